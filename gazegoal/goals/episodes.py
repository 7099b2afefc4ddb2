"""Demos of a gazegoal dataset as the episodes goal sources and training read: each demo's goal
vector per frame, its sub-task boundaries under a goal scheme, its initial simulator state, and
optionally the image goals of its goal frames.

    >>> from gazegoal.goals.schemes import GoalSpace
    >>> space = GoalSpace.from_tolerances({"robot0_eef_pos": 0.02})
    >>> load_episodes("missing.hdf5", space, "oracle")
    Traceback (most recent call last):
    ...
    gazegoal.data.dataset.DatasetError: missing.hdf5: no such dataset
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gazegoal.data.dataset import IMAGE_KEYS, DatasetError, open_dataset, require_demos, segmented

from .schemes import (DEFAULT_HORIZON, GOAL_IMAGES, Episode, GoalSpec, boundaries_from_subtask, check_scheme,
                      goal_frames)


def usable_demos(path, scheme: str, task: str | None = None, names: list[str] | None = None) -> tuple[list[str], int]:
    """The demos a goal source on ``scheme`` starts its episodes from, in the file's order, and how
    many it skips (with ``gaze``: those whose segmentation is invalid). Episode ``i`` with demo
    goals starts from demo ``i % len(demos)`` of this list (:class:`~gazegoal.goals.wrappers.DemoOrder`)."""
    path = Path(path)
    with open_dataset(path) as f:
        keys = every = require_demos(f, path)
        stored_task = str(f["data"].attrs.get("task", ""))
        if task is not None and stored_task != task:
            raise DatasetError(f"{path} holds {stored_task or 'unknown'} demos, not {task}")
        if names is not None:
            unknown = sorted(set(names) - set(keys))
            if unknown:
                raise DatasetError(f"{path}: no demos named {unknown}")
            keys = [k for k in keys if k in names]
        if scheme != "gaze":
            return keys, 0
        missing = [k for k in keys if "subtask_boundaries" not in f["data"][k]]
        if missing:
            raise DatasetError(f"{path}: data/{missing[0]} has no subtask_boundaries; "
                               f"run `gazegoal segment {path}` first")
        usable = [k for k in keys if segmented(f["data"][k])]
        if not usable:
            used = f"all {len(keys)} demos" if names is None else (
                f"all {len(keys)} demos used here ({', '.join(keys[:3])}{', ...' if len(keys) > 3 else ''}; "
                f"{sum(segmented(f['data'][k]) for k in every)} of the file's {len(every)} have a valid one)")
            raise DatasetError(f"{path}: the gaze segmentation of {used} is invalid; segment it again "
                               f"(`gazegoal segment {path}` with other parameters)")
    return usable, len(keys) - len(usable)


def load_episodes(path, space, scheme: str, task: str | None = None, names: list[str] | None = None,
                  start_subtask: int = 0):
    """Demos of a gazegoal dataset as goal-source episodes: ``(episodes, skipped)``.

    ``scheme`` decides the boundaries: ``gaze`` reads ``subtask_boundaries`` (demos whose
    segmentation is invalid are skipped and counted: :func:`usable_demos`), ``oracle`` derives
    them from ``subtask``. With ``start_subtask`` k >= 1 each episode also says where it resumes
    mid-task (``Episode.resume``): at the first step of its true sub-task k.
    """
    check_scheme(scheme)
    keys, skipped = usable_demos(path, scheme, task, names)
    episodes = []
    with open_dataset(path) as f:
        for key in keys:
            group = f["data"][key]
            if not len(group["states"]):  # no initial state to start an episode from, no goal to take
                raise DatasetError(f"{path}: data/{key} has 0 steps (its states are empty); collect the dataset "
                                   f"again or delete the demo")
            obs = {k: np.asarray(group[f"obs/{k}"]) for k in space.keys if f"obs/{k}" in group}
            true_boundaries = None
            if scheme == "oracle" or start_subtask:
                true_boundaries = boundaries_from_subtask(np.asarray(group["subtask"]))
            if scheme == "gaze":
                boundaries = np.asarray(group["subtask_boundaries"])
            else:
                boundaries = true_boundaries if scheme == "oracle" else None
            resume = _resume(path, key, group, true_boundaries, start_subtask) if start_subtask else None
            episodes.append(Episode(key, space.vector(obs), boundaries, np.asarray(group["states"][0]), resume=resume))
    return episodes, skipped


def _resume(path, key: str, group, true_boundaries: np.ndarray, subtask: int) -> dict:
    """Where demo ``key`` (its HDF5 ``group``) begins its true sub-task ``subtask``: that step's
    state, the actions executed before it and the index (the keywords of a mid-task start)."""
    begins = true_boundaries[1:-1]
    if len(begins) < subtask:
        raise DatasetError(f"{path}: data/{key} has {len(begins) + 1} true sub-tasks; it cannot start at "
                           f"sub-task {subtask}")
    step = int(begins[subtask - 1])
    return {"state": np.asarray(group["states"][step]), "actions": np.asarray(group["actions"][:step]),
            "subtask": subtask}


def goal_image_embed(goal: GoalSpec):
    """What maps ``goal``'s goal frames to its image goals: CLIP's image embedding with its weights for
    ``images="clip"``, else None (stereo frames are the goal as they are)."""
    if goal.images != "clip":
        return None
    from gazegoal.segmentation.features import ClipFeatures

    return ClipFeatures(goal.clip_pretrained).embed


def attach_goal_images(path, episodes: list, scheme: str, kind: str, horizon: int = DEFAULT_HORIZON,
                       embed=None) -> None:
    """Fill ``episode.images`` with the image goal of every goal frame of ``scheme``.

    ``kind`` is ``stereo`` (the rendered pair, channel-first) or ``clip`` (``embed`` maps
    (N, H, W, 3) uint8 images to (N, D) features; each eye is embedded and the two concatenated).
    Only goal frames are read or embedded: they are a few per demo for the segment schemes.
    """
    if kind not in GOAL_IMAGES:
        raise ValueError(f"image goal: expected one of {', '.join(GOAL_IMAGES)}, got {kind!r}")
    if kind == "clip" and embed is None:
        raise ValueError("clip image goals need an embed function (goal_image_embed)")
    with open_dataset(path) as f:
        for episode in episodes:
            group = f["data"][episode.name]
            missing = [k for k in IMAGE_KEYS if k not in group]
            if missing:
                raise DatasetError(f"{path}: data/{episode.name} has no {missing[0]}; image goals need rendered "
                                   f"frames: run `gazegoal render {path} --images WxH` first")
            frames = goal_frames(scheme, len(episode), episode.boundaries, horizon)
            left, right = (np.asarray(group[k][frames.tolist()]) for k in IMAGE_KEYS)
            if kind == "stereo":
                images = np.concatenate([left, right], axis=-1).transpose(0, 3, 1, 2)
            else:
                images = np.concatenate([embed(left), embed(right)], axis=-1).astype(np.float32)
            episode.images = dict(zip(frames.tolist(), images))
