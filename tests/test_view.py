"""``gazegoal view``: a recording read back with Rerun's own reader holds every panel of the demos,
counted against the dataset (frames per camera, events per demo, score samples, timelines); those
of ``train/bc.py --rerun`` hold an evaluation episode, counted against its row of episodes.csv."""

import csv
import importlib.util
import io
import sys
from collections import defaultdict
from dataclasses import replace

import h5py
import numpy as np
import pytest
from conftest import THETA_POS_TWO_DEMOS

from gazegoal.cli import main
from gazegoal.data.dataset import IMAGE_KEYS, load_demos
from gazegoal.envs.base import CONTROL_FREQ
from gazegoal.segmentation.metrics import ground_truth
from gazegoal.segmentation.segment import GazeSegmenter, SegmenterConfig
from gazegoal.view import PAPER_RATE, load_views

needs_rerun = pytest.mark.skipif(importlib.util.find_spec("rerun") is None, reason="the view extra (rerun-sdk)")
CONFIG = SegmenterConfig(theta_pos=THETA_POS_TWO_DEMOS, use_feat=False)
FLAGS = ["--no-feat", "--theta-pos", str(THETA_POS_TWO_DEMOS)]


def read(path) -> dict[str, dict[str, list]]:
    """Per entity, its temporal columns (static ones left out) as Python lists, in step order."""
    from rerun.chunk import RrdReader

    entities = defaultdict(lambda: defaultdict(list))
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            entities[chunk.entity_path][name] += batch.column(name).to_pylist()
    for columns in entities.values():
        order = np.argsort(columns["step"], kind="stable")
        for name in columns:
            columns[name] = [columns[name][i] for i in order]
    return entities


def segment(demos):
    """Boundaries before and after refinement, computed apart from the viewer."""
    scores = GazeSegmenter(CONFIG).scores(demos)
    refined = GazeSegmenter(CONFIG).fit(demos, scores=scores).predict(demos, scores=scores)
    default = GazeSegmenter(CONFIG, refine=False).predict(demos, scores=scores)
    return default, refined


@needs_rerun
def test_a_recording_holds_every_panel_of_every_demo(dataset, tmp_path, capsys):
    path, _ = dataset
    out, png = tmp_path / "two.rrd", tmp_path / "still.png"
    assert main(["view", str(path), "--demos", "0-1", *FLAGS, "--out", str(out), "--png", str(png)]) == 0
    assert f"wrote 2 demos (demo_0, demo_1) to {out}; open it with `rerun {out}`" in capsys.readouterr().out
    assert png.stat().st_size > 0
    demos = load_demos(path, images=True)
    default, refined = segment(demos)
    truth = ground_truth(demos)
    with h5py.File(path) as f:
        rate = float(f["data"].attrs["control_freq"])
    entities = read(out)
    from rerun.chunk import RrdReader

    assert len(RrdReader(out).blueprints()) == 1
    for k, demo in enumerate(demos):
        e = {name.removeprefix(f"/{demo.name}/"): columns for name, columns in entities.items()
             if name.startswith(f"/{demo.name}/")}
        steps = list(range(len(demo)))
        for name in ("live/left", "live/right", "gaze/raw", "gaze/filtered", "scores/position/score",
                     "scores/position/theta_default", "scores/position/theta_refined", "subtask/detected",
                     "subtask/true", "blink", "live/left/gaze", "live/right/filtered"):
            assert e[name]["step"] == steps, f"{demo.name} {name}"  # one sample per step
            np.testing.assert_allclose([t.total_seconds() for t in e[name]["time"]], np.arange(len(demo)) / rate)
        assert not any("feature" in name for name in e)  # --no-feat
        for eye, images in (("left", demo.left_images), ("right", demo.right_images)):
            from PIL import Image

            frame = np.asarray(Image.open(io.BytesIO(bytes(e[f"live/{eye}"]["EncodedImage:blob"][90][0]))))
            assert frame.shape == images[90].shape
            assert np.abs(frame.astype(int) - images[90]).mean() < 8  # JPEG of the very frame
        for name, bounds in (("boundary_default", default[k].boundaries), ("boundary_refined", refined[k].boundaries)):
            assert e[f"events/{name}"]["step"] == bounds[1:-1].tolist(), f"{demo.name} {name}"
        assert e["events/transition_true"]["step"] == truth[k].tolist()
        b = refined[k].boundaries
        assert e["subgoal/left"]["step"] == b[:-1].tolist()  # a sub-goal frame per sub-task, at its start
        detected = np.concatenate([np.ravel(v) for v in e["subtask/detected"]["Scalars:scalars"]])
        np.testing.assert_array_equal(detected, np.repeat(np.arange(len(b) - 1), np.diff(b)))
        np.testing.assert_allclose(np.concatenate(e["scores/position/theta_refined"]["Scalars:scalars"]),
                                   refined[k].theta_pos)
        blink = ~np.isfinite(demo.gaze).all(axis=1)
        assert blink.any()
        np.testing.assert_array_equal(np.concatenate(e["blink"]["Scalars:scalars"]), blink)
        assert sum(len(p) for p in e["live/left/gaze"]["Points2D:positions"]) == (~blink).sum()  # none in a blink
        assert sum(len(p) for p in e["live/left/filtered"]["Points2D:positions"]) == len(demo)
        t = int(np.flatnonzero(~blink)[0])
        np.testing.assert_allclose(e["live/right/gaze"]["Points2D:positions"][t][0],
                                   demo.gaze[t, 2:] * demo.left_images.shape[2] / demo.frame[0], rtol=1e-5)
        assert sum(n for text in e["events/blink"]["TextLog:text"] for n in [int(text[0].split()[1])]) == blink.sum()


