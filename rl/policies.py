"""Stable-Baselines3 feature extractors for Karel's small grids.

SB3's `CnnPolicy` defaults to NatureCNN, which needs images of at least 36×36 pixels with
values 0..255; Karel observations are C×H×W one-hot float tensors of 8×8 to 14×22 cells, so
the default fails. `GridCNN` keeps every cell (3×3 convolutions with padding, no striding) and
works for any grid size; pass `karel_policy_kwargs()` as the policy's `policy_kwargs`:

    from stable_baselines3 import PPO
    from rl.envs import KarelEnv
    from rl.policies import karel_policy_kwargs

    model = PPO("CnnPolicy", KarelEnv("Maze", "lelis"), policy_kwargs=karel_policy_kwargs())
"""

from __future__ import annotations

from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

__all__ = ["GridCNN", "karel_policy_kwargs"]


class GridCNN(BaseFeaturesExtractor):
    """Two padded 3×3 convolutions (32 channels, ReLU) over the C×H×W grid, then a linear
    layer to `features_dim` (ReLU): every cell keeps its own receptive field."""

    def __init__(
        self, observation_space: spaces.Box, features_dim: int = 128, channels: int = 32
    ) -> None:
        super().__init__(observation_space, features_dim)
        depth, height, width = observation_space.shape
        self.net = nn.Sequential(
            nn.Conv2d(depth, channels, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(channels, channels, 3, padding=1),
            nn.ReLU(),
            nn.Flatten(),
            nn.Linear(channels * height * width, features_dim),
            nn.ReLU(),
        )

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return self.net(observations.float())


def karel_policy_kwargs(features_dim: int = 128, **extra: Any) -> dict[str, Any]:
    """`policy_kwargs` for SB3's `CnnPolicy` on a `KarelEnv` grid observation (the values are
    0/1 already, so SB3's division by 255 is turned off)."""
    return {
        "features_extractor_class": GridCNN,
        "features_extractor_kwargs": {"features_dim": features_dim},
        "normalize_images": False,
        **extra,
    }
