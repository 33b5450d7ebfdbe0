"""Batches of start states, stacked for the compiled interpreter and cached per (task, seeds)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from karel_lang.errors import KarelValueError
from karel_lang.world import World
from rl.tasks._common import StartState
from rl.tasks.table import Task

__all__ = ["StartStates", "start_states"]


@dataclass(frozen=True, slots=True, eq=False)
class StartStates:
    """The start states of configurations `seeds` of `task`, as stacked read-only arrays.

    walls (N, H, W) bool; markers (N, H, W) int16; agents (N, 3) int64 rows of
    (row, col, direction); tstate (N, K) int64, each row a configuration's task-state vector
    (zero-padded to the longest). Runs copy what they mutate.
    """

    task: Task
    seeds: tuple[int, ...]
    walls: np.ndarray
    markers: np.ndarray
    agents: np.ndarray
    tstate: np.ndarray

    def __len__(self) -> int:
        return len(self.seeds)

    def state(self, index: int) -> StartState:
        """Configuration `index` (not its seed) as a `StartState` of fresh arrays."""
        row, col, direction = (int(v) for v in self.agents[index])
        return StartState(
            self.walls[index].copy(), self.markers[index].copy(), row, col, direction,
            self.tstate[index].copy(),
        )  # fmt: skip

    def world(self, index: int) -> World:
        """Configuration `index` as a `World`."""
        return self.state(index).world()


@lru_cache(maxsize=256)
def _cached(task: Task, seeds: tuple[int, ...]) -> StartStates:
    states = [task.generate(seed) for seed in seeds]
    width = max(len(s.tstate) for s in states)
    tstate = np.zeros((len(states), width), np.int64)
    for i, s in enumerate(states):
        tstate[i, : len(s.tstate)] = s.tstate
    batch = StartStates(
        task,
        seeds,
        np.stack([s.walls for s in states]).astype(bool),
        np.stack([s.markers for s in states]).astype(np.int16),
        np.array([[s.row, s.col, s.direction] for s in states], np.int64),
        tstate,
    )
    for array in (batch.walls, batch.markers, batch.agents, batch.tstate):
        array.setflags(write=False)
    return batch


def start_states(task: Task, seeds: Sequence[int] | None = None) -> StartStates:
    """The (cached) start states of `task` for `seeds` (default: the suite's evaluation set)."""
    chosen = task.default_seeds if seeds is None else tuple(int(s) for s in seeds)
    if not chosen:
        raise KarelValueError("evaluate on at least one configuration (seeds is empty)")
    return _cached(task, chosen)
