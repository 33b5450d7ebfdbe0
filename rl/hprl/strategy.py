"""`hprl-ppo` and `hprl-sac`: HPRL's meta-policy as synthesis strategies (`karel search`).

The budget is in macro steps (one decoded and executed sub-program per environment step). Each
strategy step trains one chunk (PPO: one rollout and its update; SAC: `sac_chunk` macro steps)
and then scores the deterministic policy, at no budget cost:

- `open-loop` (HPRL's code): its mean actions at the H macro-step images decode into one
  `ComposedProgram`, scored by the shared evaluator on the suite's fixed evaluation
  configurations, so `best.karel` is the best such program seen and `karel eval best.karel`
  reproduces its return. PPO is plain SB3 PPO (the step is in the observation).
- `state` (the paper's text): the policy sees the world, so it is a different composed program
  on each configuration. It is run on each evaluation configuration; each configuration's
  composed program is scored by the shared evaluator on that configuration, and the mean is
  the evaluation return (no single best program: `best.karel` is not written; the programs
  are in the report and in `policy-programs.txt`). PPO is sb3-contrib's RecurrentPPO (LSTM
  64, in place of HPRL's GRU); SAC stays feed-forward.

The report (result.json's `report`) holds the learning curve: macro steps -> mean return of
the last 10 training episodes (the authors' logged metric, stochastic policy on random
configurations) and -> evaluation return of the deterministic policy. `--tensorboard DIR`
writes SB3's logger output there (its own scalars plus `hprl/evaluation_return` and
`hprl/training_return` per chunk).

Checkpoints: the model, its optimisers, SB3's counters (SAC's count of gradient steps among
them, which sets its delayed actor's phase) and last observations, SAC's replay buffer,
torch's RNG and the environments' state go to `hprl-<n>.pt` in the run directory (the two
newest are kept), named by the JSON state, so a resumed run continues the same curve.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from karel_lang.ast import ComposedProgram
from karel_lang.config import option
from karel_lang.errors import KarelError
from karel_lang.fileio import atomic_write_text
from karel_lang.printer import to_line
from rl.evaluate import Evaluator, evaluate, mean_left_to_right
from rl.hprl.agents import (
    PPO_PRESETS,
    SAC_PRESETS,
    apply_log_std_schedule,
    make_ppo,
    make_sac,
    preset,
)
from rl.hprl.config import INVALID_REWARD, MetaEnvConfig
from rl.hprl.decoders import VaeDecoder, as_program
from rl.hprl.meta_env import MetaBatch, MetaVecEnv, composed_program
from rl.sb3_state import (
    load_blob,
    restore_training_state,
    save_numbered_blob,
    training_state,
)
from synth.api import Strategy
from synth.evaluator import SearchFinished
from synth.vae.shipped import MODEL_HELP

__all__ = ["HprlPPO", "HprlSAC"]


class _HprlStrategy(Strategy):
    """What both agents share: the env, evaluation, the curve, checkpoints."""

    algorithm: ClassVar[str]

    def _env_config(self) -> MetaEnvConfig:
        c = self.config
        return MetaEnvConfig(
            horizon=c.horizon, reward=c.reward, observation=c.observation,
            squash=self.algorithm == "ppo", max_actions=c.max_actions,
            sample_decoding=c.sample_decoding,
        )  # fmt: skip

    def start(self) -> None:
        self._build(int(self.rng.integers(2**31 - 1)))

    def _build(self, seed: int) -> None:
        """The environments, decoder and agent of a run seeded with `seed`."""
        torch.set_num_threads(1)
        self.seed = seed
        config = self._env_config()
        self.open_loop = config.observation == "open-loop"
        self.eval_seeds = Evaluator(self.problem.task, self.problem.suite).seeds
        self.policy_programs: list[dict[str, Any]] = []
        self.decoder = VaeDecoder(
            self.config.model or None, sample=config.sample_decoding, seed=seed + 1
        )
        self.batch = MetaBatch(
            self.problem.task, self._n_envs(), self.decoder, config, suite=self.problem.suite,
            seed=seed,
        )  # fmt: skip
        self.env = MetaVecEnv(self.batch)
        self.model = self._make_model(seed)
        self.curve: list[tuple[int, float | None, float]] = []
        self.saves = 0

    def _n_envs(self) -> int:
        raise NotImplementedError

    def _make_model(self, seed: int) -> Any:
        raise NotImplementedError

    def _chunk(self) -> int:
        raise NotImplementedError

    # -- the loop --------------------------------------------------------------------------

    def _log_std_range(self) -> tuple[float, float] | None:
        log_std = getattr(self.model.policy, "log_std", None)  # SAC's actor has none
        if log_std is None or not torch.isfinite(log_std).all():
            return None
        return float(log_std.detach().min()), float(log_std.detach().max())

    def _stop_if_diverged(
        self, log_std: tuple[float, float] | None, error: Exception | None = None
    ) -> None:
        """A clear error, instead of torch's about a NaN tensor, once an update has left the
        policy's weights non-finite: the run cannot go on. `log_std` is the range the chunk
        started from. Seen on TopOff with the `state` observation and an entropy bonus
        (`default-entropy`): once tanh saturates, a wider Gaussian no longer changes the
        decoded programs, so only the bonus acts on the log-std, which grew to about 43
        before an update overflowed (about 544k macro steps)."""
        if all(torch.isfinite(p).all() for p in self.model.policy.parameters()):
            return
        spread = "" if log_std is None else (
            f"; its log-std was {log_std[0]:.1f} to {log_std[1]:.1f} when this chunk began"
        )  # fmt: skip
        raise KarelError(
            f"training diverged at {self.model.num_timesteps:,} macro steps: an update left "
            f"the policy's weights NaN or infinite{spread}. The run's last checkpoint is from "
            "before it, but resuming repeats it; start again with another preset (one "
            "without an entropy bonus: the entropy bonus can grow the log-std without bound "
            "when tanh squashes the actions) or another seed"
        ) from error

    def step(self) -> None:
        before = self.model.num_timesteps
        log_std = self._log_std_range()
        try:
            self.model.learn(self._chunk(), reset_num_timesteps=False, progress_bar=False)
        except ValueError as error:  # torch's distributions refuse a NaN mean or spread
            self._stop_if_diverged(log_std, error)
            raise
        self._stop_if_diverged(log_std)
        done = self.model.num_timesteps - before
        # The policy is scored as the chunk's macro steps are spent, so the budget used when
        # it solves counts the chunk that trained it; the curve gets its point also when this
        # score ends the search (solved, or the budget spent), then SearchFinished goes on.
        finished = False
        try:
            if self.open_loop:
                self.evaluate(self.policy_program(), cost=done)
            else:
                self.policy_programs = self.policy_rollouts()
                returns = np.array([entry["return"] for entry in self.policy_programs])
                self.evaluate.record(mean_left_to_right(returns), cost=done)
        except SearchFinished:
            finished = True
        value = self.evaluate.last_value
        assert value is not None
        training = self.training_return()
        self.curve.append((self.model.num_timesteps, training, value))
        if self.config.tensorboard:
            logger = self.model.logger
            logger.record("hprl/evaluation_return", value)
            if training is not None:
                logger.record("hprl/training_return", training)
            logger.dump(self.model.num_timesteps)
        if finished:
            raise SearchFinished

    def training_return(self) -> float | None:
        """Mean return of the last 10 training episodes (HPRL's logged metric)."""
        episodes = list(self.model.ep_info_buffer or [])[-10:]
        return float(np.mean([e["r"] for e in episodes])) if episodes else None

    def policy_program(self) -> ComposedProgram:
        """The deterministic open-loop policy as one composed program."""
        images = self.batch._open_loop[: self.batch.config.horizon]
        actions, _ = self.model.predict(images, deterministic=True)
        latents = self.batch.latents_of(actions)
        programs = self.decoder.decode(latents.astype(np.float32))
        return ComposedProgram(tuple(as_program(p) for p in programs if p is not None))

    def policy_rollouts(self) -> list[dict[str, Any]]:
        """The deterministic closed-loop policy on each evaluation configuration: its
        composed program there and that program's return on it (shared evaluator)."""
        seeds = self.eval_seeds
        n = len(seeds)
        batch = MetaBatch(
            self.problem.task, n, self.decoder, self.batch.config, suite=self.problem.suite
        )
        for env, seed in enumerate(seeds):
            batch.reset_env(env, seed)
        observations = batch.observe()
        states = None
        starts = np.ones(n, dtype=bool)
        episodes: list[tuple | None] = [None] * n
        for _ in range(batch.config.horizon):
            actions, states = self.model.predict(
                observations, state=states, episode_start=starts, deterministic=True
            )
            starts = np.zeros(n, dtype=bool)
            out = batch.step(actions)
            for index in np.flatnonzero(out.terminated | out.truncated).tolist():
                if episodes[index] is None:
                    episodes[index] = out.infos[index]["programs"]
                batch.reset_env(index, seeds[index])  # finished: keep it steppable
            if all(e is not None for e in episodes):
                break
            observations = out.observations
        results = []
        for seed, programs in zip(seeds, episodes, strict=True):
            assert programs is not None  # every episode ends within the horizon
            composed = composed_program(programs)
            if composed is None:
                value = len(programs) * INVALID_REWARD
                text = ""
            else:
                invalid = sum(p is None for p in programs) * INVALID_REWARD
                scored = evaluate(composed, self.problem.task, self.problem.suite, seeds=[seed])
                value = invalid + float(scored.returns[0])
                text = to_line(composed)
            results.append({"config_seed": int(seed), "program": text, "return": value})
        return results

    def progress(self) -> dict[str, str]:
        value = self.training_return()
        return {} if value is None else {"train": f"{value:.3f}"}

    def report(self) -> dict[str, Any]:
        if self.open_loop:
            final: dict[str, Any] = {"final_program": to_line(self.policy_program())}
        else:
            programs = self.policy_rollouts()
            final = {"final_programs": programs}
            if self.workdir is not None:
                lines = [f"{p['config_seed']}\t{p['return']}\t{p['program']}" for p in programs]
                atomic_write_text(
                    Path(self.workdir) / "policy-programs.txt",
                    "config_seed\treturn\tcomposed program\n" + "\n".join(lines) + "\n",
                )
        return {
            "budget_unit": "macro steps",
            "observation": self.batch.config.observation,
            **final,
            "curve": [
                {"macro_steps": n, "training_return": t, "evaluation_return": e}
                for n, t, e in self.curve
            ],
            "training_return": self.training_return(),
            "note": "training_return: mean of the last 10 training episodes (the authors' "
            "metric); evaluation_return: the deterministic policy on the suite's evaluation "
            "configurations (open-loop: its one composed program; state: each configuration's "
            "own composed program on it, averaged); best_return is the best of these",
        }

    # -- checkpoints -----------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        if self.workdir is None:
            return {}
        self.saves += 1
        blob = {
            **training_state(self.model),
            "extra": self._extra_state(),
            "env": self.env.state_dict(),
        }
        name = save_numbered_blob(Path(self.workdir), "hprl", self.saves, blob)
        return {"file": name, "saves": self.saves, "curve": self.curve, "seed": self.seed}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if not state:
            return
        if self.workdir is None:
            raise KarelError("resuming an hprl run needs its run directory")
        self._build(int(state["seed"]))
        blob = load_blob(Path(self.workdir) / state["file"])
        restore_training_state(self.model, blob)
        self._load_extra_state(blob["extra"])
        self.env.load_state_dict(blob["env"])
        self.saves = int(state["saves"])
        self.curve = [(int(n), t, float(e)) for n, t, e in state["curve"]]

    def _extra_state(self) -> dict[str, Any]:
        return {}

    def _load_extra_state(self, extra: dict[str, Any]) -> None:
        pass


@dataclass(frozen=True)
class _Common:
    preset: str = option(
        "default",
        "hyper-parameters: default, hprl-code, hprl-paper or (PPO only) default-v1, "
        "default-entropy, default-bounded-std (rl/hprl/agents.py gives each one's source)",
    )
    horizon: int = option(5, "sub-programs per episode (HPRL: 5)")
    reward: str = option("dense", "dense or episodic (the paper's ablation)")
    observation: str = option("open-loop", "open-loop (HPRL's code) or state (the paper's text)")
    max_actions: int = option(-1, "sub-program action cap: -1 the task's, 0 none, n > 0 n")
    sample_decoding: bool = option(False, "sample sub-program tokens instead of greedy decoding")
    model: str = option("", MODEL_HELP)
    tensorboard: str = option("", "directory for SB3's tensorboard log (empty: none)")


class HprlPPO(_HprlStrategy):
    """HPRL's meta-policy trained with PPO; budget in macro steps."""

    name = "hprl-ppo"
    algorithm = "ppo"

    @dataclass(frozen=True)
    class Config(_Common):
        pass

    def _settings(self):
        return preset(PPO_PRESETS, self.config.preset).for_task(self.problem.task)

    def _n_envs(self) -> int:
        return self._settings().n_envs

    def _make_model(self, seed: int) -> Any:
        extra = {"tensorboard_log": self.config.tensorboard} if self.config.tensorboard else {}
        return make_ppo(
            self.env, self._settings(), recurrent=not self.open_loop, seed=seed, **extra
        )

    def _chunk(self) -> int:
        settings = self._settings()
        return settings.n_steps * settings.n_envs

    def step(self) -> None:
        # One chunk is one rollout, so a scheduled log-std is constant within each rollout.
        apply_log_std_schedule(self.model, self._settings())
        super().step()


class HprlSAC(_HprlStrategy):
    """HPRL's meta-policy trained with SAC; budget in macro steps."""

    name = "hprl-sac"
    algorithm = "sac"

    @dataclass(frozen=True)
    class Config(_Common):
        sac_chunk: int = option(2048, "macro steps between evaluations of the SAC policy")

    def _settings(self):
        return preset(SAC_PRESETS, self.config.preset)

    def _n_envs(self) -> int:
        return self._settings().n_envs

    def _make_model(self, seed: int) -> Any:
        extra = {"tensorboard_log": self.config.tensorboard} if self.config.tensorboard else {}
        return make_sac(self.env, self._settings(), seed=seed, **extra)

    def _chunk(self) -> int:
        return self.config.sac_chunk

    def _extra_state(self) -> dict[str, Any]:
        model = self.model
        return {
            "replay_buffer": model.replay_buffer,
            "log_ent_coef": model.log_ent_coef.detach().clone(),
            "action_space_rng": model.action_space.np_random.bit_generator.state,
        }

    def _load_extra_state(self, extra: dict[str, Any]) -> None:
        model = self.model
        model.replay_buffer = extra["replay_buffer"]
        with torch.no_grad():
            model.log_ent_coef.copy_(extra["log_ent_coef"])
        model.action_space.np_random.bit_generator.state = extra["action_space_rng"]
