"""PPO with the loss of HPRL's own PPO code (`pretrain/ppo_iko/algo/ppo_option.py`, after
pytorch-a2c-ppo-acktr), for the `hprl-code` and `hprl-paper` presets.

It differs from SB3's PPO update in two terms; the rest (clipped surrogate, entropy bonus,
gradient-norm clip, Adam step per minibatch) is the same:

- Value loss: `0.5 * mean(max((R - v)^2, (R - v_clip)^2))`, with
  `v_clip = v_old + clip(v - v_old, -c, c)`. SB3's `clip_range_vf` takes `mean((R - v_clip)^2)`
  alone: once the critic has moved more than c from its rollout-time values it gets no gradient
  at all, where the max keeps the unclipped error's gradient whenever that error is the larger.
  Note the 0.5: at the same `vf_coef` the authors' value term weighs half of SB3's.
- Advantages are normalised once over the whole rollout (std with Bessel's correction, +1e-5),
  not per minibatch as SB3 does.

`AuthorsPPO` (plain PPO) and `AuthorsRecurrentPPO` (sb3-contrib's LSTM PPO; its padded
sequence steps are masked out of every mean) share the update; they differ only in how a
minibatch is evaluated.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from sb3_contrib import RecurrentPPO
from stable_baselines3 import PPO
from stable_baselines3.common.utils import explained_variance

__all__ = ["AuthorsPPO", "AuthorsRecurrentPPO", "authors_value_loss"]


def authors_value_loss(
    values: torch.Tensor, old_values: torch.Tensor, returns: torch.Tensor, clip: float
) -> torch.Tensor:
    """Per-sample `0.5 * max((R - v)^2, (R - v_clip)^2)` (mean it over the valid samples)."""
    clipped = old_values + torch.clamp(values - old_values, -clip, clip)
    return 0.5 * torch.max((returns - values) ** 2, (returns - clipped) ** 2)


def _masked_mean(mask: torch.Tensor | None) -> Callable[[torch.Tensor], torch.Tensor]:
    """The mean over a minibatch's valid rows (all of them when `mask` is None)."""
    if mask is None:
        return torch.mean
    return lambda x: x[mask].mean()


class _AuthorsUpdate:
    """The PPO update with the authors' value loss and rollout-wide advantage normalisation.

    Mixed into an SB3 on-policy algorithm; `_evaluate` is the one algorithm-specific part."""

    # Provided by the SB3 algorithm this is mixed into.
    policy: Any
    rollout_buffer: Any
    clip_range: Any
    clip_range_vf: Any
    n_epochs: int
    batch_size: Any
    ent_coef: float
    vf_coef: float
    max_grad_norm: float
    target_kl: float | None
    normalize_advantage: bool
    action_space: spaces.Space
    logger: Any
    _n_updates: int
    _current_progress_remaining: float

    def _evaluate(self, batch: Any, actions: torch.Tensor) -> tuple[Any, ...]:
        """(values, log_prob, entropy, mask) of a minibatch; mask None when every row counts."""
        raise NotImplementedError

    def train(self) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)  # type: ignore[attr-defined]
        progress = self._current_progress_remaining
        clip = self.clip_range(progress)
        # The authors clip the value with the policy's clip parameter; a preset says which.
        value_clip = clip if self.clip_range_vf is None else self.clip_range_vf(progress)
        if self.normalize_advantage:
            advantages = self.rollout_buffer.advantages
            self.rollout_buffer.advantages = (advantages - advantages.mean()) / (
                advantages.std(ddof=1) + 1e-5
            )

        logs: dict[str, list[float]] = {
            "entropy_loss": [], "policy_gradient_loss": [], "value_loss": [], "clip_fraction": [],
        }  # fmt: skip
        approx_kls: list[float] = []
        loss = torch.zeros(())
        stop = False
        for _ in range(self.n_epochs):
            approx_kls = []
            for batch in self.rollout_buffer.get(self.batch_size):
                actions = batch.actions
                if isinstance(self.action_space, spaces.Discrete):
                    actions = actions.long().flatten()
                values, log_prob, entropy, mask = self._evaluate(batch, actions)
                mean = _masked_mean(mask)

                log_ratio = log_prob - batch.old_log_prob
                ratio = torch.exp(log_ratio)
                surrogate = torch.min(
                    batch.advantages * ratio,
                    batch.advantages * torch.clamp(ratio, 1 - clip, 1 + clip),
                )
                policy_loss = -mean(surrogate)
                value_loss = mean(
                    authors_value_loss(
                        values.flatten(), batch.old_values, batch.returns, value_clip
                    )
                )
                entropy_loss = -mean(-log_prob if entropy is None else entropy)
                loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss

                logs["policy_gradient_loss"].append(policy_loss.item())
                logs["value_loss"].append(value_loss.item())
                logs["entropy_loss"].append(entropy_loss.item())
                with torch.no_grad():
                    logs["clip_fraction"].append(mean((torch.abs(ratio - 1) > clip).float()).item())
                    approx_kls.append(mean(torch.exp(log_ratio) - 1 - log_ratio).item())
                if self.target_kl is not None and approx_kls[-1] > 1.5 * self.target_kl:
                    stop = True
                    break

                self.policy.optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()
            self._n_updates += 1
            if stop:
                break

        for name, values_logged in logs.items():
            self.logger.record(f"train/{name}", float(np.mean(values_logged)))
        self.logger.record("train/approx_kl", float(np.mean(approx_kls)))
        self.logger.record("train/loss", loss.item())
        self.logger.record(
            "train/explained_variance",
            explained_variance(
                self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten()
            ),
        )
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", torch.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip)
        self.logger.record("train/clip_range_vf", value_clip)


class AuthorsPPO(_AuthorsUpdate, PPO):
    """SB3's PPO with the authors' loss (module docstring)."""

    def _evaluate(self, batch: Any, actions: torch.Tensor) -> tuple[Any, ...]:
        values, log_prob, entropy = self.policy.evaluate_actions(batch.observations, actions)
        return values, log_prob, entropy, None


class AuthorsRecurrentPPO(_AuthorsUpdate, RecurrentPPO):
    """sb3-contrib's RecurrentPPO with the authors' loss (module docstring)."""

    def _evaluate(self, batch: Any, actions: torch.Tensor) -> tuple[Any, ...]:
        values, log_prob, entropy = self.policy.evaluate_actions(
            batch.observations, actions, batch.lstm_states, batch.episode_starts
        )
        return values, log_prob, entropy, batch.mask > 1e-8
