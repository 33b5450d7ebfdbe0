"""HPRL's meta environment (SPEC §7): a macro step decodes a latent into a sub-program, runs it.

`MetaBatch` holds B environments as stacked arrays (walls, markers, agent, task state) and
steps them together: all B actions are decoded in one batched call of the decoder, then each
environment's sub-program runs from that environment's current world through the shared
compiled interpreter with the task's step rule, so the world, the task state (rewards earned,
key picked, cells visited, ...) and the rules carry over from one sub-program to the next
exactly as in a `ComposedProgram` of the episode's sub-programs (`tests/rl/test_hprl_meta_env.py`
checks that the macro rewards sum to that composed program's return).

Rules, after HPRL's `ProgramEnv_option_new_vae_v2_key2door_fixed` and its `ExecEnv_option`:

- The sub-program budget is the task's semantics (`Task.semantics`: HPRL's 500 calls);
  `MetaEnvConfig.max_actions` adds or removes an action cap.
- An invalid sub-program (the decoder says None: it does not parse or has 4 tokens or fewer)
  earns -0.001, leaves the world unchanged and uses up its macro step.
- The episode ends after `horizon` sub-programs (truncated) or when the task reports done or a
  run crashes (terminated).
- Dense reward (default): a macro step earns the sum of its sub-program's per-action rewards.
  Episodic: 0 until the episode ends, then the sum of the dense rewards of the episode.
- Terms of HPRL's code dropped here: StairClimber's macro reward is its sub-program's *mean*
  per-action reward there (paired with HPRL's dense distance-based StairClimber reward); our
  StairClimber rule (SPEC §3.1) gives +1 once, so a mean would only scale that +1 down by the
  sub-program's length, and the macro rewards would no longer sum to the composed program's
  return. DoorKey's -0.0001 per extra marker lives in HPRL's task reward, which `rl.tasks.hprl`
  leaves out (documented there). The +0.001 validity bonus of HPRL's code belongs to its
  program-matching env (`ExecEnv1`), not to the option env the scripts run.

Observations (uint8 C×H×W, the suite's channel layout of SPEC §2):

- `open-loop` (HPRL's code): border walls plus the first `step` interior cells marked "agent
  facing East, 1 marker", column by column; no task state, so a trained deterministic policy
  is one composed program for every configuration.
- `state`: the current world (agent direction one-hot, walls, marker count one-hot).

Start states: every reset draws a fresh configuration seed for the task's generator, each
environment from its own generator stream (`numpy.random.SeedSequence(seed).spawn(B)`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from karel_lang.ast import ComposedProgram, Program
from karel_lang.errors import KarelValueError
from karel_lang.interpreter import Termination, WorldBatch, run_batch
from karel_lang.semantics import Semantics
from rl.evaluate import resolve_task
from rl.hprl.config import INVALID_REWARD, MetaEnvConfig
from rl.hprl.decoders import SubProgram, SubProgramDecoder, as_program, compiled_for
from rl.tasks import Task

__all__ = ["SQUASHED_BOUND", "MacroStep", "MetaBatch", "MetaEnv", "MetaVecEnv", "composed_program"]

_CONFIG_SEED_HIGH = 2**31 - 1
SQUASHED_BOUND = 10.0
"""The action bound of the squashing (PPO) form: tanh(10) = 1 - 4e-9."""
_AGENT_EAST = 1
_WALL = 4
_FIRST_COUNT = 5
_ENDS = (int(Termination.TASK_DONE), int(Termination.CRASH))


def composed_program(programs: Sequence[Program | SubProgram | None]) -> ComposedProgram | None:
    """The episode's valid sub-programs as one program (None if none was valid)."""
    valid = tuple(as_program(p) for p in programs if p is not None)
    return ComposedProgram(valid) if valid else None


def sub_program_semantics(task: Task, config: MetaEnvConfig) -> Semantics:
    """The task's semantics with the config's action cap (-1 keeps the task's)."""
    semantics = task.semantics
    if config.max_actions == 0:
        return semantics.replace(max_actions=None)
    if config.max_actions > 0:
        return semantics.replace(max_actions=config.max_actions)
    return semantics


@dataclass(frozen=True, slots=True, eq=False)
class MacroStep:
    """What one batched macro step returns (no environment is reset here)."""

    observations: np.ndarray
    """uint8 (B, C, H, W): the observation after the step."""
    rewards: np.ndarray
    """float64 (B,): the reward given (dense or episodic)."""
    terminated: np.ndarray
    """bool (B,): the task said done or the run crashed."""
    truncated: np.ndarray
    """bool (B,): the horizon was reached without the task ending."""
    infos: list[dict[str, Any]]
    """Per environment: `sub_program`, `reason`, and at the episode's end `episode`
    (`r` return, `l` macro steps), `programs` (the episode's sub-programs as the decoder gave
    them, `Program`s or `SubProgram`s, None for invalid; `composed_program` joins them)
    and `config_seed`."""


