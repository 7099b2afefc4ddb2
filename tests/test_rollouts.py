"""Evaluation on independent workers (gazegoal.training.rollouts): the same episodes whatever their
number, ordered by episode, a range alone the same as within the whole."""

import os
import time

import gymnasium as gym
import pytest
import torch


class AfterAWorker:
    """A policy that acts in the process that made it only once a worker process has acted, so that
    the workers run some of the episodes however slowly they start (this process would otherwise
    run every short episode before they are up); it counts its own calls here."""

    def __init__(self, policy, flag):
        self.policy, self.flag, self.home, self.calls = policy, flag, os.getpid(), 0
        self.action_space = policy.action_space

    def predict(self, obs, deterministic):
        if os.getpid() != self.home:
            self.flag.touch()
        else:
            self.calls += 1
            deadline = time.monotonic() + 120
            while not self.flag.exists():
                assert time.monotonic() < deadline, "no worker acted within 120 s"
                time.sleep(0.05)
        return self.policy.predict(obs, deterministic)


@pytest.fixture(scope="module")
def setup(dataset):
    """Demo goals from the session's two demos (placements that alternate), a random-weight policy
    of 3-step action chunks (temporal ensembling carries state from step to step)."""
    from gazegoal import env_id
    from gazegoal.training.policy import make_policy

    path, _ = dataset
    env_kwargs = dict(goals="fixed", horizon=5, goal_source="demo", dataset=str(path), max_episode_steps=12)
    probe = gym.make(env_id("OpenCap"), **env_kwargs)
    torch.manual_seed(0)
    inputs = {k: torch.randn(64, space.shape[0]) for k, space in probe.observation_space.spaces.items()}
    policy = make_policy(probe.observation_space, probe.action_space, 3, 1e-3, inputs)
    action_dim, gripper_dims = probe.action_space.shape[0], list(probe.unwrapped.gripper_dims)
    probe.close()
    return env_kwargs, policy, action_dim, gripper_dims


def test_the_same_episodes_for_1_2_and_3_workers(setup, tmp_path):
    from gazegoal.training.actor import Actor
    from gazegoal.training.rollouts import episode_seed, evaluate

    env_kwargs, policy, action_dim, gripper_dims = setup
    episodes, seed = 5, 2
    alone = evaluate("OpenCap", env_kwargs, Actor(policy, action_dim, gripper_dims), episodes, 1, seed)
    assert [(r["episode"], r["seed"]) for r in alone] == [(i, episode_seed(seed, i)) for i in range(episodes)]
    assert {"success", "progress", "subgoals", "length"} <= set(alone[0])
    for workers in (2, 3):
        slow = AfterAWorker(policy, tmp_path / f"acted-{workers}")
        shared = evaluate("OpenCap", env_kwargs, Actor(slow, action_dim, gripper_dims), episodes, workers, seed)
        assert shared == alone, f"{workers} workers: the episodes of one"
        assert slow.calls < episodes * env_kwargs["max_episode_steps"], f"{workers} workers: the workers ran some"
    tail = evaluate("OpenCap", env_kwargs, Actor(policy, action_dim, gripper_dims), 2, 1, seed, start=3)
    assert tail == alone[3:], "a range alone (a chunk on Ray) gives the episodes of the whole"


class FailsInAWorker(AfterAWorker):
    def predict(self, obs, deterministic):
        if os.getpid() != self.home:
            self.flag.touch()
            raise RuntimeError("a policy that fails in a worker")
        return super().predict(obs, deterministic)


def test_a_worker_that_fails_is_named(setup, tmp_path):
    """A worker's error comes back with its traceback; the pool is stopped, not waited for."""
    from gazegoal.training.actor import Actor
    from gazegoal.training.rollouts import evaluate

    env_kwargs, policy, action_dim, gripper_dims = setup
    act = Actor(FailsInAWorker(policy, tmp_path / "acted"), action_dim, gripper_dims)
    with pytest.raises(RuntimeError, match="an evaluation worker failed:(.|\n)*a policy that fails in a worker"):
        evaluate("OpenCap", env_kwargs, act, 50, 2)


def test_rollout_selection_scores_on_2_workers_as_on_1(setup, tmp_path):
    """The selection's workers stay up from one check to the next, and give the checks of one."""
    from gazegoal.training import TrainConfig
    from gazegoal.training.data import demo_names
    from gazegoal.training.selection import RolloutSelection

    env_kwargs, policy, action_dim, gripper_dims = setup
    valid = demo_names(env_kwargs["dataset"])
    config = dict(goals="fixed", horizon=5, goal_source="demo", dataset=env_kwargs["dataset"], select_episodes=2,
                  max_steps=env_kwargs["max_episode_steps"])
    with RolloutSelection(TrainConfig(**config, workers=1), valid, action_dim, gripper_dims) as select:
        one = [select(policy) for _ in range(2)]
    with RolloutSelection(TrainConfig(**config, workers=2), valid, action_dim, gripper_dims) as select:
        (worker,) = select.rollouts.processes
        two = [select(AfterAWorker(policy, tmp_path / f"acted-{check}")) for check in range(2)]
        assert worker.is_alive(), "the same worker for every check"
    assert two == one and set(one[0]) == {"select_success", "select_progress"}
