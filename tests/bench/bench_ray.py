"""Evaluation on Ray against the local process pool: episodes/min and the cost of a task.

    MUJOCO_GL=egl python tests/bench/bench_ray.py [--episodes 20] [--max-steps 200] [--chunk 5]

In one process, on this machine's cores: a random-weight policy (bc.py's network) rolled out in
OpenCap without goals, (1) through ``gazegoal.training.rollouts.evaluate`` with 1 and 2 workers
(the local pool), (2) through ``gazegoal.training.cluster.evaluate_all`` on a local Ray
instance with 1 and then 2 CPUs (chunks of ``--chunk`` episodes, one env each, so two run at once on
2 CPUs); ratios against the local pool with as many workers. Then the cost of a task: the round
trip of an empty Ray task, and a chunk's start-up (its env and policy, one 1-step episode).
"""

import argparse
import time
from dataclasses import replace

import gymnasium as gym
import ray
from stable_baselines3.common.policies import MultiInputActorCriticPolicy

import gazegoal  # noqa: F401  (registers GazeGoal-<Task>)
from gazegoal.training import TrainConfig, cluster
from gazegoal.training.actor import Actor
from gazegoal.training.rollouts import eval_env_kwargs, evaluate


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--max-steps", type=int, default=200)
    parser.add_argument("--chunk", type=int, default=5)
    args = parser.parse_args()

    probe = gym.make("gazegoal:GazeGoal-OpenCap")
    policy = MultiInputActorCriticPolicy(probe.observation_space, probe.action_space, lambda _: 1e-3, net_arch=[256, 256])
    dims, action_dim = list(probe.unwrapped.gripper_dims), probe.action_space.shape[0]
    probe.close()
    base = TrainConfig(goals="none", eval_episodes=args.episodes, max_steps=args.max_steps, workers=1, ray="local")
    env_kwargs = eval_env_kwargs(base, [], [])
    cluster.EPISODES_PER_TASK = args.chunk

    local = {}
    for workers in (1, 2):
        act = Actor(policy, action_dim, dims, binary_gripper=True)
        t0 = time.perf_counter()
        evaluate("OpenCap", env_kwargs, act, args.episodes, workers)
        local[workers] = args.episodes / (time.perf_counter() - t0) * 60
        print(f"local pool, {workers} worker(s): {local[workers]:.1f} episodes/min", flush=True)

    for cpus in (1, 2):
        ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False)
        act = Actor(policy, action_dim, dims, binary_gripper=True)
        cluster.evaluate_all(replace(base, eval_episodes=1, max_steps=1), act, env_kwargs, "local")  # warm
        t0 = time.perf_counter()
        cluster.evaluate_all(base, act, env_kwargs, "local")
        rate = args.episodes / (time.perf_counter() - t0) * 60
        print(f"Ray, {cpus} CPU(s), chunks of {args.chunk}: {rate:.1f} episodes/min "
              f"(x{rate / local[cpus]:.2f} the local pool with {cpus} worker(s))", flush=True)
        if cpus == 2:
            noop = ray.remote(lambda: None)
            ray.get(noop.remote())
            t0 = time.perf_counter()
            for _ in range(20):
                ray.get(noop.remote())
            task = (time.perf_counter() - t0) / 20
            t0 = time.perf_counter()
            cluster.evaluate_all(replace(base, eval_episodes=1, max_steps=1), act, env_kwargs, "local")
            start = time.perf_counter() - t0
            print(f"per task: an empty task's round trip {task * 1000:.1f} ms; a chunk's start-up (env, policy, "
                  f"one 1-step episode) {start:.2f} s", flush=True)
        ray.shutdown()


if __name__ == "__main__":
    main()
