"""The shared, budgeted evaluator that every synthesis strategy calls.

Strategies never run the interpreter themselves: they ask this evaluator for the return of a
program. It counts every evaluation toward the budget (cache hits included, as the reference's
accounting does), caches returns by program value, records the best program and the
best-so-far history, and ends the search — by raising `SearchFinished` right after the
evaluation that spent the budget or reached the task's maximum return — so that budgets are
comparable across methods.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from karel_lang.ast import ComposedProgram, Program
from karel_lang.parser import parse_any
from karel_lang.printer import to_line

__all__ = ["BudgetedEvaluator", "EvaluatorState", "SearchFinished"]

# How far (relative) a return may be from the task's maximum and still be the maximum: far
# above double rounding (1e-16 a term), far below any reward step of a task (1/36 at least).
_ROUNDING = 1e-9

AnyProgram = Program | ComposedProgram


class SearchFinished(Exception):
    """Raised by the evaluator when the budget is spent or the maximum return is reached."""


@dataclass
class EvaluatorState:
    """What a checkpoint keeps of the evaluator (the cache is rebuilt: returns are pure)."""

    evaluations: int = 0
    best_program: str | None = None
    best_return: float = float("-inf")
    history: list[tuple[int, float]] = field(default_factory=list)

    def to_json(self) -> dict:
        return {
            "evaluations": self.evaluations,
            "best_program": self.best_program,
            "best_return": self.best_return,
            "history": [list(point) for point in self.history],
        }

    @classmethod
    def from_json(cls, data: dict) -> EvaluatorState:
        return cls(
            evaluations=int(data["evaluations"]),
            best_program=data["best_program"],
            best_return=float(data["best_return"]),
            history=[(int(n), float(r)) for n, r in data["history"]],
        )


class BudgetedEvaluator:
    """Scores programs with `score`, under a budget of `budget` evaluations.

    Args:
        score: the task's mean return of a program (deterministic).
        budget: the number of evaluations the search may spend.
        max_return: the task's maximum return; reaching it ends the search.
        cache_size: how many distinct programs' returns to keep (0 disables the cache).
    """

    def __init__(
        self,
        score: Callable[[AnyProgram], float],
        budget: int,
        *,
        max_return: float = 1.0,
        cache_size: int = 1_000_000,
    ) -> None:
        if budget < 1:
            raise ValueError(f"budget must be at least 1 evaluation, got {budget}")
        self._score = score
        self.budget = budget
        self.max_return = max_return
        self._cache: dict[AnyProgram, float] = {}
        self._cache_size = cache_size
        self._best: AnyProgram | None = None
        self.state = EvaluatorState()
        self.cache_hits = 0
        self.last_value: float | None = None
        """The return of the last program scored (or policy recorded), also when that call
        raised SearchFinished (for a strategy that records what its last program scored)."""

    @property
    def evaluations(self) -> int:
        return self.state.evaluations

    @property
    def remaining(self) -> int:
        return self.budget - self.state.evaluations

    @property
    def best_return(self) -> float:
        return self.state.best_return

    @property
    def best_program(self) -> AnyProgram | None:
        if self._best is None and self.state.best_program is not None:
            self._best = parse_any(self.state.best_program)
        return self._best

    @property
    def finished(self) -> bool:
        return self.state.evaluations >= self.budget or self.state.best_return >= self.max_return

    def __call__(self, program: AnyProgram, *, cost: int = 1) -> float:
        """The return of `program`; counts `cost` evaluations (default one; an RL strategy,
        whose budget is macro steps, scores its policy's program at the cost of the macro
        steps that trained it since its last score). Raises SearchFinished when done."""
        if self.finished:
            raise SearchFinished
        value = self._cache.get(program)
        if value is None:
            value = self._settled(float(self._score(program)))
            if len(self._cache) < self._cache_size:
                self._cache[program] = value
        else:
            self.cache_hits += 1
        self.last_value = value
        state = self.state
        state.evaluations += cost
        if value > state.best_return:
            state.best_return = value
            state.best_program = to_line(program)
            state.history.append((state.evaluations, value))
            self._best = program
        if self.finished:
            raise SearchFinished
        return value

    def _settled(self, value: float) -> float:
        """`value`, or the task's maximum when it is within float rounding of it.

        Returns are sums of float rewards (eleven rewards of 1/11 add up to
        1.0000000000000002), so a solved task may score a hair above or below its maximum;
        the best return never exceeds the maximum and "solved" does not depend on the order
        of additions.
        """
        top = self.max_return
        if math.isfinite(top) and abs(value - top) <= _ROUNDING * max(1.0, abs(top)):
            return top
        return value

    def spend(self, units: int) -> None:
        """Count `units` of budget spent outside program evaluations (an RL strategy's macro
        steps). Raises SearchFinished when that spends the budget."""
        if units < 0:
            raise ValueError(f"cannot spend a negative budget ({units})")
        self.state.evaluations += int(units)
        if self.finished:
            raise SearchFinished

    def record(self, value: float, *, cost: int = 0) -> float:
        """Count a return that no program of this search gave, spending `cost` units: a
        policy's (a deep-RL baseline's network or decision tree, evaluated on the task's
        configurations by the caller). It enters the best return and the history as a
        program's would, with no best program: a search either scores programs or records
        policies, so that best.karel always holds the best return. Returns the settled
        value; raises SearchFinished when done."""
        if cost < 0:
            raise ValueError(f"cannot spend a negative budget ({cost})")
        if self.state.best_program is not None:
            raise ValueError("this search scores programs; record() is for searches that don't")
        if self.finished:
            raise SearchFinished
        value = self._settled(float(value))
        self.last_value = value
        state = self.state
        state.evaluations += int(cost)
        if value > state.best_return:
            state.best_return = value
            state.history.append((state.evaluations, value))
        if self.finished:
            raise SearchFinished
        return value

    def evaluate_all(self, programs: Iterable[AnyProgram]) -> list[float]:
        """Returns of several programs in order (stops with SearchFinished like `__call__`)."""
        return [self(program) for program in programs]

    def restore(self, state: EvaluatorState) -> None:
        """Continue from a checkpointed state."""
        self.state = state
        self._best = None
