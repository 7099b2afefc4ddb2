"""A gazegoal dataset in LeRobot's v3.0 layout, with gaze and the sub-task of every frame.

    DIR/meta/info.json                        features, totals, fps, path templates
    DIR/meta/stats.json                       min, max, mean, std, count, q01 ... q99 of each feature
    DIR/meta/tasks.parquet                    the task's instruction (index "task", task_index)
    DIR/meta/subtasks.parquet                 the sub-task names (index "subtask", subtask_index)
    DIR/meta/episodes/chunk-000/file-000.parquet  one row per demo: length, frame range, video times
    DIR/data/chunk-000/file-000.parquet       one row per frame
    DIR/videos/observation.images.head_<eye>/chunk-000/file-000.mp4   all demos, one after another

Per frame: ``observation.state`` (every low-dimensional observation, float32, named in info.json),
``observation.gaze`` (pixels of the nominal frame, 0 during a blink) with
``observation.gaze_valid`` (False during a blink: LeRobot's statistics would turn NaN into NaN),
``action`` (the expert's command, the label to clone) and ``action.executed`` (what was run,
which differs under DART noise), ``next.reward``, ``next.done``, ``subtask_index`` (from the gaze
segmentation or the oracle's sub-tasks), and LeRobot's ``timestamp``, ``frame_index``,
``episode_index``, ``index``, ``task_index``. Images, where the dataset has them, become H.264
videos of the head cameras.

The export is written into a folder beside ``DIR``, ``DIR.partial/``, made new for it and renamed
into place when complete. A leftover of an export killed there (marked by the file it starts with,
holding only files an export writes) is removed by the next; anything else of that name is refused.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path

import h5py
import numpy as np
from tqdm import tqdm

from .data.dataset import IMAGE_KEYS, DatasetError, action_labels, open_dataset, require_demos, segmented
from .envs.tasks import TASKS

CODEBASE_VERSION = "v3.0"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
SUBTASK_SOURCES = ("gaze", "oracle")
CAMERAS = dict(zip(("observation.images.head_left", "observation.images.head_right"), IMAGE_KEYS))
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
STAGING_MARK = ".gazegoal-export"  # the first file of a staging folder: what makes a leftover the export's own
# every file a staging folder may hold
WRITTEN = {STAGING_MARK, DATA_PATH.format(chunk_index=0, file_index=0), EPISODES_PATH, "meta/info.json",
           "meta/stats.json", "meta/tasks.parquet", "meta/subtasks.parquet",
           *(VIDEO_PATH.format(video_key=name, chunk_index=0, file_index=0) for name in CAMERAS)}

log = logging.getLogger(__name__)


def export_lerobot(path: str | Path, out: str | Path, subtasks: str = "gaze") -> dict:
    """Write ``path`` as a LeRobot v3.0 dataset folder ``out``; returns its ``info.json``."""
    path, out = Path(path), Path(out)
    if subtasks not in SUBTASK_SOURCES:
        raise ValueError(f"--subtasks: expected one of {', '.join(SUBTASK_SOURCES)}, got {subtasks!r}")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise FileExistsError(f"{out} exists and is not an empty folder; choose another path")
    partial = _staging(out)
    try:
        info = _write(path, partial, subtasks)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    os.replace(partial, out)  # a rename replaces an empty folder only
    (out / STAGING_MARK).unlink()  # after: a kill between leaves a finished export, not an unmarked leftover
    return info


def _staging(out: Path) -> Path:
    """``<out>.partial/``, made new and marked as the export's."""
    partial = out.with_name(out.name + ".partial")
    if os.path.lexists(partial):
        if not _own_leftover(partial):
            raise FileExistsError(f"{partial} exists and is not an unfinished export's folder (the export stages "
                                  f"{out} there); move it away or choose another --lerobot path")
        log.warning("removing %s, the folder of an unfinished export", partial)
        shutil.rmtree(partial)
    partial.mkdir(parents=True)  # new: a name taken since it was looked at fails here
    (partial / STAGING_MARK).touch()
    return partial


