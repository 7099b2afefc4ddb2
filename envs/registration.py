"""The gymnasium ids: a task composed with gazegoal's SubgoalWrapper.

``gym.make("GazeGoal-OpenCap", goals="gaze", goal_source="demo", dataset="opencap.hdf5")``
builds :class:`~envs.gym_env.TaskEnv` and wraps it. Without a dataset (or with ``goals="none"``)
there is no goal source: ``desired_goal`` is zeros and the reward is the task's success.
"""

from __future__ import annotations

from gazegoal.dataset import load_episodes
from gazegoal.goals import GoalSpace, check_scheme
from gazegoal.wrappers import DemoGoals, LearnedGoals, SubgoalWrapper

from .gym_env import TaskEnv

SOURCES = ("demo", "learned")


def make_env(
    task: str = "OpenCap",
    goals: str = "none",
    goal_source: str = "demo",
    dataset: str | None = None,
    horizon: int = 10,
    demos: list[str] | None = None,
    image_size=(320, 180),
    render_mode: str | None = None,
    slack: int = 10,
):
    """A goal-conditioned task; ``demos`` picks the dataset's demos a source uses (default all)."""
    check_scheme(goals, horizon)
    if goal_source not in SOURCES:
        raise ValueError(f"unknown goal source {goal_source!r}; choose one of {', '.join(SOURCES)}")
    base = TaskEnv(task, image_size=image_size, render_mode=render_mode)
    space = GoalSpace.from_spec(base.goal_spec)
    source = None
    if goals != "none":
        if dataset is None:
            raise ValueError(f"goals={goals!r} needs a dataset of {task} demos (dataset=PATH)")
        episodes, _ = load_episodes(dataset, space, goals, task=task, names=demos)
        if goal_source == "demo":
            source = DemoGoals(episodes, goals, horizon, slack)
        else:
            source = LearnedGoals(episodes, goals, horizon, slack)
    return SubgoalWrapper(base, space, source)
