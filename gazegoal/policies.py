"""An SB3 features extractor that standardises each observation key with statistics of the
training demos, so that a policy cloned from a few demos is not dominated by the largest units.
It is saved with the policy (``policy.save``), so a loaded policy normalises the same way."""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3.common.torch_layers import CombinedExtractor


STD_FLOOR = 0.01


class NormalizedExtractor(CombinedExtractor):
    """``CombinedExtractor`` after ``(x - mean) / std`` per key.

    The std is floored at 1 cm (or 0.01 of a unit): a dimension that barely varies in the demos
    (the bottle's tilt) would otherwise blow up to tens of stds at the first disturbance.
    """

    def __init__(self, observation_space, stats: dict[str, tuple[np.ndarray, np.ndarray]]):
        super().__init__(observation_space)
        for key, (mean, std) in stats.items():
            self.register_buffer(f"mean_{key}", torch.as_tensor(mean, dtype=torch.float32))
            self.register_buffer(f"std_{key}", torch.as_tensor(np.maximum(std, STD_FLOOR), dtype=torch.float32))
        self.keys = list(stats)

    def forward(self, observations):
        normalized = dict(observations)
        for key in self.keys:
            normalized[key] = (observations[key] - getattr(self, f"mean_{key}")) / getattr(self, f"std_{key}")
        return super().forward(normalized)


def observation_stats(observations: dict[str, torch.Tensor]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    return {k: (v.mean(0).numpy(), v.std(0).numpy()) for k, v in observations.items()}
