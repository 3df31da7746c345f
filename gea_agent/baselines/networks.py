"""Feature extractors for small images, named in the hyperparameter YAML.

SB3's NatureCNN (8x8 stride-4 first layer) was built for 84x84 Atari frames; on a 56x56 BabyAI
frame with 7-pixel tiles it blurs whole tiles together. ``small_cnn`` keeps 3x3 kernels and
halves resolution with pooling, in the spirit of the BabyAI/minigrid baselines.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn


class ConvFeatures(BaseFeaturesExtractor):
    """A conv stack ending in ``Flatten``, then linear(features_dim) + ReLU: the shared tail."""

    def __init__(self, observation_space: gym.spaces.Box, features_dim: int, cnn: nn.Sequential):
        super().__init__(observation_space, features_dim)
        self.cnn = cnn
        with torch.no_grad():
            n_flat = cnn(torch.as_tensor(observation_space.sample()[None]).float()).shape[1]
        self.linear = nn.Sequential(nn.Linear(n_flat, features_dim), nn.ReLU())

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return self.linear(self.cnn(observations))


class SmallCNN(ConvFeatures):
    """conv3x3(32)-pool-conv3x3(64)-pool-conv3x3(64)-pool -> linear(features_dim)."""

    def __init__(self, observation_space: gym.spaces.Box, features_dim: int = 128):
        channels = observation_space.shape[0]  # SB3 hands over channels-first images
        super().__init__(observation_space, features_dim, nn.Sequential(
            nn.Conv2d(channels, 32, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(32, 64, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(64, 64, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
            nn.Flatten(),
        ))


class PatchCNN(ConvFeatures):
    """A ``patch``x``patch`` stride-``patch`` embedding, then two 3x3 convs -> linear(features_dim).

    With ``patch`` = the tile size of a grid world (BabyAI at 56 px: 7), each embedding is one
    cell, as in the BabyAI baselines' symbolic grids but learnt from pixels; cheap on a CPU.
    ``layer_norm`` normalises the patch embeddings: BabyAI frames are mostly black with two or
    three small objects, and without it behaviour cloning on expert frames sat at the majority
    action for ~25 epochs (with it ~12; ``docs/baselines.md``).
    """

    def __init__(self, observation_space: gym.spaces.Box, features_dim: int = 128, patch: int = 7,
                 layer_norm: bool = False):
        channels, height, width = observation_space.shape
        grid = (32, height // patch, width // patch)
        super().__init__(observation_space, features_dim, nn.Sequential(
            nn.Conv2d(channels, 32, patch, stride=patch),
            nn.LayerNorm(grid) if layer_norm else nn.Identity(), nn.ReLU(),
            nn.Conv2d(32, 64, 3, padding=1), nn.ReLU(),
            nn.Conv2d(64, 64, 3, padding=1, stride=2), nn.ReLU(),
            nn.Flatten(),
        ))


FEATURE_EXTRACTORS: dict[str, type[BaseFeaturesExtractor]] = {"small_cnn": SmallCNN, "patch_cnn": PatchCNN}


def resolve_policy_kwargs(policy_kwargs: dict[str, Any] | None) -> dict[str, Any]:
    """YAML ``{features_extractor: patch_cnn, features_extractor_kwargs: {patch: 7}}`` -> SB3's
    ``policy_kwargs`` (the name becomes the class; other keys pass through)."""
    kwargs = dict(policy_kwargs or {})
    name = kwargs.pop("features_extractor", None)
    extractor_kwargs = kwargs.pop("features_extractor_kwargs", {})
    if name is None:
        return kwargs
    if name not in FEATURE_EXTRACTORS:
        raise ValueError(f"unknown features_extractor {name!r}; known: {sorted(FEATURE_EXTRACTORS)}")
    kwargs["features_extractor_class"] = FEATURE_EXTRACTORS[name]
    kwargs["features_extractor_kwargs"] = dict(extractor_kwargs)
    return kwargs
