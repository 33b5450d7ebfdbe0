"""The meta environment's settings (SPEC §7; issue 12), one typed config."""

from __future__ import annotations

from dataclasses import dataclass

from karel_lang.config import option
from karel_lang.errors import KarelValueError

__all__ = ["INVALID_REWARD", "OBSERVATIONS", "REWARDS", "MetaEnvConfig"]

OBSERVATIONS = ("open-loop", "state")
REWARDS = ("dense", "episodic")
INVALID_REWARD = -0.001
"""The reward of a sub-program that does not parse or has 4 tokens or fewer (HPRL's code)."""


@dataclass(frozen=True)
class MetaEnvConfig:
    """How the meta environment turns latent actions into sub-programs and rewards."""

    horizon: int = option(5, "sub-programs per episode (HPRL: 5)")
    reward: str = option(
        "dense",
        "dense: each macro step earns its sub-program's rewards; episodic: 0 until the episode "
        "ends, then its return (the paper's ablation)",
    )
    observation: str = option(
        "open-loop",
        "open-loop: an image of the macro-step index (HPRL's code); state: the current world "
        "(the paper's text)",
    )
    squash: bool = option(
        True, "decode tanh(action) (PPO's Gaussian sample); off: the action is a latent already"
    )
    max_actions: int = option(
        -1,
        "actions per sub-program: -1 the task's semantics (HPRL's code has no action cap), "
        "0 no cap, n > 0 stop after n (the paper's text: 100)",
    )
    sample_decoding: bool = option(
        False, "sample each token from the decoder instead of greedy (HPRL's code is greedy)"
    )

    def __post_init__(self) -> None:
        if self.horizon < 1:
            raise KarelValueError(f"horizon must be at least 1, got {self.horizon}")
        if self.reward not in REWARDS:
            raise KarelValueError(f"reward must be one of {', '.join(REWARDS)}: {self.reward!r}")
        if self.observation not in OBSERVATIONS:
            raise KarelValueError(
                f"observation must be one of {', '.join(OBSERVATIONS)}: {self.observation!r}"
            )
        if self.max_actions < -1:
            raise KarelValueError(f"max_actions must be -1, 0 or positive: {self.max_actions}")
