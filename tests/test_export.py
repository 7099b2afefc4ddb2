"""A collected dataset exported to LeRobot's v3.0 layout: schema, values, videos, sub-tasks."""

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest

pq = pytest.importorskip("pyarrow.parquet")

from gazegoal.cli import main  # noqa: E402
from gazegoal.data.dataset import demo_keys  # noqa: E402


@pytest.fixture(scope="module")
def exported(dataset, tmp_path_factory):
    path, _ = dataset
    folder = tmp_path_factory.mktemp("lerobot")
    copy = folder / "segmented.hdf5"
    copy.write_bytes(path.read_bytes())
    assert main(["segment", str(copy), "--no-feat"]) == 0
    assert main(["export", str(copy), "--lerobot", str(folder / "out")]) == 0
    return copy, folder / "out"


def test_schema_matches_info_and_every_feature_has_stats(exported):
    _, out = exported
    info = json.loads((out / "meta/info.json").read_text())
    stats = json.loads((out / "meta/stats.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10 and info["total_episodes"] == 2
    table = pq.read_table(out / info["data_path"].format(chunk_index=0, file_index=0))
    assert table.num_rows == info["total_frames"]
    for name, feature in info["features"].items():
        assert name in stats and all(np.isfinite(np.asarray(v, dtype=float)).all() for v in stats[name].values()), name
        if feature["dtype"] == "video":
            assert np.asarray(stats[name]["mean"]).shape == (3, 1, 1)
            continue
        column = table.column(name).to_pylist()
        assert np.asarray(column).shape[1:] == tuple(feature["shape"] if feature["shape"] != [1] else []), name
    assert len(info["features"]["observation.state"]["names"]) == info["features"]["observation.state"]["shape"][0]
    episodes = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [e["dataset_to_index"] - e["dataset_from_index"] for e in episodes] == [e["length"] for e in episodes]
    assert episodes[1]["dataset_from_index"] == episodes[0]["dataset_to_index"]
    tasks = pq.read_table(out / "meta/tasks.parquet").to_pandas()
    assert tasks.index.name == "task" and list(tasks["task_index"]) == [0]


def test_values_gaze_mask_and_subtasks_follow_the_dataset(exported):
    path, out = exported
    table = pq.read_table(out / "data/chunk-000/file-000.parquet").to_pandas()
    subtasks = pq.read_table(out / "meta/subtasks.parquet").to_pandas()
    assert list(subtasks.index) == ["hold_bottle", "remove_cap"]
    with h5py.File(path) as f:
        for index, key in enumerate(demo_keys(f)):
            group = f["data"][key]
            rows = table[table["episode_index"] == index]
            gaze = np.asarray(group["obs/gaze"])
            blink = ~np.isfinite(gaze).all(axis=1)
            np.testing.assert_array_equal(~rows["observation.gaze_valid"].to_numpy(), blink)
            np.testing.assert_array_equal(np.stack(rows["observation.gaze"])[~blink], gaze[~blink])
            np.testing.assert_array_equal(np.stack(rows["action"]), np.asarray(group["expert_actions"]))
            bounds = np.asarray(group["subtask_boundaries"])
            labels = rows["subtask_index"].to_numpy()
            assert [int(np.flatnonzero(labels == k)[0]) for k in range(len(bounds) - 1)] == list(bounds[:-1])
            np.testing.assert_array_equal(rows["frame_index"].to_numpy(), np.arange(len(gaze)))


def test_videos_hold_every_frame(exported):
    import imageio.v2 as imageio

    path, out = exported
    info = json.loads((out / "meta/info.json").read_text())
    with h5py.File(path) as f:
        live = np.concatenate([np.asarray(f["data"][k]["obs/stereo_left_image"]) for k in demo_keys(f)])
    video = out / info["video_path"].format(video_key="observation.images.head_left", chunk_index=0, file_index=0)
    frames = np.stack([frame for frame in imageio.get_reader(video, format="FFMPEG")])  # its len() is inf
    assert frames.shape == live.shape == (info["total_frames"], *info["features"]["observation.images.head_left"]["shape"])
    assert np.abs(frames.astype(float) - live).mean() < 6, "H.264 is lossy, but the frames are the recorded ones"


def test_an_unsegmented_dataset_or_a_used_folder_is_refused_with_one_line(dataset, exported, tmp_path):
    path, _ = dataset
    _, out = exported
    for argv, message in [([str(path), "--lerobot", str(tmp_path / "new")], "no valid gaze segmentation"),
                          ([str(path), "--lerobot", str(out), "--subtasks", "oracle"], "is not an empty folder")]:
        result = subprocess.run([sys.executable, "-m", "gazegoal.cli", "export", *argv], capture_output=True, text=True)
        assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "new").exists() and not (tmp_path / "new.partial").exists()


def test_lerobot_reads_it_back(exported):
    lerobot = pytest.importorskip("lerobot.datasets.lerobot_dataset", reason="LeRobot is not installed here")
    _, out = exported
    data = lerobot.LeRobotDataset("gazegoal/opencap", root=out)
    assert data.num_episodes == 2 and data[0]["subtask"] == "hold_bottle"
