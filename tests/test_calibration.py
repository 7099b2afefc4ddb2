"""Calibrating the simulated operator: another operator's gaze over recorded hands equals what a
collection under that operator records, so candidate operators are tried without simulating again;
training says so when a dataset it finds was recorded with another operator than its task's."""

import h5py
import numpy as np
import pytest

from gazegoal.cli import main
from gazegoal.data.dataset import load_demos
from gazegoal.envs.recorder import collect
from gazegoal.segmentation.operators import with_operator


def gaze_of(path):
    return {demo.name: demo.gaze for demo in load_demos(path)}


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """The session dataset's first demo (OpenCap, seed 3) collected under the noise-free operator."""
    out = tmp_path_factory.mktemp("operators") / "clean.hdf5"
    collect("OpenCap", demos=1, seed=3, out=out, profile="clean")
    return out


def test_resynthesised_gaze_equals_a_collection_under_that_operator(dataset, clean):
    path, _ = dataset  # the task's own operator ("literature")
    with h5py.File(path) as f, h5py.File(clean) as g:
        np.testing.assert_array_equal(f["data/demo_0/states"], g["data/demo_0/states"])  # the same hands
    recorded, collected_clean = gaze_of(path), gaze_of(clean)
    demos = load_demos(path)
    for demo in with_operator(path, demos, "task"):
        np.testing.assert_array_equal(demo.gaze, recorded[demo.name])  # its own operator: bit for bit
    (first, _) = with_operator(path, demos, "clean")
    np.testing.assert_array_equal(first.gaze, collected_clean["demo_0"])
    assert not np.array_equal(first.gaze, recorded["demo_0"], equal_nan=True)


def test_training_warns_of_a_dataset_from_another_operator(dataset, clean, caplog):
    from gazegoal.training import TrainConfig
    from gazegoal.training.data import ensure_dataset

    path, _ = dataset
    with caplog.at_level("WARNING", logger="gazegoal"):
        ensure_dataset(TrainConfig(dataset=str(path)))
    assert not caplog.records  # the task's own preset: nothing to say
    with caplog.at_level("WARNING", logger="gazegoal"):
        ensure_dataset(TrainConfig(dataset=str(clean)))
    assert f"{clean}: collected with another operator than OpenCap's preset 'literature'" in caplog.text


def test_an_operator_with_other_hand_timing_is_refused(dataset):
    path, _ = dataset
    with pytest.raises(ValueError, match=r"--operator: expected the hand timing .*opencap.hdf5.*collect anew"):
        with_operator(path, load_demos(path), "second")


def test_ablate_and_sweep_take_an_operator(dataset, tmp_path, capsys):
    path, _ = dataset
    assert main(["ablate", str(path), "--position-only", "--no-peers", "--operator", "clean"]) == 0
    table = capsys.readouterr().out
    assert "| w/o feat | 0 / 2 [2] |" in table  # noise-free eyes: both transitions found, within 2 steps
    assert "| true transitions | 0 / 2 [2] |" in table  # the floor any segmenter is held to
    assert main(["sweep", str(path), "--windows", "20", "--thetas", "50", "--operator", "clean",
                 "--out", str(tmp_path / "sweep")]) == 0
    assert (tmp_path / "sweep" / "sweep_opencap.csv").exists()
