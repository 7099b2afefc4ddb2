"""Behaviour-cloning speed: training samples/s, evaluation and selection episodes/min.

    MUJOCO_GL=egl python tests/bench/bench_bc.py [--samples 20000] [--epochs 3] [--episodes 20 (0: training only)]
        [--max-steps 300] [--loops stock lean fast] [--checks 3 (0: no selection)] [--select-episodes 10]
        [--dataset DEMOS.hdf5]

1. gazegoal.training's training step (SB3 ``MultiInputActorCriticPolicy`` with the standardising
   extractor, its action NLL, Adam) against a bare torch loop on the same MLP (256-256 tanh, Gaussian
   with a learned state-independent std) on the same tensors, in this process, with 2 torch
   threads and with 1 (what bc.py uses);
2. evaluation episodes/min through gazegoal.training's ``evaluate`` (independent workers of the
   registered ids, goals none, random-weight policy), start-up included, with 1 and 2 workers for
   each control loop (robosuite's stock loop, the lean and the fast one), in this process: 2
   workers against 1, and each loop against the stock one; the workers' forkserver is started
   and timed first, as a run starts it before its data stages;
3. rollout selection episodes/min (``RolloutSelection``: ``--checks`` checks of ``--select-episodes``
   episodes from the validation placements of ``--dataset``, or of as many OpenCap demos collected
   first, untimed), start-up included, with 1 and 2 workers: 2 against 1.
"""

import argparse
import multiprocessing
import os
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.policies import MultiInputActorCriticPolicy

from gazegoal.envs.control import LOOPS
from gazegoal.training.actor import Actor
from gazegoal.training.policy import make_policy, nll
from gazegoal.training.rollouts import evaluate, start_worker_server

OBS, GOAL, ACT = 49, 16, 14  # OpenCap's sizes


def batches(n, batch_size, generator):
    order = torch.randperm(n, generator=generator)
    return [order[i : i + batch_size] for i in range(0, n, batch_size)]


def sb3_rate(x, y, epochs, batch_size):
    space = gym.spaces.Dict({k: gym.spaces.Box(-np.inf, np.inf, (v.shape[1],), np.float32) for k, v in x.items()})
    actions = gym.spaces.Box(-1, 1, (ACT,), np.float32)
    policy = make_policy(space, actions, 1, 1e-3, x)
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3)
    generator = torch.Generator().manual_seed(0)
    t0 = time.perf_counter()
    for _ in range(epochs):
        for idx in batches(len(y), batch_size, generator):
            loss = nll(policy, {k: v[idx] for k, v in x.items()}, y[idx])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    return epochs * len(y) / (time.perf_counter() - t0)


