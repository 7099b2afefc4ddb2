"""Choosing the kept checkpoint by rollouts: a policy is judged by what it does, not by how well it
fits held-out actions (on this project's data the validation NLL does not rank policies; see
docs/study.md).

Every few epochs the policy is rolled out from the validation demos' initial states towards their
own sub-goals (demo goals, whatever source the run is evaluated with: the kept weights do not
depend on it), and the epoch with the most successes, then the most sub-tasks done, is kept. The
validation demos have then chosen the checkpoint, so an evaluation with demo goals runs on a test
set of demos collected apart (:func:`~gazegoal.training.data.ensure_test_dataset`); one with
learned goals starts from fresh placements and is apart already.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .actor import Actor
from .config import TrainConfig
from .rollouts import Rollouts, rollout_kwargs


def selection_env_kwargs(config: TrainConfig, valid: list[str]) -> dict:
    """``gym.make`` keywords of the selection rollouts: the validation demos' placements and their
    own sub-goals, whatever goal source the run is evaluated with (so one policy serves both)."""
    return rollout_kwargs(config, goal=replace(config.goal_spec, source="demo"), dataset=config.dataset, demos=valid)


class RolloutSelection:
    """``select(policy)`` for :func:`~gazegoal.training.policy.fit`: the policy's success rate and
    mean sub-tasks done over ``min(config.select_episodes, len(valid))`` rollouts, one per validation
    demo (a deterministic policy from one placement does the same every time), on the workers of
    an evaluation (:class:`~.rollouts.Rollouts`), which stay up across checks; close it (or use
    ``with``) when training ends."""

    def __init__(self, config: TrainConfig, valid: list[str], action_dim: int, gripper_dims: list[int]):
        self.episodes = min(config.select_episodes, len(valid))
        self.seed, self.action_dim, self.gripper_dims = config.seed, action_dim, gripper_dims
        self.binary_gripper = config.binary_gripper
        workers = min(config.workers, self.episodes)
        self.rollouts = Rollouts(config.task, selection_env_kwargs(config, valid), workers)

    def __call__(self, policy) -> dict:
        act = Actor(policy, self.action_dim, self.gripper_dims, self.binary_gripper)
        # episode i starts from validation demo (10000 + 1000 seed + i) % n: consecutive episodes, distinct demos
        results = self.rollouts(act, self.episodes, self.seed, desc="select")
        return {"select_success": float(np.mean([r["success"] for r in results])),
                "select_progress": float(np.mean([r["progress"] for r in results]))}

    def close(self) -> None:
        self.rollouts.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
