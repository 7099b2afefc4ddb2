"""Compare goal schemes downstream: train/bc.py for every scheme x seed on one dataset.

    python train/compare.py                          # OpenCap: all schemes, fixed horizons 5/10/20, 3 seeds
    python train/compare.py --task MoveFlask --settings gaze,gaze-w5,oracle,fixedH10,none

Writes ``results.csv``, ``results.md`` and ``results.png`` (success with 95 % Wilson intervals)
into ``--out``. Segmenter variants train on a copy of the dataset segmented their way:
``gaze-norefine`` (no refinement across demos: does the segmenter's consistency matter
downstream?) and ``gaze-w5`` (a 5-step median window, which MoveFlask's short saccades need).
Runs already finished (their evaluation's ``metrics.json`` exists) are not redone, so an
interrupted comparison resumes. The runs and segmented copies live in ``--runs`` (default:
``--out``); a policy evaluated another way (goal source, ``--goal-slack``, episodes) is not
trained again, so the same policies can be compared under other evaluations::

    python train/compare.py --goal-source learned --runs runs/compare-opencap --out runs/compare-opencap-learned
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import h5py
import numpy as np
from bc import ADDED, IRRELEVANT
from bc import Args as BCArgs
from bc import parse_args as parse_bc_args

HERE = Path(__file__).resolve().parent


@dataclass
class Args:
    task: str = "OpenCap"
    dataset: str = ""  # default: data/<task>-<demos>.hdf5, collected by the first run
    demos: int = 200
    action_noise: float = 0.1  # DART noise when bc.py collects the dataset
    settings: str = "all"  # comma-separated names from SETTINGS (spaces and '=' dropped: fixedH10)
    seeds: int = 3
    epochs: int = 100
    chunk: int = BCArgs.chunk  # actions the policy predicts per step (ACT's action chunks)
    goal_noise: float = BCArgs.goal_noise  # training-goal noise, in the goals' stds
    eval_episodes: int = 20
    max_steps: int = 0  # episode step limit; 0: the task's registered limit
    goal_source: str = "demo"  # demo goals isolate the goal scheme from the sub-goal predictor
    goal_slack: int = BCArgs.goal_slack  # steps past a sub-goal's segment length before the next
    control_loop: str = BCArgs.control_loop  # lean | fast | stock (bc.py --control-loop)
    workers: int = 2
    out: str = ""  # results; default: runs/compare-<task>
    runs: str = ""  # bc.py runs and segmented copies; default: --out


SETTINGS = [  # (name, bc.py flags)
    ("gaze", ["--goals", "gaze"]),
    ("gaze-norefine", ["--goals", "gaze"]),
    ("gaze-w5", ["--goals", "gaze"]),
    ("oracle", ["--goals", "oracle"]),
    ("fixed H=5", ["--goals", "fixed", "--horizon", "5"]),
    ("fixed H=10", ["--goals", "fixed", "--horizon", "10"]),
    ("fixed H=20", ["--goals", "fixed", "--horizon", "20"]),
    ("final", ["--goals", "final"]),
    ("none", ["--goals", "none"]),
]


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for name, default in asdict(Args()).items():
        parser.add_argument(f"--{name.replace('_', '-')}", type=type(default), default=default)
    args = Args(**vars(parser.parse_args()))
    known = [key(name) for name, _ in SETTINGS]
    unknown = set(args.settings.split(",")) - set(known) - {"all"}
    if unknown:
        parser.error(f"unknown settings {sorted(unknown)}; choose from {', '.join(known)}")
    args.dataset = args.dataset or f"data/{args.task.lower()}-{args.demos}.hdf5"
    args.out = args.out or f"runs/compare-{args.task.lower()}"
    args.runs = args.runs or args.out
    return args


def key(name: str) -> str:
    return name.replace(" ", "").replace("=", "")


def bc(args: Args, dataset: Path, flags: list[str], seed: int, out: Path) -> dict:
    flags = ["--task", args.task, "--dataset", str(dataset), "--demos", str(args.demos), "--action-noise",
             str(args.action_noise), "--seed", str(seed), "--epochs", str(args.epochs), "--chunk", str(args.chunk),
             "--goal-noise", str(args.goal_noise),
             "--eval-episodes", str(args.eval_episodes), "--max-steps", str(args.max_steps), "--goal-source", args.goal_source,
             "--goal-slack", str(args.goal_slack), "--control-loop", args.control_loop, "--workers", str(args.workers), "--out", str(out), *flags]
    subprocess.run([sys.executable, str(HERE / "bc.py"), *flags], check=True,
                   env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    # the evaluation is found by the arguments bc.py parsed from these flags; an older run's
    # metrics lack the flags added since, which it ran as their ADDED values
    asked = {k: v for k, v in asdict(parse_bc_args(flags)).items() if k not in IRRELEVANT}
    for metrics_file in out.glob("*/eval-*/metrics.json"):  # the folder may also hold runs of other configurations
        metrics = json.loads(metrics_file.read_text())
        ran = ADDED | metrics["args"]
        if all(ran[k] == v for k, v in asked.items()):
            return metrics
    raise RuntimeError(f"bc.py finished but no run in {out} has the metrics of {asked}")


SEGMENTER_VARIANTS = {  # setting -> SegmenterConfig fields that differ from bc.py's position-only default
    "gaze-norefine": {"refine": False},
    "gaze-w5": {"window": 5},
}


def segmented_copy(dataset: Path, out: Path, setting: str) -> Path:
    """The dataset segmented as ``setting`` asks (demos and train/valid split unchanged); bc.py
    keeps a segmentation it finds."""
    from gazegoal.pipeline import segment_dataset
    from gazegoal.segment import SegmenterConfig

    copy = out / f"dataset-{setting.removeprefix('gaze-')}.hdf5"
    if not copy.exists():
        partial = copy.with_suffix(".partial")
        shutil.copy(dataset, partial)
        print(segment_dataset(partial, SegmenterConfig(use_feat=False, **SEGMENTER_VARIANTS[setting]), write=True).summary())
        partial.rename(copy)  # an interrupted segmentation leaves no half-written copy behind
    return copy


def main():
    args = parse_args()
    out, runs = Path(args.out), Path(args.runs)
    out.mkdir(parents=True, exist_ok=True)
    runs.mkdir(parents=True, exist_ok=True)
    dataset = Path(args.dataset)
    if not dataset.exists():  # as bc.py would collect it (seed 0), before any copy is made of it
        from gazegoal.envs.recorder import collect

        dataset.parent.mkdir(parents=True, exist_ok=True)
        collect(args.task, demos=args.demos, seed=0, out=dataset, workers=args.workers, action_noise=args.action_noise)
    rows = []
    chosen = [(n, f) for n, f in SETTINGS if args.settings == "all" or key(n) in args.settings.split(",")]
    for name, flags in chosen:
        for seed in range(args.seeds):
            data = segmented_copy(dataset, runs, name) if name in SEGMENTER_VARIANTS else dataset
            metrics = bc(args, data, flags, seed, runs / key(name))
            rows.append({"setting": name, "seed": seed, "episodes": metrics["episodes"],
                         "success_rate": metrics["success_rate"], "ci_low": metrics["success_ci95"][0],
                         "ci_high": metrics["success_ci95"][1], "subgoals": metrics["mean_subgoals_reached"],
                         "subtasks_done": metrics["mean_subtasks_done"],
                         "length": metrics["mean_length"]})
    write_results(rows, out, args)


def write_results(rows: list[dict], out: Path, args: Args) -> None:
    from gazegoal.metrics import wilson
    from gazegoal.plots import result_bars

    with open(out / "results.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    summary = []
    for setting in dict.fromkeys(r["setting"] for r in rows):
        group = [r for r in rows if r["setting"] == setting]
        episodes = sum(r["episodes"] for r in group)
        successes = int(round(sum(r["success_rate"] * r["episodes"] for r in group)))
        low, high = wilson(successes, episodes)
        per_seed = "/".join(str(int(round(r["success_rate"] * r["episodes"]))) for r in group)
        summary.append({"setting": setting, "success": successes, "episodes": episodes, "low": low, "high": high,
                        "per_seed": per_seed,
                        "subgoals": float(np.mean([r["subgoals"] for r in group])),
                        "subtasks_done": float(np.mean([r["subtasks_done"] for r in group]))})
    with h5py.File(args.dataset, "r") as f:
        n_demos = len([k for k in f["data"] if k.startswith("demo_")])
    lines = [f"{args.task}, {n_demos} demos, {args.seeds} seed(s) x {args.eval_episodes} episodes, "
             f"goal source {args.goal_source}, goal slack {args.goal_slack}, action chunk {args.chunk}, "
             f"goal noise {args.goal_noise}", "",
             "| setting | success | 95 % CI | per seed | sub-goals reached | sub-tasks done (physics) |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {s['setting']} | {s['success']}/{s['episodes']} | {s['low']:.2f}-{s['high']:.2f} | {s['per_seed']} | "
              f"{s['subgoals']:.2f} | {s['subtasks_done']:.2f} |" for s in summary]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    result_bars(summary, out / "results.png")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
