"""OpenCap in the physics: the expert, the thread, the gaze oracle and the recorder."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gazegoal.data.dataset import demo_keys, load_demos
from gazegoal.data.machine import numerics
from gazegoal.envs.expert import Confirm, Expert, Move, gripper_frame
from gazegoal.envs.opencap import OpenCap
from gazegoal.envs.oracle import GazeOracle, operator_profile
from gazegoal.envs.recorder import collect
from gazegoal.segmentation.metrics import true_transitions
from gazegoal.segmentation.segment import GazeSegmenter

from conftest import (IMAGE_SIZE, THETA_POS_TWO_DEMOS, assert_rerendered_images_equal_live,
                      assert_robomimic_layout_and_exact_replay)


@pytest.fixture(scope="module")
def env():
    return OpenCap(render_images=True, image_size=(320, 180))


def reset(env, seed):
    env.rng = np.random.default_rng([seed, 0])
    env.reset()
    env.start_episode()


def run(env, plan, steps):
    expert = Expert(env, plan)
    for _ in range(steps):
        if expert.done:
            break
        env.step(expert.act())
    return expert


def grasp_cap_plan(then):
    down = gripper_frame([0, 0, -1], [0, 1, 0])
    return [
        Move(1, lambda e: (e.cap_pos + [0, 0, 0.07], down), grip=-1, tol=0.015),
        Move(1, lambda e: (e.cap_pos + [0, 0, -0.002], down), grip=-1, speed=0.15),
        Move(1, lambda e: (e.cap_pos + [0, 0, -0.002], down), grip=1, pause=6),
        Confirm(lambda e: e.cap_grasped()),
        *then(down),
    ]


def test_cap_cannot_be_lifted_before_it_is_unscrewed(env):
    reset(env, 0)
    plan = grasp_cap_plan(lambda down: [Move(1, lambda e: (e.eef_pos(1) + [0, 0, 0.1], down), grip=1, speed=0.2)])
    expert = run(env, plan, 150)
    assert not expert.failed
    assert not env.released
    assert np.linalg.norm(env.cap_pos - env.neck_pos) < 0.01
    assert not env._check_success()


def test_twisting_an_unheld_bottle_disturbs_it(env):
    reset(env, 1)
    yaw0 = Rotation.from_matrix(env.bottle_mat).as_euler("zyx")[0]

    def twist(down):
        return [
            Move(1, lambda e, a=a: (e.eef_pos(1), Rotation.from_euler("z", a).as_matrix() @ down), grip=1,
                 rot_tol=0.1, max_steps=12)
            for a in np.arange(0.3, 2.5, 0.3)
        ]

    run(env, grasp_cap_plan(twist), 200)
    yaw = Rotation.from_matrix(env.bottle_mat).as_euler("zyx")[0]
    turned = abs((yaw - yaw0 + np.pi) % (2 * np.pi) - np.pi)
    assert turned > np.deg2rad(20) or env.bottle_tilt() > np.deg2rad(20)
    assert env.cap_turn < np.pi / 2, "the thread should barely turn when the bottle turns with the cap"


def test_gaze_lands_on_the_landmark_in_both_eyes(env):
    reset(env, 2)
    env.sim.forward()
    quiet = operator_profile("clean")
    oracle = GazeOracle(env, quiet, np.random.default_rng(0))
    gaze, landmark, phase = oracle.step(subtask=0)
    assert landmark == phase == 0
    bodies = env.landmark_bodies()  # the label is a geom of the bottle too
    width, height = env.image_size
    for name, point in env.landmarks().items():
        pixels = env.project(point, frame=(width, height))
        for eye, camera in enumerate(("head_left", "head_right")):
            seg = env.render_segmentation(camera)
            x, y = pixels[2 * eye : 2 * eye + 2]
            geom = seg[int(y), int(x)]
            assert geom >= 0 and env.sim.model.geom_bodyid[geom] == bodies[name], (name, camera, x, y)
    nominal = env.project(env.landmarks()["bottle"])
    np.testing.assert_allclose(gaze, nominal, atol=1e-3)


def test_expert_succeeds_and_oracle_leads_the_hand(dataset):
    path, summary = dataset
    assert summary["demos"] == 2
    with h5py.File(path) as f:
        for key in demo_keys(f):
            g = f["data"][key]
            subtask = np.asarray(g["subtask"])
            phase = np.asarray(g["gaze_phase"])
            assert np.all(np.diff(subtask) >= 0) and set(subtask) == {0, 1}
            (switch,) = true_transitions(phase)
            assert switch == np.flatnonzero(np.diff(subtask))[0] + 1 + 1  # one step of latency
            left_eef = np.asarray(g["obs/robot1_eef_pos"])
            speed = np.linalg.norm(np.diff(left_eef, axis=0), axis=1)
            onset = switch + np.flatnonzero(speed[switch:] > 0.004)[0]
            assert 3 <= onset - switch <= 9, "the eyes lead the left hand's reach by 0.3-0.8 s"
            assert g.attrs["num_samples"] == len(subtask)
            assert np.asarray(g["rewards"])[-1] == 1.0


def test_blinks_are_nan(dataset):
    path, _ = dataset
    with h5py.File(path) as f:
        for key in demo_keys(f):
            g = f["data"][key]
            gaze = np.asarray(g["obs/gaze"])
            blink = np.isnan(gaze).any(axis=1)
            assert np.all(np.isnan(gaze[blink]))
            np.testing.assert_array_equal(np.asarray(g["gaze_landmark"])[blink], -1)


def test_schema(dataset):
    path, _ = dataset
    with h5py.File(path) as f:
        data = f["data"]
        assert data.attrs["task"] == "OpenCap" and list(data.attrs["nominal_frame"]) == [1280, 720]
        total = 0
        for key in demo_keys(f):
            g = data[key]
            t = g.attrs["num_samples"]
            total += t
            assert g["states"].shape[0] == t and g["actions"].shape == (t, 14)
            assert g["obs/gaze"].shape == (t, 4) and g["obs/gaze"].dtype == np.float32
            assert g["obs/stereo_left_image"].shape == (t, IMAGE_SIZE[1], IMAGE_SIZE[0], 3)
            assert g["obs/stereo_left_image"].dtype == np.uint8
            for k in ("rewards", "dones", "subtask", "gaze_landmark", "gaze_phase", "obs/bottle_pos", "obs/cap_pos"):
                assert len(g[k]) == t, k
            assert "<mujoco" in g.attrs["model_file"]
            assert json.loads(g.attrs["machine"]) == numerics(), "the machine whose numerics made the demo's bits"
        assert data.attrs["total"] == total
    assert_robomimic_layout_and_exact_replay(path)


def test_render_from_states_equals_live_images(dataset, tmp_path):
    path, _ = dataset
    assert_rerendered_images_equal_live(path, tmp_path / "copy.hdf5", "left")


def test_segmentation_recovers_the_oracle_transitions(dataset):
    path, _ = dataset
    demos = load_demos(path)
    results = GazeSegmenter(use_feat=False, theta_pos=THETA_POS_TWO_DEMOS).fit_predict(demos)
    for demo, result in zip(demos, results):
        assert result.ok
        truth = true_transitions(demo.gaze_phase)
        assert len(result.boundaries) - 2 == len(truth)
        assert np.all(np.abs(result.boundaries[1:-1] - truth) <= 2)


def test_same_seed_same_data(tmp_path):
    a, b = tmp_path / "a.hdf5", tmp_path / "b.hdf5"
    collect("OpenCap", demos=1, seed=11, out=a)
    collect("OpenCap", demos=1, seed=11, out=b, workers=2)
    with h5py.File(a) as fa, h5py.File(b) as fb:
        assert demo_keys(fa) == demo_keys(fb)
        for key in demo_keys(fa):
            ga, gb = fa["data"][key], fb["data"][key]
            names = []
            ga.visit(lambda n: names.append(n) if isinstance(ga[n], h5py.Dataset) else None)
            for name in names:
                assert np.asarray(ga[name]).tobytes() == np.asarray(gb[name]).tobytes(), name


def test_resume_after_a_killed_collection(tmp_path):
    out = tmp_path / "killed.hdf5"
    proc = subprocess.Popen(
        [sys.executable, "-m", "gazegoal.cli", "collect", "--demos", "5", "--seed", "20", "--out", str(out),
         "--no-images"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 240
    while time.time() < deadline:
        time.sleep(1)
        try:
            with h5py.File(out, "r", locking=False) as f:
                if len(demo_keys(f)) >= 1:
                    break
        except (OSError, KeyError):
            continue
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    with h5py.File(out) as f:
        kept = len(demo_keys(f))
        seeds = [int(f["data"][k].attrs["seed"]) for k in demo_keys(f)]
    assert 1 <= kept < 5
    collect("OpenCap", demos=kept + 1, seed=20, out=out, resume=True)
    with h5py.File(out) as f:
        keys = demo_keys(f)
        resumed = [int(f["data"][k].attrs["seed"]) for k in keys]
    assert len(keys) == kept + 1
    assert resumed[:kept] == seeds and len(set(resumed)) == len(resumed)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["collect", "--task", "Nope", "--out", "{tmp}/x.hdf5"], "unknown task 'Nope'; expected one of MoveFlask, OpenCap, WrapCandy"),
        (["collect", "--task", "Nope", "--operator", "literature", "--out", "{tmp}/x.hdf5"],
         "unknown task 'Nope'; expected one of MoveFlask, OpenCap, WrapCandy"),
        (["collect", "--images", "12by4", "--out", "{tmp}/x.hdf5"], "bad image size"),
        (["collect", "--operator", "nobody", "--out", "{tmp}/x.hdf5"],
         "unknown operator 'nobody'; expected one of literature, second, clean"),
        (["collect", "--out", "{tmp}/exists.hdf5"], "pass --resume"),
        (["collect", "--resume", "--out", "{tmp}/empty_folder"], "empty_folder: expected an HDF5 file, got a folder"),
        (["collect", "--out", "/proc/nope/x.hdf5"], "cannot write"),
        (["collect", "--seed", "-5", "--out", "{tmp}/x.hdf5"], "--seed: expected an integer >= 0, got -5"),
        (["collect", "--workers", "0", "--out", "{tmp}/x.hdf5"], "--workers: expected 1 to"),
        (["collect", "--workers", "1000", "--out", "{tmp}/x.hdf5"], "(the cores here), got 1000"),
        (["collect", "--action-noise", "nan", "--out", "{tmp}/x.hdf5"], "--action-noise: expected a finite number >= 0"),
        (["collect", "--action-noise", "-0.5", "--out", "{tmp}/x.hdf5"], "--action-noise: expected a finite number >= 0"),
        (["segment", "{data}", "--no-feat", "--json", "{data}"], "--json {data}: expected a file other than the input"),
        (["segment", "{data}", "--no-feat", "--json", "{tmp}/empty_folder"], "empty_folder: expected a file to write, got a folder"),
        (["ablate", "{data}", "--position-only", "--csv", "{tmp}/empty_folder"], "empty_folder: expected a file to write"),
        (["segment", "{tmp}/exists.hdf5", "--no-feat"], "exists.hdf5: not a readable HDF5 file"),
        (["segment", "{tmp}/notes.txt", "--no-feat"], "notes.txt: not a readable HDF5 file"),
        (["segment", "{tmp}/missing.hdf5", "--no-feat"], "missing.hdf5: no such dataset"),
        (["segment", "{tmp}/empty_folder", "--no-feat"], "empty_folder: no .h5 demo files"),
        (["render", "{tmp}/missing.hdf5", "--images", "32x18"], "missing.hdf5: no such dataset"),
        (["ablate", "{data}", "--position-only", "--csv", "{data}"], "--csv {data}: expected a file other than"),
        (["segment", "{data}", "--theta-pos", "nan"], "theta_pos: expected a finite number >= 0, got nan"),
    ],
)
def test_bad_input_is_one_line_and_changes_nothing(argv, message, dataset, tmp_path, capsys):
    """Each mistake: exit 2, one line on stderr naming the flag, file or value, and every file as
    it was (nothing created, nothing replaced)."""
    import hashlib

    from gazegoal.cli import main

    data = tmp_path / "data.hdf5"
    data.write_bytes(dataset[0].read_bytes())
    (tmp_path / "exists.hdf5").write_bytes(b"")
    (tmp_path / "notes.txt").write_text("not a dataset")
    (tmp_path / "empty_folder").mkdir()

    def files():
        return {p: hashlib.sha1(p.read_bytes()).hexdigest() for p in tmp_path.rglob("*") if p.is_file()}

    before = files()
    assert main([a.format(tmp=tmp_path, data=data) for a in argv]) == 2
    err = capsys.readouterr().err
    assert message.format(data=data) in err and len(err.strip().splitlines()) == 1, err
    assert files() == before


def test_segment_command_writes_only_the_boundaries(dataset, tmp_path, capsys):
    from gazegoal.cli import main

    path, _ = dataset
    copy = tmp_path / "seg.hdf5"
    copy.write_bytes(path.read_bytes())
    report = tmp_path / "seg.json"
    theta = ["--theta-pos", str(THETA_POS_TWO_DEMOS)]
    assert main(["segment", str(copy), "--no-feat", *theta, "--json", str(report)]) == 0
    assert main(["segment", str(copy), "--no-feat", *theta]) == 0  # replaces the earlier segmentation
    out = capsys.readouterr().out
    assert "target segments 2" in out and "2/2 right count" in out
    with h5py.File(path) as a, h5py.File(copy) as b:
        for key in demo_keys(a):
            ga, gb = a["data"][key], b["data"][key]
            assert set(gb) - set(ga) == {"subtask_boundaries"}
            np.testing.assert_array_equal(ga["obs/gaze"], gb["obs/gaze"])
            bounds = np.asarray(gb["subtask_boundaries"])
            assert bounds[0] == 0 and bounds[-1] == ga.attrs["num_samples"] and len(bounds) == 3
    assert report.exists()


def test_ablate_sweep_and_plot_commands(dataset, tmp_path, capsys):
    """Every Table I row, the feature rows from a local checkpoint file (random weights written
    here: the model hub is out of reach), through the loading code a user's real checkpoint takes;
    then segment with the same features (read from the cache: CLIP on CPU is the slow part, so the
    feature rows run on the session's first demo alone)."""
    import open_clip
    import torch

    from gazegoal.cli import main
    from gazegoal.segmentation.features import MODEL
    from gazegoal.segmentation.pipeline import feature_cache_dir

    path, _ = dataset
    copy = tmp_path / "feat.hdf5"
    copy.write_bytes(path.read_bytes())
    with h5py.File(copy, "a") as f:
        first, *rest = demo_keys(f)
        for key in rest:
            del f["data"][key]
    checkpoint = tmp_path / "clip.pt"
    torch.save(open_clip.create_model(MODEL).state_dict(), checkpoint)
    assert main(["ablate", str(copy), "--clip-pretrained", str(checkpoint), "--window", "10", "--theta-pos", str(THETA_POS_TWO_DEMOS),
                 "--csv", str(tmp_path / "t.csv")]) == 0
    table = capsys.readouterr().out
    for method in ("ours", "w/o refine", "w/o feat", "w/o pos, refine", "KernelCPD", "Binseg", "uniform", "fixed H=10"):
        assert f"| {method} |" in table
    assert "| w/o feat | 0 / 1 [1] | 0 / 110 (0%) |" in table  # position only finds the oracle transition
    cached = sorted(feature_cache_dir(copy).iterdir())
    assert len(cached) == 1, "one cache entry per demo"
    with h5py.File(copy) as f:
        assert not any("subtask_boundaries" in f["data"][key] for key in demo_keys(f)), "ablate writes nothing"
    assert main(["segment", str(copy), "--clip-pretrained", str(checkpoint), "--window", "10"]) == 0
    assert sorted(feature_cache_dir(copy).iterdir()) == cached, "segment reads the features ablate computed"
    capsys.readouterr()
    with h5py.File(copy) as f:
        assert all("subtask_boundaries" in f["data"][key] for key in demo_keys(f))
    assert main(["ablate", str(path), "--position-only", "--no-peers", "--clip-pretrained", "missing.pt"]) == 0
    assert set(line.split(" |")[0] for line in capsys.readouterr().out.splitlines()[3:]) == {
        "| w/o feat", "| w/o feat, refine", "| true transitions"}
    assert main(["ablate", str(path), "--clip-pretrained", str(tmp_path / "missing.pt")]) == 2
    assert "missing.pt: no such checkpoint file" in capsys.readouterr().err
    assert main(["sweep", str(path), "--out", str(tmp_path / "sweep")]) == 0
    assert (tmp_path / "sweep" / "sweep_opencap.png").stat().st_size > 0
    rows = (tmp_path / "sweep" / "sweep_opencap.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 36 and rows[0].split(",")[3] == "correct", "simulated demos have ground truth"
    assert main(["sweep", str(path), "--windows", "5,10", "--thetas", "50", "--out", str(tmp_path / "few")]) == 0
    assert len((tmp_path / "few" / "sweep_opencap.csv").read_text().splitlines()) == 1 + 2 * 2
    with pytest.raises(SystemExit):  # a flag the sweep would ignore is refused, not accepted
        main(["sweep", str(path), "--theta-feat", "0.1"])
    assert main(["plot", str(path), "--no-feat", "--strip", "--out", str(tmp_path / "fig")]) == 0
    assert (tmp_path / "fig" / "scores_demo_0.png").exists() and (tmp_path / "fig" / "strip_demo_0.png").exists()
    assert main(["plot", str(path), "--no-feat", "--demo", "7", "--out", str(tmp_path / "fig")]) == 2


def test_registered_with_robosuite():
    import robosuite

    env = robosuite.make("OpenCap", has_renderer=False, has_offscreen_renderer=False)
    obs = env.reset()
    assert env.action_dim == 14 and env.control_freq == 10
    assert {"bottle_pos", "cap_pos", "cap_turn", "robot0_eef_pos", "robot1_eef_pos"} <= set(obs)


def test_action_noise_executes_perturbed_commands_and_keeps_clean_labels(env):
    from gazegoal.envs.base import POSITION_DIMS
    from gazegoal.envs.recorder import run_episode

    attempt = run_episode(env, 1, operator_profile("literature"), images=False, action_noise=0.1)
    assert attempt.success, "the expert recovers from the perturbations it is given"
    executed, labels = attempt.data["actions"], attempt.data["expert_actions"]
    assert np.abs(executed[:, POSITION_DIMS] - labels[:, POSITION_DIMS]).mean() > 0.03
    others = np.setdiff1d(np.arange(14), POSITION_DIMS)
    np.testing.assert_array_equal(executed[:, others].astype(np.float32), labels[:, others])  # labels: float32
    states = attempt.data["states"]

    def replay(actions):
        env.set_state(states[0])
        for t in range(40):
            env.step(actions[t].astype(np.float64))
        return np.abs(env.get_state() - states[40]).max()

    # the executed actions, not the labels, reproduce the recorded states (up to the controller's
    # internal state, which set_state does not restore)
    assert replay(executed) < 1e-3 < 5e-3 < replay(labels)


def test_ctrl_c_keeps_the_finished_demos_and_the_collection_resumes(tmp_path):
    """SIGINT once the first demo is on disk: one line, exit 130, and --resume finishes the file."""
    out = tmp_path / "interrupted.hdf5"
    demos = 4  # two workers: when the first is counted, the fourth has not begun
    argv = [sys.executable, "-m", "gazegoal.cli", "collect", "--demos", str(demos), "--no-images", "--seed", "1",
            "--workers", "2", "--out", str(out)]
    env = {**os.environ, "MUJOCO_GL": "egl"}
    # a Ctrl-C at a terminal: SIGINT handled as Python does by default, also when these tests run as a
    # background job (whose children a shell starts with SIGINT ignored, which Python then keeps)
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # the progress bar counts a demo once it is written and flushed (reading the file while it is
    # being written fails more often than not)
    stderr: list[str] = []
    reader = threading.Thread(target=lambda: stderr.extend(iter(lambda: proc.stderr.read(1), "")), daemon=True)
    reader.start()
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and f"| 1/{demos} [" not in "".join(stderr):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    reader.join(timeout=10)
    err = "".join(stderr)
    assert proc.returncode == 130, err[-2000:]
    assert err.strip().splitlines()[-1] == ("gazegoal collect: interrupted; finished work is kept "
                                            "(--resume continues the collection)")
    assert "Traceback" not in err
    with h5py.File(out) as f:
        kept = [int(f["data"][k].attrs["seed"]) for k in demo_keys(f)]
    assert 1 <= len(kept) < demos
    resumed = subprocess.run(argv + ["--resume"], capture_output=True, text=True, env=env, check=False)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    with h5py.File(out) as f:
        seeds = [int(f["data"][k].attrs["seed"]) for k in demo_keys(f)]
    assert len(seeds) == demos and seeds[: len(kept)] == kept


def test_resume_of_a_file_killed_before_its_first_demo(tmp_path, caplog):
    """Nothing can be read from it: it is kept aside under a name nothing held (an earlier set-aside's
    file and a folder of that name stay as they were), and the collection starts afresh."""
    out = tmp_path / "early.hdf5"
    out.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 40)  # a superblock's first bytes, then nothing
    (tmp_path / "early.hdf5.unreadable").write_bytes(b"an earlier one")
    (tmp_path / "early.hdf5.unreadable.1").mkdir()
    (tmp_path / "early.hdf5.unreadable.1" / "notes.txt").write_text("a user's")
    collect("OpenCap", demos=1, seed=4, out=out, resume=True)
    with h5py.File(out) as f:
        assert len(demo_keys(f)) == 1
    assert (tmp_path / "early.hdf5.unreadable.2").read_bytes() == b"\x89HDF\r\n\x1a\n" + b"\0" * 40
    assert (tmp_path / "early.hdf5.unreadable").read_bytes() == b"an earlier one"
    assert (tmp_path / "early.hdf5.unreadable.1" / "notes.txt").read_text() == "a user's"
    assert "early.hdf5: not a readable HDF5 file" in caplog.text
    assert f"moving it to {tmp_path / 'early.hdf5.unreadable.2'}, the collection starts afresh" in caplog.text


@pytest.mark.parametrize("argv, message", [
    (["--out", "{tmp}/other.hdf5"], "other.hdf5: cannot resume: not a gazegoal dataset"),
    (["--task", "MoveFlask", "--out", "{tmp}/data.hdf5"], "it was collected with task=OpenCap, not MoveFlask"),
    (["--seed", "0", "--images", "96x54", "--out", "{tmp}/data.hdf5"], "it was collected with seed=3, not 0"),
    (["--seed", "3", "--no-images", "--out", "{tmp}/data.hdf5"], 'collected with image_size=[96, 54], not null'),
])
def test_resume_refuses_a_file_it_would_not_continue_and_leaves_it_as_it_was(argv, message, dataset, tmp_path, capsys):
    """Another program's HDF5 file, or a dataset collected otherwise: one line, exit 2, before anything
    is written into it or moved aside."""
    import hashlib

    from gazegoal.cli import main

    (tmp_path / "data.hdf5").write_bytes(dataset[0].read_bytes())
    with h5py.File(tmp_path / "other.hdf5", "w") as f:
        f.create_group("measurements").attrs["by"] = "another program"
    before = {p.name: hashlib.sha1(p.read_bytes()).hexdigest() for p in tmp_path.iterdir()}
    assert main(["collect", "--resume", "--demos", "3", *[a.format(tmp=tmp_path) for a in argv]]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    after = {p.name: hashlib.sha1(p.read_bytes()).hexdigest() for p in tmp_path.iterdir() if p.suffix != ".lock"}
    assert after == before, "the file as it was, nothing set aside"


def test_an_authors_folder_with_bad_files_segments_the_good_ones(tmp_path, capsys, caplog):
    from gazegoal.cli import main

    rng = np.random.default_rng(0)
    for i in range(3):
        with h5py.File(tmp_path / f"demo_{i}.h5", "w") as f:
            # pixels of the stored 32x18 images: theta_pos scales to 50 * 32 / 1280 there
            gaze = np.where(np.arange(120)[:, None] < 50 + i, 8.0, 16.0) + rng.normal(0, 0.2, (120, 4))
            f["gaze"] = gaze
            f["left_img"] = f["right_img"] = np.zeros((120, 18, 32, 3), np.uint8)
    (tmp_path / "broken.h5").write_text("not hdf5")
    with h5py.File(tmp_path / "nogaze.h5", "w") as f:
        f["left_img"] = np.zeros((5, 18, 32, 3), np.uint8)
    assert main(["segment", str(tmp_path), "--no-feat"]) == 0
    assert "skipped " + str(tmp_path / "broken.h5") + ": not a readable HDF5 file" in caplog.text
    assert "skipped " + str(tmp_path / "nogaze.h5") + ": no 'gaze' dataset" in caplog.text
    for i in range(3):
        with h5py.File(tmp_path / f"demo_{i}.h5") as f:
            assert f["change_steps"][()].tolist() == [0, 50 + i, 120]
    assert main(["segment", str(tmp_path), "--no-feat", "--strict"]) == 2
    assert "broken.h5: not a readable HDF5 file" in capsys.readouterr().err
