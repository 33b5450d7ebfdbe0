"""SAC whose actor and temperature learn only on every N-th gradient step, as HPRL's SAC does.

What the authors' SAC does (HPRL at commit 6690f3f: `pretrain/sac_iko/sac.py` lines 104-155,
`SACAgent.update_actor_and_alpha` and `update`; the loop that calls it,
`pretrain/sac_trainer_new_vae.py` lines 161-190; the values, `pretrain/cfg_option_new_vae.py`
lines 271-293): each call samples one batch and steps the critic on it; when
`step % actor_update_frequency == 0` (10) it then steps the actor on the same batch's
observations and, right after, the temperature with that actor loss's log-probabilities
(`update_actor_and_alpha`: the two always go together); when
`step % critic_target_update_frequency == 0` (20) it moves the target critic towards the
critic by tau (0.005). `step` is the trainer's loop index: one iteration is one step of all
16 envs and, once the seed phase is over, exactly one gradient step; the index counts the
seed-phase iterations too, so the first gradient step is iteration 10^4 / 16 = 625.

`DelayedActorSAC` keeps one counter, SB3's `_n_updates` (gradient steps done so far in the
whole run, so the first gradient step is number 0): on gradient step g the critic always
learns; the actor and the temperature learn, on that step's batch, when g is a multiple of
`actor_update_interval`; the target critic moves when g is a multiple of
`target_update_interval`. On an actor step the sequence is exactly SB3's SAC (so interval 1
with a target interval that SB3 counts the same way is SB3's SAC, bit for bit); on the other
steps no action is sampled for the actor loss and neither the actor nor the temperature nor
their optimisers change. The counter is `_n_updates`, so SB3's `save` and `rl.sb3_state`'s
checkpoints (one of its `COUNTERS`) keep it, and a resumed run keeps its phase.

Where it departs from SB3 or from the authors:

- SB3's SAC tests `target_update_interval` against the gradient step's index inside one
  `train` call, which restarts at 0 on every call; with its default of one gradient step per
  call, every gradient step is then a target step whatever the interval says (DLR-RM/
  stable-baselines3#2158). Here both intervals count over the whole run, as the authors'.
- The authors' count starts at their seed phase's length, ours at the first gradient step:
  with their 16 envs and 10^4 seed steps their first actor step is their 6th gradient step
  (iteration 630) and their first target step their 16th (640), ours the 1st; the spacing
  afterwards is the same.
- The rest of an actor step is SB3's, not the authors': SB3 steps the temperature before the
  critic (the authors after the actor; both use its old value for that step's losses), on
  the loss -log(alpha) * (log_prob + target) where the authors use alpha in place of
  log(alpha), and halves the critic loss.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as F

from karel_lang.errors import KarelValueError

__all__ = ["DelayedActorSAC"]


def _interval(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise KarelValueError(
            f"{name} must be a whole number of gradient steps >= 1, not {value!r}"
        )
    return value


class DelayedActorSAC(SAC):
    """SB3's SAC with the actor and temperature stepped every `actor_update_interval` gradient
    steps and the target critic every `target_update_interval`, both counted over the run."""

    def __init__(self, *args: Any, actor_update_interval: int = 1, **kwargs: Any) -> None:
        self.actor_update_interval = _interval("actor_update_interval", actor_update_interval)
        super().__init__(*args, **kwargs)
        _interval("target_update_interval", self.target_update_interval)

    def _temperature(self) -> torch.Tensor:
        """The entropy coefficient now, out of every graph (SB3's fixed one or exp(log))."""
        if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
            return torch.exp(self.log_ent_coef.detach())
        return self.ent_coef_tensor

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        assert self.replay_buffer is not None  # SB3 builds it in _setup_model
        temperatures: list[float] = []
        temperature_losses: list[float] = []
        actor_losses: list[float] = []
        critic_losses: list[float] = []
        for _ in range(gradient_steps):
            step = self._n_updates  # this gradient step's number in the whole run
            actor_step = step % self.actor_update_interval == 0
            batch = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            discounts = batch.discounts if batch.discounts is not None else self.gamma
            if self.use_sde:
                self.actor.reset_noise()

            # The temperature the critic target and the actor loss use: its value before this
            # step changes it (as in SB3's SAC).
            temperature = self._temperature()
            temperatures.append(temperature.item())
            if actor_step:
                # Sampled before the critic learns, as SB3 does: the critic's step does not
                # change the actor, so the distribution is the one the authors sample after it.
                actions_pi, log_prob = self.actor.action_log_prob(batch.observations)
                log_prob = log_prob.reshape(-1, 1)
                if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                    assert isinstance(self.target_entropy, float)
                    gap = (log_prob + self.target_entropy).detach()
                    temperature_loss = -(self.log_ent_coef * gap).mean()
                    temperature_losses.append(temperature_loss.item())
                    self.ent_coef_optimizer.zero_grad()
                    temperature_loss.backward()
                    self.ent_coef_optimizer.step()

            with torch.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(batch.next_observations)
                next_q = torch.cat(self.critic_target(batch.next_observations, next_actions), dim=1)
                soft_next_q = next_q.min(dim=1, keepdim=True).values
                soft_next_q = soft_next_q - temperature * next_log_prob.reshape(-1, 1)
                target_q = batch.rewards + (1 - batch.dones) * discounts * soft_next_q
            predicted = self.critic(batch.observations, batch.actions)
            critic_loss = 0.5 * torch.stack([F.mse_loss(q, target_q) for q in predicted]).sum()
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            if actor_step:
                q_pi = torch.cat(self.critic(batch.observations, actions_pi), dim=1)
                actor_loss = (temperature * log_prob - q_pi.min(dim=1, keepdim=True).values).mean()
                actor_losses.append(actor_loss.item())
                self.actor.optimizer.zero_grad()
                actor_loss.backward()
                self.actor.optimizer.step()

            if step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                # Batch-norm running statistics are copied, not averaged (SB3 does the same).
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
            self._n_updates += 1

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", np.mean(temperatures))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        if actor_losses:  # a call without an actor step logs no actor loss (not a NaN)
            self.logger.record("train/actor_loss", np.mean(actor_losses))
        if temperature_losses:
            self.logger.record("train/ent_coef_loss", np.mean(temperature_losses))
