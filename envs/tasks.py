"""The task registry: every task's name, class and episode step limit, in one place.

A class is named by its module and imported on first use: robosuite takes seconds to import, and
``import gazegoal`` (which registers a Gymnasium id per task from this table) should not.

    >>> TASKS["OpenCap"].max_episode_steps
    400
    >>> make_task("OpenBox")
    Traceback (most recent call last):
    ...
    ValueError: unknown task 'OpenBox'; expected one of MoveFlask, OpenCap, WrapCandy
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import import_module


@dataclass(frozen=True)
class TaskSpec:
    name: str
    module: str  # the module of gazegoal.envs that defines the class of that name
    max_episode_steps: int  # about 1.5x the task's longest demo
    instruction: str  # what the operator does, in words (LeRobot's task description)

    @property
    def cls(self):
        return getattr(import_module(f"gazegoal.envs.{self.module}"), self.name)


TASKS = {spec.name: spec for spec in (
    TaskSpec("OpenCap", "opencap", 400, "hold the bottle with one hand, unscrew and lift its cap with the other"),
    TaskSpec("MoveFlask", "moveflask", 300, "pick the flask up and place it in the target slot"),
    TaskSpec("WrapCandy", "wrapcandy", 600, "place the candy on the wrapper, then fold the wrapper's corner over it"),
)}


def task_class(name: str):
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; expected one of {', '.join(sorted(TASKS))}")
    return TASKS[name].cls


def make_task(name: str, **kwargs):
    """A task's robosuite environment (:class:`~gazegoal.envs.base.DualArmTask`)."""
    return task_class(name)(**kwargs)
