"""The simulation (installed as ``gazegoal.envs``): robosuite tasks on two UR5e arms, the scripted
expert and gaze oracle, the recorder, the control loop and the Gymnasium view of a task.

robosuite warns on every import and every environment about what this project configures on
purpose (no private macro file, robots and IK solvers it does not use, controller parts a UR5e does
not have); those warnings are held back here unless ``GAZEGOAL_ROBOSUITE_LOG=WARNING`` (or INFO)
asks for them, or a command's ``--verbose``. Errors always pass.

Importing this package registers the tasks with robosuite (``robosuite.make("OpenCap")``, and so
robomimic's ``EnvUtils.create_env_from_metadata`` on a gazegoal dataset) without importing
robosuite, which takes seconds: a task's entry is added to robosuite's registry when robosuite
is first imported, as a factory that imports the task's module on first use.
"""

import importlib.abc
import importlib.util
import logging
import os
import sys

from .tasks import TASKS, make_task

ROBOSUITE_LOG = "GAZEGOAL_ROBOSUITE_LOG"


class _RobosuiteLevel(logging.Filter):
    def __init__(self, level: str):
        super().__init__()
        self.level = getattr(logging, level.upper(), None)
        if not isinstance(self.level, int):
            raise ValueError(f"{ROBOSUITE_LOG}: expected DEBUG, INFO, WARNING or ERROR, got {level!r}")

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= self.level


_robosuite_filter = _RobosuiteLevel(os.environ.get(ROBOSUITE_LOG, "ERROR"))
# a filter on robosuite's own logger, set before robosuite first configures it: it survives the
# level robosuite sets
logging.getLogger("robosuite_logs").addFilter(_robosuite_filter)


def show_robosuite_warnings(level: str = "WARNING") -> None:
    """Let robosuite's messages of ``level`` and above through (a command's ``--verbose``)."""
    _robosuite_filter.level = _RobosuiteLevel(level).level


def _register(registry: dict) -> None:
    for name in TASKS:
        # the class itself replaces this entry when its module is imported (robosuite's metaclass)
        registry.setdefault(name, lambda *args, _name=name, **kwargs: make_task(_name, *args, **kwargs))


class _RegisterWhenImported(importlib.abc.MetaPathFinder):
    """Adds the tasks to robosuite's registry right after ``robosuite.environments.base`` runs."""

    MODULE = "robosuite.environments.base"

    def find_spec(self, fullname, path, target=None):
        if fullname != self.MODULE:
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        run = spec.loader.exec_module

        def exec_module(module):
            run(module)
            _register(module.REGISTERED_ENVS)

        spec.loader.exec_module = exec_module
        return spec


if _RegisterWhenImported.MODULE in sys.modules:
    _register(sys.modules[_RegisterWhenImported.MODULE].REGISTERED_ENVS)
else:
    sys.meta_path.insert(0, _RegisterWhenImported())