def _own_leftover(partial: Path) -> bool:
    """Whether ``partial`` is a folder an export was killed in: marked, and holding nothing it did not write."""
    if partial.is_symlink() or not (partial / STAGING_MARK).is_file():
        return False
    for root, folders, files in os.walk(partial):
        for name in files + [f for f in folders if os.path.islink(os.path.join(root, f))]:
            entry = Path(root, name)
            if entry.is_symlink() or entry.relative_to(partial).as_posix() not in WRITTEN:
                return False
    return True


def _write(path: Path, partial: Path, subtasks: str) -> dict:
    import pandas as pd

    with open_dataset(path) as f, _Videos(partial) as videos:
        keys = require_demos(f, path)
        task = str(f["data"].attrs["task"])
        fps = videos.fps = int(f["data"].attrs["control_freq"])  # the recording rate
        first = f["data"][keys[0]]
        state_keys = sorted(k for k in first["obs"] if k != "gaze" and first["obs"][k].ndim == 2)
        state_names = [f"{k}.{i}" for k in state_keys for i in range(first["obs"][k].shape[1])]
        cameras = {name: first[key].shape[1:3] for name, key in CAMERAS.items() if key in first}
        frames, episodes = [], []
        start = 0
        for index, key in enumerate(tqdm(keys, desc="export", unit="demo")):
            group = f["data"][key]
            frame = _frames(path, group, key, state_keys, subtasks)
            length = len(frame["action"])
            frame.update(timestamp=np.arange(length, dtype=np.float32) / fps,
                         frame_index=np.arange(length), episode_index=np.full(length, index),
                         index=np.arange(start, start + length), task_index=np.zeros(length, dtype=np.int64))
            frames.append(frame)
            episode = {"episode_index": index, "tasks": [TASKS[task].instruction], "length": length,
                       "data/chunk_index": 0, "data/file_index": 0,
                       "dataset_from_index": start, "dataset_to_index": start + length,
                       "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
            for name in cameras:
                videos.append(name, np.asarray(group[CAMERAS[name]]))
                episode |= {f"videos/{name}/chunk_index": 0, f"videos/{name}/file_index": 0,
                            f"videos/{name}/from_timestamp": start / fps,
                            f"videos/{name}/to_timestamp": (start + length) / fps}
            episodes.append(episode)
            start += length
        names = _subtask_names(task, frames)
        stats = {name: _image_stats(np.stack(sample)) for name, sample in videos.samples.items()}
    columns = {name: np.concatenate([frame[name] for frame in frames]) for name in frames[0]}
    features = _features(columns, state_names, cameras, fps)
    info = {"codebase_version": CODEBASE_VERSION, "robot_type": "ur5e_bimanual", "fps": fps,
            "total_episodes": len(episodes), "total_frames": start, "total_tasks": 1,
            "chunks_size": 1000, "data_files_size_in_mb": 100, "video_files_size_in_mb": 200,
            "data_path": DATA_PATH, "video_path": VIDEO_PATH if cameras else None,
            "features": features, "splits": {"train": f"0:{len(episodes)}"}}
    stats |= {name: _stats(values) for name, values in columns.items()}
    _parquet(pd.DataFrame({name: list(values) if values.ndim > 1 else values for name, values in columns.items()}),
             partial / DATA_PATH.format(chunk_index=0, file_index=0))
    _parquet(pd.DataFrame(episodes), partial / EPISODES_PATH)
    _parquet(pd.DataFrame({"task_index": [0]}, index=pd.Index([TASKS[task].instruction], name="task")),
             partial / "meta/tasks.parquet")
    _parquet(pd.DataFrame({"subtask_index": range(len(names))}, index=pd.Index(names, name="subtask")),
             partial / "meta/subtasks.parquet")
    (partial / "meta/info.json").write_text(json.dumps(info, indent=4))
    (partial / "meta/stats.json").write_text(json.dumps(stats, indent=4))
    return info


def _frames(path: Path, group: h5py.Group, key: str, state_keys: list[str], subtasks: str) -> dict:
    gaze = np.asarray(group["obs/gaze"], dtype=np.float32)
    valid = np.isfinite(gaze).all(axis=1)
    dones = np.asarray(group["dones"]).astype(bool)
    return {
        "observation.state": np.concatenate([np.asarray(group[f"obs/{k}"], dtype=np.float32) for k in state_keys], axis=1),
        "observation.gaze": np.where(valid[:, None], gaze, 0.0).astype(np.float32),
        "observation.gaze_valid": valid,
        "action": np.asarray(group[action_labels(group)], dtype=np.float32),
        "action.executed": np.asarray(group["actions"], dtype=np.float32),
        "next.reward": np.asarray(group["rewards"], dtype=np.float32),
        "next.done": dones,
        "subtask_index": _subtask_index(path, group, key, subtasks),
    }


def _subtask_index(path: Path, group: h5py.Group, key: str, source: str) -> np.ndarray:
    if source == "oracle":
        return np.asarray(group["subtask"], dtype=np.int64)
    if not segmented(group):
        raise DatasetError(f"{path}: data/{key} has no valid gaze segmentation (run `gazegoal segment {path}` "
                           f"first, or export with --subtasks oracle)")
    bounds = np.asarray(group["subtask_boundaries"])
    return np.repeat(np.arange(len(bounds) - 1), np.diff(bounds)).astype(np.int64)


def _subtask_names(task: str, frames: list[dict]) -> list[str]:
    from gazegoal.envs.tasks import task_class

    names = list(task_class(task).subtasks)
    count = 1 + max(int(frame["subtask_index"].max()) for frame in frames)
    return names + [f"segment_{k}" for k in range(len(names), count)]  # a gaze segmentation with more parts


def _features(columns: dict, state_names: list[str], cameras: dict[str, tuple[int, int]], fps: int) -> dict:
    dtypes = {np.dtype(np.float32): "float32", np.dtype(np.int64): "int64", np.dtype(bool): "bool"}
    features = {}
    for name, values in columns.items():
        shape = list(values.shape[1:]) or [1]
        features[name] = {"dtype": dtypes[values.dtype], "shape": shape, "names": None}
    features["observation.state"]["names"] = state_names
    features["observation.gaze"]["names"] = ["left_x", "left_y", "right_x", "right_y"]
    for name, (height, width) in cameras.items():
        features[name] = {"dtype": "video", "shape": [height, width, 3], "names": ["height", "width", "channels"],
                          "info": {"video.height": height, "video.width": width, "video.codec": "h264",
                                   "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": fps,
                                   "video.channels": 3, "has_audio": False}}
    return features


def _stats(values: np.ndarray) -> dict:
    data = values.reshape(len(values), -1).astype(np.float64)
    stats = {"min": data.min(0), "max": data.max(0), "mean": data.mean(0), "std": data.std(0),
             "count": np.array([len(data)])}
    for q in QUANTILES:
        stats[f"q{round(q * 100):02d}"] = np.quantile(data, q, axis=0)
    return {k: v.tolist() for k, v in stats.items()}


def _image_stats(frames: np.ndarray) -> dict:
    """Per channel, of pixels scaled to [0, 1], shaped (3, 1, 1) as LeRobot keeps them."""
    pixels = frames.reshape(-1, 3).astype(np.float64) / 255.0
    stats = _stats(pixels)
    return {k: (np.asarray(v)[:, None, None].tolist() if k != "count" else [len(frames)]) for k, v in stats.items()}


class _Videos:
    """One H.264 file per camera, demos appended in order, and a sample of frames for statistics."""

    SAMPLE_EVERY = 10  # frames: image statistics from a tenth of them, as LeRobot samples too

    def __init__(self, root: Path):
        self.root, self.fps, self.writers, self.samples = root, None, {}, {}  # fps: the dataset's, set on opening it

    def __enter__(self):
        return self

    def append(self, name: str, frames: np.ndarray) -> None:
        import imageio.v2 as imageio

        if name not in self.writers:
            out = self.root / VIDEO_PATH.format(video_key=name, chunk_index=0, file_index=0)
            out.parent.mkdir(parents=True, exist_ok=True)
            # every frame a keyframe: LeRobot seeks to arbitrary timestamps
            self.writers[name] = imageio.get_writer(out, format="FFMPEG", mode="I", fps=self.fps, codec="libx264",
                                                    pixelformat="yuv420p", macro_block_size=2,
                                                    output_params=["-g", "1"])
            self.samples[name] = []
        for frame in frames:
            self.writers[name].append_data(frame)
        self.samples[name].extend(frames[:: self.SAMPLE_EVERY])

    def __exit__(self, *exc):
        for writer in self.writers.values():
            writer.close()


def _parquet(frame, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    frame.to_parquet(out)
