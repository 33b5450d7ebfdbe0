"""`viper`: a decision tree distilled from a trained DRL policy (Bastani et al. 2018).

The teacher is a `drl` policy (PPO on the grid): the best policy of a finished `drl` run
(`--teacher DIR`), or one this run trains first for `--teacher-steps` environment steps with
`drl`'s settings (the same seed gives the same teacher as the `drl` run of that seed), keeping
its best evaluated parameters, as "the best DRL policy" of the paper.

Then DAgger with Q-weighted resampling (VIPER's Q-DAgger), one iteration per strategy step:

1. roll out `--rollout-steps` environment steps on random configurations with the teacher
   (first iteration) or the last tree (later ones), in `--rollout-envs` environments;
2. label every visited state with the teacher's most likely action and weigh it by
   l(s) = max_a Q(s, a) - min_a Q(s, a), VIPER's loss bound for a wrong action. The teacher is
   an actor-critic, not a Q-network, so Q comes from one exact step of the simulator and the
   teacher's critic: Q(s, a) = r(s, a) + gamma * V(s') (V(s') = 0 where the episode ends),
   computed for all 5 actions with `KarelVecEnv.peek` (those lookahead transitions are
   reported, not charged to the budget: they stand in for a Q-network's output);
3. aggregate the states with every earlier iteration's, draw `--max-samples` of them with
   probability proportional to l(s), and fit a scikit-learn `DecisionTreeClassifier`
   (`--max-depth`, 0: unlimited) on their features: the 5 perceptions (`--features
   perceptions`, default) or the raw grid (`grid`);
4. score it: a perception tree becomes a Karel program (`rl.baselines.tree_program`), scored
   by the shared evaluator on the suite's configurations, so `best.karel` is VIPER's row as a
   program; a grid tree is scored as a policy (one episode per configuration). The report has
   both the tree's return as a policy and its program's.

The budget is in environment steps: the teacher's training (when it is trained here) plus the
rollouts; it must leave room for at least one iteration. The best tree (by its scored return)
is `best_tree.pkl` (pickle of the sklearn estimator); the report gives its depth and leaves.
"""

from __future__ import annotations

import json
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from karel_lang.config import option
from karel_lang.errors import KarelError, KarelValueError
from karel_lang.printer import to_line
from karel_lang.vocab import HPRL, LEAPS
from rl.baselines.agents import mean_policy_return, settings_for
from rl.baselines.drl import BEST_POLICY, EVAL_POLICIES
from rl.baselines.trainer import PolicyTrainer, set_threads
from rl.baselines.tree_program import tree_program
from rl.evaluate import resolve_task
from rl.sb3_state import load_blob, save_numbered_blob
from rl.vec_env import KarelVecEnv
from synth.api import Strategy
from synth.evaluator import SearchFinished

__all__ = ["FEATURES", "Viper"]

FEATURES = ("perceptions", "grid")
BEST_TREE = "best_tree.pkl"
# Repeat counts of the exported program per suite: the vocabulary its programs are written in.
_COUNTS = {"hprl": HPRL.counts, "lelis": LEAPS.counts}


