"""The meta-policy's network, hyper-parameter presets, and the SB3 agents built from them.

Network (HPRL's `prl_gym` policy): Conv(C->32, kernel 4, stride 1)+ReLU, Conv(32->32, kernel 2)
+ReLU, Linear(->64)+ReLU as SB3 features shared by actor and critic, a linear action mean and
critic on top, and a state-independent learned log-std initialised to 0 (SB3's default). HPRL's
GRU(64) has no SB3 counterpart: the `open-loop` observation already holds the step, so plain
PPO is used there, and sb3-contrib's RecurrentPPO (LSTM 64) for the `state` observation.

Presets, each with its source:

- `hprl-code`: the authors' run scripts (SPEC §7): Adam lr 1e-5, eps 1e-5; 16 envs x 800
  steps; 3 epochs of 16 minibatches of 800 (SB3 draws its minibatches at random, not one env's
  800 steps each); clip 0.2 with the authors' clipped value loss and rollout-wide advantage
  normalisation (see below); value coef 0.5; grad norm 0.5; gamma
  0.99; GAE lambda 0.95; normalised advantages; entropy 0.05 (0.1 on OneStroke). SAC (the code's
  defaults in `pretrain/cfg_option_new_vae.py`; no script exists): initial temperature 0.1,
  actor (with the temperature) every 10 gradient steps, critic target every 20, 10^4 seed
  steps, lr 1e-4, batch 512.
- `hprl-paper`: the appendix tables: PPO lr 5e-5 and entropy 0.1, the rest as above; SAC
  temperature 0.0002, actor every 200 gradient steps and target every 200 (the table's "Actor
  Update Frequency" and "Critic Target Update Frequency"), 2x10^4 seed steps, lr 1e-5, batch
  1024.
- `default`: this project's choice for a 2-core budget of at most 2.5M macro steps:
  `default-v1` (below) with an unclipped value loss (`clip_range_vf` None). Why: in three of
  the four 2.5M grid cells of `default-v1` that stopped improving, the critic was broken: it
  predicted returns of 18 (FourCorners) to 10^11 (TopOff, Maze) where true returns lie in
  [-1, 1] (`benchmarks/hprl_policy_stats.py`). SB3's `clip_range_vf` clips the new value
  prediction to within 0.2 of the old one and takes the squared error of the clipped
  prediction only, so a critic that has drifted gets no gradient back; the actor's updates
  move the CNN that actor and critic share, so the values (and the features, on TopOff and
  Maze to 10^8) drift further; the advantages are then noise, and the policy's mean runs off
  to where tanh is saturated, where every sample decodes to the same program. The authors' code (and
  pytorch-a2c-ppo-acktr, which it follows) takes the larger of the clipped and unclipped
  errors, which keeps that gradient; the unclipped loss keeps it too. On the stuck cells'
  seeds (`benchmarks/hprl_presets.py`; README): StairClimber seed 0 solves at 4,608 macro
  steps (`default-v1`: 12,288), Maze seed 0 at 5,632 (best 0.3 in 2.5M), FourCorners seed 1
  at 122,880 (0.75), TopOff seed 0 reaches 0.64 in 204,800 (0.51), Harvester seed 0 0.81
  (0.03), CleanHouse seed 0 0.61 (0.28). A bounded mean (`mean_bound`) was tried first and
  is kept as an option; with the unclipped loss it did not help (FourCorners seed 1 stayed at
  0.75 with it).
- `default-v1`: the first project default, tuned on StairClimber: lr 3e-3, 16 envs x
  32 steps, 10 epochs of 4 minibatches (128), clip 0.4, no entropy bonus, log-std initialised
  to -0.8, the rest as `hprl-code`. Why: the action is 64-d, so a sample's log-probability
  ratio moves about 8 (= sqrt 64) times faster than one coordinate of the mean, and PPO's clip
  0.2 then allows about 0.03 sigma of movement per update; a wider clip and 10 epochs let the
  mean move to a solving latent in a few thousand macro steps. Clip 0.8 moved it faster but
  left 3 of 7 StairClimber seeds on programs that solve only some configurations; clip 0.4
  solves all 7 within 20,480 macro steps and is no worse on Maze
  (`benchmarks/hprl_presets.py`). A log-std of -0.8 (sigma 0.45,
  pre-tanh) matches the spread of the VAE's program embeddings (their mu has a standard
  deviation of about 0.45 per dimension, tanh(mu) 0.38), where sigma 1 draws latents mostly
  from outside them. An entropy bonus only keeps sigma high. SAC, not tuned at all:
  `hprl-code` with 10^3 seed steps (a tenth of the authors', for short runs); its actor every
  10 and target every 20 gradient steps are the authors' values, kept until a measurement
  says otherwise.
- `default-entropy` (PPO only): `default-v1` with an entropy bonus of 0.05 (the authors'
  coefficient). At 204,800 macro steps on five paired seeds it left fewer policies stuck on
  one composed program than `default-v1` (mean best evaluation return 0.82 against 0.47;
  README, `benchmarks/results/hprl_presets_*_entropy.json`), but it broke StairClimber seed 0,
  which `default-v1` solves. With the `state` observation its log-std grew without bound
  (about 39 by 544k macro steps on TopOff, where an update overflowed; README, "Closed loop").
- `default-bounded-std` (PPO only): `default` with its learned log-std kept within [-1.6,
  -0.8] (sigma 0.20 to 0.45 before tanh; `log_std_bounds`). Why: in `state` mode `default`'s
  log-std fell to about -2.6 on TopOff's seeds 1 and 2, which then stopped improving, and an
  entropy bonus instead grew it without bound. The floor keeps the spread at which samples
  around a TopOff solution still score 0.37 on average (`benchmarks/hprl_basin.py`); the
  ceiling is `default`'s initial spread, matched to the VAE's program embeddings.

A preset's values never change under its name once a grid cell has used it: an experiment
cell's id hashes the preset's name, not its values (the cells of the first default were
renamed to `default-v1` when `default` changed).

The clipped value loss: SB3 computes `(returns - clip(v, v_old - c, v_old + c))^2`, the
authors' code `0.5 * max((returns - v)^2, (returns - clip(...))^2)`, and normalises the
advantages over the whole rollout where SB3 does it per minibatch. The `hprl-code` and
`hprl-paper` presets take the authors' form (`loss="authors"`: `rl.hprl.authors_ppo`); the
project's presets keep SB3's.

SAC is `rl.hprl.delayed_sac.DelayedActorSAC`: SB3's SAC with the authors' delayed actor (and
temperature) update, and with its target interval counted over the whole run (SB3's own
counts inside each `train` call, so with one gradient step per call its target moved at every
step whatever the preset said). One gradient step per step of the 16 envs, as in the authors'
loop. SB3 has one learning rate for actor, critic and temperature, where the authors' code and
table give each its own (the table: actor and temperature 1e-4, critic 1e-5).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticCnnPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from karel_lang.errors import KarelValueError

__all__ = ["PPO_PRESETS", "SAC_PRESETS", "HprlCnn", "PPOSettings", "SACSettings", "make_ppo"]


class HprlCnn(BaseFeaturesExtractor):
    """Conv(C->32, k4, s1)+ReLU, Conv(32->32, k2)+ReLU, Linear(->64)+ReLU over a C×H×W grid."""

    def __init__(self, observation_space: spaces.Box, features_dim: int = 64) -> None:
        super().__init__(observation_space, features_dim)
        channels, height, width = observation_space.shape
        self.net = nn.Sequential(
            nn.Conv2d(channels, 32, 4, stride=1),
            nn.ReLU(),
            nn.Conv2d(32, 32, 2),
            nn.ReLU(),
            nn.Flatten(),
            nn.Linear(32 * (height - 4) * (width - 4), features_dim),
            nn.ReLU(),
        )

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        # The network runs once per distinct observation. The open-loop observation takes only
        # `horizon` values, so a PPO minibatch of 128 holds about 5 distinct rows: the
        # convolutions (most of a training step's time) then shrink 25-fold, and the gather's
        # backward adds up the duplicates' gradients, so values and gradients are the same sums.
        observations = observations.float()
        unique, inverse = torch.unique(observations.flatten(1), dim=0, return_inverse=True)
        if unique.shape[0] == observations.shape[0]:
            return self.net(observations)
        return self.net(unique.view(-1, *observations.shape[1:]))[inverse]


class BoundedMean(nn.Module):
    """The Gaussian's mean as `bound * tanh(linear(features))`.

    PPO decodes tanh(z) of its sample z. In the stuck cells of `default-v1`'s 2.5M grid the
    mean had run to 10^7-10^9 in every dimension (TopOff, Maze seed 0): tanh was saturated and
    every sample decoded to the same program. A bounded mean keeps samples where the decoder's
    input still varies with them. (The drift's cause was the critic; see the module docstring:
    `default` fixes that instead and leaves the mean unbounded.)"""

    def __init__(self, linear: nn.Module, bound: float) -> None:
        super().__init__()
        self.linear = linear
        self.bound = bound

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        return self.bound * torch.tanh(self.linear(latent))


class _BoundedMeanHead:
    """Mixin for an SB3 actor-critic policy: `BoundedMean` as its action head."""

    action_net: nn.Module

    def __init__(self, *args: Any, mean_bound: float, **kwargs: Any) -> None:
        self.mean_bound = mean_bound
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)  # type: ignore[misc]  # the optimiser holds the head's parameters
        self.action_net = BoundedMean(self.action_net, self.mean_bound)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "mean_bound": self.mean_bound}  # type: ignore[misc]


class BoundedMeanCnnPolicy(_BoundedMeanHead, ActorCriticCnnPolicy):
    """SB3's CNN actor-critic with a bounded action mean."""


