"""Fault injection: collection and segmentation killed at random points lose nothing finished.

The process is ended with ``os._exit`` (no cleanup, no HDF5 close: what SIGKILL or a power cut
does) at the k-th dataset it creates, k drawn from a seeded generator over the writes the job
makes. After each kill the file must open, hold every demo finished before it unchanged, and the
same command must complete the job with the data an uninterrupted run makes.
"""

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

from gazegoal.data.dataset import demo_keys

DIE_AT = """
import os, sys
import h5py
from gazegoal.cli import main

calls = 0
create = h5py.Group.create_dataset

def create_or_die(self, *args, **kwargs):
    global calls
    calls += 1
    if calls == {k}:
        os._exit(137)
    return create(self, *args, **kwargs)

h5py.Group.create_dataset = create_or_die
sys.exit(main({argv!r}))
"""


# killed as the count of attempts is set to ``count``: after the flush of the demo that made it
DIE_COUNTING = """
import os, sys
import h5py
from gazegoal.cli import main

setitem = h5py.AttributeManager.__setitem__

def set_or_die(self, name, value):
    if name == "attempts" and value == {count}:
        os._exit(137)
    return setitem(self, name, value)

h5py.AttributeManager.__setitem__ = set_or_die
sys.exit(main({argv!r}))
"""


def run_killed(argv: list[str], k: int, script: str = DIE_AT) -> int:
    code = script.format(k=k, count=k, argv=argv)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600).returncode


def recordings(path) -> dict:
    """Every recorded array of every complete demo (the segmentation left out)."""
    out = {}
    with h5py.File(path) as f:
        for key in demo_keys(f):
            def add(name, item, key=key):
                if isinstance(item, h5py.Dataset) and name != "subtask_boundaries":
                    out[f"{key}/{name}"] = np.asarray(item)
            f["data"][key].visititems(add)
    return out


