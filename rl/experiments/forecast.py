"""How long the cells a store lacks will take, judged by the like cells it holds.

A missing cell is expected to take the mean wall time of the done cells that differ from it
only in the seed. When none is done, it takes the longest of the done cells with the same
method, settings and budget on another task or suite, each scaled to its whole budget: a run
that solves its task stops early (a DRL cell that solved at its first evaluation spent 51,200
of its 2M steps) and one that does not spends the whole budget, so a done cell's time per unit
of budget times the budget is the likelier guess for a task not seen yet. When there is none
either, it has no estimate. Entries' labels play no part (two entries with the same settings
share their cells).
An interrupted search cell counts for the part of its budget its checkpoint has not spent
(`Store.progress`; a run that solves early stops sooner, so this is an upper bound like the
rest). The wall times are those the cells recorded, so they carry whatever load the machine had
then.
"""

from __future__ import annotations

import json
import statistics
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from rl.experiments.spec import Cell
from rl.experiments.store import Store

__all__ = ["Forecast", "forecast"]


@dataclass(frozen=True)
class Forecast:
    """The expected seconds of one worker for the cells not done yet."""

    seconds: float
    """Sum of the estimates of the cells that have one."""
    estimated: int
    """Cells with an estimate from the same entry and task."""
    rough: int
    """Cells estimated from the longest like cell on another task."""
    unknown: int
    """Cells with no like cell done to go by."""

    @property
    def cells(self) -> int:
        return self.estimated + self.rough + self.unknown

    def describe(self) -> str:
        """One line for `karel experiment status`."""
        if not self.cells:
            return "nothing left to run"
        known = self.estimated + self.rough
        if not known:
            return f"no estimate: none of the {self.cells} cells left has a like cell done"
        hours = self.seconds / 3600
        text = f"about {hours:.1f} hours of one worker for {known} of the {self.cells} cells left"
        notes = []
        if self.rough:
            notes.append(f"{self.rough} judged by the longest like cell on another task")
        if self.unknown:
            notes.append(f"{self.unknown} with no like cell done to go by")
        return text + (f" ({'; '.join(notes)})" if notes else "")


def _key(cell: Cell, *dropped: str) -> str:
    """What a cell is, whatever its seed, less the params `dropped`."""
    kept = {k: v for k, v in cell.across_seeds.items() if k not in dropped}
    return json.dumps([cell.kind, kept], sort_keys=True)


def _task_key(cell: Cell) -> str:
    return _key(cell)


def _entry_key(cell: Cell) -> str:
    return _key(cell, "suite", "task")


def _wall_time(record: dict[str, Any]) -> float | None:
    value = record.get("metrics", {}).get("wall_time")
    if value is None:
        value = record.get("provenance", {}).get("wall_time")
    return None if value is None else float(value)


def _whole_budget_time(record: dict[str, Any], seconds: float) -> float:
    """`seconds` scaled up to the cell's whole budget, where it stopped before spending it."""
    budget = record["cell"].get("params", {}).get("budget")
    spent = record.get("metrics", {}).get("evaluations")
    if not budget or not spent or spent >= budget:
        return seconds
    return seconds * budget / spent


def forecast(store: Store, cells: Iterable[Cell]) -> Forecast:
    """The expected time of the cells of `cells` that `store` does not hold as done."""
    by_task: dict[str, list[float]] = defaultdict(list)
    by_entry: dict[str, list[float]] = defaultdict(list)
    done: set[str] = set()
    for record in store.done_records():
        cell = Cell.from_json(record["cell"])
        done.add(record["cell"]["id"])
        seconds = _wall_time(record)
        if seconds is None or cell.kind == "aggregate":
            continue
        by_task[_task_key(cell)].append(seconds)
        by_entry[_entry_key(cell)].append(_whole_budget_time(record, seconds))
    seconds, estimated, rough, unknown = 0.0, 0, 0, 0
    for cell in cells:
        if cell.id in done:
            continue
        left = 1.0 - (store.progress(cell) or 0.0)
        if times := by_task.get(_task_key(cell)):
            seconds += left * statistics.fmean(times)
            estimated += 1
        elif times := by_entry.get(_entry_key(cell)):
            seconds += left * max(times)
            rough += 1
        else:
            unknown += 1
    return Forecast(seconds, estimated, rough, unknown)