def _bounded_recurrent_policy() -> type:
    """sb3-contrib's CNN-LSTM actor-critic with a bounded action mean (imported on use)."""
    from sb3_contrib.common.recurrent.policies import RecurrentActorCriticCnnPolicy

    return type("BoundedMeanCnnLstmPolicy", (_BoundedMeanHead, RecurrentActorCriticCnnPolicy), {})


@dataclass(frozen=True)
class PPOSettings:
    """One PPO preset (see the module docstring for the sources)."""

    learning_rate: float
    adam_eps: float = 1e-5
    n_envs: int = 16
    n_steps: int = 800
    n_epochs: int = 3
    batch_size: int = 800
    clip_range: float = 0.2
    clip_range_vf: float | None = 0.2
    """SB3's value clip (None: unclipped); with `loss="authors"` the clip of the authors' max
    form (None there: the policy's `clip_range`, as in their code)."""
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    gamma: float = 0.99
    gae_lambda: float = 0.95
    ent_coef: float = 0.05
    ent_coef_one_stroke: float = 0.1
    log_std_init: float = 0.0
    """The Gaussian's initial log-std (HPRL: 0)."""
    learn_log_std: bool = True
    """False: the log-std stays at `log_std_init` (the policy keeps exploring at that spread;
    the deterministic policy, which is what is scored, is the mean either way)."""
    loss: Literal["sb3", "authors"] = "sb3"
    """The PPO update: SB3's, or the authors' (value loss 0.5 * max of the unclipped and clipped
    errors, advantages normalised over the rollout; `rl.hprl.authors_ppo`)."""
    mean_bound: float | None = None
    """None: the Gaussian's mean is the linear head's output (HPRL, SB3). A number b: the mean
    is b * tanh(head output), so it cannot drift to where tanh(sample) is saturated."""
    log_std_final: float | None = None
    """None: the log-std starts at `log_std_init` and is learned or fixed (`learn_log_std`). A
    number: the log-std is not learned; it falls linearly from `log_std_init` to this value
    over the first `log_std_decay_steps` macro steps and then stays there (`scheduled_log_std`).
    Why try it: a wide Gaussian explores, but PPO maximises the return of its samples, and
    around a program whose latent basin is narrower than sigma that return is low, so a broad
    basin of mediocre programs wins over a sharp solving one. On TopOff's pilots (204,800
    macro steps, seeds 0 and 1) it did no better than `default` (README, "TopOff: how narrow a
    solution is"); no preset uses it."""
    log_std_decay_steps: int = 1_000_000
    """Macro steps over which a scheduled log-std reaches `log_std_final`."""
    log_std_bounds: tuple[float, float] | None = None
    """None: a learned log-std may go anywhere. (low, high): after every optimiser step each
    dimension of the learned log-std is clamped into [low, high] (projected gradient descent),
    so it can neither collapse (the `state` runs of `default` fell to about -2.6, sigma 0.07,
    and stopped exploring) nor grow until tanh saturates (`default-entropy` in `state` mode
    overflowed at about 43)."""

    def for_task(self, task: str) -> PPOSettings:
        """OneStroke takes its own entropy coefficient."""
        if task == "OneStroke":
            return replace(self, ent_coef=self.ent_coef_one_stroke)
        return self


