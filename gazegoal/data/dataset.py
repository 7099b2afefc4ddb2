"""The project's HDF5 dataset: robomimic's layout plus gaze, and the authors' per-demo files.

Layout of a gazegoal dataset (robomimic's, see its docs)::

    data                      attrs: total, env_args (JSON: robomimic's env metadata), task, seed,
                                     operator (JSON), action_noise, placements, nominal_frame [W, H],
                                     control_freq, attempts, failures, numerics (JSON),
                                     control_loop (``fast`` only: the demos of the compiled loop)
    data/demo_<i>             attrs: num_samples, seed, model_file, complete, machine (JSON)
        states    (T, S)      MuJoCo flattened state before each action
        actions   (T, 14)     float64, as executed, per arm: dx dy dz, axis-angle, gripper
        expert_actions (T, 14) the expert's commands (differ from actions under --action-noise)
        rewards, dones (T,)
        subtask       (T,)    ground-truth sub-task index
        gaze_landmark (T,)    landmark actually fixated (-1: glance elsewhere or blink)
        gaze_phase    (T,)    landmark attended (its changes are the true gaze transitions)
        obs/<key>             low-dimensional observations (robot proprioception, object poses)
        obs/gaze      (T, 4)  float32 [lx, ly, rx, ry] in pixels of the nominal frame, NaN = blink
        obs/stereo_left_image, obs/stereo_right_image (T, H, W, 3) uint8 RGB, when rendered
        next_obs/<key>        the observation after each action (robomimic's), every obs key
        subtask_boundaries    [0, b1, ..., T] written by ``gazegoal segment`` (attrs: parameters)
    mask/train, mask/valid    demo names (bytes) of the default split (:func:`split_demos`)

Replaying ``actions`` from ``states[0]`` in a fresh environment under the file's control loop
reproduces ``states`` bit for bit.
A demo is written under ``unfinished/`` and moved into ``data/`` whole, then the file is flushed:
an interrupted collection keeps every finished demo, and a half-written one is never in ``data/``.
"""

from __future__ import annotations

import json
import logging
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from filelock import FileLock, Timeout

# the format's sizes and keys, named here as well as in their leaf module
from gazegoal.constants import (IMAGE_KEYS, IMAGE_SIDES, IMAGE_SIZE, NOMINAL_FRAME,  # noqa: F401
                                VALID_FRACTION, check_image_size)  # noqa: F401

log = logging.getLogger(__name__)

UNFINISHED = "unfinished"  # where a demo is written before it moves into data/


class DatasetError(ValueError):
    """A dataset that cannot be used, with the file, demo and key at fault."""


class DatasetInUse(DatasetError):
    """A dataset another process is writing (HDF5's file lock or :func:`writing`'s): left untouched."""


@dataclass
class Demo:
    """What the segmenter and the goal schemes need of one demonstration.

        >>> demo = Demo("demo_0", gaze=np.full((100, 4), 640.0))    # [lx, ly, rx, ry], pixels of ``frame``
        >>> len(demo), demo.frame
        (100, (1280, 720))
    """

    name: str
    gaze: np.ndarray  # (T, 4) pixels of ``frame``
    frame: tuple[int, int] = NOMINAL_FRAME
    left_images: np.ndarray | None = None  # (T, H, W, 3) RGB
    right_images: np.ndarray | None = None
    gaze_phase: np.ndarray | None = None  # ground truth where known
    subtask: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.gaze)


