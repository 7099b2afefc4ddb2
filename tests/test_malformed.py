"""Malformed dataset files, generated: every reader either reads them or names the problem.

A file from a crashed tool, another program or a hand edit can hold anything; what the readers
(``load_demos`` and the segmentation of what it read, as ``gazegoal segment`` runs them) may do
with it is work or raise one :class:`DatasetError` line naming the file, never another exception.
"""

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gazegoal.data.dataset import DatasetError
from gazegoal.segmentation.pipeline import segment_dataset
from gazegoal.segmentation.segment import SegmenterConfig

LENGTHS = st.integers(0, 120)
GAZE_VALUES = st.sampled_from(["normal", "nan", "inf", "huge", "constant", "int"])


@st.composite
def demos(draw):
    length = draw(LENGTHS)
    shape = draw(st.sampled_from([(length, 4)] * 6 + [(length, 3), (length,), (length, 4, 1), (length, 8)]))
    kind = draw(GAZE_VALUES)
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    gaze = rng.normal(640, 50, shape)
    if kind == "nan":
        gaze[rng.random(shape) < 0.5] = np.nan
    elif kind == "inf":
        gaze.flat[:: max(1, gaze.size // 3 or 1)] = np.inf
    elif kind == "huge":
        gaze *= 1e300
    elif kind == "constant":
        gaze[:] = 5.0
    elif kind == "int":
        gaze = gaze.astype(np.int64)
    return {
        "gaze": gaze,
        "has_gaze": draw(st.integers(0, 9)) > 0,  # mostly well-formed, so that later stages are reached
        "complete": draw(st.sampled_from([True] * 8 + [False, None])),
        "phase": draw(st.sampled_from([None, "right", "right", "short", "float"])),
    }


@st.composite
def files(draw):
    return {
        "data": draw(st.integers(0, 19)) > 0,
        "frame": draw(st.sampled_from([None, [1280, 720], [1280, 720], [1280, 720], [640, 360], [0, 720], [1280],
                                       ["a", "b"], [-5, 3]])),
        "demos": draw(st.lists(demos(), min_size=0, max_size=4)),
    }


def write(path, spec):
    with h5py.File(path, "w") as f:
        if not spec["data"]:
            f.create_group("other")
            return
        data = f.create_group("data")
        if spec["frame"] is not None:
            data.attrs["nominal_frame"] = spec["frame"]
        for i, demo in enumerate(spec["demos"]):
            group = data.create_group(f"demo_{i}")
            if demo["has_gaze"]:
                group["obs/gaze"] = demo["gaze"]
            length = len(demo["gaze"])
            if demo["phase"] == "right":
                group["gaze_phase"] = np.repeat([0, 1], [length // 2, length - length // 2])
            elif demo["phase"] == "short":
                group["gaze_phase"] = np.zeros(max(0, length - 3), dtype=np.int64)
            elif demo["phase"] == "float":
                group["gaze_phase"] = np.full(length, 0.5)
            if demo["complete"] is not None:
                group.attrs["complete"] = demo["complete"]


def test_a_demo_of_no_steps_is_named_as_such(tmp_path):
    path = tmp_path / "zero.hdf5"
    write(path, {"data": True, "frame": None, "demos": [
        {"gaze": np.zeros((0, 4)), "has_gaze": True, "complete": True, "phase": None},
        {"gaze": np.full((50, 4), 100.0), "has_gaze": True, "complete": True, "phase": None}]})
    with pytest.raises(DatasetError) as caught:
        segment_dataset(path, SegmenterConfig(use_feat=False), write=False)
    assert str(caught.value) == f"{path}: demo_0: no gaze samples (a demo of 0 steps)"


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(spec=files())
def test_readers_read_or_name_the_problem(spec, tmp_path):
    path = tmp_path / "malformed.hdf5"
    write(path, spec)
    try:
        report = segment_dataset(path, SegmenterConfig(use_feat=False), write=False)
    except DatasetError as exc:
        message = str(exc)
        assert str(path) in message and "\n" not in message, message
        return
    report.summary()  # the accuracy against the ground truth too
    for result in report.results:
        if result.ok:
            assert result.boundaries[0] == 0 and np.all(np.diff(result.boundaries) > 0)