@dataclass(frozen=True)
class SACSettings:
    """One SAC preset (see the module docstring for the sources)."""

    learning_rate: float
    n_envs: int = 16
    initial_temperature: float = 0.1
    actor_update_interval: int = 10
    """The actor and the temperature learn on every n-th gradient step (HPRL's code: 10)."""
    target_update_interval: int = 20
    """The target critic moves by tau on every n-th gradient step (HPRL's code: 20)."""
    learning_starts: int = 10_000
    batch_size: int = 512
    buffer_size: int = 100_000
    gamma: float = 0.99
    tau: float = 0.005
    gradient_steps: int = 1
    """Gradient steps per step of all envs (the authors' loop: 1, so one per 16 macro steps)."""


PPO_PRESETS: dict[str, PPOSettings] = {
    "hprl-code": PPOSettings(learning_rate=1e-5, loss="authors"),
    "hprl-paper": PPOSettings(
        learning_rate=5e-5, ent_coef=0.1, ent_coef_one_stroke=0.1, loss="authors"
    ),
    "default-v1": PPOSettings(
        learning_rate=3e-3,
        n_steps=32,
        n_epochs=10,
        batch_size=128,
        clip_range=0.4,
        ent_coef=0.0,
        ent_coef_one_stroke=0.0,
        log_std_init=-0.8,
    ),
}
PPO_PRESETS["default"] = replace(PPO_PRESETS["default-v1"], clip_range_vf=None)
PPO_PRESETS["default-entropy"] = replace(
    PPO_PRESETS["default-v1"], ent_coef=0.05, ent_coef_one_stroke=0.05
)
PPO_PRESETS["default-bounded-std"] = replace(PPO_PRESETS["default"], log_std_bounds=(-1.6, -0.8))
SAC_PRESETS: dict[str, SACSettings] = {
    "hprl-code": SACSettings(learning_rate=1e-4),
    "hprl-paper": SACSettings(
        learning_rate=1e-5,
        initial_temperature=0.0002,
        actor_update_interval=200,
        target_update_interval=200,
        learning_starts=20_000,
        batch_size=1024,
    ),
    "default": SACSettings(learning_rate=1e-4, learning_starts=1_000),
}