def open_dataset(path: str | Path, mode: str = "r") -> h5py.File:
    """``h5py.File`` of an existing dataset file; a missing, foldered or unreadable one (empty,
    truncated, not HDF5, locked by a writer) is a :class:`DatasetError` naming it."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such dataset" if not path.exists() else f"{path}: expected an HDF5 file, got a folder")
    try:
        return h5py.File(path, mode)
    except OSError as exc:
        reason = str(exc).splitlines()[0]
        if "unable to lock file" in reason.lower():  # HDF5's own lock: a writer has the file open
            raise DatasetInUse(f"{path}: in use by another process writing it ({reason})") from None
        raise DatasetError(f"{path}: not a readable HDF5 file ({reason})") from None


@contextmanager
def writing(path: str | Path, create: bool = False):
    """Hold the dataset's own write lock (``<file>.lock`` beside it) while a block writes it.

    HDF5 refuses a second writer only where its file locking is on; on the network file systems of
    clusters it is often off (``HDF5_USE_FILE_LOCKING=FALSE``), and two writers then corrupt the
    file. Every gazegoal command that writes a dataset (collect, segment, render) holds this lock,
    so a second one is refused at once, naming the file; readers are not held back. Unless
    ``create``, a missing or unreadable dataset is named before any lock file is made beside it.
    """
    if not create:
        open_dataset(path).close()
    lock = FileLock(f"{path}.lock")
    try:
        lock.acquire(timeout=0)
    except Timeout:
        raise DatasetInUse(f"{path}: in use by another process writing it (a collection, segmentation or "
                           f"render); run this once it has finished") from None
    try:
        yield
    finally:
        lock.release()


def demo_keys(f: h5py.File) -> list[str]:
    """Complete demos in index order."""
    if "data" not in f:
        return []
    # "complete": files written before demos were staged under unfinished/ may hold half a demo in data/
    keys = [k for k in f["data"] if k.startswith("demo_") and f["data"][k].attrs.get("complete", False)]
    return sorted(keys, key=lambda k: int(k.split("_")[1]))


def require_demos(f: h5py.File, path) -> list[str]:
    """:func:`demo_keys`, refusing a file that holds none (a reader has nothing to do with it)."""
    keys = demo_keys(f)
    if not keys:
        raise DatasetError(f"{path}: the dataset holds no complete demo")
    return keys


def action_labels(group: h5py.Group) -> str:
    """The key of a demo's action labels: the expert's commands where the executed ones carry DART noise."""
    return "expert_actions" if "expert_actions" in group else "actions"


def segmented(group: h5py.Group) -> bool:
    """Whether a demo holds a gaze segmentation the segmenter found valid."""
    return "subtask_boundaries" in group and group["subtask_boundaries"].attrs.get("status") == "ok"


def write_demo(f: h5py.File, index: int, demo: dict, attrs: dict) -> None:
    """Append one demo; ``demo`` maps dataset paths (``obs/gaze``) to arrays.

    The demo is written under ``unfinished/`` and moved into ``data/`` whole, so a reader (robomimic
    counts every group of ``data/``) never sees half a demo; the masks are then made again.
    """
    name = f"demo_{index}"
    if UNFINISHED in f:
        del f[UNFINISHED]  # a half-written leftover of an interrupted run
    group = f.create_group(f"{UNFINISHED}/{name}")
    for key, value in demo.items():
        value = np.asarray(value)
        compression = "gzip" if value.dtype == np.uint8 and value.ndim == 4 else None
        group.create_dataset(key, data=value, compression=compression, track_times=False)
    for key, value in attrs.items():
        group.attrs[key] = value
    group.attrs["num_samples"] = len(demo["actions"])
    group.attrs["complete"] = True
    f.move(f"{UNFINISHED}/{name}", f"data/{name}")
    del f[UNFINISHED]
    f["data"].attrs["total"] = int(f["data"].attrs.get("total", 0)) + len(demo["actions"])
    write_masks(f)
    f.flush()


def split_demos(keys: list[str], fraction: float = VALID_FRACTION, seed: int = 0) -> tuple[list[str], list[str]]:
    """The train/validation split of a dataset's demos: ``fraction`` of them (at least one) held out
    by a seeded permutation, both lists in index order.

        >>> split_demos([f"demo_{i}" for i in range(5)])
        (['demo_0', 'demo_1', 'demo_3', 'demo_4'], ['demo_2'])
    """
    order = np.random.default_rng(seed).permutation(len(keys))
    n_valid = max(1, int(round(fraction * len(keys))))
    valid = sorted((keys[i] for i in order[:n_valid]), key=lambda k: int(k.split("_")[1]))
    return [k for k in keys if k not in valid], valid


def write_masks(f: h5py.File) -> None:
    """robomimic's ``mask/train`` and ``mask/valid`` (demo names as bytes) of the default split."""
    train, valid = split_demos(demo_keys(f))
    for key, names in (("train", train), ("valid", valid)):
        if f"mask/{key}" in f:
            del f[f"mask/{key}"]
        f.create_dataset(f"mask/{key}", data=np.array(names, dtype="S"))


def dataset_task(path: str | Path) -> str | None:
    """The simulated task a gazegoal file records (its ``data`` attribute), None for other data."""
    path = Path(path)
    if path.is_dir() or not path.exists():
        return None
    with open_dataset(path) as f:
        return str(f["data"].attrs["task"]) if "data" in f and "task" in f["data"].attrs else None


def load_demos(path: str | Path, images: bool = False, strict: bool = False) -> list[Demo]:
    """Read a gazegoal HDF5 file or a folder of the authors' per-demo ``.h5`` files (``strict``: see
    :func:`load_authors_folder`)."""
    path = Path(path)
    if path.is_dir():
        return load_authors_folder(path, images=images, strict=strict)
    demos = []
    with open_dataset(path) as f:
        keys = require_demos(f, path)
        frame = _frame(path, f["data"].attrs.get("nominal_frame", NOMINAL_FRAME))
        for key in keys:
            group = f["data"][key]
            if "obs/gaze" not in group:
                raise DatasetError(f"{path}: data/{key} has no obs/gaze")
            gaze = _gaze(path, f"data/{key}/obs/gaze", group["obs/gaze"])
            left = right = None
            if images:
                missing = [name for name in IMAGE_KEYS if name not in group]
                if missing:
                    raise DatasetError(
                        f"{path}: data/{key} has no {missing[0]}: features need images "
                        f"(add them with `gazegoal render {path} --images WxH`)"
                    )
                left, right = (np.asarray(group[name]) for name in IMAGE_KEYS)
            demos.append(
                Demo(
                    name=key,
                    gaze=gaze,
                    frame=frame,
                    left_images=left,
                    right_images=right,
                    gaze_phase=_labels(path, f"data/{key}/gaze_phase", group, len(gaze)),
                    subtask=_labels(path, f"data/{key}/subtask", group, len(gaze)),
                )
            )
    return demos