def bare_rate(x, y, epochs, batch_size):
    inputs = torch.cat(list(x.values()), dim=1)
    mean, std = inputs.mean(0), inputs.std(0).clamp_min(0.01)
    net = torch.nn.Sequential(torch.nn.Linear(inputs.shape[1], 256), torch.nn.Tanh(), torch.nn.Linear(256, 256),
                              torch.nn.Tanh(), torch.nn.Linear(256, ACT))
    log_std = torch.nn.Parameter(torch.zeros(ACT))
    optimizer = torch.optim.Adam([*net.parameters(), log_std], lr=1e-3)
    generator = torch.Generator().manual_seed(0)
    t0 = time.perf_counter()
    for _ in range(epochs):
        for idx in batches(len(y), batch_size, generator):
            dist = torch.distributions.Normal(net((inputs[idx] - mean) / std), log_std.exp())
            loss = -dist.log_prob(y[idx]).sum(-1).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    return epochs * len(y) / (time.perf_counter() - t0)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--max-steps", type=int, default=300)
    parser.add_argument("--loops", nargs="+", choices=LOOPS, default=list(LOOPS))
    parser.add_argument("--checks", type=int, default=3)
    parser.add_argument("--select-episodes", type=int, default=10)
    parser.add_argument("--dataset", default="", help="OpenCap demos to select from (default: collected first)")
    args = parser.parse_args()

    torch.manual_seed(0)
    x = {"observation": torch.randn(args.samples, OBS), "achieved_goal": torch.randn(args.samples, GOAL),
         "desired_goal": torch.randn(args.samples, GOAL)}
    y = torch.rand(args.samples, ACT) * 2 - 1
    bare_rate(x, y, 1, args.batch_size)  # warm-up
    for threads in (2, 1):  # bc.py trains on one thread; 2 shows what that costs on an idle machine
        torch.set_num_threads(threads)
        bare = bare_rate(x, y, args.epochs, args.batch_size)
        ours = sb3_rate(x, y, args.epochs, args.batch_size)
        print(f"training, {threads} torch thread(s): bare torch {bare:.0f} samples/s, bc.py's SB3 policy "
              f"{ours:.0f} samples/s, ratio {ours / bare:.2f}")
    if args.episodes == 0:
        return
    torch.set_num_threads(1)  # as run() does: the policy of this process's own worker on one thread

    probe = gym.make("gazegoal:GazeGoal-OpenCap")
    policy = MultiInputActorCriticPolicy(probe.observation_space, probe.action_space, lambda _: 1e-3,
                                         net_arch=[256, 256])
    gripper_dims = list(probe.unwrapped.gripper_dims)
    probe.close()
    act = Actor(policy, ACT, gripper_dims)

    # a run starts the workers' forkserver before its data stages, so its imports are done when the
    # first worker is wanted; here it is timed apart, and ready before the evaluations are timed
    t0 = time.perf_counter()
    start_worker_server()
    ready = multiprocessing.get_context("forkserver").Process(target=os.getpid)
    ready.start()
    ready.join()
    print(f"the workers' forkserver, with torch and robosuite imported: ready in {time.perf_counter() - t0:.1f} s "
          "(bc.py starts it before collecting)", flush=True)

    rates = {}
    for loop in args.loops:
        rates[loop] = {}
        for workers in (1, 2):
            t0 = time.perf_counter()
            evaluate("OpenCap", {"max_episode_steps": args.max_steps, "control_loop": loop}, act, args.episodes, workers)
            rates[loop][workers] = args.episodes / (time.perf_counter() - t0) * 60
        one, two = rates[loop][1], rates[loop][2]
        stock = (f"; against stock x{one / rates['stock'][1]:.2f} and x{two / rates['stock'][2]:.2f}"
                 if "stock" in rates and loop != "stock" else "")
        print(f"evaluation, {loop} loop ({args.episodes} episodes of {args.max_steps} steps, start-up included): "
              f"1 worker {one:.1f} episodes/min, 2 workers {two:.1f} (x{two / one:.2f}){stock}", flush=True)

    if args.checks:
        selection(policy, gripper_dims, args)


def selection(policy, gripper_dims, args):
    """Rollout selection's episodes/min with 1 and 2 workers, start-up included."""
    from gazegoal.training import TrainConfig
    from gazegoal.training.data import demo_names
    from gazegoal.training.selection import RolloutSelection

    with tempfile.TemporaryDirectory() as folder:
        dataset = args.dataset
        if not dataset:
            from gazegoal.envs.recorder import collect

            dataset = str(Path(folder) / "opencap.hdf5")
            collect("OpenCap", demos=args.select_episodes, seed=0, out=dataset, workers=min(2, os.cpu_count() or 1))
        valid = demo_names(Path(dataset))[: args.select_episodes]  # as validation demos: one episode each
        rates = {}
        for workers in (1, 2):
            config = TrainConfig(goals="none", dataset=dataset, select_episodes=len(valid), max_steps=args.max_steps,
                                 workers=workers)
            t0 = time.perf_counter()
            with RolloutSelection(config, valid, ACT, gripper_dims) as select:
                for _ in range(args.checks):
                    select(policy)
            rates[workers] = args.checks * len(valid) / (time.perf_counter() - t0) * 60
        print(f"selection, {config.control_loop} loop ({args.checks} checks of {len(valid)} episodes of "
              f"{args.max_steps} steps, start-up included): 1 worker {rates[1]:.1f} episodes/min, 2 workers "
              f"{rates[2]:.1f} (x{rates[2] / rates[1]:.2f})", flush=True)


if __name__ == "__main__":
    main()
