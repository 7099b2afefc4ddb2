"""gazegoal: gaze-guided task decomposition for goal-conditioned imitation learning.

The stages, each importable from here: the dataset format (:func:`load_demos`), the segmenter
(:class:`GazeSegmenter` with its :class:`SegmenterConfig`, :func:`segment_dataset` for a whole
file), goals (:class:`GoalSpace`, :func:`load_episodes`) and the goal-conditioned wrapper
(:class:`SubgoalWrapper` fed by :class:`DemoGoals` or :class:`LearnedGoals`; ``gym.make`` takes a
:class:`GoalSpec`). Training, which needs torch, is :mod:`gazegoal.training`; the simulation is
:mod:`gazegoal.envs`. Each stage is a subpackage, importing only those before it:
:mod:`gazegoal.data`, :mod:`gazegoal.envs`, :mod:`gazegoal.segmentation`, :mod:`gazegoal.goals`,
:mod:`gazegoal.training`, :mod:`gazegoal.study`.

Importing the package registers the Gymnasium ids ``GazeGoal-OpenCap``, ``GazeGoal-MoveFlask`` and
``GazeGoal-WrapCandy`` (string entry points, so robosuite is imported only when an environment is
made)::

    import gymnasium as gym
    import gazegoal  # noqa: F401  (or gym.make("gazegoal:GazeGoal-OpenCap"))
    env = gym.make("GazeGoal-OpenCap")

    >>> import gazegoal
    >>> sorted(gazegoal.TASKS)
    ['MoveFlask', 'OpenCap', 'WrapCandy']
    >>> gazegoal.SegmenterConfig().window
    20
"""

from importlib import metadata as _metadata

from .data.machine import pin as _pin
from .lazy import lazy_exports as _lazy_exports

# before numpy, OpenBLAS and torch load (so every import below comes after it): the numerics of
# every AVX2 machine, gazegoal.data.machine
_pin()

import gymnasium as gym  # noqa: E402

from .envs.tasks import TASKS  # noqa: E402  (names and step limits only: no robosuite)

# the public names and the stage each comes from, imported when first used: ``import
# gazegoal.segmentation.segment`` then loads the segmenter alone (no h5py), a flag or a config no simulator
_EXPORTS = {
    "DatasetError": "data.dataset", "Demo": "data.dataset", "load_demos": "data.dataset",
    "SegmenterConfig": "segmentation.segment", "GazeSegmenter": "segmentation.segment",
    "Segmentation": "segmentation.segment", "segment_dataset": "segmentation.pipeline",
    "SCHEMES": "goals.schemes", "GoalSpace": "goals.schemes", "GoalSpec": "goals.schemes", "Episode": "goals.schemes",
    "load_episodes": "goals.episodes", "SubgoalWrapper": "goals.wrappers", "DemoGoals": "goals.wrappers",
    "LearnedGoals": "goals.wrappers", "DemoStarts": "goals.wrappers",
}

__getattr__, __dir__ = _lazy_exports(__name__, _EXPORTS)


__version__ = _metadata.version("gazegoal")  # the installed metadata: pyproject.toml's at install
ENV_ID = "GazeGoal-{}"  # a task's Gymnasium id

__all__ = [
    "TASKS", "DatasetError", "Demo", "load_demos", "SegmenterConfig", "GazeSegmenter", "Segmentation",
    "segment_dataset", "SCHEMES", "GoalSpace", "GoalSpec", "Episode", "load_episodes", "SubgoalWrapper", "DemoGoals",
    "LearnedGoals", "DemoStarts", "ENV_ID", "env_id", "__version__",
]


def env_id(task: str) -> str:
    """``task``'s id for ``gym.make`` with its module named, so it works before ``import gazegoal``
    too (and in an evaluation's worker processes)."""
    return f"gazegoal:{ENV_ID.format(task)}"


for _spec in TASKS.values():
    if ENV_ID.format(_spec.name) not in gym.registry:
        gym.register(
            ENV_ID.format(_spec.name),
            entry_point="gazegoal.goals.registration:make_env",
            kwargs={"task": _spec.name},
            max_episode_steps=_spec.max_episode_steps,
            additional_wrappers=(gym.envs.registration.WrapperSpec(
                "GoalEnvMethods", "gazegoal.goals.wrappers:GoalEnvMethods", {}),),
        )
