"""The cloned policy: SB3's ``MultiInputActorCriticPolicy`` (a 256x256 MLP) over the wrapper's Dict
observation, its inputs standardised with the training demos' statistics, trained by maximum
likelihood of the expert's actions (or of their next ``chunk`` actions, ACT's action chunks),
optionally with a cosine-decayed learning rate and an exponential moving average of the weights
(Diffusion Policy's recipe): the averaged weights are the ones validated, selected and kept.

The sub-goal enters as the wrapper gives it (absolute) or relative to the achieved goal, per
dimension ``desired_goal - achieved_goal`` (``relative=True``): a goal that says "move 3 cm that
way" holds when the scene moves, where one that says "go to x" names the training placements.

The policy can be fine-tuned with SB3's PPO or SAC (or SAC + HER on the wrapper's
``compute_reward``); behaviour cloning trains only its action head, not its value head.
"""

from __future__ import annotations

import copy
import math
import sys
from typing import Callable

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.torch_layers import CombinedExtractor
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from tqdm import tqdm

NET_ARCH = [256, 256]
STD_FLOOR = 0.01


class NormalizedExtractor(CombinedExtractor):
    """``CombinedExtractor`` after ``(x - mean) / std`` per key, with statistics of the training demos
    (saved with the policy, so a loaded policy normalises the same way).

    The std is floored at 1 cm (or 0.01 of a unit): a dimension that barely varies in the demos
    (the bottle's tilt) would otherwise blow up to tens of stds at the first disturbance.
    """

    def __init__(self, observation_space, stats: dict[str, tuple[np.ndarray, np.ndarray]], relative: bool = False):
        super().__init__(observation_space)
        for key, (mean, std) in stats.items():
            self.register_buffer(f"mean_{key}", torch.as_tensor(mean, dtype=torch.float32))
            self.register_buffer(f"std_{key}", torch.as_tensor(np.maximum(std, STD_FLOOR), dtype=torch.float32))
        self.keys, self.relative = list(stats), relative

    def forward(self, observations):
        normalized = goal_input(observations, self.relative)
        for key in self.keys:
            normalized[key] = (normalized[key] - getattr(self, f"mean_{key}")) / getattr(self, f"std_{key}")
        return super().forward(normalized)


def goal_input(observations: dict, relative: bool) -> dict:
    """The observations as the policy sees them: with ``relative``, the sub-goal minus the achieved goal."""
    seen = dict(observations)
    if relative:
        seen["desired_goal"] = observations["desired_goal"] - observations["achieved_goal"]
    return seen


