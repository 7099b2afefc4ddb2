"""Ray (gazegoal.training.cluster): a comparison grid and a chunked evaluation on a local Ray
instance give the local results, file for file."""

import json
import os
import subprocess
import sys
from pathlib import Path

import ray

ROOT = Path(__file__).resolve().parents[1]
TIMING = ("episodes_per_min",)  # the only field a run on other processes may change


def compare(*flags):
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, str(ROOT / "train" / "compare.py"), *flags], capture_output=True,
                          text=True, env=env, check=False)


def evaluations(out: Path) -> dict:
    """Per run and evaluation folder: its metrics (less timing and the output folder) and episodes."""
    found = {}
    for metrics_file in sorted(out.glob("*/*/eval-*/metrics.json")):
        metrics = json.loads(metrics_file.read_text())
        metrics = {k: v for k, v in metrics.items() if k not in TIMING}
        metrics["args"] = {k: v for k, v in metrics["args"].items() if k != "out"}
        episodes = (metrics_file.parent / "episodes.csv").read_text()
        found[metrics_file.relative_to(out).parent.as_posix()] = (metrics, episodes)
    return found


def test_a_comparison_on_ray_gives_the_local_results(dataset, test_set, tmp_path):
    path, _ = dataset
    data, test = tmp_path / "opencap.hdf5", tmp_path / "opencap-test.hdf5"
    data.write_bytes(path.read_bytes())
    test.write_bytes(test_set.read_bytes())
    flags = ["--dataset", str(data), "--test-dataset", str(test), "--settings", "fixedH5,none", "--seeds", "1",
             "--epochs", "1", "--eval-episodes", "3", "--max-steps", "30", "--workers", "1"]
    local = compare(*flags, "--out", str(tmp_path / "local"))
    assert local.returncode == 0, local.stderr[-2000:]
    on_ray = compare(*flags, "--ray", "--out", str(tmp_path / "ray"))
    assert on_ray.returncode == 0, on_ray.stderr[-2000:]
    a, b = evaluations(tmp_path / "local"), evaluations(tmp_path / "ray")
    assert len(a) == 2 and a == b, "the same run folders, metrics and episodes"
    assert (tmp_path / "local" / "results.md").read_text() == (tmp_path / "ray" / "results.md").read_text()
    finished = {p: p.stat().st_mtime_ns for p in (tmp_path / "local").glob("*/*/*policy.zip")}
    finished |= {p: p.stat().st_mtime_ns for p in (tmp_path / "local").glob("*/*/eval-*/*")}
    again = compare(*flags, "--ray", "--out", str(tmp_path / "local"))
    assert again.returncode == 0, again.stderr[-2000:]
    assert len(finished) == 2 * 3 and all(p.stat().st_mtime_ns == t for p, t in finished.items()), \
        "a local study resumes on Ray: nothing trained or evaluated again"


def test_evaluation_chunks_on_ray_are_the_local_episodes(dataset, tmp_path, monkeypatch):
    from gazegoal.training import TrainConfig, cluster, run

    path, _ = dataset
    data = tmp_path / "opencap.hdf5"
    data.write_bytes(path.read_bytes())
    config = dict(goals="fixed", horizon=5, goal_source="demo", dataset=str(data), epochs=1, eval_episodes=5,
                  max_steps=30, workers=2, select="nll")  # the validation demos are the evaluation's
    run(TrainConfig(**config, out=str(tmp_path / "local")))
    monkeypatch.setattr(cluster, "EPISODES_PER_TASK", 2)  # chunks of 2, 2 and 1 episodes
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        run(TrainConfig(**config, out=str(tmp_path / "ray"), ray="local"))
    finally:
        ray.shutdown()
    (local,), (on_ray,) = (tmp_path / "local").glob("*/eval-*/episodes.csv"), (tmp_path / "ray").glob("*/eval-*/episodes.csv")
    assert local.relative_to(tmp_path / "local") == on_ray.relative_to(tmp_path / "ray")
    assert local.read_text() == on_ray.read_text() and len(local.read_text().splitlines()) == 6
    import torch

    from gazegoal.training.policy import load_policy

    a, b = (load_policy(p.parent.parent / "policy.zip").state_dict() for p in (local, on_ray))
    assert all(torch.equal(a[k], b[k]) for k in a), "joining Ray before training leaves the weights as they were"


def test_an_address_where_nothing_answers_fails_at_once_in_one_line(tmp_path):
    """Ray's own retries take minutes there; the connection is tried first, for a few seconds."""
    import time

    started = time.time()
    result = compare("--ray", "127.0.0.1:1", "--out", str(tmp_path / "out"))
    elapsed = time.time() - started
    assert result.returncode == 2 and result.stderr.strip() == (
        "compare.py: error: --ray 127.0.0.1:1: cannot join a Ray cluster there (nothing answers at 127.0.0.1:1 "
        "within 5 s: [Errno 111] Connection refused); expected local or a cluster's address (auto, HOST:6379, "
        "ray://HOST:10001)")
    assert elapsed < 15, f"{elapsed:.1f} s"
    assert not (tmp_path / "out").exists(), "refused before any work"
