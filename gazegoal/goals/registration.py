"""The gymnasium ids: a task composed with gazegoal's SubgoalWrapper.

``gym.make("GazeGoal-OpenCap", goal=GoalSpec("gaze", source="demo"), dataset="opencap.hdf5")``
builds :class:`~gazegoal.envs.gym_env.TaskEnv` and wraps it; the spec's fields may be given as
keywords instead (``goals="gaze", goal_source="demo"``: :data:`GOAL_KEYWORDS`). With goals ``none``
there is no goal source: ``desired_goal`` is zeros and the reward is the task's success; given a
dataset and goal source ``demo``, episodes still start from its demos' initial states (the
held-out placements the goal-conditioned schemes are evaluated on).
"""

from __future__ import annotations

from gazegoal.constants import DEFAULT_LOOP
from gazegoal.data.dataset import IMAGE_SIZE
from gazegoal.envs.gym_env import TaskEnv
from gazegoal.envs.placements import TRAIN

from .episodes import attach_goal_images, goal_image_embed, load_episodes
from .schemes import GoalSpace, GoalSpec, GoalSpecError
from .wrappers import DemoGoals, DemoStarts, LearnedGoals, SubgoalWrapper

# the keyword of each GoalSpec field, as make_env took them before there was a GoalSpec
GOAL_KEYWORDS = {"goals": "goals", "horizon": "horizon", "source": "goal_source", "slack": "slack",
                 "images": "goal_images", "clip_pretrained": "clip_pretrained"}


def make_env(
    task: str = "OpenCap",
    *,
    goal: GoalSpec | None = None,
    dataset: str | None = None,
    demos: list[str] | None = None,
    image_size=IMAGE_SIZE,
    render_mode: str | None = None,
    control_loop: str = DEFAULT_LOOP,
    placements: str = TRAIN,
    starts: str | None = None,
    start_demos: list[str] | None = None,
    start_subtask: int = 0,
    **goal_fields,
):
    """A goal-conditioned task fed the goals of ``goal`` (:class:`~gazegoal.goals.schemes.GoalSpec`; by
    default none), or of ``goal_fields``, its fields as keywords; ``demos`` picks the dataset's
    demos a source uses (default all).

    Image goals come from demo frames, which the dataset must hold. ``control_loop`` picks what runs
    the physics substeps (:mod:`gazegoal.envs.control`), ``placements`` the region a reset draws
    objects and arms from (:mod:`gazegoal.envs.placements`; a demo's initial state replaces it).
    ``starts`` names a dataset whose demos' initial states every episode starts from instead (learned
    goals, or none, on a test set's states; ``start_demos`` picks its demos, default all).
    ``start_subtask`` k >= 1 starts each episode from its demo mid-task instead: where the demo's
    true sub-task k begins, the free hands moved by a seeded offset
    (:class:`~gazegoal.envs.gym_env.MidTaskStart`); the goal source starts at that sub-task.
    """
    goal = goal_from_keywords(goal, goal_fields)
    if starts is not None and goal.goals != "none" and goal.source == "demo":
        raise ValueError(f"starts={starts!r}: expected a learned goal source or goals none, got goal source 'demo' "
                         f"(demo goals start from their own demos)")
    if starts is None and goal.goals == "none" and dataset is not None and goal.source == "demo":
        starts, start_demos = dataset, demos
    demo_goals = goal.goals != "none" and goal.source == "demo"
    if start_subtask < 0 or (start_subtask and not (demo_goals or starts is not None)):
        raise ValueError(f"start_subtask={start_subtask}: expected 0, or >= 1 for episodes that start from demos "
                         f"(demo goals, goals none on a dataset, or starts=PATH)")
    if goal.images == "clip":
        from gazegoal.segmentation.features import import_before_rendering

        import_before_rendering(clip=True)
    base = TaskEnv(task, image_size=image_size, render_mode=render_mode, control_loop=control_loop,
                   placements=placements)
    space = GoalSpace.from_tolerances(base.goal_tolerances)
    source = None
    if starts is not None:
        episodes, _ = load_episodes(starts, space, "final", task=task, names=start_demos, start_subtask=start_subtask)
        base = DemoStarts(base, [episode.initial_state for episode in episodes], [episode.name for episode in episodes],
                          [episode.resume for episode in episodes] if start_subtask else None)
    if goal.goals != "none":
        if dataset is None:
            raise ValueError(f"goals={goal.goals!r} needs a dataset of {task} demos (dataset=PATH)")
        episodes, _ = load_episodes(dataset, space, goal.goals, task=task, names=demos,
                                    start_subtask=start_subtask if demo_goals else 0)
        if goal.images is not None:
            attach_goal_images(dataset, episodes, goal.goals, goal.images, goal.horizon, goal_image_embed(goal))
        if goal.source == "demo":
            source = DemoGoals(episodes, goal.goals, goal.horizon, goal.slack)
        else:
            source = LearnedGoals(episodes, goal.goals, goal.horizon, goal.slack,
                                  per_window=goal.source == "learned-windows")
    return SubgoalWrapper(base, space, source)


def goal_from_keywords(goal: GoalSpec | None, goal_fields: dict) -> GoalSpec:
    """``goal``, or the spec of its fields given as keywords (:data:`GOAL_KEYWORDS`), refused in
    those keywords' names; not both."""
    unknown = sorted(set(goal_fields) - set(GOAL_KEYWORDS.values()))
    if unknown:
        raise TypeError(f"make_env() got an unexpected keyword argument {unknown[0]!r}")
    if goal is not None and goal_fields:
        raise TypeError(f"make_env(): expected goal=GoalSpec(...) or its fields as keywords, got both (goal and "
                        f"{', '.join(goal_fields)})")
    if goal is not None and not isinstance(goal, GoalSpec):
        raise TypeError(f"make_env(): expected goal to be a GoalSpec, got {goal!r}")
    if goal is not None:
        return goal
    try:
        return GoalSpec(**{field: goal_fields[name] for field, name in GOAL_KEYWORDS.items() if name in goal_fields})
    except GoalSpecError as exc:
        raise exc.named(GOAL_KEYWORDS) from None
