"""Task speed and expert success.

    MUJOCO_GL=egl python tests/bench/bench_tasks.py [--tasks OpenCap MoveFlask WrapCandy] [--seeds 100]

1. control steps/s of bare robosuite TwoArmLift (same two UR5e, BASIC/OSC_POSE, 10 Hz) against
   each task stepping with the gaze oracle, in this process (ratio: the scene's and oracle's cost);
2. demos/min of `collect` with 1 and 2 workers (no images), unless --no-collect;
3. each expert's success rate over --seeds seeds (seeds 0..N-1, spread over --workers processes).
"""

import argparse
import multiprocessing
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import robosuite

from gazegoal.envs.base import controller_config
from gazegoal.envs.oracle import GazeOracle, OperatorProfile
from gazegoal.envs.recorder import TASKS, collect, make_task, run_episode


def steps_per_second(env, steps, per_step=None):
    env.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        if per_step:
            per_step()
        env.step(np.zeros(env.action_dim))
    return steps / (time.perf_counter() - t0)


def expert_successes(job) -> list[str]:
    """Failure reasons ('' for a success) of the expert on a list of seeds."""
    task, seeds = job
    env = make_task(task)
    profile = env.operator or OperatorProfile()
    return [run_episode(env, seed, profile, images=False).reason for seed in seeds]


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", nargs="+", default=list(TASKS))
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--demos", type=int, default=6)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--no-collect", action="store_true")
    args = parser.parse_args()

    bare = robosuite.make("TwoArmLift", robots=["UR5e", "UR5e"], env_configuration="parallel",
                          controller_configs=controller_config(), has_renderer=False,
                          has_offscreen_renderer=False, use_camera_obs=False, control_freq=10,
                          hard_reset=False, ignore_done=True)
    base = steps_per_second(bare, args.steps)
    for task in args.tasks:
        ours = make_task(task)
        oracle = GazeOracle(ours, ours.operator or OperatorProfile(), np.random.default_rng(0))
        with_oracle = steps_per_second(ours, args.steps, per_step=lambda: oracle.step(0))
        print(f"TwoArmLift {base:.1f} steps/s, {task} + oracle {with_oracle:.1f} steps/s, "
              f"ratio {with_oracle / base:.2f}")

        if not args.no_collect:
            with tempfile.TemporaryDirectory() as tmp:
                rates = {}
                for workers in (1, 2):
                    t0 = time.perf_counter()
                    collect(task, demos=args.demos, seed=1000, out=Path(tmp) / f"w{workers}.hdf5", workers=workers)
                    rates[workers] = args.demos / (time.perf_counter() - t0) * 60
                print(f"{task} collect: {rates[1]:.1f} demos/min with 1 worker, {rates[2]:.1f} with 2 "
                      f"(x{rates[2] / rates[1]:.2f})")

        chunks = [(task, list(range(args.seeds))[i :: args.workers]) for i in range(args.workers)]
        with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("forkserver")) as pool:
            reasons = [r for chunk in pool.map(expert_successes, chunks) for r in chunk]
        failures = {r: reasons.count(r) for r in set(reasons) if r}
        ok = reasons.count("")
        print(f"{task} expert success: {ok}/{args.seeds} seeds ({ok / args.seeds:.0%}); failures {failures}", flush=True)


if __name__ == "__main__":
    main()
