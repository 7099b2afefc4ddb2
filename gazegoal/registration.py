"""The gymnasium ids: a task composed with gazegoal's SubgoalWrapper.

``gym.make("GazeGoal-OpenCap", goals="gaze", goal_source="demo", dataset="opencap.hdf5")``
builds :class:`~gazegoal.envs.gym_env.TaskEnv` and wraps it. With ``goals="none"`` there is no goal
source: ``desired_goal`` is zeros and the reward is the task's success; given a dataset and
``goal_source="demo"``, episodes still start from its demos' initial states (the held-out
placements the goal-conditioned schemes are evaluated on).
"""

from __future__ import annotations

from .dataset import IMAGE_SIZE
from .constants import DEFAULT_LOOP
from .envs.gym_env import TaskEnv
from .envs.placements import TRAIN
from .episodes import attach_goal_images, load_episodes
from .features import DEFAULT_PRETRAINED
from .goals import DEFAULT_HORIZON, GOAL_SOURCES, GoalSpace, check_scheme, check_source
from .wrappers import DEFAULT_SLACK, DemoGoals, DemoStarts, LearnedGoals, SubgoalWrapper


def make_env(
    task: str = "OpenCap",
    goals: str = "none",
    goal_source: str = "demo",
    dataset: str | None = None,
    horizon: int = DEFAULT_HORIZON,
    demos: list[str] | None = None,
    image_size=IMAGE_SIZE,
    render_mode: str | None = None,
    slack: int = DEFAULT_SLACK,
    goal_images: str | None = None,
    clip_pretrained: str | None = DEFAULT_PRETRAINED,
    control_loop: str = DEFAULT_LOOP,
    placements: str = TRAIN,
):
    """A goal-conditioned task; ``demos`` picks the dataset's demos a source uses (default all).

    ``goal_images`` (``stereo`` or ``clip``, with ``clip_pretrained`` an open_clip tag, by default
    the pretrained one the model hub serves, a checkpoint path or None for random weights) adds the
    goal frame's image to the observation; only demo goals have frames to show. ``control_loop``
    picks what runs the physics substeps (:mod:`gazegoal.envs.control`), ``placements`` the region
    a reset draws objects and arms from (:mod:`gazegoal.envs.placements`; a demo's initial state
    replaces it).
    """
    check_scheme(goals, horizon)
    if goal_source not in GOAL_SOURCES:
        raise ValueError(f"goal_source: expected one of {', '.join(GOAL_SOURCES)}, got {goal_source!r}")
    check_source(goals, goal_source)
    if goal_images is not None and (goals == "none" or goal_source != "demo"):
        raise ValueError(f"goal_images={goal_images!r}: expected goal_source='demo' and a goal scheme, got "
                         f"goal_source={goal_source!r} and goals={goals!r} (a learned predictor outputs goal "
                         "vectors, not frames)")
    if goal_images == "clip":
        from gazegoal.features import ClipFeatures, import_before_rendering

        import_before_rendering(clip=True)
    base = TaskEnv(task, image_size=image_size, render_mode=render_mode, control_loop=control_loop,
                   placements=placements)
    space = GoalSpace.from_spec(base.goal_spec)
    source = None
    if goals == "none" and dataset is not None and goal_source == "demo":
        episodes, _ = load_episodes(dataset, space, "final", task=task, names=demos)
        base = DemoStarts(base, [episode.initial_state for episode in episodes])
    elif goals != "none":
        if dataset is None:
            raise ValueError(f"goals={goals!r} needs a dataset of {task} demos (dataset=PATH)")
        episodes, _ = load_episodes(dataset, space, goals, task=task, names=demos)
        if goal_images is not None:
            embed = None
            if goal_images == "clip":
                embed = ClipFeatures(clip_pretrained).embed
            attach_goal_images(dataset, episodes, goals, goal_images, horizon, embed)
        if goal_source == "demo":
            source = DemoGoals(episodes, goals, horizon, slack)
        else:
            source = LearnedGoals(episodes, goals, horizon, slack, per_window=goal_source == "learned-windows")
    return SubgoalWrapper(base, space, source)
