"""The loss terms of a VAE training batch (`synth.vae.train`, `synth.vae.parallel`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["Losses"]


@dataclass(frozen=True, slots=True)
class Losses:
    """The loss terms of a batch (tensors while training, floats once averaged)."""

    total: Any
    reconstruction: Any
    kl: Any
    executor: Any
    token_accuracy: Any
    action_accuracy: Any
