"""Reading and writing both dataset formats."""

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from gazegoal.data.dataset import UNFINISHED, DatasetError, demo_keys, load_demos, write_boundaries, write_demo
from gazegoal.segmentation.segment import Segmentation


def test_authors_folder_round_trip(tmp_path):
    rgb = np.zeros((30, 18, 32, 3), dtype=np.uint8)
    rgb[..., 0] = 255  # red
    for i in range(2):
        with h5py.File(tmp_path / f"{i:03d}.h5", "w") as f:
            f["left_img"] = rgb[..., ::-1]  # stored BGR
            f["right_img"] = rgb[..., ::-1]
            f["gaze"] = np.full((30, 4), 10.0)
    demos = load_demos(tmp_path, images=True)
    assert [d.name for d in demos] == ["000.h5", "001.h5"]
    assert demos[0].frame == (32, 18)
    assert np.all(demos[0].left_images[..., 0] == 255)
    results = {
        "000.h5": Segmentation(np.array([0, 12, 30]), 50, 0.04),
        "001.h5": Segmentation(np.array([0, 30]), 50, 0.04, ok=False, reason="x"),
    }
    write_boundaries(tmp_path, results, {})
    with h5py.File(tmp_path / "000.h5") as f:
        np.testing.assert_array_equal(f["change_steps"], [0, 12, 30])
        assert f["left_img"].shape == (30, 18, 32, 3)
    with h5py.File(tmp_path / "001.h5") as f:
        assert "change_steps" not in f


def test_errors_name_the_problem(tmp_path):
    with pytest.raises(DatasetError, match="no .h5 demo files"):
        load_demos(tmp_path)
    with h5py.File(tmp_path / "a.h5", "w") as f:
        f["left_img"] = np.zeros((3, 4, 4, 3), dtype=np.uint8)
    with pytest.raises(DatasetError, match="a.h5: no 'gaze'"):
        load_demos(tmp_path, strict=True)
    with pytest.raises(DatasetError, match="none of its 1 .h5 files is a readable demo"):
        load_demos(tmp_path)
    empty = tmp_path / "empty.hdf5"
    with h5py.File(empty, "w") as f:
        f.create_group("data")
    with pytest.raises(DatasetError, match="no complete demo"):
        load_demos(empty)


def test_a_demo_cut_short_stays_outside_data(tmp_path):
    path = tmp_path / "d.hdf5"
    demo = {"actions": np.zeros((3, 14)), "obs/gaze": np.zeros((3, 4), np.float32)}
    with h5py.File(path, "w") as f:
        f.create_group("data")
        write_demo(f, 0, demo, {"seed": 0})
        with pytest.raises(TypeError):  # h5py cannot store an object array: the write stops half-way
            write_demo(f, 1, demo | {"states": np.array([object()] * 3)}, {"seed": 1})
        assert list(f["data"]) == ["demo_0"] and "demo_1" in f[UNFINISHED]
        assert [k.decode() for k in f["mask/valid"]] == ["demo_0"]
        write_demo(f, 1, demo, {"seed": 1})  # a resumed collection writes it again
        assert list(f["data"]) == ["demo_0", "demo_1"] and UNFINISHED not in f
        assert demo_keys(f) == ["demo_0", "demo_1"] and f["data"].attrs["total"] == 6


def test_import_registers_the_tasks_with_robosuite_without_importing_it():
    code = ("import sys, gazegoal; assert 'robosuite' not in sys.modules; import robosuite; "
            "env = robosuite.make('WrapCandy', has_renderer=False, has_offscreen_renderer=False, ignore_done=True, "
            "use_object_obs=True, use_camera_obs=False, camera_depths=False); print(type(env).__name__)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0 and result.stdout.split()[-1] == "WrapCandy", result.stderr[-2000:]


def test_a_second_writer_is_refused_where_hdf5_locking_is_off(dataset, tmp_path):
    from gazegoal.data.dataset import writing

    path, _ = dataset
    copy = tmp_path / "copy.hdf5"
    copy.write_bytes(path.read_bytes())
    before = copy.read_bytes()
    env = {**os.environ, "HDF5_USE_FILE_LOCKING": "FALSE"}
    # render takes the lock as segment does
    commands = [["segment", str(copy), "--no-feat"],
                ["collect", "--demos", "3", "--seed", "3", "--out", str(copy), "--resume", "--no-images"]]
    with writing(copy):  # as a collection appending to it would
        for argv in commands:
            result = subprocess.run([sys.executable, "-m", "gazegoal.cli", *argv], capture_output=True, text=True,
                                    env=env, timeout=300)
            assert result.returncode == 2 and "in use by another process writing it" in result.stderr, argv
            assert len(result.stderr.strip().splitlines()) == 1 and copy.read_bytes() == before, argv
    assert not (tmp_path / "copy.hdf5.unreadable").exists()


def test_a_file_hdf5_holds_for_a_writer_is_refused_not_set_aside(dataset, tmp_path):
    """With HDF5's own locking on, a file a writer holds open cannot be read; a resumed collection
    must name it as in use and leave it where it is, not take it for unreadable and start afresh."""
    path, _ = dataset
    copy = tmp_path / "held.hdf5"
    copy.write_bytes(path.read_bytes())
    holder = subprocess.Popen([sys.executable, "-c", f"import h5py, time; f = h5py.File({str(copy)!r}, 'a'); "
                               "print('open', flush=True); time.sleep(300)"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "open"
        result = subprocess.run([sys.executable, "-m", "gazegoal.cli", "collect", "--demos", "3", "--seed", "3",
                                 "--out", str(copy), "--resume", "--no-images"], capture_output=True, text=True,
                                timeout=300)
    finally:
        holder.kill()
        holder.wait()
    assert result.returncode == 2 and "in use by another process writing it" in result.stderr, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert copy.exists() and not (tmp_path / "held.hdf5.unreadable").exists()
