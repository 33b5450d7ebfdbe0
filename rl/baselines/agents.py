"""The deep-RL baselines' agents: hyper-parameter presets, environments, policy evaluation.

DRL is SB3's PPO with `rl.policies.GridCNN` on the `grid` observation; DRL-abs sb3-contrib's
RecurrentPPO (an LSTM policy) on the `perceptions` observation. Both train on a
`rl.vec_env.KarelVecEnv`.

Presets, and where each setting comes from. The HPRL paper's appendix ("Method Details: DRL,
DRL-abs") says: PPO, 2M time steps, the raw grid as a binary tensor (DRL); a recurrent policy
trained with PPO, 2M time steps, the binary vector of every perception's value (DRL-abs).
HPRL copied both rows from the LEAPS paper (Trivedi et al. 2021), whose public code
(clvrai/leaps) holds no DRL baseline. Nothing else is published, so:

- `paper`: the 2M steps of the appendix are the experiment's budget
  (`experiments/baselines.toml`); every other value is the library's default, because
  neither paper gives one: SB3's PPO defaults for DRL (learning rate 3e-4, 10 epochs,
  minibatch 64, gamma 0.99, GAE lambda 0.95, clip 0.2, entropy 0, value coefficient 0.5,
  gradient norm 0.5, actor and critic MLPs [64, 64] after the features), with 8 environments
  of 256 steps (SB3's default rollout of 2048 steps, spread over 8 environments); sb3-contrib's
  RecurrentPPO defaults for DRL-abs (128 steps, minibatch 128, 10 epochs, the rest as PPO,
  LSTM of 256 units, a separate critic LSTM), with 8 environments. The grid network is this
  project's `GridCNN` (two padded 3x3 convolutions of 32 channels, a linear layer of 128): the
  papers name none, and SB3's NatureCNN needs 36x36 images.
- `fast`: this project's setting for a 2-core machine (not from a paper): 64 environments of
  64 steps (32 for the LSTM), 4 epochs of minibatches of 512, entropy 0.01, the rest as
  `paper`. Fewer, larger gradient steps per environment step: about 3x (DRL) and 6x
  (DRL-abs) the paper preset's environment steps per CPU second
  (`benchmarks/drl_training.py`).

The agents `make_agent` builds compute what the libraries' do, faster (fused Adam; for the
LSTM, `rl.recurrent.WholeSequenceLstmPolicy`): the presets' meaning does not depend on it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvWrapper

from karel_lang.errors import KarelValueError
from rl.evaluate import mean_left_to_right
from rl.policies import karel_policy_kwargs
from rl.tasks import Task
from rl.vec_env import KarelVecEnv

__all__ = [
    "PRESETS",
    "AgentSettings",
    "PreviousAction",
    "make_agent",
    "make_env",
    "policy_returns",
    "settings_for",
]


@dataclass(frozen=True)
class AgentSettings:
    """One PPO / RecurrentPPO preset (see the module docstring for the sources)."""

    n_envs: int
    n_steps: int
    batch_size: int
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    lstm_hidden_size: int = 256


# (preset, recurrent) -> settings.
PRESETS: dict[tuple[str, bool], AgentSettings] = {
    ("paper", False): AgentSettings(n_envs=8, n_steps=256, batch_size=64),
    ("paper", True): AgentSettings(n_envs=8, n_steps=128, batch_size=128),
    ("fast", False): AgentSettings(
        n_envs=64, n_steps=64, batch_size=512, n_epochs=4, ent_coef=0.01
    ),
    ("fast", True): AgentSettings(n_envs=64, n_steps=32, batch_size=512, n_epochs=4, ent_coef=0.01),
}


def settings_for(preset: str, recurrent: bool, n_envs: int = 0) -> AgentSettings:
    """The preset's settings (`n_envs` > 0 replaces its number of environments)."""
    settings = PRESETS.get((preset, recurrent))
    if settings is None:
        names = sorted({name for name, _ in PRESETS})
        raise KarelValueError(f"unknown agent preset {preset!r}; choose one of {', '.join(names)}")
    return replace(settings, n_envs=n_envs) if n_envs > 0 else settings


class PreviousAction(VecEnvWrapper):
    """Appends the previous action, one-hot (zeros at an episode's start), to a perceptions
    observation: an option for DRL-abs, whose input the papers describe as the perceptions."""

    def __init__(self, venv: VecEnv) -> None:
        space = venv.observation_space
        if not isinstance(space, spaces.MultiBinary):
            raise KarelValueError("PreviousAction extends the perceptions observation only")
        size = int(np.prod(space.shape))
        super().__init__(venv, observation_space=spaces.MultiBinary(size + 5))
        self._previous = np.zeros((venv.num_envs, 5), np.int8)
        self._actions = np.zeros(venv.num_envs, np.int64)

    def _join(self, observations: Any) -> np.ndarray:
        return np.concatenate([np.asarray(observations), self._previous], axis=1)

    def reset(self) -> np.ndarray:
        self._previous[:] = 0
        return self._join(self.venv.reset())

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, np.int64).reshape(-1)
        self.venv.step_async(actions)

    def step_wait(self) -> Any:
        observations, rewards, dones, infos = self.venv.step_wait()
        for env in np.flatnonzero(dones):
            terminal = infos[env]["terminal_observation"]
            one_hot = np.zeros(5, np.int8)
            one_hot[self._actions[env]] = 1
            infos[env]["terminal_observation"] = np.concatenate([terminal, one_hot])
        self._previous[:] = 0
        self._previous[np.arange(self.num_envs), self._actions] = 1
        self._previous[dones] = 0
        return self._join(observations), rewards, dones, infos

    def state_dict(self) -> dict[str, Any]:
        return {"venv": self.venv.state_dict(), "previous": self._previous.copy()}  # type: ignore[attr-defined]

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.venv.load_state_dict(state["venv"])  # type: ignore[attr-defined]
        self._previous[...] = state["previous"]


