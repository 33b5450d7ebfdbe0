"""How long the cells a store lacks will take, judged by the cells of the same entry it holds.

A missing cell is expected to take the mean wall time of the done cells that differ from it
only in the seed (same entry label, kind, suite, task and budget); when none is done, the
longest of the done cells of the same entry and budget on other tasks (rougher: a run that
solves its task stops early, one that does not spends the whole budget, so the longest is
the likelier guess for a task not yet seen); when there is none either, it has no estimate.
An interrupted cell counts as a whole one (how far its checkpoint got is the strategy's own
business). The wall times are those the cells recorded, so they carry whatever load the
machine had then.
"""

from __future__ import annotations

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
    """Cells estimated from the longest cell of the same entry on other tasks."""
    unknown: int
    """Cells with no done cell of their entry to go by."""

    @property
    def cells(self) -> int:
        return self.estimated + self.rough + self.unknown

    def describe(self) -> str:
        """One line for `karel experiment status`."""
        if not self.cells:
            return "nothing left to run"
        known = self.estimated + self.rough
        if not known:
            return f"no estimate: none of the {self.cells} cells left has a done cell of its entry"
        hours = self.seconds / 3600
        text = f"about {hours:.1f} hours of one worker for {known} of the {self.cells} cells left"
        notes = []
        if self.rough:
            notes.append(f"{self.rough} judged by their entry's longest cell on another task")
        if self.unknown:
            notes.append(f"{self.unknown} with no done cell of their entry to go by")
        return text + (f" ({'; '.join(notes)})" if notes else "")


def _task_key(cell: Cell | dict[str, Any]) -> tuple[Any, ...]:
    kind, label, params = _parts(cell)
    return (kind, label, params.get("suite"), params.get("task"), _size(params))


def _entry_key(cell: Cell | dict[str, Any]) -> tuple[Any, ...]:
    kind, label, params = _parts(cell)
    return (kind, label, _size(params))


def _parts(cell: Cell | dict[str, Any]) -> tuple[str, str | None, dict[str, Any]]:
    if isinstance(cell, Cell):
        return cell.kind, cell.label, cell.params
    return cell["kind"], cell.get("label"), cell["params"]


def _size(params: dict[str, Any]) -> Any:
    """What sets a cell's length besides its task: the budget, or a VAE's latent and epochs."""
    return params.get("budget", (params.get("latent"), params.get("epochs")))


def _wall_time(record: dict[str, Any]) -> float | None:
    value = record.get("metrics", {}).get("wall_time")
    if value is None:
        value = record.get("provenance", {}).get("wall_time")
    return None if value is None else float(value)


def forecast(store: Store, cells: Iterable[Cell]) -> Forecast:
    """The expected time of the cells of `cells` that `store` does not hold as done."""
    by_task: dict[tuple[Any, ...], list[float]] = defaultdict(list)
    by_entry: dict[tuple[Any, ...], list[float]] = defaultdict(list)
    for record in store.done_records():
        seconds = _wall_time(record)
        if seconds is None or record["cell"]["kind"] == "aggregate":
            continue
        by_task[_task_key(record["cell"])].append(seconds)
        by_entry[_entry_key(record["cell"])].append(seconds)
    seconds, estimated, rough, unknown = 0.0, 0, 0, 0
    for cell in cells:
        if store.read_done(cell.id) is not None:
            continue
        if times := by_task.get(_task_key(cell)):
            seconds += statistics.fmean(times)
            estimated += 1
        elif times := by_entry.get(_entry_key(cell)):
            seconds += max(times)
            rough += 1
        else:
            unknown += 1
    return Forecast(seconds, estimated, rough, unknown)
