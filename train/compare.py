"""Compare goal schemes downstream: train/bc.py for every scheme x seed on one dataset.

    python train/compare.py                          # all schemes, fixed horizons 5/10/20, 3 seeds
    python train/compare.py --seeds 1 --eval-episodes 10

Writes ``results.csv``, ``results.md`` and ``results.png`` (success with 95 % Wilson intervals)
into ``--out``. Also trains on the segmenter's boundaries without refinement (``gaze-norefine``),
to show whether the segmenter's consistency matters downstream. Runs already finished (their
``metrics.json`` exists) are not redone, so an interrupted comparison resumes.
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

HERE = Path(__file__).resolve().parent


@dataclass
class Args:
    task: str = "OpenCap"
    dataset: str = "data/opencap.hdf5"
    demos: int = 20
    action_noise: float = 0.1  # DART noise when bc.py collects the dataset
    settings: str = "all"  # comma-separated names from SETTINGS (spaces and '=' dropped: fixedH10)
    seeds: int = 3
    epochs: int = 200
    eval_episodes: int = 50
    goal_source: str = "learned"
    workers: int = 2
    out: str = "runs/compare"


SETTINGS = [  # (name, bc.py flags)
    ("gaze", ["--goals", "gaze"]),
    ("gaze-norefine", ["--goals", "gaze"]),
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
    return args


def key(name: str) -> str:
    return name.replace(" ", "").replace("=", "")


def bc(args: Args, dataset: Path, flags: list[str], seed: int, out: Path) -> dict:
    command = [sys.executable, str(HERE / "bc.py"), "--task", args.task, "--dataset", str(dataset),
               "--demos", str(args.demos), "--action-noise", str(args.action_noise), "--seed", str(seed), "--epochs", str(args.epochs),
               "--eval-episodes", str(args.eval_episodes), "--goal-source", args.goal_source,
               "--workers", str(args.workers), "--out", str(out), *flags]
    subprocess.run(command, check=True, env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    (run,) = [p for p in out.iterdir() if (p / "metrics.json").exists() and f"-s{seed}-" in p.name]
    return json.loads((run / "metrics.json").read_text())


def unrefined_copy(dataset: Path, out: Path) -> Path:
    """The dataset segmented without refinement (the split and demos are the same)."""
    from gazegoal.pipeline import segment_dataset
    from gazegoal.segment import SegmenterConfig

    copy = out / "dataset-norefine.hdf5"
    if not copy.exists():
        shutil.copy(dataset, copy)
        segment_dataset(copy, SegmenterConfig(use_feat=False, refine=False), write=True)
    return copy


def main():
    args = parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    dataset = Path(args.dataset)
    rows = []
    chosen = [(n, f) for n, f in SETTINGS if args.settings == "all" or key(n) in args.settings.split(",")]
    for name, flags in chosen:
        for seed in range(args.seeds):
            data = dataset
            if name == "gaze-norefine":  # after "gaze", whose run collected the dataset
                data = unrefined_copy(dataset, out)
            metrics = bc(args, data, flags, seed, out / key(name))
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
        summary.append({"setting": setting, "success": successes, "episodes": episodes, "low": low, "high": high,
                        "subgoals": float(np.mean([r["subgoals"] for r in group])),
                        "subtasks_done": float(np.mean([r["subtasks_done"] for r in group]))})
    with h5py.File(args.dataset, "r") as f:
        n_demos = len([k for k in f["data"] if k.startswith("demo_")])
    lines = [f"{args.task}, {n_demos} demos, {args.seeds} seed(s) x {args.eval_episodes} episodes, "
             f"goal source {args.goal_source}", "", "| setting | success | 95 % CI | sub-goals reached | sub-tasks done (physics) |",
             "|---|---|---|---|---|"]
    lines += [f"| {s['setting']} | {s['success']}/{s['episodes']} | {s['low']:.2f}-{s['high']:.2f} | "
              f"{s['subgoals']:.2f} | {s['subtasks_done']:.2f} |" for s in summary]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    result_bars(summary, out / "results.png")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
