"""Collection speed, and what the control loop does to the experts and to segmentation.

    MUJOCO_GL=egl python tests/bench/bench_tasks.py [--tasks OpenCap MoveFlask WrapCandy] [--seeds 100]

1. demos/min of ``collect`` (no images, worker start-up included) with robosuite's stock loop and
   the lean loop, 1 and 2 workers, in this process: the ratio is the lean loop's gain on the
   whole collection (expert, gaze oracle, recorder). Skipped with --no-collect;
2. per control loop (--loops, default lean and fast), the expert's success over --seeds seeds
   (seeds 0..N-1 on --workers processes) and the position-only segmentation of its successful
   demos at the paper's defaults (w 20, theta_pos 50, refinement), scored against the oracle's
   true transitions: the lean loop is robosuite's bit for bit, so any difference the fast loop
   makes shows here, with a 95 % interval on the difference in success rates.
"""

import argparse
import multiprocessing
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from gazegoal.data.dataset import Demo
from gazegoal.envs.control import LOOPS
from gazegoal.envs.oracle import operator_profile
from gazegoal.envs.recorder import collect, run_episode
from gazegoal.envs.tasks import TASKS, make_task
from gazegoal.segmentation.experiments import score
from gazegoal.segmentation.metrics import true_transitions
from gazegoal.segmentation.segment import GazeSegmenter


def expert_runs(job) -> list[tuple[int, str, np.ndarray | None, np.ndarray | None]]:
    """(seed, failure reason or '', gaze, gaze phase) of the expert on a list of seeds."""
    task, loop, seeds = job
    env = make_task(task, control_loop=loop)
    profile = operator_profile(env.operator)
    out = []
    for seed in seeds:
        attempt = run_episode(env, seed, profile, images=False)
        data = attempt.data or {}
        out.append((seed, attempt.reason, data.get("obs/gaze"), data.get("gaze_phase")))
    return out


def success_interval(a: int, b: int, n: int) -> tuple[float, float]:
    """95 % Wald interval of the difference of two success rates over n seeds each."""
    p, q = a / n, b / n
    half = 1.96 * np.sqrt(max(p * (1 - p) + q * (1 - q), 1e-12) / n)
    return q - p - half, q - p + half


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--demos", type=int, default=6, help="demos per collection timing")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--loops", nargs="+", default=["lean", "fast"], choices=LOOPS)
    parser.add_argument("--no-collect", action="store_true")
    args = parser.parse_args()

    for task in args.tasks:
        if not args.no_collect:
            with tempfile.TemporaryDirectory() as tmp:
                for workers in (1, 2):
                    rates = {}
                    for loop in ("stock", "lean"):
                        t0 = time.perf_counter()
                        collect(task, demos=args.demos, seed=1000, out=Path(tmp) / f"{loop}{workers}.hdf5",
                                workers=workers, control_loop=loop)
                        rates[loop] = args.demos / (time.perf_counter() - t0) * 60
                    print(f"{task} collect, {workers} worker(s): stock {rates['stock']:.1f} demos/min, "
                          f"lean {rates['lean']:.1f} (x{rates['lean'] / rates['stock']:.2f})", flush=True)

        successes = {}
        for loop in args.loops:
            chunks = [(task, loop, list(range(args.seeds))[i :: args.workers]) for i in range(args.workers)]
            with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("forkserver")) as pool:
                runs = sorted(r for chunk in pool.map(expert_runs, chunks) for r in chunk)
            failures = {}
            for _, reason, _, _ in runs:
                if reason:
                    failures[reason] = failures.get(reason, 0) + 1
            demos = [Demo(f"seed {seed}", gaze) for seed, reason, gaze, _ in runs if not reason]
            truth = [true_transitions(phase) for _, reason, _, phase in runs if not reason]
            results = GazeSegmenter(use_feat=False).fit_predict(demos)
            row = score(task, loop, [r.boundaries if r.ok else None for r in results], truth)
            successes[loop] = len(demos)
            print(f"{task} {loop}: expert success {len(demos)}/{args.seeds}, failures {failures}; segmentation "
                  f"(w 20, theta_pos 50, refined) {row.correct}/{row.demos} correct, {row.minority} minority, "
                  f"F1@2 {row.f1:.3f}, MAE {row.mae:.2f}", flush=True)
        if len(args.loops) == 2:
            a, b = (successes[loop] for loop in args.loops)
            low, high = success_interval(a, b, args.seeds)
            print(f"{task}: success {args.loops[1]} - {args.loops[0]} = {(b - a) / args.seeds:+.2f} "
                  f"(95 % interval {low:+.2f} to {high:+.2f})", flush=True)


if __name__ == "__main__":
    main()