@needs_rerun
def test_feature_scores_have_their_series_and_view(dataset, tmp_path):
    """With features the feature score and its thresholds are series too, and get a plot."""
    import rerun as rr

    from gazegoal.view import blueprint, record

    path, _ = dataset
    view = load_views(path, CONFIG, [0], "--demo 0")[0]
    view = replace(view, s_feat=np.linspace(0, 0.1, len(view)), theta_feat=(0.04, 0.05))
    out = tmp_path / "features.rrd"
    with rr.RecordingStream("gazegoal") as rec:
        rec.save(out, default_blueprint=blueprint([view]))
        record(rec, view)
    e = read(out)
    for name in ("score", "theta_default", "theta_refined"):
        assert e[f"/demo_0/scores/feature/{name}"]["step"] == list(range(len(view)))
    np.testing.assert_allclose(np.concatenate(e["/demo_0/scores/feature/theta_refined"]["Scalars:scalars"]), 0.05)


def test_a_states_only_demo_gets_frames_rendered_from_its_states(dataset, tmp_path):
    """The frames equal the recorded ones bit for bit; the demo is cut short to keep rendering small."""
    path, _ = dataset
    copy, steps = tmp_path / "states-only.hdf5", 40
    copy.write_bytes(path.read_bytes())
    with h5py.File(copy, "a") as f:
        group = f["data/demo_0"]
        recorded = [np.asarray(group[key][:steps]) for key in IMAGE_KEYS]
        for key in ("states", "obs/gaze", "gaze_phase", "subtask"):
            data = np.asarray(group[key][:steps])
            del group[key]
            group[key] = data
        for key in IMAGE_KEYS:
            del group[key]
    size = "x".join(map(str, recorded[0].shape[2:0:-1]))
    view = load_views(copy, replace(CONFIG, window=5), [0], "--demo 0", image_size=size)[0]
    np.testing.assert_array_equal(view.left, recorded[0])
    np.testing.assert_array_equal(view.right, recorded[1])


@needs_rerun
def test_an_authors_folder_and_a_headless_spawn(dataset, tmp_path, monkeypatch, capsys):
    """The authors' per-demo files (no ground truth, no rate: the paper's); --spawn without a
    display writes the default file and says how to open it."""
    path, _ = dataset
    folder = tmp_path / "authors"
    folder.mkdir()
    demos = load_demos(path, images=True)
    for demo in demos:
        with h5py.File(folder / f"{demo.name}.h5", "w") as f:
            f["gaze"] = demo.gaze
            f["left_img"] = demo.left_images[..., ::-1]  # stored BGR
            f["right_img"] = demo.right_images[..., ::-1]
    monkeypatch.chdir(tmp_path)
    for name in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["view", str(folder), "--demo", "1", *FLAGS, "--spawn"]) == 0
    assert "no display to open a viewer on: wrote 1 demo (demo_1.h5) to authors.rrd; open it with " \
           "`rerun authors.rrd` where there is a display" in capsys.readouterr().out
    e = read(tmp_path / "authors.rrd")
    names = {name.split("/")[1] for name in e}
    assert names == {"demo_1.h5"}
    assert not any("true" in name for name in e)
    left = e["/demo_1.h5/live/left"]
    assert left["step"] == list(range(len(demos[1])))
    assert left["time"][10].total_seconds() == pytest.approx(10 / PAPER_RATE)


