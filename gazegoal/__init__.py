"""gazegoal: gaze-guided task decomposition for goal-conditioned imitation learning.

Importing the package registers the Gymnasium ids ``GazeGoal-OpenCap``, ``GazeGoal-MoveFlask`` and
``GazeGoal-WrapCandy`` (string entry points, so robosuite is imported only when an environment is
made)::

    import gymnasium as gym
    import gazegoal  # noqa: F401  (or gym.make("gazegoal:GazeGoal-OpenCap"))
    env = gym.make("GazeGoal-OpenCap")
"""

import gymnasium as gym

__version__ = "0.1.0"

# task -> episode step limit (about 1.5x its longest demo)
TASKS = {"OpenCap": 400, "MoveFlask": 300, "WrapCandy": 600}

for _task, _steps in TASKS.items():
    if f"GazeGoal-{_task}" not in gym.registry:
        gym.register(
            f"GazeGoal-{_task}",
            entry_point="gazegoal.envs.registration:make_env",
            kwargs={"task": _task},
            max_episode_steps=_steps,
        )