def _frame(path: Path, value) -> tuple[int, int]:
    size = np.asarray(value)
    if size.shape != (2,) or not np.issubdtype(size.dtype, np.number) or not (size > 0).all():
        raise DatasetError(f"{path}: data attribute nominal_frame: expected [width, height] in pixels, got {value!r}")
    return int(size[0]), int(size[1])


def _gaze(path: Path, key: str, dataset: h5py.Dataset) -> np.ndarray:
    if len(dataset.shape) != 2 or dataset.shape[1] != 4 or not np.issubdtype(dataset.dtype, np.number):
        raise DatasetError(f"{path}: {key}: expected numbers of shape (T, 4) [lx, ly, rx, ry], got "
                           f"{dataset.dtype} of shape {dataset.shape}")
    return np.asarray(dataset, dtype=np.float64)


def _labels(path: Path, key: str, group: h5py.Group, length: int) -> np.ndarray | None:
    """A per-step integer label (ground truth), None where the file has none."""
    name = key.rsplit("/", 1)[1]
    if name not in group:
        return None
    labels = group[name]
    if labels.shape != (length,) or not np.issubdtype(labels.dtype, np.integer):
        raise DatasetError(f"{path}: {key}: expected {length} integers (one per gaze step), got {labels.dtype} "
                           f"of shape {labels.shape}")
    return np.asarray(labels)


def load_authors_folder(folder: Path, images: bool = False, strict: bool = False) -> list[Demo]:
    """The released code's format: one ``.h5`` per demo, ``left_img``/``right_img`` BGR, ``gaze``.

    A file that is not such a demo is named on stderr and skipped, so the others are segmented;
    ``strict`` stops at the first instead.
    """
    files = sorted(folder.glob("*.h5"))
    if not files:
        raise DatasetError(f"{folder}: no .h5 demo files")
    demos = []
    for file in files:
        try:
            demos.append(_authors_demo(file, images))
        except DatasetError as exc:
            if strict:
                raise
            log.warning("skipped %s", exc)
    if not demos:
        raise DatasetError(f"{folder}: none of its {len(files)} .h5 files is a readable demo")
    return demos


def _authors_demo(file: Path, images: bool) -> Demo:
    with open_dataset(file) as f:
        needed = ["gaze", "left_img"] + (["right_img"] if images else [])
        missing = [k for k in needed if k not in f]
        if missing:
            raise DatasetError(f"{file}: no {missing[0]!r} dataset (the released code's demos hold gaze, left_img "
                               f"and right_img)")
        gaze = _gaze(file, "gaze", f["gaze"])
        if len(f["left_img"].shape) != 4:
            raise DatasetError(f"{file}: left_img: expected images of shape (T, H, W, 3), got {f['left_img'].shape}")
        height, width = f["left_img"].shape[1:3]
        left = right = None
        if images:
            left = np.asarray(f["left_img"])[..., ::-1].copy()  # stored BGR
            right = np.asarray(f["right_img"])[..., ::-1].copy()
    return Demo(name=file.name, gaze=gaze, frame=(width, height), left_images=left, right_images=right)


def write_boundaries(path: str | Path, results: dict[str, "object"], params: dict) -> None:
    """Store segmentations, replacing only an earlier segmentation.

    In a gazegoal file: ``data/<demo>/subtask_boundaries`` with the parameters and status in its
    attrs (invalid demos get an empty array and their reason). In the authors' folder:
    ``change_steps`` in each valid demo's file, as their code does.
    """
    path = Path(path)
    if path.is_dir():
        for name, result in results.items():
            with h5py.File(path / name, "a") as f:
                if "change_steps" in f:
                    del f["change_steps"]
                if result.ok:
                    f.create_dataset("change_steps", data=np.asarray(result.boundaries, dtype=np.int64))
        return
    with writing(path), open_dataset(path, "a") as f:
        for name, result in results.items():
            group = f["data"][name]
            if "subtask_boundaries" in group:
                del group["subtask_boundaries"]
            data = np.asarray(result.boundaries if result.ok else [], dtype=np.int64)
            ds = group.create_dataset("subtask_boundaries", data=data)
            ds.attrs["params"] = json.dumps(params)
            ds.attrs["status"] = "ok" if result.ok else "invalid"
            ds.attrs["reason"] = result.reason
            ds.attrs["theta_pos"] = result.theta_pos
            ds.attrs["theta_feat"] = result.theta_feat