def observation_stats(observations: dict[str, torch.Tensor]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per key, the mean and std over the training steps (uint8 images are left unnormalised)."""
    return {k: (v.mean(0).numpy(), v.std(0).numpy()) for k, v in observations.items() if v.dtype != torch.uint8}


def chunk_space(space: gym.spaces.Box, chunk: int) -> gym.spaces.Box:
    """The policy's action space: ``chunk`` consecutive actions of the env, flattened."""
    return gym.spaces.Box(np.tile(space.low, chunk), np.tile(space.high, chunk), dtype=space.dtype)


def make_policy(observation_space: gym.spaces.Dict, action_space: gym.spaces.Box, chunk: int, lr: float,
                train_inputs: dict[str, torch.Tensor], relative: bool = False) -> MultiInputActorCriticPolicy:
    """A policy standardising its inputs (``relative``: the goal relative to the achieved goal) by
    their statistics over ``train_inputs``."""
    extractor = {"stats": observation_stats(goal_input(train_inputs, relative))}
    if relative:  # absent for the absolute input, so such a policy pickles as policies always have
        extractor["relative"] = True
    return MultiInputActorCriticPolicy(
        observation_space, chunk_space(action_space, chunk), lambda _: lr, net_arch=NET_ARCH,
        features_extractor_class=NormalizedExtractor, features_extractor_kwargs=extractor,
    )


def load_policy(path) -> MultiInputActorCriticPolicy:
    # a policy.zip pickles its extractor's class by module path; those saved before the training
    # code moved here (2026-12-15) name gazegoal.policies
    sys.modules.setdefault("gazegoal.policies", sys.modules[__name__])
    return MultiInputActorCriticPolicy.load(path)


def nll(policy, obs: dict, actions: torch.Tensor) -> torch.Tensor:
    """Mean negative log-likelihood of the demonstrated actions under the policy's action
    distribution (its value head, which BC does not train, is not run)."""
    return -policy.get_distribution(obs).log_prob(actions).mean()


def fit(policy, train: tuple[dict, torch.Tensor], valid: tuple[dict, torch.Tensor], *, epochs: int,
        batch_size: int, lr: float, goal_noise: float, seed: int, writer=None,
        select: Callable[[MultiInputActorCriticPolicy], dict] | None = None,
        select_every: int = 1, lr_schedule: str = "constant", ema: float = 0.0) -> tuple[list[dict], int]:
    """Adam on the NLL of the training demos' actions, its learning rate constant or decayed along
    a cosine to 0 at the last epoch (``lr_schedule``). With ``ema`` > 0, an exponential moving
    average of the weights (decay ``ema`` per minibatch) is what each epoch validates and selects.

    The policy ends with the weights of the epoch kept: without ``select``, the lowest validation
    NLL (robomimic's best-validation checkpoint); with it, ``select(policy)`` is called every
    ``select_every`` epochs and at the last, and the epoch whose rollouts succeed most (then
    complete most sub-tasks) is kept. Ties go to the later epoch. Returns the per-epoch log (the
    kept epoch's entry marked ``"kept": True``) and the epoch kept."""
    (x_train, y_train), (x_valid, y_valid) = train, valid
    optimizer = torch.optim.Adam(policy.parameters(), lr=lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, epochs) if lr_schedule == "cosine" else None
    averaged = AveragedModel(policy, multi_avg_fn=get_ema_multi_avg_fn(ema), use_buffers=True) if ema else None
    judged = averaged.module if averaged else policy  # the weights validated, selected and kept
    goal_std = policy.features_extractor.std_desired_goal  # the std the policy standardises goals by
    generator = torch.Generator().manual_seed(seed)
    log, best, best_score, best_epoch = [], None, None, -1
    for epoch in tqdm(range(epochs), desc="train", unit="epoch"):
        policy.train()
        order = torch.randperm(len(y_train), generator=generator)
        losses = []
        try:
            for start in range(0, len(order), batch_size):
                idx = order[start : start + batch_size]
                batch = {k: v[idx] for k, v in x_train.items()}
                if goal_noise:  # blurs a goal that would otherwise name its training demo
                    noise = torch.randn(batch["desired_goal"].shape, generator=generator)
                    batch["desired_goal"] = batch["desired_goal"] + goal_noise * goal_std * noise
                loss = nll(policy, batch, y_train[idx])
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
                if averaged:
                    averaged.update_parameters(policy)
                losses.append(loss.item())
            if schedule:
                schedule.step()
            judged.eval()
            with torch.no_grad():
                valid_nll = float(nll(judged, x_valid, y_valid))
        except ValueError as exc:  # torch refuses a Gaussian whose parameters became NaN
            raise FloatingPointError(f"training diverged at epoch {epoch} (the policy's outputs are not finite); "
                                     f"try a smaller --lr than {lr}") from exc
        log.append({"epoch": epoch, "train_nll": float(np.mean(losses)), "valid_nll": valid_nll})
        score = None
        if not math.isfinite(valid_nll):
            pass  # a diverged epoch is never kept
        elif select is None:
            score = (-valid_nll,)
        elif (epoch + 1) % select_every == 0 or epoch == epochs - 1:
            log[-1].update(select(judged))
            score = (log[-1]["select_success"], log[-1]["select_progress"])
        if score is not None and (best_score is None or score >= best_score):
            best, best_score, best_epoch = copy.deepcopy(judged.state_dict()), score, epoch
        if writer:
            writer.add_scalars("nll", {k: log[-1][k] for k in ("train_nll", "valid_nll")}, epoch)
            if "select_success" in log[-1]:
                writer.add_scalars("select", {k: log[-1][k] for k in ("select_success", "select_progress")}, epoch)
    if best is None:
        raise FloatingPointError(f"the validation NLL is not finite at any of the {epochs} epochs (last: "
                                 f"{log[-1]['valid_nll']}): training diverged; try a smaller --lr")
    policy.load_state_dict(best)
    log[best_epoch]["kept"] = True
    return log, best_epoch
