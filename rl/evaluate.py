"""Evaluating a program on a task: the mean return over the suite's start configurations.

One call runs the program on every configuration in a single compiled batch
(`karel_lang.interpreter.run_batch`, with the task's step rule as the hook). The mean is the
returns summed left to right over the configurations, then divided by their number: the
reference's order, which decides whether a solved task scores exactly 1.0.

    >>> from karel_lang import parse
    >>> from rl.evaluate import evaluate
    >>> program = parse("DEF run m( WHILE c( frontIsClear c) w( move w) turnRight m)")
    >>> evaluate(program, "Maze", "lelis").mean_return
    0.0625

`Evaluator` binds a task once (start states, hook, semantics) and scores programs with the least
Python work, for synthesis loops; `evaluate` returns the full typed record.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from karel_lang.ast import ComposedProgram, Program
from karel_lang.errors import KarelValueError
from karel_lang.interpreter import (
    BatchResult,
    BoundBatch,
    CompiledProgram,
    TaskHook,
    Termination,
    WorldBatch,
    compile_program,
    run_batch,
)
from karel_lang.printer import to_line
from karel_lang.semantics import Semantics
from rl.tasks import StartStates, Task, get_task, start_states
from synth.api import SearchProblem

__all__ = ["Evaluation", "Evaluator", "evaluate", "mean_left_to_right", "resolve_task"]

AnyProgram = Program | ComposedProgram


def mean_left_to_right(values: Sequence[float] | np.ndarray) -> float:
    """The mean of `values`, summed left to right in float64 (not numpy's pairwise sum)."""
    total = 0.0
    for value in values:
        total += float(value)
    return total / len(values)


def resolve_task(task: str | Task, suite: str | None = None, **params: object) -> Task:
    """`task` as a `Task`: a name is looked up in `suite` (default hprl) with `params`."""
    if isinstance(task, Task):
        if params:
            raise KarelValueError("give task parameters either in get_task(...) or here, not both")
        if suite is not None and suite != task.suite:
            raise KarelValueError(
                f"task {task.describe()} is from suite {task.suite!r}, not {suite!r}"
            )
        return task
    return get_task(task, suite, **params)


@dataclass(frozen=True, slots=True, eq=False)
class Evaluation:
    """The outcome of evaluating one program on one task's configurations."""

    program: AnyProgram
    task: Task
    seeds: tuple[int, ...]
    """The configurations, in the order of the arrays below."""
    mean_return: float
    """The returns summed left to right, divided by their number."""
    returns: np.ndarray
    """float64 (N,): each configuration's return."""
    actions: np.ndarray
    """int64 (N,): actions executed per configuration."""
    calls: np.ndarray
    """int64 (N,): calls (actions + condition evaluations) per configuration."""
    reasons: tuple[Termination, ...]
    """Why each run ended."""
    semantics: Semantics

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (program in line form, reasons by name)."""
        return {
            "program": to_line(self.program),
            "task": self.task.name,
            "suite": self.task.suite,
            "params": dict(self.task.values),
            "seeds": list(self.seeds),
            "mean_return": self.mean_return,
            "returns": [float(r) for r in self.returns],
            "actions": [int(a) for a in self.actions],
            "calls": [int(c) for c in self.calls],
            "reasons": [reason.name.lower() for reason in self.reasons],
            "semantics": self.semantics.describe(),
        }


@dataclass(frozen=True, slots=True, eq=False)
class _Prepared:
    """What a batch run of one task needs, built once per (task, seeds, semantics)."""

    states: StartStates
    batch: WorldBatch
    tstate: np.ndarray
    params: np.ndarray
    hook: TaskHook
    semantics: Semantics


@lru_cache(maxsize=256)
def _prepare(task: Task, seeds: tuple[int, ...] | None, semantics: Semantics) -> _Prepared:
    states = start_states(task, seeds)
    # The interpreter copies what it mutates; writeable copies avoid a copy on every call.
    batch = WorldBatch(states.walls.copy(), states.markers.copy(), states.agents.copy())
    return _Prepared(states, batch, states.tstate.copy(), task.rule_params, task.hook, semantics)


def _seeds_for(task: Task, seeds: Sequence[int] | None, n_configs: int | None) -> tuple[int, ...]:
    if seeds is not None and n_configs is not None:
        raise KarelValueError("give seeds or n_configs, not both")
    if n_configs is not None:
        if isinstance(n_configs, bool) or not isinstance(n_configs, int) or n_configs < 1:
            raise KarelValueError(f"n_configs must be a positive integer, got {n_configs!r}")
        return tuple(range(n_configs))
    if seeds is None:
        return task.default_seeds
    return tuple(int(s) for s in seeds)  # start_states refuses an empty tuple


class Evaluator:
    """Scores programs on one task: `evaluator(program)` is the mean return.

    Args:
        task: a task name (looked up in `suite`) or a `Task`.
        suite: `hprl` (default) or `lelis`.
        seeds: the configurations (default: the suite's, 0..9 or 0..15).
        n_configs: shorthand for seeds 0..n_configs-1.
        semantics: execution rules replacing the task's (e.g. another budget).
        **params: task parameters (see `karel tasks`).
    """

    def __init__(
        self,
        task: str | Task,
        suite: str | None = None,
        *,
        seeds: Sequence[int] | None = None,
        n_configs: int | None = None,
        semantics: Semantics | None = None,
        **params: object,
    ) -> None:
        self.task = resolve_task(task, suite, **params)
        chosen = _seeds_for(self.task, seeds, n_configs)
        p = self._prepared = _prepare(self.task, chosen, semantics or self.task.semantics)
        # The evaluator's own bound batch (outputs and scratch are per instance, so two
        # evaluators of one task never share them).
        self._bound = BoundBatch(p.batch, p.semantics, p.hook, p.tstate, p.params)

    @property
    def seeds(self) -> tuple[int, ...]:
        return self._prepared.states.seeds

    @property
    def semantics(self) -> Semantics:
        return self._prepared.semantics

    @property
    def start_states(self) -> StartStates:
        return self._prepared.states

    @property
    def max_return(self) -> float:
        return self.task.max_return

    def search_problem(self) -> SearchProblem:
        """What a search strategy may know of this task, from the task table."""
        return SearchProblem(self.task.name, self.task.suite, self.max_return, self.task.spec.cem)

    @property
    def world_batch(self) -> WorldBatch:
        """The stacked start states the interpreter runs (never modified by a run)."""
        return self._prepared.batch

    @property
    def task_state(self) -> np.ndarray:
        """int64 (N, T): each configuration's initial task state (copied by every run)."""
        return self._prepared.tstate

    @property
    def task_params(self) -> np.ndarray:
        """int64 (P,): the step rule's parameters."""
        return self._prepared.params

    @property
    def hook(self) -> TaskHook:
        """The task's step rule as the interpreter's hook."""
        return self._prepared.hook

    def run(self, program: AnyProgram, *, trace: bool = False) -> BatchResult:
        """The interpreter's raw batch result (final worlds, counters, optional traces)."""
        p = self._prepared
        return run_batch(program, p.batch, p.semantics, p.hook, p.tstate, p.params, trace=trace)

    def __call__(self, program: AnyProgram) -> float:
        """The mean return of `program` over the configurations.

        The hot path of every search: one compiled-cache lookup and one kernel call on the
        bound batch, which sums the returns left to right in float64 and divides by their
        number, as `mean_left_to_right` does.
        """
        return self._bound.mean_return(compile_program(program))

    def returns_of(self, compiled: CompiledProgram) -> tuple[float, np.ndarray]:
        """The mean return and each configuration's return of a compiled program.

        For callers that compile without an AST (`karel_lang.interpreter.from_tokens`): one
        kernel call on the bound batch, the same figures `evaluate` reports.
        """
        return self._bound.mean_return(compiled), self._bound.returns()

    def evaluate(self, program: AnyProgram) -> Evaluation:
        """The full record: mean, per-configuration returns, actions, calls, reasons."""
        result = self.run(program)
        return Evaluation(
            program=program,
            task=self.task,
            seeds=self.seeds,
            mean_return=mean_left_to_right(result.returns),
            returns=result.returns,
            actions=result.actions,
            calls=result.calls,
            reasons=tuple(Termination(int(code)) for code in result.reasons),
            semantics=self.semantics,
        )


def evaluate(
    program: AnyProgram,
    task: str | Task,
    suite: str | None = None,
    *,
    seeds: Sequence[int] | None = None,
    n_configs: int | None = None,
    semantics: Semantics | None = None,
    **params: object,
) -> Evaluation:
    """Evaluate `program` (plain or composed) on `task`; see `Evaluator` for the arguments."""
    evaluator = Evaluator(
        task, suite, seeds=seeds, n_configs=n_configs, semantics=semantics, **params
    )
    return evaluator.evaluate(program)