def preset(table: dict[str, Any], name: str) -> Any:
    try:
        return table[name]
    except KeyError:
        raise KarelValueError(
            f"unknown preset {name!r}; choose one of {', '.join(table)}"
        ) from None


def _policy_kwargs(adam_eps: float | None = None) -> dict[str, Any]:
    kwargs: dict[str, Any] = {
        "features_extractor_class": HprlCnn,
        "features_extractor_kwargs": {"features_dim": 64},
        "normalize_images": False,
    }
    # Fused Adam: the same update as the per-tensor loop, in one kernel (3.3 ms -> 0.4 ms per
    # step on this network's 380k parameters, one thread).
    kwargs["optimizer_kwargs"] = {"fused": True}
    if adam_eps is not None:
        kwargs["optimizer_kwargs"]["eps"] = adam_eps
    return kwargs


def make_ppo(env: Any, settings: PPOSettings, *, recurrent: bool, seed: int, **kwargs: Any):
    """PPO (or RecurrentPPO with an LSTM of 64) over `env` with the HPRL network."""
    policy_kwargs = {
        **_policy_kwargs(settings.adam_eps), "net_arch": {"pi": [], "vf": []},
        "log_std_init": settings.log_std_init,
    }  # fmt: skip
    bounded = settings.mean_bound is not None
    if bounded:
        policy_kwargs["mean_bound"] = settings.mean_bound
    common: dict[str, Any] = dict(
        learning_rate=settings.learning_rate, n_steps=settings.n_steps,
        batch_size=settings.batch_size, n_epochs=settings.n_epochs, gamma=settings.gamma,
        gae_lambda=settings.gae_lambda, clip_range=settings.clip_range,
        clip_range_vf=settings.clip_range_vf, normalize_advantage=True,
        ent_coef=settings.ent_coef, vf_coef=settings.vf_coef,
        max_grad_norm=settings.max_grad_norm, seed=seed, device="cpu", verbose=0,
    )  # fmt: skip
    algorithm = _algorithm(recurrent=recurrent, authors=settings.loss == "authors")
    if recurrent:
        policy_kwargs.update(lstm_hidden_size=64, n_lstm_layers=1, shared_lstm=True,
                             enable_critic_lstm=False)  # fmt: skip
        policy: Any = _bounded_recurrent_policy() if bounded else "CnnLstmPolicy"
    else:
        policy = BoundedMeanCnnPolicy if bounded else "CnnPolicy"
    model = algorithm(policy, env, policy_kwargs=policy_kwargs, **common, **kwargs)
    return _fix_log_std(model, settings)


