"""train/bc.py and the library behind it (gazegoal.training) end to end on a tiny configuration:
stage skipping, run names, reproducibility, bad flags."""

import csv
import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import h5py
import pytest

ROOT = Path(__file__).resolve().parents[1]


def bc(*flags):
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, str(ROOT / "train" / "bc.py"), *flags], capture_output=True, text=True,
                          env=env, check=False)


@pytest.fixture(scope="module")
def data(dataset, tmp_path_factory):
    path, _ = dataset
    copy = tmp_path_factory.mktemp("bc") / "opencap.hdf5"
    copy.write_bytes(path.read_bytes())
    return copy


@pytest.mark.parametrize("goals", ["gaze", "oracle", "fixed", "final", "none"])
def test_bc_runs_end_to_end_for_every_scheme(data, test_set, tmp_path, goals):
    out = tmp_path / "runs"
    flags = ["--goals", goals, "--dataset", str(data), "--epochs", "2", "--eval-episodes", "2", "--max-steps", "15",
             "--workers", "1", "--out", str(out), "--test-dataset", str(test_set),
             "--goal-source", "demo" if goals in ("gaze", "none") else "learned"]
    result = bc(*flags)
    assert result.returncode == 0, result.stderr[-2000:]
    (run,) = out.iterdir()
    (evaluation,) = run.glob("eval-*")
    metrics = json.loads((evaluation / "metrics.json").read_text())
    assert metrics["episodes"] == 2 and 0 <= metrics["success_ci95"][0] <= metrics["success_ci95"][1] <= 1
    log = json.loads((run / "train_log.json").read_text())
    assert log[-1]["train_nll"] < log[0]["train_nll"], "training reduces the BC loss"
    assert "select_success" in log[-1] and "select_success" not in log[0], "rollouts judge the last epoch"
    trained_with = json.loads((run / "machine.json").read_text())
    assert trained_with == metrics["machine"] and trained_with["isa"] and trained_with["torch"]
    with h5py.File(data) as f:
        assert len(f["mask/train"]) + len(f["mask/valid"]) == 2
    if goals == "gaze":
        again = bc(*flags)  # every stage is done: nothing is retrained or re-evaluated
        assert again.returncode == 0 and "train NLL" not in again.stdout and "success" not in again.stdout
        learned = bc(*flags, "--goal-source", "learned")  # another evaluation of the same policy
        assert learned.returncode == 0 and "train NLL" not in learned.stdout and "success" in learned.stdout
        assert [p.parent.parent for p in out.glob("*/eval-*/metrics.json")] == [run] * 2


def test_bc_with_stereo_image_goals(data, test_set, tmp_path):
    out = tmp_path / "runs"
    result = bc("--goals", "oracle", "--goal-source", "demo", "--goal-images", "stereo", "--dataset", str(data),
                "--test-dataset", str(test_set),
                "--epochs", "2", "--eval-episodes", "1", "--max-steps", "5", "--workers", "1", "--out", str(out),
                "--videos", "1")
    assert result.returncode == 0, result.stderr[-2000:]
    (run,) = out.iterdir()
    log = json.loads((run / "train_log.json").read_text())
    assert log[-1]["train_nll"] < log[0]["train_nll"]
    (gif,) = run.glob("eval-demo-*/rollout_0_*.gif")
    from PIL import Image

    with Image.open(gif) as image:
        assert image.n_frames == 6 and image.size == (240, 135), "the reset frame and one per step"


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--goals", "subgoal"], "--goals/--horizon: goal scheme: expected one of gaze, oracle, fixed, final, none, got 'subgoal'"),
        (["--goals", "fixed", "--horizon", "0"], "horizon: expected >= 1 steps for the fixed scheme, got 0"),
        (["--task", "OpenBox"], "--task: expected one of OpenCap, MoveFlask, WrapCandy, got 'OpenBox'"),
        (["--goal-source", "oracle"], "--goal-source: expected one of demo, learned, learned-windows, got 'oracle'"),
        (["--goal-images", "stereo"], "--goal-images: expected goal source demo and a goal scheme"),
        (["--goals", "none", "--goal-source", "learned-windows"],
         "--goal-source/--goals: goal source learned-windows: no effect with goal scheme none"),
        (["--goal-slack", "-1"], "--goal-slack: expected an integer >= 0, got -1"),
        (["--chunk", "0"], "--chunk: expected an integer >= 1, got 0"),
        (["--goal-noise", "-0.1"], "--goal-noise: expected a finite number >= 0, got -0.1"),
        (["--goal-noise", "nan"], "--goal-noise: expected a finite number >= 0, got nan"),
        (["--lr", "0"], "--lr: expected a finite number > 0, got 0.0"),
        (["--lr-schedule", "step"], "--lr-schedule: expected one of constant, cosine, got 'step'"),
        (["--ema", "1"], "--ema: expected a number in [0, 1), got 1.0"),
        (["--valid-fraction", "1"], "--valid-fraction: expected a number in (0, 1), got 1.0"),
        (["--control-loop", "quick"], "--control-loop: expected one of lean, fast, stock, got 'quick'"),
        (["--eval-placements", "train,y-9cm"],
         "--eval-placements: expected one of train, y-2cm, y-4cm, arms-3cm, arms-6cm (OpenCap), got 'y-9cm'\n"),
        (["--eval-placements", "train,train"], "--eval-placements: expected each region once, got 'train,train'\n"),
        (["--demos", "0"], "--demos: expected an integer >= 1, got 0"),
        (["--workers", "100"], "--workers: expected 1 to "),
        (["--image-size", "12by4"], "--image-size: bad image size '12by4'"),
        (["--goals", "oracle", "--goal-source", "demo", "--goal-images", "clip", "--clip-pretrained", "missing.pt"],
         "--clip-pretrained: expected an open_clip tag or a checkpoint file, got 'missing.pt', which does not exist"),
    ],
)
def test_bc_bad_flags(flags, message, capsys):
    """Checked in this process (bc.py's own main, no interpreter start-up per case); the first case
    also through the script, as a user runs it."""
    sys.path.insert(0, str(ROOT / "train"))
    from bc import main

    try:
        code = main(flags)
    except SystemExit as exc:  # argparse's error: the flag's one line, exit code 2
        code = exc.code
    stderr = capsys.readouterr().err
    assert code == 2 and message in stderr and "Traceback" not in stderr
    if flags == ["--goals", "subgoal"]:
        result = bc(*flags)
        assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr


