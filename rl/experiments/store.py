"""The results store: one folder per cell, and an SQLite index over the finished ones.

    STORE/
      index.sqlite             the index (rebuilt from the folders whenever it is opened)
      experiments/NAME.toml    the experiment files run into this store (the report's layout)
      cells/CELL_ID/
        cell.json              what the cell runs
        running.json           while a worker runs it (host, pid, start time)
        running.lock           the worker's lock on the cell (see `hold_cell`)
        run/ or model/         the strategy's run folder (checkpoint.json while it runs) or the
                               VAE's model folder (last.pt while it trains)
        result.json curve.json best.karel provenance.json
        done.json              written last, atomically: the cell counts as done only then

A worker holds an exclusive `flock` on the cell's `running.lock` while it runs the cell, so two
runs into one store (two terminals, or two machines on one shared filesystem with working
`flock`) never run the same cell: the second skips it. The kernel drops the lock when the
process ends, however it ends, so no stale lease has to be cleaned up.

A killed worker leaves no `done.json`, so its cell is never counted; its checkpoint lets the
next run resume it. The index is a cache of the `done.json` files: workers (on any node of a
cluster) only write their own cell folder, and the process that drives a run adds each record
as it arrives, so SQLite never sees concurrent writers from other machines.

Imported results (measured earlier and kept only as per-task summaries) are stored as
*aggregate* cells: a `done.json` whose cell kind is `aggregate`, with the mean, std and number
of seeds, and its source.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import sqlite3
from collections.abc import Iterable, Iterator
from contextlib import closing, contextmanager
from pathlib import Path
from typing import Any

from karel_lang.errors import KarelError
from karel_lang.fileio import atomic_write_json, atomic_write_text
from karel_lang.workers import pid_alive
from rl.experiments.spec import Cell, Experiment, load_experiment

__all__ = ["CellBusy", "CellState", "Store", "hold_cell"]

DONE_FILE = "done.json"
LEASE_FILE = "running.json"
LOCK_FILE = "running.lock"
INDEX_FILE = "index.sqlite"
CHECKPOINTS = ("run/checkpoint.json", "model/last.pt")
"""The files whose presence makes an unfinished cell interrupted (resumable), by cell kind."""

_COLUMNS = {
    "id": "TEXT PRIMARY KEY",
    "kind": "TEXT",  # search, vae or aggregate
    "label": "TEXT",
    "method": "TEXT",
    "suite": "TEXT",
    "task": "TEXT",
    "budget": "INTEGER",
    "seed": "INTEGER",
    "seeds": "TEXT",  # aggregates: the seeds summarised, as JSON
    "n": "INTEGER",  # runs behind the row: 1, or an aggregate's seed count
    "config": "TEXT",
    "latent": "INTEGER",
    "epochs": "INTEGER",
    "final_return": "REAL",
    "std_return": "REAL",
    "solved": "INTEGER",
    "evaluations": "REAL",
    "evaluations_to_solve": "REAL",
    "budget_unit": "TEXT",
    "executions": "REAL",  # program executions on one start state (one axis for all methods)
    "program_accuracy": "REAL",
    "execution_accuracy": "REAL",
    "wall_time": "REAL",
    "source": "TEXT",
    "git_commit": "TEXT",
    "finished": "TEXT",
}


class CellState:
    DONE = "done"
    RUNNING = "running"
    INTERRUPTED = "interrupted"  # a checkpoint is there: the next run resumes it
    MISSING = "missing"


class CellBusy(KarelError):
    """Another process is running the cell (it holds the cell's lock)."""


@contextmanager
def hold_cell(directory: Path) -> Iterator[None]:
    """Hold the lock of the cell in `directory` for the block; `CellBusy` if another process
    holds it. The lock file stays: removing it could let two processes lock two files."""
    directory.mkdir(parents=True, exist_ok=True)
    descriptor = os.open(directory / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise CellBusy(f"{directory.name}: another process is running this cell") from None
        yield
    finally:
        os.close(descriptor)  # closing the descriptor releases the lock


def _locked(directory: Path) -> bool:
    """Whether a process holds the lock of the cell in `directory` now."""
    try:
        descriptor = os.open(directory / LOCK_FILE, os.O_RDWR)
    except OSError:
        return False
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(descriptor)
    return False


def _row(record: dict[str, Any]) -> dict[str, Any]:
    """The index row of one done.json record."""
    cell = record["cell"]
    params = cell["params"]
    metrics = record.get("metrics", {})
    provenance = record.get("provenance", {})
    seeds = params.get("seeds")
    return {
        "id": cell["id"],
        "kind": cell["kind"],
        "label": cell.get("label"),
        "method": params.get("method", "vae" if cell["kind"] == "vae" else None),
        "suite": params.get("suite"),
        "task": params.get("task"),
        "budget": params.get("budget"),
        "seed": params.get("seed"),
        "seeds": None if seeds is None else json.dumps(seeds),
        "n": metrics.get("n", 1),
        "config": json.dumps(params.get("config", {}), sort_keys=True),
        "latent": params.get("latent"),
        "epochs": params.get("epochs"),
        "final_return": metrics.get("final_return"),
        "std_return": metrics.get("std_return"),
        "solved": metrics.get("solved"),
        "evaluations": metrics.get("evaluations"),
        "evaluations_to_solve": metrics.get("evaluations_to_solve"),
        "budget_unit": metrics.get("budget_unit"),
        "executions": metrics.get("executions"),
        "program_accuracy": metrics.get("program_accuracy"),
        "execution_accuracy": metrics.get("execution_accuracy"),
        "wall_time": metrics.get("wall_time"),
        "source": record.get("source"),
        "git_commit": provenance.get("git_commit"),
        "finished": provenance.get("finished"),
    }


class Store:
    """A results store rooted at a folder (created on first write)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    # -- folders ----------------------------------------------------------------------------

    @property
    def cells_dir(self) -> Path:
        return self.root / "cells"

    @property
    def experiments_dir(self) -> Path:
        return self.root / "experiments"

    def cell_dir(self, cell_id: str) -> Path:
        return self.cells_dir / cell_id

    def read_done(self, cell_id: str) -> dict[str, Any] | None:
        """The finished cell's record, or None (also for a damaged one, which then reruns)."""
        try:
            return json.loads((self.cell_dir(cell_id) / DONE_FILE).read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError, UnicodeDecodeError):
            return None

    def state(self, cell: Cell) -> str:
        return self.state_of(cell.id)

    def state_of(self, cell_id: str) -> str:
        """The `CellState` of the cell folder `cell_id` (missing if there is none)."""
        directory = self.cell_dir(cell_id)
        if self.read_done(cell_id) is not None:
            return CellState.DONE
        if _locked(directory):
            return CellState.RUNNING
        # A lease without the lock: a worker of another machine (whose lock this machine may
        # not see), or one whose process is gone.
        lease = directory / LEASE_FILE
        if lease.exists():
            try:
                holder = json.loads(lease.read_text(encoding="utf-8"))
                if holder.get("host") != socket.gethostname() or pid_alive(int(holder["pid"])):
                    return CellState.RUNNING
            except (OSError, json.JSONDecodeError, KeyError, ValueError, TypeError):
                pass
        if any((directory / name).exists() for name in CHECKPOINTS):
            return CellState.INTERRUPTED
        return CellState.MISSING

    def progress(self, cell: Cell) -> float | None:
        """How far an interrupted search cell's checkpoint got: its evaluations (in the
        budget's unit) over the cell's budget, in [0, 1]; None without such a checkpoint."""
        path = self.cell_dir(cell.id) / CHECKPOINTS[0]
        try:
            spent = float(json.loads(path.read_text(encoding="utf-8"))["evaluator"]["evaluations"])
            total = float(cell.params["budget"])
        except (OSError, json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError):
            return None
        return min(1.0, max(0.0, spent / total)) if total > 0 else None

    def done_records(self) -> Iterator[dict[str, Any]]:
        """Every finished cell's record (aggregates included), in folder-name order."""
        if not self.cells_dir.is_dir():
            return
        for directory in sorted(self.cells_dir.iterdir()):
            if directory.name.startswith("."):  # a merge's staging copy (rl.experiments.merge)
                continue
            record = self.read_done(directory.name)
            if record is not None:
                yield record

    def write_done(self, record: dict[str, Any]) -> None:
        """Mark a cell done (atomically), then add it to the index."""
        atomic_write_json(self.cell_dir(record["cell"]["id"]) / DONE_FILE, record)
        self.index_records([record])

    # -- experiments ------------------------------------------------------------------------

    def save_experiment(self, experiment: Experiment) -> None:
        """Keep the experiment file in the store: the report lays its tables out from it."""
        path = self.experiments_dir / f"{experiment.name}.toml"
        atomic_write_text(path, experiment.source)

    def experiments(self) -> list[Experiment]:
        if not self.experiments_dir.is_dir():
            return []
        found = [load_experiment(path) for path in self.experiments_dir.glob("*.toml")]
        return sorted(found, key=lambda experiment: (experiment.order, experiment.name))

    # -- the index --------------------------------------------------------------------------

    @property
    def index_path(self) -> Path:
        return self.root / INDEX_FILE

    def _connect(self) -> sqlite3.Connection:
        self.root.mkdir(parents=True, exist_ok=True)
        connection = sqlite3.connect(self.index_path, timeout=30)
        columns = ", ".join(f"{name} {kind}" for name, kind in _COLUMNS.items())
        connection.execute(f"CREATE TABLE IF NOT EXISTS cells ({columns})")
        return connection

    def index_records(self, records: Iterable[dict[str, Any]]) -> None:
        rows = [_row(record) for record in records]
        if not rows:
            return
        names = list(_COLUMNS)
        marks = ", ".join("?" for _ in names)
        try:
            with closing(self._connect()) as connection, connection:
                connection.executemany(
                    f"INSERT OR REPLACE INTO cells ({', '.join(names)}) VALUES ({marks})",
                    [[row[name] for name in names] for row in rows],
                )
        except sqlite3.Error as error:
            raise KarelError(f"{self.index_path}: cannot update the index: {error}") from None

    def reindex(self) -> int:
        """Rebuild the index from the cell folders; returns the number of finished cells."""
        records = list(self.done_records())
        try:
            with closing(self._connect()) as connection, connection:
                connection.execute("DELETE FROM cells")
        except sqlite3.Error as error:
            raise KarelError(f"{self.index_path}: cannot rebuild the index: {error}") from None
        self.index_records(records)
        return len(records)

    def query(self, sql: str, parameters: tuple[Any, ...] = ()) -> list[dict[str, Any]]:
        """Rows of an SQL query on the index (table `cells`), as dicts."""
        with closing(self._connect()) as connection:
            connection.row_factory = sqlite3.Row
            return [dict(row) for row in connection.execute(sql, parameters)]

    def frame(self) -> Any:
        """The index as a pandas DataFrame (pandas is needed only here)."""
        import pandas as pd

        with closing(self._connect()) as connection:
            return pd.read_sql_query("SELECT * FROM cells", connection)