class MetaBatch:
    """B meta environments of one task, stepped together.

    Args:
        task: task name (or `Task`) of `suite` (default hprl).
        n_envs: environments.
        decoder: latents -> sub-programs (`rl.hprl.decoders`).
        config: horizon, reward, observation, squashing, action cap.
        seed: seeds every environment's own configuration stream.
        configs: configuration seeds resets draw from (default: any seed).
    """

    def __init__(
        self,
        task: str | Task,
        n_envs: int,
        decoder: SubProgramDecoder,
        config: MetaEnvConfig | None = None,
        *,
        suite: str | None = None,
        seed: int = 0,
        configs: Sequence[int] | None = None,
    ) -> None:
        if n_envs < 1:
            raise KarelValueError(f"n_envs must be at least 1, got {n_envs}")
        self.task = resolve_task(task, suite)
        self.config = config or MetaEnvConfig()
        self.decoder = decoder
        self.n_envs = int(n_envs)
        self.configs = None if configs is None else tuple(int(c) for c in configs)
        self.semantics = sub_program_semantics(self.task, self.config)
        self.hook = self.task.hook
        self.params = self.task.rule_params
        height, width = self.task.shape
        self.channels = self.task.spec.suite_spec.channels
        if self.config.horizon > (height - 2) * (width - 2) and self.config.observation == (
            "open-loop"
        ):
            raise KarelValueError(
                f"the open-loop observation marks one interior cell per step: a horizon of "
                f"{self.config.horizon} does not fit a {height}x{width} grid"
            )
        self.observation_shape = (self.channels, height, width)
        first = self.task.generate(0)
        self._tstate_width = len(first.tstate)
        n = self.n_envs
        self.walls = np.zeros((n, height, width), np.bool_)
        self.markers = np.zeros((n, height, width), np.int16)
        self.agent = np.zeros((n, 3), np.int64)
        self.tstate = np.zeros((n, self._tstate_width), np.int64)
        self.steps = np.zeros(n, np.int64)
        self.returns = np.zeros(n, np.float64)
        self.config_seeds = np.full(n, -1, np.int64)
        self.history: list[list[Program | SubProgram | None]] = [[] for _ in range(n)]
        # Each environment's world as a one-world batch viewing the arrays above, built once:
        # a sub-program runs from the current state without copying it into a new batch.
        self._worlds = [
            WorldBatch(self.walls[e : e + 1], self.markers[e : e + 1], self.agent[e : e + 1])
            for e in range(n)
        ]
        self._open_loop = self._open_loop_images(self.config.horizon)
        self.seed(seed)

    # -- seeding and resets -----------------------------------------------------------------

    def seed(self, seed: int) -> None:
        """Give every environment its own generator stream of configuration seeds."""
        children = np.random.SeedSequence(int(seed)).spawn(self.n_envs)
        self.rngs = [np.random.default_rng(child) for child in children]

    def draw_config(self, env: int) -> int:
        rng = self.rngs[env]
        if self.configs is not None:
            return self.configs[int(rng.integers(len(self.configs)))]
        return int(rng.integers(0, _CONFIG_SEED_HIGH))

    def reset_env(self, env: int, config_seed: int | None = None) -> None:
        """Start environment `env`'s next episode (a drawn configuration unless given)."""
        config = self.draw_config(env) if config_seed is None else int(config_seed)
        start = self.task.generate(config)
        if len(start.tstate) != self._tstate_width:
            raise RuntimeError(f"task {self.task.describe()}: task-state width varies by seed")
        self.walls[env] = start.walls
        self.markers[env] = start.markers
        self.agent[env] = (start.row, start.col, start.direction)
        self.tstate[env] = start.tstate
        self.steps[env] = 0
        self.returns[env] = 0.0
        self.config_seeds[env] = config
        self.history[env] = []

    def reset_all(self) -> np.ndarray:
        for env in range(self.n_envs):
            self.reset_env(env)
        return self.observe()

    # -- observations -----------------------------------------------------------------------

    def _open_loop_images(self, horizon: int) -> np.ndarray:
        """(horizon + 1, C, H, W): HPRL's macro-step images, index = sub-programs run so far."""
        channels, height, width = self.observation_shape
        images = np.zeros((horizon + 1, channels, height, width), np.uint8)
        images[:, _WALL, 0, :] = images[:, _WALL, -1, :] = 1
        images[:, _WALL, :, 0] = images[:, _WALL, :, -1] = 1
        if horizon > (height - 2) * (width - 2):
            return images
        for step in range(1, horizon + 1):
            images[step] = images[step - 1]
            i = step - 1
            row, col = i % (height - 2) + 1, (i // (height - 2)) % (width - 2) + 1
            images[step, _AGENT_EAST, row, col] = 1
            images[step, _FIRST_COUNT + 1, row, col] = 1
        return images

    def observe(self, envs: np.ndarray | None = None) -> np.ndarray:
        """uint8 (B', C, H, W) observations of `envs` (default: all)."""
        index = np.arange(self.n_envs) if envs is None else np.asarray(envs)
        if self.config.observation == "open-loop":
            return self._open_loop[np.minimum(self.steps[index], self.config.horizon)].copy()
        channels = self.channels
        out = np.zeros((len(index), *self.observation_shape), np.uint8)
        rows = np.arange(len(index))
        agent = self.agent[index]
        out[rows, agent[:, 2], agent[:, 0], agent[:, 1]] = 1
        out[:, _WALL] = self.walls[index]
        counts = np.minimum(self.markers[index], channels - 1 - _FIRST_COUNT).astype(np.int64)
        hw = np.indices(counts.shape[1:])
        out[rows[:, None, None], _FIRST_COUNT + counts, hw[0][None], hw[1][None]] = 1
        return out

    # -- stepping ---------------------------------------------------------------------------

    def latents(self, actions: np.ndarray) -> np.ndarray:
        """The decoder's input for one action per environment (tanh of it when squashing)."""
        values = np.asarray(actions, dtype=np.float64)
        if values.shape != (self.n_envs, self.decoder.latent):
            raise KarelValueError(
                f"actions must be ({self.n_envs}, {self.decoder.latent}), got {values.shape}"
            )
        return self.latents_of(values)

    def latents_of(self, actions: np.ndarray) -> np.ndarray:
        """The decoder's input for any (N, latent) actions (tanh when squashing, else clipped)."""
        values = np.asarray(actions, dtype=np.float64)
        return np.tanh(values) if self.config.squash else np.clip(values, -1.0, 1.0)

    def step(self, actions: np.ndarray) -> MacroStep:
        """One macro step of every environment (none may have ended without a reset)."""
        programs = self.decoder.decode(self.latents(actions).astype(np.float32))
        return self.step_programs(programs)

    def step_programs(self, programs: Sequence[Program | SubProgram | None]) -> MacroStep:
        """One macro step with given sub-programs (what `step` does after decoding)."""
        n = self.n_envs
        if len(programs) != n:
            raise KarelValueError(f"need {n} sub-programs, got {len(programs)}")
        if (self.steps >= self.config.horizon).any():
            raise KarelValueError("an episode has ended: reset it before stepping again")
        dense = np.zeros(n, np.float64)
        terminated = np.zeros(n, np.bool_)
        infos: list[dict[str, Any]] = []
        for env, program in enumerate(programs):
            self.history[env].append(program)
            if program is None:
                dense[env] = INVALID_REWARD
                infos.append({"sub_program": None, "reason": "invalid"})
                continue
            reason = self._run(env, program)
            dense[env] = self._last_return
            terminated[env] = reason in _ENDS
            infos.append({"sub_program": program, "reason": Termination(reason).name.lower()})
        self.steps += 1
        self.returns += dense
        truncated = (self.steps >= self.config.horizon) & ~terminated
        ended = terminated | truncated
        episodic = np.where(ended, self.returns, 0.0)
        rewards = dense if self.config.reward == "dense" else episodic
        observations = self.observe()
        for index in np.flatnonzero(ended).tolist():
            info = infos[index]
            info["episode"] = {"r": float(self.returns[index]), "l": int(self.steps[index])}
            info["programs"] = tuple(self.history[index])
            info["config_seed"] = int(self.config_seeds[index])
        # Ended environments stay ended until reset: mark them past the horizon.
        self.steps[ended] = self.config.horizon
        return MacroStep(observations, rewards, terminated, truncated, infos)

    def _run(self, env: int, program: Program | SubProgram) -> int:
        s = slice(env, env + 1)
        result = run_batch(
            compiled_for(program, self.semantics.counting), self._worlds[env],
            self.semantics, self.hook, self.tstate[s], self.params,
        )  # fmt: skip
        self.walls[env] = result.walls[0]
        self.markers[env] = result.markers[0]
        self.agent[env] = result.agent[0]
        self.tstate[env] = result.tstate[0]
        self._last_return = float(result.returns[0])
        return int(result.reasons[0])

    # -- checkpoints ------------------------------------------------------------------------

    _ARRAYS: ClassVar[tuple[str, ...]] = (
        "walls", "markers", "agent", "tstate", "steps", "returns", "config_seeds",
    )  # fmt: skip

    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs (arrays, histories, generator states, decoder)."""
        return {
            **{name: getattr(self, name).copy() for name in self._ARRAYS},
            "history": [list(h) for h in self.history],
            "rngs": [rng.bit_generator.state for rng in self.rngs],
            "decoder": self.decoder.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name in self._ARRAYS:
            getattr(self, name)[...] = state[name]
        self.history = [list(h) for h in state["history"]]
        for rng, rng_state in zip(self.rngs, state["rngs"], strict=True):
            rng.bit_generator.state = rng_state
        self.decoder.load_state_dict(state["decoder"])


def _spaces(batch: MetaBatch) -> tuple[spaces.Box, spaces.Box]:
    observation = spaces.Box(0, 1, batch.observation_shape, dtype=np.uint8)
    latent = batch.decoder.latent
    if batch.config.squash:
        # PPO's Gaussian sample is unbounded and the environment squashes it with tanh; SB3
        # needs finite bounds and clips the env's copy to them (the rollout keeps the raw
        # sample), so they are set where tanh is 1 to within 1e-8.
        action = spaces.Box(-SQUASHED_BOUND, SQUASHED_BOUND, (latent,), dtype=np.float32)
    else:
        action = spaces.Box(-1.0, 1.0, (latent,), dtype=np.float32)
    return observation, action


class MetaVecEnv(VecEnv):
    """`MetaBatch` as a Stable-Baselines3 `VecEnv` (auto-reset, `terminal_observation`,
    `TimeLimit.truncated` and `episode` infos, as SB3's own vectorised envs give)."""

    def __init__(self, batch: MetaBatch) -> None:
        self.batch = batch
        observation, action = _spaces(batch)
        self.render_mode = None  # SB3's VecEnv reads it (and warns without it)
        super().__init__(batch.n_envs, observation, action)
        self._actions: np.ndarray | None = None
        self._observations = np.zeros((batch.n_envs, *batch.observation_shape), np.uint8)

    def reset(self) -> np.ndarray:
        for env, seed in enumerate(self._seeds):
            if seed is not None:
                self.batch.rngs[env] = np.random.default_rng(seed)
        self._reset_seeds()
        self._observations = self.batch.reset_all()
        return self._observations.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        assert self._actions is not None
        out = self.batch.step(self._actions)
        self._actions = None
        observations = out.observations
        dones = out.terminated | out.truncated
        for env in np.flatnonzero(dones):
            out.infos[env]["terminal_observation"] = observations[env].copy()
            out.infos[env]["TimeLimit.truncated"] = bool(out.truncated[env])
            self.batch.reset_env(int(env))
        if dones.any():
            observations[dones] = self.batch.observe(np.flatnonzero(dones))
        self._observations = observations
        return observations.copy(), out.rewards.astype(np.float32), dones, out.infos

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is not None:
            self.batch.seed(seed)
        return [seed] * self.num_envs

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any):
        return [getattr(self, method_name)(*args, **kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def _get_indices(self, indices: Any) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def state_dict(self) -> dict[str, Any]:
        return {"batch": self.batch.state_dict(), "observations": self._observations.copy()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.batch.load_state_dict(state["batch"])
        self._observations = state["observations"].copy()


class MetaEnv(gym.Env[np.ndarray, np.ndarray]):
    """One meta environment as a gymnasium `Env` (a `MetaBatch` of one)."""

    metadata = {"render_modes": []}  # noqa: RUF012 - gymnasium's own declaration

    def __init__(
        self,
        task: str | Task,
        decoder: SubProgramDecoder,
        config: MetaEnvConfig | None = None,
        *,
        suite: str | None = None,
    ) -> None:
        self.batch = MetaBatch(task, 1, decoder, config, suite=suite)
        self.observation_space, self.action_space = _spaces(self.batch)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """`options={"config_seed": n}` starts from configuration n."""
        super().reset(seed=seed)
        if seed is not None:
            self.batch.seed(seed)
        config = None if not options else options.get("config_seed")
        self.batch.reset_env(0, config)
        return self.batch.observe()[0], {"config_seed": int(self.batch.config_seeds[0])}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        out = self.batch.step(np.asarray(action, dtype=np.float64)[None])
        info = out.infos[0]
        return (
            out.observations[0], float(out.rewards[0]), bool(out.terminated[0]),
            bool(out.truncated[0]), info,
        )  # fmt: skip