def test_every_flag_has_help():
    from dataclasses import fields

    from gazegoal.training import TrainConfig

    assert all(f.metadata.get("help") for f in fields(TrainConfig))
    usage = bc("--help")
    assert usage.returncode == 0 and all(f"--{f.name.replace('_', '-')}" in usage.stdout for f in fields(TrainConfig))


def test_bc_refuses_a_dataset_of_another_task(data, tmp_path):
    other = tmp_path / "other.hdf5"
    other.write_bytes(data.read_bytes())
    with h5py.File(other, "a") as f:
        f["data"].attrs["task"] = "MoveFlask"
    result = bc("--dataset", str(other), "--epochs", "1", "--eval-episodes", "0")
    assert result.returncode == 2 and "holds MoveFlask demos, not --task OpenCap" in result.stderr
    assert "Traceback" not in result.stderr


def test_bc_names_a_dataset_too_small_to_split(data, tmp_path, capsys):
    """One demo is all held out for validation: named, with the cause, before any training."""
    sys.path.insert(0, str(ROOT / "train"))
    from bc import main

    one = tmp_path / "one.hdf5"
    one.write_bytes(data.read_bytes())
    with h5py.File(one, "a") as f:
        del f["data/demo_1"]
    assert main(["--dataset", str(one), "--goals", "none", "--epochs", "1", "--eval-episodes", "0",
                 "--out", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    assert f"bc.py: error: {one} holds 1 demo(s), all held out for validation at --valid-fraction 0.2: training " \
           "needs at least one more (collect more demos)" in err
    assert "Traceback" not in err and not (tmp_path / "runs").exists()


def test_bc_names_a_dataset_recorded_without_the_policy_observation(data, tmp_path):
    old = tmp_path / "old.hdf5"
    old.write_bytes(data.read_bytes())
    with h5py.File(old, "a") as f:
        del f["data/demo_0/obs/bottle_up"]
    result = bc("--dataset", str(old), "--goals", "none", "--epochs", "1", "--eval-episodes", "0",
                "--out", str(tmp_path / "runs"))
    assert result.returncode == 2 and "data/demo_0 has no obs/bottle_up" in result.stderr


def test_opencap_failures_replays_the_runs_episodes(data, test_set, tmp_path):
    out = tmp_path / "runs"
    result = bc("--goals", "gaze", "--goal-source", "demo", "--dataset", str(data), "--test-dataset", str(test_set),
                "--epochs", "1",
                "--eval-episodes", "2", "--max-steps", "8", "--workers", "1", "--out", str(out))
    assert result.returncode == 0, result.stderr[-2000:]
    (evaluation,) = out.glob("*/eval-demo-*")
    replay = subprocess.run([sys.executable, str(ROOT / "train" / "opencap_failures.py"), str(evaluation)],
                            capture_output=True, text=True, env={**os.environ, "MUJOCO_GL": "egl"}, check=False)
    assert replay.returncode == 0, replay.stderr[-2000:]
    report = json.loads((evaluation / "failures.json").read_text())
    metrics = json.loads((evaluation / "metrics.json").read_text())
    assert [r["length"] for r in report["episodes"]] == [8, 8], "the run's episodes, to its step limit"
    successes = sum(r["outcome"] == "success" for r in report["episodes"])
    assert successes == round(metrics["success_rate"] * metrics["episodes"]) == 0
    # 8 steps after a reset the right hand has not reached the bottle yet
    assert {r["outcome"] for r in report["episodes"]} == {"no hold"}


def test_failure_classes():
    sys.path.insert(0, str(ROOT / "train"))
    from opencap_failures import classify

    step = {"held": True, "tilt": 0.1, "released": False, "cap_grasped": False}
    assert classify([step], success=True) == "success"
    assert classify([{**step, "held": False}], False) == "no hold"
    assert classify([step, {**step, "tilt": 1.5}], False) == "bottle down"
    assert classify([step], False) == "cap missed"
    assert classify([step, {**step, "cap_grasped": True}], False) == "not unscrewed"
    assert classify([{**step, "cap_grasped": True}, {**step, "released": True}], False) == "not lifted"


def test_a_diverged_training_is_named_not_kept(data, tmp_path, monkeypatch):
    """Training that diverges, or whose validation NLL is NaN at every epoch, ends in one line
    naming it, and saves no policy that a later run would take for finished."""
    import torch

    from gazegoal.training import TrainConfig, policy, run

    result = bc("--goals", "none", "--dataset", str(data), "--epochs", "2", "--eval-episodes", "0", "--lr", "1e30",
                "--select", "nll", "--out", str(tmp_path / "runs"))
    assert result.returncode == 2 and "bc.py: error: training diverged at epoch" in result.stderr
    assert "Traceback" not in result.stderr

    train_nll = policy.nll
    monkeypatch.setattr(policy, "nll", lambda *a: train_nll(*a) if torch.is_grad_enabled() else torch.tensor(float("nan")))
    with pytest.raises(FloatingPointError, match="validation NLL is not finite at any of the 2 epochs"):
        run(TrainConfig(goals="none", dataset=str(data), epochs=2, eval_episodes=0, select="nll", out=str(tmp_path / "runs")))
    assert not list((tmp_path / "runs").glob("*/policy.zip"))


def test_bc_retrains_when_the_dataset_is_segmented_again(data, test_set, tmp_path):
    from gazegoal.segmentation.pipeline import segment_dataset
    from gazegoal.segmentation.segment import SegmenterConfig

    copy, test_copy = tmp_path / "opencap.hdf5", tmp_path / "opencap-test.hdf5"
    copy.write_bytes(data.read_bytes())
    test_copy.write_bytes(test_set.read_bytes())
    out = tmp_path / "runs"
    flags = ["--goals", "gaze", "--goal-source", "demo", "--dataset", str(copy), "--test-dataset", str(test_copy),
             "--epochs", "1",
             "--eval-episodes", "1", "--max-steps", "3", "--workers", "1", "--out", str(out)]
    assert bc(*flags).returncode == 0
    segment_dataset(copy, SegmenterConfig(use_feat=False, window=5), write=True)
    again = bc(*flags)
    assert again.returncode == 0 and "train NLL" in again.stdout, "the new segmentation is trained on"
    windows = sorted(json.loads(m.read_text())["segmentation"]["window"] for m in out.glob("*/eval-*/metrics.json"))
    assert windows == [5, 20]
    with h5py.File(test_copy) as f:
        params = {json.loads(f["data"][k]["subtask_boundaries"].attrs["params"])["window"] for k in f["data"]}
    assert params == {5}, "the test set is segmented as the training set is"


def test_bc_training_is_reproducible_and_keyed_by_the_demos(data, tmp_path):
    import torch
    from stable_baselines3.common.policies import MultiInputActorCriticPolicy

    def train(dataset, out):
        result = bc("--goals", "fixed", "--dataset", str(dataset), "--epochs", "2", "--eval-episodes", "0",
                    "--max-steps", "20", "--out", str(tmp_path / out))
        assert result.returncode == 0, result.stderr[-2000:]
        (policy,) = (tmp_path / out).glob("*/policy.zip")
        return policy.parent.name, MultiInputActorCriticPolicy.load(policy).state_dict()

    same = tmp_path / "same.hdf5"
    same.write_bytes(data.read_bytes())
    (name_a, a), (name_b, b) = train(data, "a"), train(same, "b")
    assert name_a == name_b and all(torch.equal(a[k], b[k]) for k in a), "same seed, same demos: the same policy"

    with h5py.File(same, "a") as f:
        f["data/demo_0/expert_actions"][0, 0] += 0.5
    assert train(same, "c")[0] != name_a, "other demos train another policy"


def test_rollout_selection_keeps_the_epoch_whose_rollouts_did_best():
    """fit() asks select(policy) every select_every epochs and at the last, and ends with the weights
    of the best check (successes first, then sub-tasks done; the later on ties), not the best NLL."""
    import gymnasium as gym
    import numpy as np
    import torch

    from gazegoal.training.policy import fit, make_policy

    space = gym.spaces.Dict({k: gym.spaces.Box(-10, 10, (3,), np.float32)
                             for k in ("observation", "achieved_goal", "desired_goal")})
    generator = torch.Generator().manual_seed(0)
    x = {k: torch.randn(64, 3, generator=generator) for k in space.spaces}
    y = torch.tanh(x["observation"][:, :2])
    policy = make_policy(space, gym.spaces.Box(-1, 1, (2,), np.float32), 1, 1e-2, x)
    scores = iter([(0.2, 1.0), (0.8, 1.5), (0.8, 1.5), (0.8, 1.2), (0.1, 2.0)])
    seen = []

    def select(p):
        seen.append({k: v.clone() for k, v in p.state_dict().items()})
        success, progress = next(scores)
        return {"select_success": success, "select_progress": progress}

    log, kept = fit(policy, (x, y), (x, y), epochs=9, batch_size=16, lr=1e-2, goal_noise=0.0, seed=0,
                    select=select, select_every=2)
    assert [e["epoch"] for e in log if "select_success" in e] == [1, 3, 5, 7, 8], "every 2 epochs and the last"
    assert kept == 5, "the best successes, then sub-tasks done, the later of a tie"
    assert all(torch.equal(policy.state_dict()[k], seen[2][k]) for k in seen[2])
    assert min(range(9), key=lambda e: log[e]["valid_nll"]) != kept, "not the NLL's choice"


def test_the_relative_goal_input_is_the_goal_minus_the_achieved_goal(tmp_path):
    """--goal-input relative: the policy acts on desired - achieved, standardised by that input's own
    statistics, exactly as an absolute policy fed the difference; it survives a save and load; it
    names a new run, except without goals, whose observation it leaves as it is."""
    import gymnasium as gym
    import numpy as np
    import torch

    from gazegoal.training import TrainConfig
    from gazegoal.training.policy import load_policy, make_policy
    from gazegoal.training.runs import run_params

    space = gym.spaces.Dict({k: gym.spaces.Box(-10, 10, (3,), np.float32)
                             for k in ("observation", "achieved_goal", "desired_goal")})
    generator = torch.Generator().manual_seed(0)
    x = {k: torch.randn(64, 3, generator=generator) + 2 for k in space.spaces}
    moved = x | {"desired_goal": x["desired_goal"] - x["achieved_goal"]}
    actions = gym.spaces.Box(-1, 1, (2,), np.float32)
    torch.manual_seed(1)
    relative = make_policy(space, actions, 1, 1e-3, x, relative=True)
    torch.manual_seed(1)
    absolute = make_policy(space, actions, 1, 1e-3, moved)
    mean = relative.get_distribution(x).distribution.mean
    assert torch.allclose(mean, absolute.get_distribution(moved).distribution.mean)
    shifted = x | {"desired_goal": x["desired_goal"] + 1}
    assert not torch.allclose(mean, relative.get_distribution(shifted).distribution.mean), "it sees the goal"
    relative.save(tmp_path / "policy.zip")
    assert torch.equal(load_policy(tmp_path / "policy.zip").get_distribution(x).distribution.mean, mean)

    names = {(goals, goal_input): json.dumps(run_params(TrainConfig(goals=goals, goal_input=goal_input)), sort_keys=True)
             for goals in ("gaze", "none") for goal_input in ("absolute", "relative")}
    assert names["gaze", "absolute"] != names["gaze", "relative"] and names["none", "absolute"] == names["none", "relative"]
    assert "goal_input" not in names["gaze", "absolute"], "runs made before the flag keep their names"


def test_ema_keeps_the_moving_average_of_the_trained_weights():
    """With --ema the weights validated, selected and kept are the exponential moving average of
    the raw weights after each minibatch (the raw trajectory is the one training without it takes)."""
    import gymnasium as gym
    import numpy as np
    import torch

    from gazegoal.training.policy import fit, make_policy

    space = gym.spaces.Dict({k: gym.spaces.Box(-10, 10, (3,), np.float32)
                             for k in ("observation", "achieved_goal", "desired_goal")})
    x = {k: torch.randn(32, 3, generator=torch.Generator().manual_seed(0)) for k in space.spaces}
    y = torch.tanh(x["observation"][:, :2])

    def train(ema):
        torch.manual_seed(0)
        policy = make_policy(space, gym.spaces.Box(-1, 1, (2,), np.float32), 1, 1e-2, x)
        seen = []

        def select(p):
            seen.append({k: v.clone() for k, v in p.state_dict().items()})
            return {"select_success": 0.0, "select_progress": 0.0}  # ties: the last epoch is kept

        fit(policy, (x, y), (x, y), epochs=6, batch_size=32, lr=1e-2, goal_noise=0.0, seed=0, select=select,
            lr_schedule="cosine", ema=ema)  # one minibatch per epoch
        return policy.state_dict(), seen

    _, raw = train(0.0)
    kept, averaged = train(0.7)
    expected = dict(raw[0])
    for step in raw[1:]:
        expected = {k: 0.7 * expected[k] + 0.3 * step[k] if expected[k].is_floating_point() else step[k]
                    for k in expected}
    assert all(torch.allclose(kept[k], expected[k], atol=1e-6) for k in expected), "the average is kept"
    assert all(torch.allclose(averaged[-1][k], expected[k], atol=1e-6) for k in expected), "and selected"
    assert not all(torch.allclose(kept[k], raw[-1][k]) for k in expected), "not the raw weights"


def test_a_test_set_sharing_a_placement_with_the_training_set_is_refused(data, tmp_path):
    overlapping = tmp_path / "test.hdf5"
    overlapping.write_bytes(data.read_bytes())
    result = bc("--goals", "none", "--goal-source", "demo", "--dataset", str(data), "--test-dataset", str(overlapping),
                "--epochs", "1", "--out", str(tmp_path / "runs"))
    assert result.returncode == 2 and "shares demo seeds with --dataset" in result.stderr, result.stderr[-2000:]
    assert not list((tmp_path / "runs").glob("*/policy.zip")), "refused before training"


def test_action_chunk_labels_are_the_next_actions(data):
    import gymnasium as gym
    import numpy as np

    from gazegoal.goals.schemes import GoalSpec
    from gazegoal.training.data import relabel

    probe = gym.make("gazegoal:GazeGoal-OpenCap")
    spaces = (probe.unwrapped.observation_space, probe.get_wrapper_attr("space"))
    dim = probe.action_space.shape[0]
    probe.close()
    with h5py.File(data) as f:
        expert = np.asarray(f["data/demo_0/expert_actions"], dtype=np.float32)
    goal = GoalSpec("fixed", horizon=10)
    _, single = relabel(data, ["demo_0"], goal, *spaces)
    _, chunks = relabel(data, ["demo_0"], goal, *spaces, chunk=3)
    np.testing.assert_array_equal(single.numpy(), expert)
    chunks = chunks.numpy().reshape(len(expert), 3, dim)
    np.testing.assert_array_equal(chunks[:-2, 2], expert[2:])
    np.testing.assert_array_equal(chunks[-1], np.repeat(expert[-1:], 3, axis=0))  # held past the demo's end


def test_a_runs_clip_goal_images_with_the_flags_word_none_are_random_weights_embeddings(data):
    """--goal-images clip --clip-pretrained none: each step's image goal is its goal frame's pair of
    embeddings under CLIP's seeded random weights."""
    import gymnasium as gym
    import numpy as np

    from gazegoal.data.dataset import IMAGE_KEYS
    from gazegoal.goals.episodes import goal_image_embed
    from gazegoal.goals.schemes import boundaries_from_subtask
    from gazegoal.segmentation.features import ClipFeatures
    from gazegoal.training import TrainConfig
    from gazegoal.training.data import relabel

    goal = TrainConfig(goals="oracle", goal_source="demo", goal_images="clip", clip_pretrained="none").goal_spec
    probe = gym.make("gazegoal:GazeGoal-OpenCap")
    inputs, _ = relabel(data, ["demo_0"], goal, probe.unwrapped.observation_space, probe.get_wrapper_attr("space"),
                        goal_image_embed(goal))
    probe.close()
    with h5py.File(data) as f:
        end = int(boundaries_from_subtask(np.asarray(f["data/demo_0/subtask"]))[1]) - 1  # sub-task 0's goal frame
        left, right = (np.asarray(f[f"data/demo_0/{key}"][end:end + 1]) for key in IMAGE_KEYS)
    clip = ClipFeatures(None)
    expected = np.concatenate([clip.embed(left), clip.embed(right)], axis=-1)[0]
    np.testing.assert_allclose(inputs["desired_goal_image"][0].numpy(), expected, atol=2e-2)  # bf16/fp16 batches


def test_actor_averages_the_chunks_predicted_for_each_step():
    import gymnasium as gym
    import numpy as np

    from gazegoal.training.actor import Actor

    class Replay:  # a policy of 3-step chunks of a 1-d action: call n predicts n, n + 10, n + 20
        action_space = gym.spaces.Box(-100, 100, (3,), np.float32)
        calls = 0

        def predict(self, obs, deterministic):
            self.calls += 1
            return np.tile(np.float32([self.calls, self.calls + 10, self.calls + 20]), (len(obs), 1)), None

    act = Actor(Replay(), 1, binary_gripper=False)
    obs = np.zeros((2, 1))
    assert act(obs)[0, 0] == 1, "a first call has only its own prediction"
    w = np.exp(0.01 * np.arange(3))  # older predictions weigh more (ACT)
    np.testing.assert_allclose(act(obs)[:, 0], (w[0] * 2 + w[1] * 11) / w[:2].sum(), rtol=1e-6)
    np.testing.assert_allclose(act(obs)[:, 0], (w[0] * 3 + w[1] * 12 + w[2] * 21) / w.sum(), rtol=1e-6)
    act.reset()
    assert act(obs)[0, 0] == 4, "a new episode forgets the chunks of the last"


def test_bc_trains_and_rolls_out_a_policy_of_action_chunks(data, tmp_path):
    from stable_baselines3.common.policies import MultiInputActorCriticPolicy

    out = tmp_path / "runs"
    flags = ["--goals", "fixed", "--goal-source", "demo", "--dataset", str(data), "--select", "nll", "--epochs", "2",
             "--eval-episodes", "2", "--max-steps", "12", "--workers", "1", "--out", str(out)]
    chunked = bc(*flags, "--chunk", "4", "--goal-noise", "0.5")
    assert chunked.returncode == 0, chunked.stderr[-2000:]
    assert bc(*flags, "--chunk", "1", "--goal-noise", "0").returncode == 0
    runs = {json.loads(m.read_text())["args"]["chunk"]: m.parent.parent for m in out.glob("*/eval-*/metrics.json")}
    assert set(runs) == {1, 4}, "the chunk size names the run"
    sizes = {k: MultiInputActorCriticPolicy.load(run / "policy.zip").action_space.shape[0] for k, run in runs.items()}
    assert sizes[4] == 4 * sizes[1] == 4 * 14
    metrics = json.loads(next(runs[4].glob("eval-*/metrics.json")).read_text())
    assert metrics["episodes"] == 2 and metrics["mean_length"] == 12 and metrics["args"]["goal_noise"] == 0.5


# bc.py's defaults before 2026-12-16 (the runs of docs/study.md): NLL selection, 200 epochs, single steps,
# a constant learning rate, the raw weights
BEFORE = {"select": "nll", "epochs": 200, "chunk": 1, "goal_noise": 0.0, "lr_schedule": "constant", "ema": 0.0}


def test_flags_added_later_name_a_run_only_away_from_their_default():
    from gazegoal.training import TrainConfig
    from gazegoal.training.runs import ADDED, run_params

    before = TrainConfig(**BEFORE)
    assert not set(ADDED) & set(run_params(before)), "a run trained before the flags existed keeps its name"
    assert (run_params(TrainConfig(**{**BEFORE, "chunk": 10, "goal_noise": 0.5}))
            == run_params(before) | {"chunk": 10, "goal_noise": 0.5})


def test_rollout_selection_names_the_run_by_what_its_rollouts_depend_on():
    """Checkpoints chosen by rollouts depend on how those rollouts run (slack, step limit, gripper
    threshold), not on the goal source the run is evaluated with (they use demo goals); the
    selection budget names only runs that select by rollouts."""
    from gazegoal.training import TrainConfig
    from gazegoal.training.runs import run_params

    rollouts = run_params(TrainConfig())
    assert rollouts["select"] == "rollouts" and {"goal_slack", "select_every", "select_episodes"} <= set(rollouts)
    assert run_params(TrainConfig(goal_source="demo")) == rollouts
    assert run_params(TrainConfig(goal_slack=5)) != rollouts
    assert run_params(TrainConfig(select="nll", select_every=3)) == run_params(TrainConfig(select="nll"))


def test_a_run_gives_gym_make_its_goal_spec_whole():
    """TrainConfig's flat goal flags make one GoalSpec (the flags' none is None), which every env of
    the run is given; selection rollouts change its source alone."""
    from gazegoal.goals.schemes import GoalSpec
    from gazegoal.training import TrainConfig
    from gazegoal.training.rollouts import rollout_kwargs
    from gazegoal.training.selection import selection_env_kwargs

    config = TrainConfig(goals="oracle", goal_source="learned", goal_slack=4, clip_pretrained="none")
    assert config.goal_spec == GoalSpec("oracle", source="learned", slack=4, images=None, clip_pretrained=None)
    assert rollout_kwargs(config, dataset="d") == {"goal": config.goal_spec, "control_loop": "lean",
                                                   "max_episode_steps": None, "dataset": "d"}
    assert rollout_kwargs(replace(config, max_steps=12))["max_episode_steps"] == 12
    assert selection_env_kwargs(config, ["demo_0"])["goal"] == replace(config.goal_spec, source="demo")


def test_control_loop_names_an_evaluation_only_away_from_lean():
    """The lean loop is robosuite's bit for bit: evaluations run before it existed keep their folder."""
    from gazegoal.training import TrainConfig
    from gazegoal.training.runs import evaluation_params

    before = ("goal_source", "goal_slack", "eval_episodes", "max_steps", "binary_gripper")
    assert evaluation_params(TrainConfig()) == {k: getattr(TrainConfig(), k) for k in before}
    assert (evaluation_params(TrainConfig(control_loop="fast"))
            == evaluation_params(TrainConfig()) | {"control_loop": "fast"})


@pytest.mark.parametrize("fields, run, evaluation", [
    ({}, "3a2c858664", "83e43af23a"),
    ({"goals": "fixed", "horizon": 5, "chunk": 10, "goal_noise": 0.5}, "67b9d36ecb", "83e43af23a"),
    ({"goals": "none", "goal_source": "demo", "control_loop": "fast"}, "14a52f4de1", "c46a762a4e"),
    ({"task": "WrapCandy", "seed": 3, "epochs": 100}, "57e82dd37c", "83e43af23a"),
])
def test_run_names_are_those_of_the_script_before_it_became_a_library(fields, run, evaluation):
    """Hashes computed with train/bc.py's own Args and run_params at commit 20988ed, before the
    training code moved into gazegoal.training: every run folder made since keeps its name."""
    from gazegoal.training import TrainConfig
    from gazegoal.training.runs import digest, evaluation_params, run_params

    config = TrainConfig(**{**BEFORE, **fields})
    assert digest(run_params(config) | {"data": "abcdef0123"}) == run
    assert digest(evaluation_params(config)) == evaluation


def test_a_policy_saved_before_the_training_code_moved_still_loads(tmp_path, monkeypatch):
    """policy.zip pickles its extractor's class by module path: files saved before 2026-12-15 name
    gazegoal.policies, which is gone."""
    import gymnasium as gym
    import numpy as np
    import torch

    from gazegoal.training import policy

    space = gym.spaces.Dict({"observation": gym.spaces.Box(-1, 1, (3,), np.float32)})
    old = policy.make_policy(space, gym.spaces.Box(-1, 1, (2,), np.float32), 1, 1e-3, {"observation": torch.randn(8, 3)})
    monkeypatch.setattr(policy.NormalizedExtractor, "__module__", "gazegoal.policies")
    monkeypatch.setitem(sys.modules, "gazegoal.policies", policy)
    old.save(tmp_path / "policy.zip")
    monkeypatch.undo()
    monkeypatch.delitem(sys.modules, "gazegoal.policies", raising=False)  # as in a fresh process
    loaded = policy.load_policy(tmp_path / "policy.zip")
    assert all(torch.equal(a, b) for a, b in zip(old.state_dict().values(), loaded.state_dict().values()))


def test_the_library_trains_the_scripts_policy(data, tmp_path):
    """compare.py calls gazegoal.training.run in its own process: the same run folder and the same
    weights, bit for bit, as train/bc.py in a fresh one."""
    import torch

    from gazegoal.training import TrainConfig, run
    from gazegoal.training.policy import load_policy

    flags = ["--goals", "fixed", "--chunk", "2", "--dataset", str(data), "--epochs", "2", "--eval-episodes", "0",
             "--select", "nll"]
    assert bc(*flags, "--out", str(tmp_path / "script")).returncode == 0
    run(TrainConfig(goals="fixed", chunk=2, dataset=str(data), epochs=2, eval_episodes=0, select="nll",
                    out=str(tmp_path / "library")))
    (script,), (library,) = (tmp_path / "script").glob("*/policy.zip"), (tmp_path / "library").glob("*/policy.zip")
    assert script.parent.name == library.parent.name
    a, b = load_policy(script).state_dict(), load_policy(library).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_bc_evaluates_one_policy_in_each_placement_region(data, tmp_path):
    """--eval-placements train,y-4cm: one training, an evaluation folder per region, each row and
    metrics naming its region and distance; the training region's folder is the one without the flag."""
    out = tmp_path / "runs"
    flags = ["--goals", "fixed", "--horizon", "5", "--goal-source", "learned", "--dataset", str(data), "--epochs", "1",
             "--select", "nll", "--eval-episodes", "2", "--max-steps", "15", "--workers", "1", "--out", str(out)]
    result = bc(*flags, "--eval-placements", "train,y-4cm")
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.count("train NLL") == 1 and result.stdout.count("success") == 2
    (run,) = out.iterdir()
    folders = sorted(p.name for p in run.glob("eval-*"))
    assert len(folders) == 2 and folders[1].startswith("eval-learned-y-4cm-") and folders[0].count("-") == 2
    for folder, (region, distance, unit) in zip(folders, [("train", 0.0, ""), ("y-4cm", 4.0, "cm")]):
        metrics = json.loads((run / folder / "metrics.json").read_text())
        assert (metrics["region"], metrics["distance"], metrics["distance_unit"]) == (region, distance, unit)
        assert metrics["args"]["eval_placements"] == region
        with open(run / folder / "episodes.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert list(rows[0]) == ["episode", "seed", "success", "progress", "subgoals", "length", "region", "distance",
                                 "distance_unit", "demo", "start_subtask"], "the new columns after the old"
        assert [(r["region"], float(r["distance"]), r["distance_unit"]) for r in rows] == [(region, distance, unit)] * 2
    again = bc(*flags)  # without the flag: the training region's evaluation, already made
    assert again.returncode == 0 and "train NLL" not in again.stdout and "success" not in again.stdout
    assert sorted(p.name for p in run.glob("eval-*")) == folders


def test_demo_goals_outside_the_training_region_run_on_that_regions_test_set(data, test_set, tmp_path):
    """Demo goals in y-4cm (whatever --select) run on a test set collected in y-4cm beside the named
    one, from the test seeds; one that records another region is refused. Learned goals draw their
    placements in the region."""
    from gazegoal.data.dataset import DatasetError
    from gazegoal.training import TrainConfig
    from gazegoal.training.config import TEST_SEED
    from gazegoal.training.data import demo_seeds, ensure_segmentation, ensure_test_dataset
    from gazegoal.training.rollouts import eval_env_kwargs

    config = TrainConfig(goals="none", goal_source="demo", select="nll", dataset=str(data), test_demos=1,
                         test_dataset=str(tmp_path / "opencap-test.hdf5"), eval_placements="train,y-4cm", workers=1)
    train, outside = config.in_regions()
    assert not train.uses_test_set and outside.uses_test_set, "--select nll: validation demos are the training region's"
    path = ensure_test_dataset(outside, ensure_segmentation(data))
    assert path == tmp_path / "opencap-test-y-4cm.hdf5" and not (tmp_path / "opencap-test.hdf5").exists()
    with h5py.File(path) as f:
        assert f["data"].attrs["placements"] == "y-4cm"
    assert list(demo_seeds(path).values()) == [TEST_SEED]
    assert eval_env_kwargs(outside, [], [])["dataset"] == str(path)

    named = tmp_path / "named"
    named.mkdir()
    (named / "test-y-4cm.hdf5").write_bytes(test_set.read_bytes())  # the training region's demos
    with pytest.raises(DatasetError, match="test-y-4cm.hdf5 holds demos from placements train, expected y-4cm$"):
        ensure_test_dataset(replace(outside, test_dataset=str(named / "test.hdf5")), {})

    learned = [eval_env_kwargs(replace(at, goal_source="learned"), ["demo_0"], []) for at in (train, outside)]
    assert [kwargs["placements"] for kwargs in learned] == ["train", "y-4cm"]


def test_learned_goals_start_from_the_test_sets_states_when_asked(data, test_set):
    """--learned-starts test-set: learned goals, fitted on the training demos, start each episode from
    a test demo's initial state (the states demo goals start from); the default keeps fresh
    placements and the evaluation names it had. Demo goals refuse a second set of starts."""
    import gymnasium as gym
    import numpy as np

    from gazegoal import env_id
    from gazegoal.goals.schemes import GoalSpec
    from gazegoal.training import TrainConfig
    from gazegoal.training.rollouts import eval_env_kwargs
    from gazegoal.training.runs import evaluation_params

    fresh = TrainConfig(goals="fixed", horizon=5, goal_source="learned", select="nll", dataset=str(data),
                        test_dataset=str(test_set), test_demos=1, workers=1)
    paired = replace(fresh, learned_starts="test-set")
    assert not fresh.uses_test_set and paired.uses_test_set
    assert "learned_starts" not in evaluation_params(fresh) and evaluation_params(paired)["learned_starts"] == "test-set"
    kwargs = eval_env_kwargs(paired, ["demo_0"], [])
    assert kwargs["starts"] == str(test_set) and kwargs["dataset"] == str(data) and "placements" not in kwargs
    env = gym.make(env_id("OpenCap"), **kwargs)
    _, info = env.reset(seed=12)
    with h5py.File(test_set) as f:
        state = f["data/demo_0/states"][0]
    assert info["demo"] == "demo_0" and np.array_equal(env.unwrapped.task.get_state(), state)
    env.close()
    with pytest.raises(ValueError, match="starts=.*expected a learned goal source or goals none"):
        gym.make(env_id("OpenCap"), goal=GoalSpec("fixed", horizon=5, source="demo"), dataset=str(data),
                 starts=str(test_set))


def test_learned_goals_start_from_the_validation_demos_states_to_choose_between_policies(data, test_set):
    """--learned-starts validation: every episode starts from a validation demo's initial state (demo
    i % n of them), learned goals fitted on the training demos, in an evaluation folder that says
    so; refused with demo goals (their validation is the selection's) and outside the training
    region (the demos' own)."""
    import gymnasium as gym
    import numpy as np

    from gazegoal import env_id
    from gazegoal.training import TrainConfig
    from gazegoal.training.rollouts import eval_env_kwargs
    from gazegoal.training.runs import evaluation_folder

    config = TrainConfig(goals="fixed", horizon=5, goal_source="learned", learned_starts="validation",
                         dataset=str(data), test_dataset=str(test_set), workers=1)
    assert not config.uses_test_set
    assert evaluation_folder(config, Path("run")).name.startswith("eval-learned-validation-")
    kwargs = eval_env_kwargs(config, ["demo_0"], ["demo_1"])
    assert kwargs["starts"] == str(data) and kwargs["start_demos"] == ["demo_1"] and kwargs["demos"] == ["demo_0"]
    with h5py.File(data) as f:
        for valid, expected in ((["demo_1"], ["demo_1", "demo_1"]), (["demo_0", "demo_1"], ["demo_0", "demo_1"])):
            env = gym.make(env_id("OpenCap"), **eval_env_kwargs(config, ["demo_0"], valid))
            for seed, demo in enumerate(expected):  # the validation demos alone, each once in as many resets
                _, info = env.reset(seed=seed)
                assert info["demo"] == demo and np.array_equal(env.unwrapped.task.get_state(),
                                                               f[f"data/{demo}/states"][0])
            env.close()
    for wrong in ({"goal_source": "demo"}, {"eval_placements": "train,y-4cm"}):
        with pytest.raises(ValueError, match="--learned-starts validation: expected a learned goal source .* in the "
                                             "training region"):
            replace(config, **wrong)


def test_a_policy_without_goals_on_the_test_sets_states_is_evaluated_once_for_every_source(data, dataset):
    """Without goals, a learned source on the test set's states builds the demo source's episodes
    (the same demos in the same order, observations, rewards and ends step for step, from the first
    state or mid-task), so its evaluation is that one, in the same folder; not where the demo source
    starts elsewhere (--select nll's validation demos) nor for a policy that sees goals."""
    import gymnasium as gym
    import numpy as np

    from gazegoal import env_id
    from gazegoal.training import TrainConfig
    from gazegoal.training.rollouts import eval_env_kwargs
    from gazegoal.training.runs import evaluation_folder

    test_set, _ = dataset  # the demos of ``data`` under another name: a test set of several demos
    demo = TrainConfig(goals="none", goal_source="demo", dataset=str(data), test_dataset=str(test_set), workers=1)
    learned = replace(demo, goal_source="learned", learned_starts="test-set")
    assert learned.evaluated_as == demo
    assert evaluation_folder(learned, Path("run")) == evaluation_folder(demo, Path("run"))
    for other in (replace(learned, goals="gaze"), replace(learned, learned_starts="fresh"),
                  replace(learned, select="nll")):
        assert other.evaluated_as == other, other
    rng = np.random.default_rng(0)
    for start_subtask in (0, 1):
        configs = [replace(config, start_subtask=start_subtask) for config in (demo, learned)]
        envs = [gym.make(env_id("OpenCap"), **eval_env_kwargs(config, ["demo_0"], ["demo_1"])) for config in configs]
        for seed in range(3):
            steps = [[env.reset(seed=seed)] for env in envs]
            assert steps[0][0][1]["demo"] == steps[1][0][1]["demo"] == f"demo_{seed % 2}"
            for _ in range(5):
                action = rng.uniform(-1, 1, envs[0].action_space.shape)
                for env, taken in zip(envs, steps):
                    taken.append(env.step(action))
            for a, b in zip(*steps):
                assert all(np.array_equal(a[0][k], b[0][k]) for k in a[0]) and a[1:-1] == b[1:-1]
        for env in envs:
            env.close()