def make_env(
    task: Task,
    n_envs: int,
    observation: str,
    *,
    seed: int | None = None,
    previous_action: bool = False,
    configs: Sequence[int] | None = None,
) -> VecEnv:
    """The training (or evaluation) environments of a baseline."""
    env: VecEnv = KarelVecEnv(task, n_envs=n_envs, observation=observation, configs=configs)
    if seed is not None:
        env.seed(seed)
    return PreviousAction(env) if previous_action else env


def make_agent(
    env: VecEnv,
    settings: AgentSettings,
    *,
    recurrent: bool,
    seed: int,
    reference: bool = False,
    **kwargs: Any,
) -> Any:
    """PPO with GridCNN (DRL) or RecurrentPPO with an LSTM (DRL-abs) over `env`.

    Two implementation choices make training faster without changing what it computes:
    fused Adam (one kernel for the whole update in place of a loop over the parameters; the
    same update up to float rounding) and, for the LSTM, `rl.recurrent.WholeSequenceLstmPolicy`
    (the library's policy with its LSTM run over whole sequences; the same outputs, gradients
    equal up to float rounding). `reference=True` builds the libraries' own policy and
    optimizer loop instead, the slow original the tests and `benchmarks/drl_training.py`
    compare with."""
    # SB3 gives Adam eps=1e-5 (not torch's 1e-8) only when no optimizer_kwargs are passed:
    # passing {"fused": True} alone would change it.
    speed: dict[str, Any] = {} if reference else {"optimizer_kwargs": {"fused": True, "eps": 1e-5}}
    common: dict[str, Any] = dict(
        learning_rate=settings.learning_rate, n_steps=settings.n_steps,
        batch_size=settings.batch_size, n_epochs=settings.n_epochs, gamma=settings.gamma,
        gae_lambda=settings.gae_lambda, clip_range=settings.clip_range,
        ent_coef=settings.ent_coef, vf_coef=settings.vf_coef,
        max_grad_norm=settings.max_grad_norm, seed=seed, device="cpu", verbose=0, **kwargs,
    )  # fmt: skip
    if recurrent:
        from sb3_contrib import RecurrentPPO

        from rl.recurrent import WholeSequenceLstmPolicy

        policy_kwargs = {"lstm_hidden_size": settings.lstm_hidden_size, **speed}
        policy = "MlpLstmPolicy" if reference else WholeSequenceLstmPolicy
        return RecurrentPPO(policy, env, policy_kwargs=policy_kwargs, **common)
    from stable_baselines3 import PPO

    return PPO("CnnPolicy", env, policy_kwargs=karel_policy_kwargs(**speed), **common)


# act(observations, state, episode_starts) -> (actions, state): a deterministic policy.
Act = Callable[[np.ndarray, Any, np.ndarray], tuple[np.ndarray, Any]]


def model_act(model: Any, *, deterministic: bool = True) -> Act:
    """An SB3 model's policy as an `Act` (recurrent models keep their state): its most
    likely action, or (`deterministic=False`) an action sampled with torch's generator."""

    def act(observations: np.ndarray, state: Any, starts: np.ndarray) -> tuple[np.ndarray, Any]:
        return model.predict(observations, state, starts, deterministic=deterministic)

    return act


def policy_returns(
    act: Act,
    task: Task,
    seeds: Sequence[int],
    observation: str,
    *,
    previous_action: bool = False,
) -> np.ndarray:
    """Each configuration's return (float64) when `act` plays it for one episode (the
    suite's action budget), all configurations at once."""
    seeds = list(seeds)
    env = make_env(task, len(seeds), observation, previous_action=previous_action)
    env.set_options([{"config_seed": int(s)} for s in seeds])
    observations = np.asarray(env.reset())
    returns = np.full(len(seeds), np.nan)
    active = np.ones(len(seeds), bool)
    starts = np.ones(len(seeds), bool)
    state = None
    while active.any():
        actions, state = act(observations, state, starts)
        stepped, _, dones, infos = env.step(np.asarray(actions))
        observations = np.asarray(stepped)
        starts = dones
        for env_index in np.flatnonzero(dones & active):
            returns[env_index] = infos[env_index]["return"]
            active[env_index] = False
    return returns


def mean_policy_return(act: Act, task: Task, observation: str, **kwargs: Any) -> float:
    """The mean return on the suite's evaluation configurations (left-to-right mean)."""
    return mean_left_to_right(policy_returns(act, task, task.default_seeds, observation, **kwargs))