def assert_same(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_a_collection_killed_anywhere_resumes_to_the_same_file(tmp_path):
    from gazegoal.envs.recorder import collect

    argv = ["collect", "--demos", "2", "--seed", "30", "--no-images"]
    reference = tmp_path / "reference.hdf5"
    collect("OpenCap", demos=2, seed=30, out=reference)
    expected = recordings(reference)
    with h5py.File(reference) as f:
        counts = {key: int(f["data"].attrs[key]) for key in ("attempts", "failures")}
    writes = len(expected) + 2  # each demo's datasets, and the masks after it
    rng = np.random.default_rng(0)
    # one kill point in each demo, and one after the last demo's flush, before its attempt is counted
    kills = [(rng.integers(1, writes // 2), DIE_AT), (rng.integers(writes // 2, writes), DIE_AT),
             (counts["attempts"], DIE_COUNTING)]
    for trial, (k, script) in enumerate(kills):
        out = tmp_path / f"killed_{trial}.hdf5"
        assert run_killed([*argv, "--out", str(out)], int(k), script) == 137
        with h5py.File(out) as f:  # it opens, and holds what was finished
            kept = len(demo_keys(f))
        finished = recordings(out)
        assert_same(finished, {name: expected[name] for name in finished})
        assert kept == len({name.split("/")[0] for name in finished})
        assert subprocess.run([sys.executable, "-m", "gazegoal.cli", *argv, "--out", str(out), "--resume"],
                              capture_output=True, timeout=600).returncode == 0
        assert_same(recordings(out), expected)
        with h5py.File(out) as f:  # the expert's success rate is read from these counts
            assert {key: int(f["data"].attrs[key]) for key in counts} == counts


def test_a_run_resumes_its_own_test_set_cut_short_and_takes_a_named_one_as_it_is(
        dataset, test_set, tmp_path, monkeypatch, caplog):
    from conftest import IMAGE_SIZE

    from gazegoal.envs.recorder import render_dataset
    from gazegoal.training.config import TrainConfig, default_test_dataset
    from gazegoal.training.data import ensure_test_dataset

    monkeypatch.chdir(tmp_path)
    own, named = tmp_path / default_test_dataset("OpenCap", 2), tmp_path / "named-test.hdf5"
    own.parent.mkdir()
    for path in (own, named):  # one demo of two: a collection killed after its first
        path.write_bytes(test_set.read_bytes())
    render_dataset(own, IMAGE_SIZE)  # a run had rendered it (the image size is the file's, from then on)
    first = recordings(own)
    true_boundaries = {"oracle": {"shift": 0, "count": 0}}
    with caplog.at_level("WARNING", logger="gazegoal"):
        ensure_test_dataset(TrainConfig(dataset=str(dataset[0]), test_demos=2, workers=1), true_boundaries)
    assert f"{default_test_dataset('OpenCap', 2)} holds 1 of its 2 demos (an interrupted collection): resuming it" \
        in caplog.text
    resumed = recordings(own)
    with h5py.File(own) as f:
        assert len(demo_keys(f)) == 2, "the run's own test set, completed"
        assert f["data/demo_1/obs/stereo_left_image"].shape[1:3] == IMAGE_SIZE[::-1], "at the file's image size"
    assert_same({name: resumed[name] for name in first}, first)

    ensure_test_dataset(TrainConfig(dataset=str(dataset[0]), test_dataset=str(named), test_demos=2), true_boundaries)
    with h5py.File(named) as f:
        assert len(demo_keys(f)) == 1, "a test set the user named is used as it is"


def test_a_segmentation_killed_anywhere_keeps_the_recordings_and_runs_again(dataset, tmp_path):
    from gazegoal.cli import main

    path, _ = dataset
    clean = tmp_path / "clean.hdf5"
    clean.write_bytes(path.read_bytes())
    assert main(["segment", str(clean), "--no-feat"]) == 0
    with h5py.File(clean) as f:
        boundaries = {k: np.asarray(f["data"][k]["subtask_boundaries"]) for k in demo_keys(f)}
    expected = recordings(path)
    for k in range(1, len(boundaries) + 1):  # each demo's boundaries is one dataset written
        copy = tmp_path / f"killed_{k}.hdf5"
        copy.write_bytes(path.read_bytes())
        assert run_killed(["segment", str(copy), "--no-feat"], k) == 137
        assert_same(recordings(copy), expected)
        assert main(["segment", str(copy), "--no-feat"]) == 0
        with h5py.File(copy) as f:
            for key, bounds in boundaries.items():
                np.testing.assert_array_equal(f["data"][key]["subtask_boundaries"], bounds)


DIE_IN = """
import os, sys
import {module} as module
from gazegoal.cli import main

real = getattr(module, {name!r})
calls = 0

def die_in(*args, **kwargs):
    global calls
    calls += 1
    if calls == {k} and {before!r}:
        os._exit(137)
    result = real(*args, **kwargs)
    if calls == {k}:
        os._exit(137)
    return result

setattr(module, {name!r}, die_in)
sys.exit(main({argv!r}))
"""


def run_killed_in(argv: list[str], module: str, name: str, k: int = 1, before: bool = False):
    """``argv`` ended by ``os._exit`` at the k-th call of ``module.name``, before or after it runs."""
    code = DIE_IN.format(module=module, name=name, k=k, before=before, argv=argv)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)


def test_a_set_aside_killed_anywhere_leaves_the_bytes_where_it_said(tmp_path):
    """A resumed collection moving an unreadable file aside, killed before the move, between its
    link and unlink, or once it is done: the bytes are at the file's own path or at the one named on
    stderr, and an earlier set-aside is untouched."""
    unreadable = b"\x89HDF\r\n\x1a\n" + b"\0" * 40
    for point, (module, name, before) in enumerate([("os", "link", True), ("os", "link", False),
                                                    ("gazegoal.envs.recorder", "_record", True)]):
        folder = tmp_path / str(point)
        folder.mkdir()
        out = folder / "killed.hdf5"
        out.write_bytes(unreadable)
        (folder / "killed.hdf5.unreadable").write_bytes(b"an earlier set-aside")
        result = run_killed_in(["collect", "--demos", "1", "--no-images", "--resume", "--out", str(out)],
                               module, name, before=before)
        assert result.returncode == 137, result.stderr[-2000:]
        aside = folder / "killed.hdf5.unreadable.1"
        assert f"moving it to {aside}" in result.stderr
        assert unreadable in {p.read_bytes() for p in (out, aside) if p.exists()}, f"kill point {point}"
        assert (folder / "killed.hdf5.unreadable").read_bytes() == b"an earlier set-aside"


def test_a_collection_over_the_file_size_limit_stops_whole_and_resumes(tmp_path):
    """A write HDF5 cannot finish crashes it: a demo that would pass the file size limit (or the
    disk's free space) is not begun, and the collection ends in one line naming the file and the
    demos it holds."""
    import resource

    out = tmp_path / "limited.hdf5"
    argv = [sys.executable, "-m", "gazegoal.cli", "collect", "--demos", "2", "--seed", "30", "--no-images",
            "--out", str(out)]
    limit = 1_000_000  # a demo without images takes about 0.6 MB: room for one

    def limited():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    result = subprocess.run(argv, capture_output=True, text=True, timeout=600, preexec_fn=limited)
    assert result.returncode == 2, result.stderr[-2000:]
    assert "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines()[-1] == (
        f"gazegoal collect: error: {out}: no room for demo_1 (0.9 MB at most): the file size limit is 1.0 MB "
        "(ulimit -f); the file holds 1 complete demos, which a resumed collection continues from")
    first = recordings(out)
    assert {name.split("/")[0] for name in first} == {"demo_0"}
    resumed = subprocess.run([*argv, "--resume"], capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    again = recordings(out)
    assert {name.split("/")[0] for name in again} == {"demo_0", "demo_1"}
    assert_same({name: again[name] for name in first}, first)


def test_an_export_killed_anywhere_is_redone_by_the_next(dataset, tmp_path):
    """An export killed while it writes its staging folder leaves the dataset as it was and a leftover
    the next export removes (saying so) before it writes the same export; a folder of that name the
    export did not make is refused, whatever it holds."""
    from gazegoal.cli import main

    path = tmp_path / "segmented.hdf5"
    path.write_bytes(dataset[0].read_bytes())
    assert main(["segment", str(path), "--no-feat"]) == 0
    recorded = path.read_bytes()
    assert main(["export", str(path), "--lerobot", str(tmp_path / "clean")]) == 0
    clean = {p.relative_to(tmp_path / "clean"): p.read_bytes() for p in (tmp_path / "clean").rglob("*") if p.is_file()}
    for k in range(1, 5):  # each of the four parquet files
        out = tmp_path / f"killed_{k}"
        result = run_killed_in(["export", str(path), "--lerobot", str(out)], "gazegoal.export", "_parquet", k)
        assert result.returncode == 137, result.stderr[-2000:]
        assert not out.exists() and (tmp_path / f"killed_{k}.partial").is_dir()
        again = subprocess.run([sys.executable, "-m", "gazegoal.cli", "export", str(path), "--lerobot", str(out)],
                               capture_output=True, text=True, timeout=600)
        assert again.returncode == 0, again.stderr[-2000:]
        assert f"removing {out}.partial, the folder of an unfinished export" in again.stderr
        assert not (tmp_path / f"killed_{k}.partial").exists()
        exported = {p.relative_to(out) for p in out.rglob("*") if p.is_file()}
        assert exported == set(clean), "the same files, the staging mark gone"
        assert (out / "meta/info.json").read_bytes() == clean[Path("meta/info.json")]
    assert path.read_bytes() == recorded

    target, staging = tmp_path / "fresh", tmp_path / "fresh.partial"
    staging.mkdir()
    (staging / "notes.txt").write_text("a user's")
    for mark in (False, True):  # a user's folder; the same with the export's mark (a leftover the user added to)
        if mark:
            (staging / ".gazegoal-export").touch()
        result = subprocess.run([sys.executable, "-m", "gazegoal.cli", "export", str(path), "--lerobot", str(target)],
                                capture_output=True, text=True, timeout=600)
        assert result.returncode == 2 and result.stderr.strip() == (
            f"gazegoal export: error: {staging} exists and is not an unfinished export's folder (the export stages "
            f"{target} there); move it away or choose another --lerobot path")
        assert (staging / "notes.txt").read_text() == "a user's" and not target.exists()
