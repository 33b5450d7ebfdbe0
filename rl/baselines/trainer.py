"""One deep-RL agent on its batched environments: training in rollouts, evaluation, the best
policy, and a checkpoint of all of it (what DRL, DRL-abs and VIPER's teacher share).

`PolicyTrainer.train()` runs one rollout of `n_envs x n_steps` environment steps and its PPO
update; `evaluate()` plays the deterministic policy on the suite's evaluation configurations
(10 for hprl, 16 for lelis; one episode each, the suite's action budget) and returns the mean
return, summed left to right as program evaluation does; `note()` adds a point to the
learning curve and keeps the best policy's parameters. The training return is the mean of the
last 10 training episodes (stochastic policy, random configurations), as the hprl strategies
report it.
"""

from __future__ import annotations

import copy
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rl.baselines.agents import (
    AgentSettings,
    make_agent,
    make_env,
    mean_policy_return,
    model_act,
)
from rl.sb3_state import restore_training_state, training_state
from rl.tasks import Task

__all__ = ["CurvePoint", "PolicyTrainer"]

# (environment steps, training return or None, deterministic and stochastic evaluation return)
CurvePoint = tuple[int, float | None, float, float]
# The sampling seed of stochastic evaluations.
EVALUATION_SEED = 12345


class PolicyTrainer:
    """An SB3 agent (PPO or RecurrentPPO) over `KarelVecEnv`s of one task."""

    def __init__(
        self,
        task: Task,
        settings: AgentSettings,
        *,
        recurrent: bool,
        observation: str,
        seed: int,
        previous_action: bool = False,
        tensorboard: str = "",
        reference: bool = False,
    ) -> None:
        self.task = task
        self.settings = settings
        self.recurrent = recurrent
        self.observation = observation
        self.previous_action = previous_action
        self.env = make_env(
            task, settings.n_envs, observation, seed=seed, previous_action=previous_action
        )
        extra = {"tensorboard_log": tensorboard} if tensorboard else {}
        # reference: the libraries' own (slower) policy and optimizer (`make_agent`).
        self.model = make_agent(
            self.env, settings, recurrent=recurrent, seed=seed, reference=reference, **extra
        )
        self.curve: list[CurvePoint] = []
        self.best_return = float("-inf")
        self.best_parameters: dict[str, Any] | None = None
        self.train_seconds = 0.0
        self.train_cpu_seconds = 0.0  # the process's CPU time: the figure on a shared machine
        self.eval_seconds = 0.0

    @property
    def chunk(self) -> int:
        """Environment steps of one rollout."""
        return self.settings.n_steps * self.settings.n_envs

    @property
    def steps(self) -> int:
        return int(self.model.num_timesteps)

    def train(self) -> int:
        """One rollout and its update; the environment steps it took."""
        before = self.model.num_timesteps
        start, cpu = time.perf_counter(), time.process_time()
        self.model.learn(self.chunk, reset_num_timesteps=False, progress_bar=False)
        self.train_seconds += time.perf_counter() - start
        self.train_cpu_seconds += time.process_time() - cpu
        return int(self.model.num_timesteps - before)

    def evaluate(self) -> tuple[float, float]:
        """The mean return on the suite's evaluation configurations of the deterministic
        policy (the most likely action) and of the stochastic one (actions sampled with a
        fixed seed, so the figure is reproducible, from a forked torch generator, so
        training draws the same numbers whether or not it evaluates)."""
        start = time.perf_counter()
        deterministic = mean_policy_return(
            model_act(self.model), self.task, self.observation,
            previous_action=self.previous_action,
        )  # fmt: skip
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(EVALUATION_SEED)
            stochastic = mean_policy_return(
                model_act(self.model, deterministic=False), self.task, self.observation,
                previous_action=self.previous_action,
            )  # fmt: skip
        self.eval_seconds += time.perf_counter() - start
        return deterministic, stochastic

    def training_return(self) -> float | None:
        """Mean return of the last 10 training episodes."""
        episodes = list(self.model.ep_info_buffer or [])[-10:]
        return float(np.mean([e["r"] for e in episodes])) if episodes else None

    def note(self, returns: tuple[float, float], value: float) -> bool:
        """Add a curve point with the (deterministic, stochastic) evaluation `returns`;
        whether `value` (the one of them the run scores) is a new best."""
        self.curve.append((self.steps, self.training_return(), *returns))
        if value > self.best_return:
            self.best_return = value
            self.best_parameters = copy.deepcopy(self.model.policy.state_dict())
            return True
        return False

    def use_best(self) -> None:
        """Load the best evaluated policy's parameters into the model (for distillation)."""
        if self.best_parameters is not None:
            self.model.policy.load_state_dict(self.best_parameters)

    def save_policy(self, path: Path) -> None:
        """The current policy as an SB3 archive (`PPO.load` / `RecurrentPPO.load` reads it),
        written through a temporary file, without the optimizer's moments.

        Adam's two moment estimates are twice the policy's size, and a saved policy is read
        to act or to be distilled, never to continue training (the checkpoints do that), so
        the archive holds an empty optimizer state: a third of the size, and `load` still
        works (Adam builds its state on its first step)."""
        temporary = path.with_name(path.stem + ".tmp.zip")
        optimizer = self.model.policy.optimizer
        moments = optimizer.state
        optimizer.state = defaultdict(dict)
        try:
            self.model.save(temporary)
        finally:
            optimizer.state = moments
        temporary.replace(path)

    def best_is_current(self) -> bool:
        """Whether the best evaluated parameters are the model's current ones."""
        best = self.best_parameters
        current = self.model.policy.state_dict()
        return (
            best is not None
            and best.keys() == current.keys()
            and all(torch.equal(best[name], current[name]) for name in current)
        )

    def steps_per_second(self, clock: str = "wall") -> float | None:
        """Environment steps per second of training (rollouts and updates, no evaluation),
        by the wall clock or (`clock="cpu"`) the process's CPU time."""
        seconds = self.train_seconds if clock == "wall" else self.train_cpu_seconds
        return self.steps / seconds if seconds > 0 else None

    def state(self) -> dict[str, Any]:
        """Everything `load_state` needs to continue exactly (tensors: save with torch)."""
        return {
            **training_state(self.model),
            "env": self.env.state_dict(),  # type: ignore[attr-defined]
            "curve": list(self.curve),
            "best_return": self.best_return,
            "best_parameters": self.best_parameters,
            "seconds": (self.train_seconds, self.train_cpu_seconds, self.eval_seconds),
        }

    def load_state(self, state: dict[str, Any]) -> None:
        restore_training_state(self.model, state)
        self.env.load_state_dict(state["env"])  # type: ignore[attr-defined]
        self.curve = [(int(n), t, float(d), float(s)) for n, t, d, s in state["curve"]]
        self.best_return = float(state["best_return"])
        self.best_parameters = state["best_parameters"]
        self.train_seconds, self.train_cpu_seconds, self.eval_seconds = state["seconds"]

    def curve_json(self) -> list[dict[str, Any]]:
        return [
            {"env_steps": n, "training_return": t, "evaluation_return": d,
             "stochastic_return": s}
            for n, t, d, s in self.curve
        ]  # fmt: skip


def set_threads(threads: int) -> None:
    """torch's intra-op threads (1 by default: the rollouts are many small forward passes)."""
    torch.set_num_threads(threads)