def test_errors_in_one_line(dataset, tmp_path, monkeypatch, capsys):
    path, _ = dataset
    assert main(["view", str(path), "--demos", "1-5", *FLAGS, "--out", str(tmp_path / "x.rrd")]) == 2
    assert capsys.readouterr().err == f"gazegoal view: error: {path}: --demos 1-5 out of range (0..1)\n"
    assert main(["view", str(path), *FLAGS, "--out", str(path)]) == 2
    assert "expected a file other than the input" in capsys.readouterr().err
    assert main(["view", str(path), *FLAGS, "--at", "5"]) == 2
    assert capsys.readouterr().err == "gazegoal view: error: --at 5: the step of a still, expected with --png FILE\n"
    monkeypatch.setitem(sys.modules, "rerun", None)  # the view extra not installed
    assert main(["view", str(path), *FLAGS, "--out", str(tmp_path / "x.rrd")]) == 2
    assert capsys.readouterr().err == ('gazegoal view: error: needs rerun-sdk, which the view extra installs: '
                                       'pip install -e ".[view]"\n')
    assert not (tmp_path / "x.rrd").exists()


@needs_rerun
def test_bc_records_its_first_evaluation_episodes(dataset, tmp_path):
    """--rerun N: an .rrd per episode whose samples (the reset, then each step) match the episode's row
    in episodes.csv; a fixed horizon of 5 moves the sub-goal on at least every 5 steps, each move an
    event. A larger --rerun later adds the missing episodes alone, with nothing trained or evaluated again."""
    from gazegoal.training import TrainConfig, run
    from gazegoal.training.runs import evaluation_folder

    path, _ = dataset
    data = tmp_path / "opencap.hdf5"
    data.write_bytes(path.read_bytes())
    config = TrainConfig(goals="fixed", horizon=5, dataset=str(data), epochs=1, select="nll", eval_episodes=1,
                         max_steps=15, workers=1, rerun=1, out=str(tmp_path / "runs"))
    (metrics,) = run(config)
    (folder,) = (tmp_path / "runs").glob("*/eval-*")
    assert folder == evaluation_folder(replace(config, rerun=0), folder.parent)  # --rerun names no evaluation
    with open(folder / "episodes.csv") as f:
        (episode,) = csv.DictReader(f)
    length = int(episode["length"])
    outcome = "success" if episode["success"] == "True" else "failure"
    (recording,) = folder.glob("*.rrd")
    assert recording.name == f"rollout_0_{outcome}.rrd"
    e = {name.removeprefix("/rollout_0/"): columns for name, columns in read(recording).items()}
    assert set(e) == {"subgoal/index", "subgoal/vector", "achieved", "progress/subtasks_done",
                      "progress/subgoals_reached", "events/subgoal_switch", "events/outcome"}
    for name in ("subgoal/index", "subgoal/vector", "achieved", "progress/subtasks_done", "progress/subgoals_reached"):
        assert e[name]["step"] == list(range(length + 1)), name
        np.testing.assert_allclose([t.total_seconds() for t in e[name]["time"]], np.arange(length + 1) / CONTROL_FREQ)
    vector = np.stack(e["subgoal/vector"]["Scalars:scalars"])
    # OpenCap's goal: both hands' positions and two finger joints each, the bottle's and the cap's positions
    assert vector.shape == (length + 1, 16) and np.isfinite(vector).all()
    index = np.concatenate(e["subgoal/index"]["Scalars:scalars"])
    switches = np.flatnonzero(np.diff(index)) + 1
    assert e["events/subgoal_switch"]["step"] == switches.tolist()
    assert len(switches) >= length // 5
    assert np.concatenate(e["progress/subtasks_done"]["Scalars:scalars"])[-1] == int(episode["progress"])
    assert np.concatenate(e["progress/subgoals_reached"]["Scalars:scalars"])[-1] == int(episode["subgoals"])
    (text,) = e["events/outcome"]["TextLog:text"]
    assert e["events/outcome"]["step"] == [length]
    assert text[0].startswith(f"{outcome} after {length} steps")
    assert f": {episode['progress']} sub-task" in text[0] and f"{episode['subgoals']} sub-goal" in text[0]

    first = recording.stat().st_mtime_ns
    assert run(replace(config, rerun=2)) == [metrics]
    assert sorted(p.name.split("_")[1] for p in folder.glob("*.rrd")) == ["0", "1"]
    assert recording.stat().st_mtime_ns == first


def test_rerun_flag_errors(monkeypatch):
    from gazegoal.training import TrainConfig

    with pytest.raises(ValueError, match=r"^--rerun: expected an integer >= 0, got -1$"):
        TrainConfig(rerun=-1)
    monkeypatch.setitem(sys.modules, "rerun", None)  # the view extra not installed
    with pytest.raises(ValueError) as error:
        TrainConfig(rerun=1)
    assert str(error.value) == '--rerun: needs rerun-sdk, which the view extra installs: pip install -e ".[view]"'
