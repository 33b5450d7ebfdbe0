"""`drl` and `drl-abs`: the deep-RL baselines of HPRL's Table 1 as search methods.

`drl` trains SB3's PPO with `GridCNN` on the C×H×W grid; `drl-abs` trains sb3-contrib's
RecurrentPPO (LSTM) on the 5 perceptions (optionally with the previous action,
`--previous-action`; the papers describe the input as the perceptions only, which is the
default). Presets and their sources: `rl.baselines.agents`.

The budget is in environment steps (one primitive action of one environment). Each strategy
step trains one rollout; every `--eval-every` steps, and after the last rollout, the
deterministic policy plays the suite's evaluation configurations, and that return is the
run's point on the learning curve (`report.curve`: environment steps -> training and
evaluation return). `best_return` is the best evaluation return, and `best_policy.zip` (an SB3
archive: `PPO.load`, `RecurrentPPO.load`; without the optimizer's state) the policy that
reached it (1.3 MB for `drl` on Maze's grid, 5.4 MB on CleanHouse's). `final_policy.zip`, the
policy at the end, is written with `--save-final` when it is not the best one;
`report.final_policy` names the file that holds it (None: not kept). As every method here, a
run stops early once its policy reaches the task's maximum return on every evaluation
configuration. The budget rounds up to whole rollouts.

Checkpoints: the agent's training state, the environments (episodes in progress and their
generators), the curve and the best parameters go to `drl-<n>.pt` in the run directory (the
two newest are kept), so a resumed run continues the same curve.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from karel_lang.config import option
from karel_lang.errors import KarelError, KarelValueError
from rl.baselines.agents import settings_for
from rl.baselines.trainer import PolicyTrainer, set_threads
from rl.evaluate import resolve_task
from rl.sb3_state import load_blob, save_numbered_blob
from synth.api import Strategy

__all__ = ["DeepRL", "DeepRLAbs"]

EVAL_POLICIES = ("deterministic", "stochastic")
BEST_POLICY = "best_policy.zip"
FINAL_POLICY = "final_policy.zip"


@dataclass(frozen=True)
class _Common:
    agent_preset: str = option(
        "paper", "PPO hyper-parameters: paper (the papers' PPO, library defaults; see "
        "rl.baselines.agents) or fast (this project's CPU setting)",
    )  # fmt: skip
    n_envs: int = option(0, "environments stepped together (0: the preset's)", minimum=0)
    eval_every: int = option(
        50_000, "environment steps between evaluations on the suite's configurations", minimum=1
    )
    eval_policy: str = option(
        "deterministic", "the policy whose evaluation return the run scores: deterministic "
        "(most likely action) or stochastic (sampled, fixed seed); the curve has both",
    )  # fmt: skip
    save_final: bool = option(
        False, "also write the policy at the end of the run, final_policy.zip, when it is not "
        "the best one (best_policy.zip is always written)",
    )  # fmt: skip
    threads: int = option(1, "torch threads", minimum=1)
    tensorboard: str = option("", "directory for SB3's tensorboard log (empty: none)")


class _DeepRLStrategy(Strategy):
    """What `drl` and `drl-abs` share: one PolicyTrainer, evaluation, checkpoints."""

    recurrent: ClassVar[bool]
    observation: ClassVar[str]
    checkpoint_prefix: ClassVar[str] = "drl"
    result_kind = "policy"

    def _previous_action(self) -> bool:
        return False

    def start(self) -> None:
        self._build(int(self.rng.integers(2**31 - 1)))

    def _build(self, seed: int) -> None:
        if self.config.eval_policy not in EVAL_POLICIES:
            raise KarelValueError(
                f"eval_policy must be one of {', '.join(EVAL_POLICIES)}, got "
                f"{self.config.eval_policy!r}"
            )
        set_threads(self.config.threads)
        self.seed = seed
        task = resolve_task(self.problem.task, self.problem.suite)
        settings = settings_for(self.config.agent_preset, self.recurrent, self.config.n_envs)
        self.trainer = PolicyTrainer(
            task, settings, recurrent=self.recurrent, observation=self.observation, seed=seed,
            previous_action=self._previous_action(), tensorboard=self.config.tensorboard,
        )  # fmt: skip
        self.next_eval = self.config.eval_every
        self.saves = 0

    def step(self) -> None:
        trainer = self.trainer
        done = trainer.train()
        last = self.evaluate.remaining <= done
        if trainer.steps < self.next_eval and not last:
            self.evaluate.spend(done)
            return
        while self.next_eval <= trainer.steps:
            self.next_eval += self.config.eval_every
        returns = trainer.evaluate()
        value = returns[0] if self.config.eval_policy == "deterministic" else returns[1]
        if trainer.note(returns, value) and self.workdir is not None:
            trainer.save_policy(Path(self.workdir) / BEST_POLICY)
        self.evaluate.record(value, cost=done)

    def progress(self) -> dict[str, str]:
        value = self.trainer.training_return()
        shown = {} if value is None else {"train": f"{value:.3f}"}
        if self.trainer.curve:
            shown["eval"] = f"{self.trainer.curve[-1][2]:.3f}"
            shown["sampled"] = f"{self.trainer.curve[-1][3]:.3f}"
        return shown

    def report(self) -> dict[str, Any]:
        trainer = self.trainer
        final: str | None = None
        if self.workdir is not None:
            # A run that ends on its best evaluation (every run that solves its task) has
            # one policy: the report names best_policy.zip twice instead of storing a copy.
            if trainer.best_is_current():
                final = BEST_POLICY
            elif self.config.save_final:
                final = FINAL_POLICY
                trainer.save_policy(Path(self.workdir) / FINAL_POLICY)
        curve = trainer.curve
        return {
            "budget_unit": "env steps",
            "policy": BEST_POLICY if self.workdir is not None else None,
            "final_policy": final,
            "observation": self.observation + (" + previous action" * self._previous_action()),
            "curve": trainer.curve_json(),
            "eval_policy": self.config.eval_policy,
            "final_return": curve[-1][2] if curve else None,
            "final_stochastic_return": curve[-1][3] if curve else None,
            "training_return": trainer.training_return(),
            "env_steps": trainer.steps,
            "train_seconds": trainer.train_seconds,
            "eval_seconds": trainer.eval_seconds,
            "env_steps_per_s": trainer.steps_per_second(),
            "train_cpu_seconds": trainer.train_cpu_seconds,
            "env_steps_per_cpu_s": trainer.steps_per_second("cpu"),
            "settings": dataclasses.asdict(trainer.settings),
            "note": "training_return: mean of the last 10 training episodes; "
            "evaluation_return: the deterministic policy (most likely action) on the suite's "
            "evaluation configurations; stochastic_return: the policy's sampled actions on "
            "them (fixed seed); best_return is the best of the eval_policy's returns, reached "
            "by best_policy.zip",
        }

    # -- checkpoints -----------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        if self.workdir is None:
            return {}
        self.saves += 1
        name = save_numbered_blob(
            Path(self.workdir), self.checkpoint_prefix, self.saves, self.trainer.state()
        )
        return {
            "file": name, "saves": self.saves, "seed": self.seed, "next_eval": self.next_eval,
        }  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if not state:
            return
        if self.workdir is None:
            raise KarelError(f"resuming a {self.name} run needs its run directory")
        self._build(int(state["seed"]))
        self.trainer.load_state(load_blob(Path(self.workdir) / state["file"]))
        self.next_eval = int(state["next_eval"])
        self.saves = int(state["saves"])


class DeepRL(_DeepRLStrategy):
    """DRL: PPO with a grid CNN on the raw C×H×W grid; budget in environment steps."""

    name = "drl"
    recurrent = False
    observation = "grid"

    @dataclass(frozen=True)
    class Config(_Common):
        pass


class DeepRLAbs(_DeepRLStrategy):
    """DRL-abs: recurrent PPO (LSTM) on the 5 perceptions; budget in environment steps."""

    name = "drl-abs"
    recurrent = True
    observation = "perceptions"

    @dataclass(frozen=True)
    class Config(_Common):
        previous_action: bool = option(
            False, "DRL-abs: also feed the previous action, one-hot (the papers: perceptions only)"
        )

    def _previous_action(self) -> bool:
        return bool(self.config.previous_action)
