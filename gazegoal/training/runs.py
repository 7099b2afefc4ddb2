"""Run folders and their names: a run is one trained policy, named by what shapes it.

``<out>/<task>-<goals>-s<seed>-<hash>/`` holds ``policy.zip``, ``train_log.json`` and
``machine.json``; the hash covers the configuration fields that shape training, a fingerprint of
the demos and their split, and (for gaze goals) the segmenter's parameters. Each evaluation of the
policy gets ``eval-<goal source>-<hash>/`` inside (``eval-<goal source>-<region>-<hash>/`` in a
placement region other than the training one, ``...-subtask<K>-<hash>/`` from mid-task starts,
``eval-<goal source>-validation-<hash>/`` from the validation demos' states), its hash over the
fields that change the rollouts only, so evaluating a policy another way does not train it again.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, fields
from importlib.metadata import version
from pathlib import Path

import h5py
import numpy as np

from gazegoal.data.dataset import open_dataset
from gazegoal.data.machine import numerics
from gazegoal.envs.placements import TRAIN

from .config import Role, TrainConfig


def _with(*roles: str) -> tuple[str, ...]:
    """TrainConfig's fields of these roles (each field says its own where it is defined)."""
    return tuple(f.name for f in fields(TrainConfig) if f.metadata["role"] in roles)


# fields that change the rollouts but not the policy: an evaluation of its own in the run's folder
EVALUATION = _with(Role.ROLLOUTS, Role.EVALUATION)
# ... of which these shape the policy too when rollouts choose its checkpoint (--select rollouts)
SELECTION = _with(Role.ROLLOUTS)
SELECTION_BUDGET = _with(Role.BUDGET)
IRRELEVANT = _with(Role.IGNORED)
# those, and the fields the data fingerprint and the test set's fingerprint cover
UNUSED = _with(Role.IGNORED, Role.DATA, Role.TEST_SET)
# fields added after runs were first named: the value those runs had ("lean" is bit for bit the stock
# loop they ran with, whatever the default loop becomes)
ADDED = {f.name: f.metadata["added"] for f in fields(TrainConfig) if "added" in f.metadata}


def _named(config: TrainConfig, names) -> dict:
    return {k: getattr(config, k) for k in names if not (k in ADDED and getattr(config, k) == ADDED[k])}


def run_params(config: TrainConfig) -> dict:
    shaping = [k for k in asdict(config) if k not in EVALUATION + UNUSED]
    if not config.relative_goal:  # goals none: the same observation whatever the goal input
        shaping.remove("goal_input")
    if config.select == "rollouts":
        shaping += SELECTION
    else:
        shaping = [k for k in shaping if k not in SELECTION_BUDGET]
    return _named(config, shaping)


def evaluation_params(config: TrainConfig) -> dict:
    return _named(config, EVALUATION)


def digest(params: dict) -> str:
    return hashlib.sha1(json.dumps(params, sort_keys=True).encode()).hexdigest()[:10]


def data_digest(path: Path, train: list[str], valid: list[str]) -> str:
    """A fingerprint of the recordings a run learns from and is evaluated on, and of their split:
    a dataset collected again trains the same run only if it is equal bit for bit. Segmentations
    are left out (their parameters name the run) and so are rendered images (made from the states)."""
    sha = hashlib.sha1(json.dumps([train, valid]).encode())

    def add(name, item):
        if isinstance(item, h5py.Dataset) and name != "subtask_boundaries" and not name.endswith("_image"):
            sha.update(name.encode())
            sha.update(np.ascontiguousarray(item[()]).tobytes())

    with open_dataset(path) as f:
        for demo in train + valid:
            f["data"][demo].visititems(add)
    return sha.hexdigest()[:10]


def run_folder(config: TrainConfig, data: str, segmentation: dict) -> Path:
    params = run_params(config) | {"data": data}
    if config.goals == "gaze":  # a dataset segmented again (other parameters) trains a new policy
        params["segmentation"] = segmentation
    return Path(config.out) / f"{config.task}-{config.goals}-s{config.seed}-{digest(params)}"


def evaluation_folder(config: TrainConfig, run: Path, test: str | None = None) -> Path:
    """The folder of ``config``'s evaluation (in its one region) of the policy in ``run``; ``test``:
    the fingerprint of the test set the evaluation runs on, if it runs on one. A region other than
    the training one is named in the folder too, so that a reader sees where it evaluated, and so
    are the validation demos' starts (``--learned-starts validation``). A
    configuration evaluated as another (:attr:`TrainConfig.evaluated_as`) has that one's folder."""
    config = config.evaluated_as
    params = evaluation_params(config) | ({"test": test} if test else {})
    where = "" if config.eval_region == TRAIN else f"{config.eval_region}-"
    where += "validation-" if config.learned_starts == "validation" else ""
    mid = f"subtask{config.start_subtask}-" if config.start_subtask else ""
    return run / f"eval-{config.goal_source}-{where}{mid}{digest(params)}"


def machine() -> dict:
    """What a policy was trained or evaluated with: the same run gives the same weights bit for bit
    only with the same libraries on the same kind of CPU (torch picks kernels by instruction set;
    :mod:`gazegoal.data.machine` says what else)."""
    import torch

    return {**numerics(), "isa": torch.backends.cpu.get_cpu_capability(),
            **{name: version(name) for name in ("torch", "stable-baselines3")}}


def cpu_kind(machine: dict) -> str:
    """The part of :func:`machine` that decides the weights' bits: the CPU and the kernels torch picked."""
    return f"{machine['cpu']} ({machine['isa']})"
