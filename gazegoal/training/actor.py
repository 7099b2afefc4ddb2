"""From a cloned policy's predictions to the actions a rollout executes."""

from __future__ import annotations

import numpy as np
import torch


class Actor:
    """Batched observations -> actions of a cloned policy: its mean action, or for a policy of
    action chunks the average of the predictions made for this step by the last K calls (ACT's
    temporal ensembling, an older prediction weighted exp(0.01 * its age) as in ACT); gripper
    commands thresholded at 0 if asked. ``reset()`` forgets every prediction: an episode starts
    afresh, whatever ran before it.

        >>> import gymnasium as gym
        >>> class Constant:  # any object with SB3's predict: here one 2-step chunk of a 1-d action
        ...     action_space = gym.spaces.Box(-1, 1, (2,), np.float32)
        ...     def predict(self, obs, deterministic):
        ...         return np.tile(np.float32([0.5, -0.5]), (len(obs), 1)), None
        >>> act = Actor(Constant(), action_dim=1, binary_gripper=False)
        >>> act(np.zeros((1, 3))).tolist()  # the first call: its own prediction only
        [[0.5]]
        >>> float(act(np.zeros((1, 3)))[0, 0])  # then the new 0.5 and the older -0.5, weighted by age
        -0.0024999...
    """

    DECAY = 0.01

    def __init__(self, policy, action_dim: int, gripper_dims: list[int] = (), binary_gripper: bool = True):
        if policy.action_space.shape[0] % action_dim:
            raise ValueError(f"Actor: expected a policy whose action size is a multiple of action_dim={action_dim}, "
                             f"got {policy.action_space.shape[0]}")
        self.policy, self.dim = policy, action_dim
        self.chunk = policy.action_space.shape[0] // action_dim
        self.gripper_dims, self.binary_gripper = list(gripper_dims), binary_gripper
        self.past = None  # (envs, age, step of the chunk, action): the chunk predicted `age` calls ago
        self.known = None  # (envs, age): that chunk was predicted in the env's current episode

    def reset(self) -> None:
        self.past = self.known = None

    def __call__(self, obs) -> np.ndarray:
        with torch.no_grad():
            prediction, _ = self.policy.predict(obs, deterministic=True)
        chunks = prediction.reshape(len(prediction), self.chunk, self.dim)
        if self.past is None or len(self.past) != len(chunks):
            self.past = np.zeros((len(chunks), self.chunk, self.chunk, self.dim), dtype=chunks.dtype)
            self.known = np.zeros((len(chunks), self.chunk), dtype=bool)
        self.past, self.known = np.roll(self.past, 1, axis=1), np.roll(self.known, 1, axis=1)
        self.past[:, 0], self.known[:, 0] = chunks, True
        ages = np.arange(self.chunk)
        weights = self.known * np.exp(self.DECAY * ages)
        now = self.past[:, ages, ages]  # each remembered chunk's action for this step
        action = ((weights[..., None] * now).sum(1) / weights.sum(1, keepdims=True)).astype(chunks.dtype)
        if self.binary_gripper:
            action[..., self.gripper_dims] = np.where(action[..., self.gripper_dims] > 0, 1.0, -1.0)
        return action
