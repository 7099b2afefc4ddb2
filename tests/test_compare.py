"""train/compare.py on a tiny configuration: segmenter variants, result files, resuming."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import h5py

from gazegoal.study.study import load_episode_rows, load_runs, successes
from gazegoal.training.runs import cpu_kind, machine

ROOT = Path(__file__).resolve().parents[1]


def compare(*flags):
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, str(ROOT / "train" / "compare.py"), *flags], capture_output=True,
                          text=True, env=env, check=False)


def test_compare_refuses_a_flag_it_does_not_have():
    """--seed is a run's, set by the grid: it is not taken for an abbreviation of --seeds."""
    result = compare("--seed", "1")
    assert result.returncode == 2 and "unrecognized arguments: --seed 1" in result.stderr


def test_compare_trains_each_setting_on_its_own_segmentation_and_resumes(dataset, test_set, tmp_path):
    path, _ = dataset
    data, test = tmp_path / "opencap.hdf5", tmp_path / "opencap-test.hdf5"
    data.write_bytes(path.read_bytes())
    test.write_bytes(test_set.read_bytes())
    out = tmp_path / "compare"
    flags = ["--dataset", str(data), "--test-dataset", str(test), "--settings", "gaze,gaze-norefine,none", "--seeds",
             "1", "--epochs", "1", "--eval-episodes", "1", "--max-steps", "5", "--goal-slack", "3", "--workers", "1",
             "--out", str(out)]
    result = compare(*flags)
    assert result.returncode == 0, result.stderr[-2000:]

    for copy in ("dataset-norefine.hdf5", "testset-norefine.hdf5"):  # its demos and its test set
        with h5py.File(out / copy) as f:
            params = json.loads(f["data/demo_0/subtask_boundaries"].attrs["params"])
        assert params["refine"] is False, copy
    (unrefined,) = (out / "gaze-norefine").glob("*/eval-*/metrics.json")
    (refined,) = (out / "gaze").glob("*/eval-*/metrics.json")
    assert json.loads(unrefined.read_text())["segmentation"]["refine"] is False, "bc.py kept the copy's segmentation"
    assert json.loads(refined.read_text())["segmentation"]["refine"] is True
    assert json.loads(refined.read_text())["args"]["goal_slack"] == 3

    table = (out / "results.md").read_text()
    assert all(f"| {name} | " in table for name in ("gaze", "gaze-norefine", "none"))
    assert len((out / "results.csv").read_text().splitlines()) == 4 and (out / "results.png").stat().st_size > 0

    results = tmp_path / "results"
    again = compare(*flags, "--results", str(results))
    assert again.returncode == 0 and "train NLL" not in again.stdout, "finished runs are not redone"

    learned = compare(*flags, "--goal-source", "learned", "--runs", str(out), "--out", str(tmp_path / "learned"),
                      "--results", str(results))
    assert learned.returncode == 0 and "train NLL" not in learned.stdout, "the same policies, evaluated again"
    assert "goal source learned" in (tmp_path / "learned" / "results.md").read_text()
    assert len(list(out.glob("*/*/eval-*/metrics.json"))) == 6

    more = compare(*flags, "--settings", "none", "--first-seed", "1")
    assert more.returncode == 0 and more.stdout.count("train NLL") == 1, "seed 1 alone is trained"
    seeds = sorted(json.loads(m.read_text())["args"]["seed"] for m in (out / "none").glob("*/eval-demo-*/metrics.json"))
    assert seeds == [0, 1]

    # the study's rows: one file per run, each episode's initial state its placement's seed
    with h5py.File(test) as f:
        test_seed = int(f["data/demo_0"].attrs["seed"])
    rows = {r["goal_source"]: r for r in load_episode_rows(results) if r["setting"] == "gaze-norefine"}
    assert sorted(p.name for p in (results / "OpenCap").glob("*.csv")) == sorted(
        ["runs.csv"] + [f"{s}-{source}-s0.csv" for s in ("gaze", "gaze-norefine", "none") for source in ("demo", "learned")])
    assert rows["demo"]["initial_state"] == str(test_seed), "demo goals: the test demo's collection seed"
    (episode,) = csv.DictReader(open(next((out / "gaze-norefine").glob("*/eval-learned-*/episodes.csv"))))
    assert rows["learned"]["initial_state"] == episode["seed"] and rows["learned"]["steps"] == int(episode["length"])
    (run,) = [r for r in load_runs(results) if r["setting"] == "none" and r["goal_source"] == "demo"]
    assert run["kept_epoch"] == "0" and run["select_success"] != "", "the kept epoch and its selection score"
    assert run["trained_on"] == run["evaluated_on"] == cpu_kind(machine()), "the CPU that made the weights' bits"

    # the same policy in another region: a file of its own, rows naming the region, one training
    away = compare(*flags, "--settings", "none", "--goal-source", "learned", "--eval-placements", "train,y-4cm",
                   "--runs", str(out), "--out", str(tmp_path / "away"), "--results", str(results))
    assert away.returncode == 0 and "train NLL" not in away.stdout, away.stderr[-2000:]
    assert (results / "OpenCap" / "none-learned-s0-y-4cm.csv").exists()
    rows = [r for r in load_episode_rows(results) if (r["setting"], r["goal_source"]) == ("none", "learned")]
    assert {(r["region"], r["distance"], r["start_subtask"]) for r in rows} == {("train", 0.0, 0), ("y-4cm", 4.0, 0)}
    assert successes(rows, "OpenCap", "none", "learned").keys() == successes(rows, "OpenCap", "none", "learned",
                                                                                 "y-4cm").keys() == {0}
    assert len([r for r in load_runs(results) if (r["setting"], r["goal_source"]) == ("none", "learned")]) == 1

    # learned goals on the test set's states: every setting's rows start where demo goals do, and a
    # policy without goals is not evaluated again (its episodes are the demo source's)
    evaluations = set(out.glob("*/*/eval-*"))
    paired_results = tmp_path / "paired-results"
    paired = compare(*flags, "--settings", "gaze,none", "--goal-source", "learned", "--learned-starts", "test-set",
                     "--runs", str(out), "--out", str(tmp_path / "paired"), "--results", str(paired_results))
    assert paired.returncode == 0 and "train NLL" not in paired.stdout, paired.stderr[-2000:]
    (new,) = set(out.glob("*/*/eval-*")) - evaluations
    assert new.parts[-3] == "gaze" and new.name.startswith("eval-learned-")
    learned = {r["setting"]: r for r in load_episode_rows(paired_results) if r["region"] == "train"}
    demo = {r["setting"]: r for r in load_episode_rows(results) if (r["goal_source"], r["region"]) == ("demo", "train")}
    assert learned["gaze"]["initial_state"] == learned["none"]["initial_state"] == str(test_seed)
    assert learned["none"] | {"goal_source": "demo"} == demo["none"], "none's rows: its demo-source episodes"

    # learned goals from the validation demos' states choose between policies: no test rows, only the
    # run's validation score in its row, which a later evaluation of the run keeps
    chooser = tmp_path / "choice"
    valid = compare(*flags, "--settings", "gaze", "--goal-source", "learned", "--learned-starts", "validation",
                    "--runs", str(out), "--out", str(tmp_path / "valid"), "--results", str(chooser))
    assert valid.returncode == 0 and "train NLL" not in valid.stdout, valid.stderr[-2000:]
    (metrics,) = (out / "gaze").glob("*/eval-learned-validation-*/metrics.json")
    metrics = json.loads(metrics.read_text())
    assert [p.name for p in (chooser / "OpenCap").glob("*.csv")] == ["runs.csv"], "no test rows"
    (run,) = load_runs(chooser)
    assert (float(run["valid_success"]), float(run["valid_progress"])) == (metrics["success_rate"],
                                                                            metrics["mean_subtasks_done"])
    later = compare(*flags, "--settings", "gaze", "--goal-source", "learned", "--learned-starts", "test-set",
                    "--runs", str(out), "--out", str(tmp_path / "later"), "--results", str(chooser))
    assert later.returncode == 0, later.stderr[-2000:]
    (again,) = load_runs(chooser)
    assert again == run, "the test-set evaluation keeps the validation score"
    assert (chooser / "OpenCap" / "gaze-learned-s0.csv").exists()
    more = compare(*flags, "--settings", "gaze", "--goal-source", "learned", "--learned-starts", "validation",
                   "--eval-episodes", "2", "--runs", str(out), "--out", str(tmp_path / "valid"))
    assert more.returncode == 2
    assert "--eval-episodes: expected at most 1 with --learned-starts validation" in more.stderr