class Viper(Strategy):
    """VIPER: Q-DAgger from a DRL teacher into a decision tree; budget in environment steps."""

    name = "viper"

    @dataclass(frozen=True)
    class Config:
        teacher: str = option(
            "", "a finished drl run directory whose best policy is the teacher (empty: train "
            "one in this run first)",
        )  # fmt: skip
        teacher_steps: int = option(
            2_000_000, "environment steps of the teacher trained in this run", minimum=1
        )
        agent_preset: str = option(
            "paper", "PPO hyper-parameters: paper (the papers' PPO, library defaults; see "
            "rl.baselines.agents) or fast (this project's CPU setting)",
        )  # fmt: skip
        n_envs: int = option(0, "environments stepped together (0: the preset's)", minimum=0)
        eval_every: int = option(
            50_000, "environment steps between evaluations on the suite's configurations",
            minimum=1,
        )  # fmt: skip
        eval_policy: str = option(
            "deterministic", "the policy whose evaluation return the run scores: "
            "deterministic (most likely action) or stochastic (sampled, fixed seed); the curve "
            "has both",
        )  # fmt: skip
        threads: int = option(1, "torch threads", minimum=1)
        rollout_steps: int = option(
            20_000, "VIPER: environment steps of rollouts per DAgger iteration", minimum=1
        )
        rollout_envs: int = option(16, "VIPER: environments of the rollouts", minimum=1)
        max_samples: int = option(
            20_000, "VIPER: states drawn (Q-weighted) to fit each tree", minimum=1
        )
        max_depth: int = option(0, "VIPER: tree depth limit (0: none)", minimum=0)
        features: str = option(
            "perceptions", "VIPER: what the tree tests: perceptions (exported as a program) or "
            "grid (the raw grid cells; scored as a policy)",
        )  # fmt: skip

    # -- set-up ----------------------------------------------------------------------------

    def start(self) -> None:
        self._build(int(self.rng.integers(2**31 - 1)))

    def _check(self) -> None:
        c = self.config
        if c.features not in FEATURES:
            raise KarelValueError(f"features must be one of {', '.join(FEATURES)}: {c.features!r}")
        if c.eval_policy not in EVAL_POLICIES:
            raise KarelValueError(
                f"eval_policy must be one of {', '.join(EVAL_POLICIES)}: {c.eval_policy!r}"
            )
        needed = c.rollout_steps + (0 if c.teacher else c.teacher_steps)
        if self.evaluate.budget < needed:
            raise KarelValueError(
                f"viper's budget ({self.evaluate.budget:,} environment steps) must cover the "
                f"teacher's training ({0 if c.teacher else c.teacher_steps:,}) and at least "
                f"one DAgger iteration ({c.rollout_steps:,}); raise --budget to {needed:,}"
            )

    def _build(self, seed: int) -> None:
        self._check()
        set_threads(self.config.threads)
        self.seed = seed
        self.task = resolve_task(self.problem.task, self.problem.suite)
        settings = settings_for(self.config.agent_preset, False, self.config.n_envs)
        self.trainer = PolicyTrainer(
            self.task, settings, recurrent=False, observation="grid", seed=seed
        )
        self.phase = "teacher"
        self.next_eval = self.config.eval_every
        if self.config.teacher:
            self._load_teacher(Path(self.config.teacher))
            self.phase = "dagger"
        self.env = KarelVecEnv(self.task, n_envs=self.config.rollout_envs, seed=seed + 1)
        self.observations = self.env.reset()
        self.features: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.weights: list[np.ndarray] = []
        self.tree: Any = None
        self.best_tree: Any = None
        self.best_value = float("-inf")
        self.iterations: list[dict[str, Any]] = []
        self.rollout_steps = 0
        self.lookahead_steps = 0
        self.saves = 0

    def _load_teacher(self, directory: Path) -> None:
        result_path = directory / "result.json"
        try:
            result = json.loads(result_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as error:
            raise KarelError(f"--teacher {directory}: no finished run there ({error})") from None
        if result.get("method") != "drl":
            raise KarelError(
                f"--teacher {directory}: a {result.get('method')!r} run; VIPER distils a drl "
                "policy (PPO on the grid)"
            )
        if (result.get("task"), result.get("suite")) != (self.task.name, self.task.suite):
            raise KarelError(
                f"--teacher {directory}: trained on {result.get('task')} "
                f"({result.get('suite')}), not on {self.task.name} ({self.task.suite})"
            )
        policy = directory / BEST_POLICY
        if not policy.exists():
            raise KarelError(f"--teacher {directory}: {BEST_POLICY} is missing")
        from stable_baselines3 import PPO

        loaded = PPO.load(policy, device="cpu")
        self.trainer.model.policy.load_state_dict(loaded.policy.state_dict())
        self.teacher_source = str(directory)

    # -- the teacher -----------------------------------------------------------------------

    def _teacher_step(self) -> None:
        trainer = self.trainer
        done = trainer.train()
        finished = trainer.steps >= self.config.teacher_steps
        if trainer.steps >= self.next_eval or finished:
            while self.next_eval <= trainer.steps:
                self.next_eval += self.config.eval_every
            returns = trainer.evaluate()
            value = returns[0] if self.config.eval_policy == "deterministic" else returns[1]
            trainer.note(returns, value)
            finished = finished or value >= self.problem.max_return
        if finished:
            trainer.use_best()
            self.phase = "dagger"
        self.evaluate.spend(done)

    @torch.no_grad()
    def _teacher(self, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The teacher's most likely actions and its critic's values at `grid` observations."""
        policy = self.trainer.model.policy
        policy.set_training_mode(False)
        # One pass through the shared features: the mode of the action distribution (its
        # most likely action) and the critic's value.
        actions, values, _ = policy(torch.as_tensor(grid), deterministic=True)
        return actions.numpy(), values.flatten().numpy().astype(np.float64)

    # -- DAgger ----------------------------------------------------------------------------

    def _features(self) -> np.ndarray:
        if self.config.features == "perceptions":
            return self.env.observe("perceptions")
        return self.observations.reshape(self.env.num_envs, -1).astype(np.int8)

    def _weights(self) -> np.ndarray:
        """l(s) = max_a Q(s, a) - min_a Q(s, a) at the environments' current states."""
        gamma = self.trainer.settings.gamma
        n = self.env.num_envs
        peeks = [self.env.peek(np.full(n, action), "grid") for action in range(5)]
        _, values = self._teacher(np.concatenate([p.observations for p in peeks]))
        q = np.empty((n, 5))
        for action, peek in enumerate(peeks):
            after = values[action * n : (action + 1) * n]
            q[:, action] = peek.rewards + gamma * np.where(peek.terminated, 0.0, after)
        self.lookahead_steps += 5 * n
        return q.max(axis=1) - q.min(axis=1)

    def _rollout(self) -> int:
        """One iteration's states, labels and weights; the environment steps taken."""
        steps = 0
        student = self.tree if self.iterations else None
        while steps < self.config.rollout_steps:
            features = self._features()
            labels, _ = self._teacher(self.observations)
            self.features.append(features)
            self.labels.append(labels)
            self.weights.append(self._weights())
            actions = labels if student is None else student.predict(features)
            stepped, _, _, _ = self.env.step(np.asarray(actions, np.int64))
            self.observations = np.asarray(stepped)
            steps += self.env.num_envs
        self.rollout_steps += steps
        return steps

    def _fit(self) -> Any:
        from sklearn.tree import DecisionTreeClassifier

        features = np.concatenate(self.features)
        labels = np.concatenate(self.labels)
        weights = np.concatenate(self.weights)
        total = weights.sum()
        p = weights / total if total > 0 else None
        chosen = self.rng.choice(len(labels), size=self.config.max_samples, p=p)
        tree = DecisionTreeClassifier(
            max_depth=self.config.max_depth or None,
            random_state=int(self.rng.integers(2**31 - 1)),
        )
        tree.fit(features[chosen], labels[chosen])
        return tree

    def _tree_return(self, tree: Any) -> float:
        observation = self.config.features

        def act(observations: np.ndarray, state: Any, starts: np.ndarray) -> tuple[Any, Any]:
            flat = observations.reshape(observations.shape[0], -1)
            return tree.predict(flat), None

        return mean_policy_return(act, self.task, observation)

    def _dagger_step(self) -> None:
        steps = self._rollout()
        tree = self.tree = self._fit()
        tree_return = self._tree_return(tree)
        record: dict[str, Any] = {
            "iteration": len(self.iterations),
            "env_steps": self.evaluate.evaluations + steps,
            "dataset": int(sum(len(x) for x in self.labels)),
            "depth": int(tree.get_depth()),
            "leaves": int(tree.get_n_leaves()),
            "tree_return": tree_return,
            "program": None,
            "program_return": None,
        }
        self.iterations.append(record)
        if self.config.features == "perceptions":
            program = tree_program(
                tree, self.task.spec.suite_spec.max_episode_steps, _COUNTS[self.task.suite]
            )
            record["program"] = to_line(program)
            finished = False
            try:  # the rollout's steps are this evaluation's cost
                value = self.evaluate(program, cost=steps)
            except SearchFinished:  # solved, or the budget is spent: record it first
                if self.evaluate.last_value is None:  # it ended before scoring the program
                    raise
                value, finished = self.evaluate.last_value, True
            record["program_return"] = value
            self._keep(tree, value)
            if finished:
                raise SearchFinished
        else:
            self._keep(tree, tree_return)
            self.evaluate.record(tree_return, cost=steps)

    def _keep(self, tree: Any, value: float) -> None:
        if value > self.best_value:
            self.best_value = value
            self.best_tree = tree
            if self.workdir is not None:
                path = Path(self.workdir) / BEST_TREE
                path.with_suffix(".tmp").write_bytes(pickle.dumps(tree))
                path.with_suffix(".tmp").replace(path)

    def step(self) -> None:
        if self.phase == "teacher":
            self._teacher_step()
        else:
            self._dagger_step()

    # -- reporting and checkpoints ---------------------------------------------------------

    def progress(self) -> dict[str, str]:
        if self.phase == "teacher":
            value = self.trainer.training_return()
            return {"teacher": f"{value:.3f}"} if value is not None else {"teacher": "-"}
        if not self.iterations:
            return {}
        last = self.iterations[-1]
        return {"depth": str(last["depth"]), "tree": f"{last['tree_return']:.3f}"}

    def report(self) -> dict[str, Any]:
        best = max(
            self.iterations,
            key=lambda r: r["program_return"] if r["program_return"] is not None else
            r["tree_return"],
            default=None,
        )  # fmt: skip
        trainer = self.trainer
        return {
            "budget_unit": "env steps",
            "features": self.config.features,
            "tree": BEST_TREE if self.workdir is not None and self.best_tree is not None else None,
            "depth": None if best is None else best["depth"],
            "leaves": None if best is None else best["leaves"],
            "tree_return": None if best is None else best["tree_return"],
            "program_return": None if best is None else best["program_return"],
            "iterations": self.iterations,
            "teacher": {
                "source": getattr(self, "teacher_source", "trained in this run"),
                "env_steps": trainer.steps,
                "best_return": trainer.best_return if trainer.curve else None,
                "curve": trainer.curve_json(),
                "env_steps_per_s": trainer.steps_per_second(),
            },
            "rollout_steps": self.rollout_steps,
            "lookahead_steps": self.lookahead_steps,
            "note": "best_return: the best tree's exported program on the suite's evaluation "
            "configurations (features=perceptions) or the tree as a policy (features=grid); "
            "tree_return: the tree played as a policy for one episode per configuration; "
            "depth: sklearn's tree depth; lookahead_steps: simulated one-step transitions for "
            "the Q-weights, not counted in the budget",
        }

    def state_dict(self) -> dict[str, Any]:
        if self.workdir is None:
            return {}
        self.saves += 1
        blob = {
            "trainer": self.trainer.state(),
            "env": self.env.state_dict(),
            "observations": self.observations,
            "features": self.features,
            "labels": self.labels,
            "weights": self.weights,
            "tree": self.tree,
            "best_tree": self.best_tree,
        }
        name = save_numbered_blob(Path(self.workdir), "viper", self.saves, blob)
        return {
            "file": name, "saves": self.saves, "seed": self.seed, "phase": self.phase,
            "next_eval": self.next_eval, "best_value": self.best_value,
            "iterations": self.iterations, "rollout_steps": self.rollout_steps,
            "lookahead_steps": self.lookahead_steps,
        }  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if not state:
            return
        if self.workdir is None:
            raise KarelError("resuming a viper run needs its run directory")
        self._build(int(state["seed"]))
        blob = load_blob(Path(self.workdir) / state["file"])
        # In the DAgger phase the saved parameters are the teacher's (the best ones).
        self.trainer.load_state(blob["trainer"])
        self.env.load_state_dict(blob["env"])
        self.observations = blob["observations"]
        self.features, self.labels, self.weights = blob["features"], blob["labels"], blob["weights"]
        self.tree, self.best_tree = blob["tree"], blob["best_tree"]
        self.phase = state["phase"]
        self.next_eval = int(state["next_eval"])
        self.best_value = float(state["best_value"])
        self.iterations = list(state["iterations"])
        self.rollout_steps = int(state["rollout_steps"])
        self.lookahead_steps = int(state["lookahead_steps"])
        self.saves = int(state["saves"])