def _algorithm(*, recurrent: bool, authors: bool) -> type:
    """The PPO class: SB3's or sb3-contrib's (imported on use), or their authors'-loss forms."""
    if authors:
        from rl.hprl.authors_ppo import AuthorsPPO, AuthorsRecurrentPPO

        return AuthorsRecurrentPPO if recurrent else AuthorsPPO
    if recurrent:
        from sb3_contrib import RecurrentPPO

        return RecurrentPPO
    from stable_baselines3 import PPO

    return PPO


def _fix_log_std(model: Any, settings: PPOSettings) -> Any:
    """Freeze the log-std when the preset says so (Adam skips a parameter without gradient),
    or keep it within the preset's bounds after every optimiser step. The hook stays on the
    optimiser when a resume loads its state, so a resumed run is bounded too."""
    log_std = model.policy.log_std
    if not settings.learn_log_std or settings.log_std_final is not None:
        log_std.requires_grad_(False)
    elif settings.log_std_bounds is not None:
        low, high = settings.log_std_bounds

        def clamp(*_: Any) -> None:
            with torch.no_grad():
                log_std.clamp_(low, high)

        clamp()
        model.policy.optimizer.register_step_post_hook(clamp)
    return model


def scheduled_log_std(settings: PPOSettings, macro_steps: int) -> float | None:
    """The log-std a scheduled preset sets after `macro_steps` (None: not scheduled)."""
    if settings.log_std_final is None:
        return None
    fraction = min(1.0, macro_steps / max(1, settings.log_std_decay_steps))
    return settings.log_std_init + fraction * (settings.log_std_final - settings.log_std_init)


def apply_log_std_schedule(model: Any, settings: PPOSettings) -> None:
    """Set every dimension of the policy's log-std to the schedule's value for the macro steps
    trained so far (called before each rollout chunk; a resumed run recomputes the same one)."""
    value = scheduled_log_std(settings, int(model.num_timesteps))
    if value is not None:
        with torch.no_grad():
            model.policy.log_std.fill_(value)


def make_sac(env: Any, settings: SACSettings, *, seed: int, **kwargs: Any):
    """SAC (squashed Gaussian actor, delayed actor updates) over `env` with the HPRL network as
    features."""
    from rl.hprl.delayed_sac import DelayedActorSAC

    return DelayedActorSAC(
        "CnnPolicy", env, learning_rate=settings.learning_rate,
        buffer_size=settings.buffer_size, learning_starts=settings.learning_starts,
        batch_size=settings.batch_size, gamma=settings.gamma, tau=settings.tau,
        gradient_steps=settings.gradient_steps,
        ent_coef=f"auto_{settings.initial_temperature}",
        actor_update_interval=settings.actor_update_interval,
        target_update_interval=settings.target_update_interval,
        policy_kwargs={**_policy_kwargs(), "net_arch": [64, 64]}, seed=seed, device="cpu",
        verbose=0, **kwargs,
    )  # fmt: skip
