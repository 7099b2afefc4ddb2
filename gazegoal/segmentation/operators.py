"""Another operator's eyes over recorded hands: a simulated dataset's demos with re-synthesised gaze.

Calibrating the simulated operator against the paper's Table I means segmenting the same
demonstrations under many candidate operators. The hands depend on the operator only through the
eyes' lead (:meth:`~gazegoal.envs.oracle.OperatorProfile.hand_timing`), so a candidate with the
recorded hand timing is tried by re-synthesising the gaze from the recorded states, in seconds,
instead of collecting again; the result equals what a collection under that operator records
(tests/test_calibration.py). Needs the simulator.

    gazegoal ablate data/opencap-100.hdf5 --position-only --operator clean   # a preset by name
    gazegoal sweep data/*.hdf5 --operator task     # each task's preset as it stands in the code
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gazegoal.data.dataset import Demo, DatasetError, demo_keys, open_dataset


def recorded_operator(f, path: Path):
    """The operator a simulated dataset was collected with."""
    from gazegoal.envs.oracle import OperatorProfile

    if "operator" not in f["data"].attrs:
        raise DatasetError(f"{path}: records no operator (not a simulated gazegoal collection): "
                           f"its gaze cannot be re-synthesised")
    fields = json.loads(f["data"].attrs["operator"])
    return OperatorProfile(**{k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()})


def preset_mismatch(f, path: Path) -> str | None:
    """Why a simulated dataset's gaze is not what collecting it now gives, if it is not: it was
    recorded with an operator other than its task's preset as the code has it (older data, or a
    ``collect --operator`` choice); None when they agree or the file records no operator."""
    from gazegoal.envs.oracle import operator_profile
    from gazegoal.envs.tasks import task_class

    if "operator" not in f["data"].attrs:
        return None
    task = str(f["data"].attrs["task"])
    name = task_class(task).operator
    if recorded_operator(f, path) == operator_profile(name):
        return None
    return (f"{path}: collected with another operator than {task}'s preset {name!r} as it stands (older data, "
            f"before the calibration of 2026-12-15, or collect --operator): delete it to collect it anew")


def with_operator(path: str | Path, demos: list[Demo], operator) -> list[Demo]:
    """``demos`` (loaded from ``path``) with the gaze ``operator`` gives them, hands unchanged.

    ``operator``: an :class:`~gazegoal.envs.oracle.OperatorProfile`, a preset's name, or ``"task"``
    for the dataset task's preset as it stands (to see what a changed preset does to old data).
    """
    from gazegoal.envs.oracle import operator_profile
    from gazegoal.envs.recorder import resynthesise_gaze
    from gazegoal.envs.tasks import make_task, task_class

    path = Path(path)
    with open_dataset(path) as f:
        recorded = recorded_operator(f, path)
        task = str(f["data"].attrs["task"])
        if isinstance(operator, str):
            operator = operator_profile(task_class(task).operator if operator == "task" else operator)
        if operator.hand_timing() != recorded.hand_timing():
            raise ValueError(f"--operator: expected the hand timing {path} was recorded with (lead_s, latency_steps "
                             f"= {recorded.hand_timing()}), got {operator.hand_timing()}: collect anew for that operator")
        env = make_task(task, render_images=False)
        try:
            by_name = {}
            for key in tqdm(demo_keys(f), desc=f"re-synthesise gaze {path.name}", unit="demo"):
                group = f["data"][key]
                by_name[key] = resynthesise_gaze(env, int(group.attrs["seed"]), np.asarray(group["states"]),
                                                 np.asarray(group["subtask"]), operator)
        finally:
            env.close()
    return [replace(demo, gaze=by_name[demo.name]) for demo in demos]
