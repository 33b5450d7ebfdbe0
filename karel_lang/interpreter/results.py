"""What a run returns: the termination reason, counters, return, final world and optional trace.

Both interpreters return these records, so the differential tests compare them field by field
and every consumer (evaluator, dataset generator, CLI) reads one format.
"""

from __future__ import annotations

import enum
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from karel_lang.world import World

__all__ = ["BatchResult", "RunResult", "Termination", "Trace"]


class Termination(enum.IntEnum):
    """Why a run ended. When several apply at one step, the highest in this order wins:
    CRASH, TASK_DONE, BUDGET, ACTION_LIMIT (LOOP and FINISHED never coincide with another)."""

    FINISHED = 0
    """The program (the last sub-program of a composed one) reached its end."""
    BUDGET = 1
    """The call budget `max_calls` was crossed."""
    ACTION_LIMIT = 2
    """`max_actions` actions were executed."""
    CRASH = 3
    """An invalid action under a crash setting (blocked move, pick on 0, put at the cap)."""
    LOOP = 4
    """The WHILE repeat detector saw a WHILE loop start an iteration in a repeated state."""
    TASK_DONE = 5
    """The task's step rule returned done."""


@dataclass(frozen=True, slots=True, eq=False)
class Trace:
    """The steps of one run: one row per executed action, the state after it (and the task).

    `actions[t]` is the world action index (0 move, 1 turnLeft, 2 turnRight, 3 pickMarker,
    4 putMarker); `rewards[t]` the task's reward for that step; `agent[t]` = (row, col,
    direction), `markers[t]` and `walls[t]` the world after the action and the task's step rule.
    `programs[t]` is the index of the sub-program that executed the action (0 for a plain
    program).
    """

    actions: np.ndarray  # int8 (T,)
    rewards: np.ndarray  # float64 (T,)
    agent: np.ndarray  # int64 (T, 3)
    markers: np.ndarray  # int16 (T, H, W)
    walls: np.ndarray  # bool (T, H, W)
    programs: np.ndarray  # int16 (T,)

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    def world(self, step: int) -> World:
        """The world after action `step` (0-based)."""
        row, col, direction = (int(v) for v in self.agent[step])
        return World(self.walls[step].copy(), self.markers[step].copy(), row, col, direction)

    def worlds(self) -> Iterator[World]:
        """The world after each action, in order."""
        for step in range(len(self)):
            yield self.world(step)

    def equals(self, other: Trace) -> bool:
        """Exact equality of every array (rewards compared bit for bit)."""
        return all(
            np.array_equal(getattr(self, name), getattr(other, name))
            for name in ("actions", "rewards", "agent", "markers", "walls", "programs")
        )


@dataclass(frozen=True, slots=True, eq=False)
class RunResult:
    """The outcome of running a program on one world."""

    world: World
    """The final world (after the last executed action and the task's step rule)."""
    actions: int
    """Actions executed, over all sub-programs."""
    calls: int
    """Calls used (actions + condition evaluations, the crossing call included), summed over
    sub-programs."""
    reason: Termination
    """Why the run ended (for a composed program: why its last executed sub-program ended)."""
    ret: float
    """The return: the task's step rewards summed left to right (0.0 without a task)."""
    programs: int
    """Sub-programs started (1 for a plain program)."""
    tstate: np.ndarray
    """The task state array at the end (int64; empty without a task)."""
    trace: Trace | None = None
    """The steps, when a trace was requested."""

    def summary(self) -> str:
        """One line with the counters and the reason, for logs and the CLI."""
        return (
            f"reason={self.reason.name.lower()} actions={self.actions} calls={self.calls} "
            f"programs={self.programs} return={self.ret:g}"
        )


@dataclass(frozen=True, slots=True, eq=False)
class BatchResult:
    """The outcome of running one program on a batch of B worlds (arrays indexed by world)."""

    walls: np.ndarray
    """bool (B, H, W): final walls (tasks may change walls)."""
    markers: np.ndarray
    """int16 (B, H, W): final marker counts."""
    agent: np.ndarray
    """int64 (B, 3): final (row, col, direction)."""
    tstate: np.ndarray
    """int64 (B, T): final task states."""
    actions: np.ndarray
    """int64 (B,): actions executed."""
    calls: np.ndarray
    """int64 (B,): calls used."""
    reasons: np.ndarray
    """int64 (B,): `Termination` codes."""
    returns: np.ndarray
    """float64 (B,): returns."""
    programs: np.ndarray
    """int64 (B,): sub-programs started."""
    traces: tuple[Trace, ...] | None = None
    """One trace per world, when requested."""

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    def mean_return(self) -> float:
        """The mean return over the batch (the evaluation protocols' score)."""
        return float(self.returns.mean())

    def reason(self, index: int) -> Termination:
        return Termination(int(self.reasons[index]))

    def result(self, index: int) -> RunResult:
        """World `index`'s outcome as a `RunResult` (copies its arrays)."""
        row, col, direction = (int(v) for v in self.agent[index])
        world = World(self.walls[index].copy(), self.markers[index].copy(), row, col, direction)
        return RunResult(
            world=world,
            actions=int(self.actions[index]),
            calls=int(self.calls[index]),
            reason=self.reason(index),
            ret=float(self.returns[index]),
            programs=int(self.programs[index]),
            tstate=self.tstate[index].copy(),
            trace=None if self.traces is None else self.traces[index],
        )

    def results(self) -> list[RunResult]:
        return [self.result(i) for i in range(len(self))]
