"""OpenCap speed and expert success.

    MUJOCO_GL=egl python tests/bench/bench_opencap.py [--seeds 100] [--steps 200]

1. control steps/s of bare robosuite TwoArmLift (same two UR5e, BASIC/OSC_POSE, 10 Hz) against
   OpenCap stepping with the gaze oracle, in this process (ratio: the oracle's cost);
2. demos/min of `collect` with 1 and 2 workers (no images);
3. the expert's success rate over --seeds seeds.
"""

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import robosuite

from gazegoal.envs.base import controller_config
from gazegoal.envs.opencap import OpenCap
from gazegoal.envs.oracle import GazeOracle, OperatorProfile
from gazegoal.envs.recorder import collect, run_episode


def steps_per_second(env, steps, per_step=None):
    env.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        if per_step:
            per_step()
        env.step(np.zeros(env.action_dim))
    return steps / (time.perf_counter() - t0)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--demos", type=int, default=6)
    args = parser.parse_args()

    bare = robosuite.make("TwoArmLift", robots=["UR5e", "UR5e"], env_configuration="parallel",
                          controller_configs=controller_config(), has_renderer=False,
                          has_offscreen_renderer=False, use_camera_obs=False, control_freq=10,
                          hard_reset=False, ignore_done=True)
    ours = OpenCap()
    oracle = GazeOracle(ours, OperatorProfile(), np.random.default_rng(0))
    base = steps_per_second(bare, args.steps)
    with_oracle = steps_per_second(ours, args.steps, per_step=lambda: oracle.step(0))
    print(f"TwoArmLift {base:.1f} steps/s, OpenCap + oracle {with_oracle:.1f} steps/s, "
          f"ratio {with_oracle / base:.2f}")

    with tempfile.TemporaryDirectory() as tmp:
        rates = {}
        for workers in (1, 2):
            t0 = time.perf_counter()
            collect("OpenCap", demos=args.demos, seed=1000, out=Path(tmp) / f"w{workers}.hdf5", workers=workers)
            rates[workers] = args.demos / (time.perf_counter() - t0) * 60
        print(f"collect: {rates[1]:.1f} demos/min with 1 worker, {rates[2]:.1f} with 2 "
              f"(x{rates[2] / rates[1]:.2f})")

    ok = sum(run_episode(ours, seed, OperatorProfile(), images=False).success for seed in range(args.seeds))
    print(f"expert success: {ok}/{args.seeds} seeds ({ok / args.seeds:.0%})")


if __name__ == "__main__":
    main()
