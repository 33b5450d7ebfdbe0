"""Running an experiment's missing cells: a local process pool, or Ray tasks on a cluster.

Both backends call `rl.experiments.cells.run_cell` once per cell and hand each finished record
to the store's index in this (the driving) process, with a progress bar over cells. A cell
that requires others (a VIPER cell its teacher's) starts only once they are done. A cell that
another run into the same store is running (`rl.experiments.store.hold_cell`) is skipped, with
the cells that require it, and reported as such, not as failed. Cells are
independent and idempotent (a done cell is returned, an interrupted one resumes from its
checkpoint), so Ray may retry a cell whose worker was lost.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass, field
from functools import partial
from typing import Any

from tqdm import tqdm

from karel_lang.errors import KarelError
from karel_lang.workers import worker_pool
from rl.experiments.cells import run_cell
from rl.experiments.spec import Cell
from rl.experiments.store import CellBusy, Store

__all__ = ["BACKENDS", "RunOptions", "run_cells"]

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class RunOptions:
    """How `karel experiment run` runs the missing cells."""

    backend: str = "local"
    workers: int | None = None  # local: processes; ray: CPUs of a local instance
    address: str | None = None  # ray: a running cluster (`ray start --head`); None: local
    retries: int = 3  # ray: times a cell is retried after its worker dies
    progress: bool = True


@dataclass(frozen=True)
class RunSummary:
    ran: int
    failed: list[tuple[str, str]]
    busy: list[tuple[str, str]] = field(default_factory=list)
    """Cells left to another run: (cell id, why)."""


class _Releases:
    """Hands out the cells of a run in their order, each once the cells it requires are done,
    and keeps the run's failures, the cells left to another run, and the progress bar.

    A cell whose required cell failed, or is neither done nor part of this run, is not handed
    out: it goes into `failed` with the reason it cannot run. One whose required cell another
    run holds goes into `busy`, as that cell does."""

    def __init__(self, store: Store, cells: Sequence[Cell], bar: tqdm) -> None:
        self.store = store
        self.waiting = list(cells)
        self.in_run = {cell.id for cell in cells}
        self.broken: set[str] = set()
        self.failed: list[tuple[str, str]] = []
        self.busy: list[tuple[str, str]] = []
        self.elsewhere: set[str] = set()
        self.bar = bar

    def settle(
        self, cell: Cell, record: Callable[[], Any], on_done: Callable[[dict], None]
    ) -> None:
        """Hand a finished cell's record (`record()` raises if the cell failed) to `on_done`."""
        try:
            on_done(record())
        except CellBusy:
            self._leave(cell.id, "another run is running it")
        except Exception as error:  # one bad cell does not stop the others
            self._fail(cell.id, f"{type(error).__name__}: {error}")
        self.in_run.discard(cell.id)
        self.bar.update(1)

    def _fail(self, cell_id: str, reason: str) -> None:
        self.failed.append((cell_id, reason))
        self.broken.add(cell_id)

    def _leave(self, cell_id: str, reason: str) -> None:
        self.busy.append((cell_id, reason))
        self.elsewhere.add(cell_id)

    def close(self) -> None:
        """Once nothing runs: the cells still waiting fail (none do, unless the cells require
        one another in a cycle)."""
        for cell in self.waiting:
            self._fail(cell.id, "the cells it requires never ran")
        self.waiting = []

    def release(self) -> list[Cell]:
        """The cells that may start now (those that never can go into `failed` or `busy`)."""
        ready: list[Cell] = []
        still: list[Cell] = []
        for cell in self.waiting:
            verdict = self._verdict(cell)
            if verdict == "ready":
                ready.append(cell)
            elif verdict == "waits":
                still.append(cell)
            else:
                self.in_run.discard(cell.id)
                self.bar.update(1)
        self.waiting = still
        return ready

    def _verdict(self, cell: Cell) -> str:
        """One of "ready", "waits" (a cell it requires is still part of this run) and
        "dropped" (it went into `failed` or `busy`)."""
        waits = False
        for required in cell.requires:
            if self.store.read_done(required) is not None:
                continue
            if required in self.elsewhere:
                self._leave(cell.id, f"it requires {required}, which another run is running")
            elif required in self.broken:
                self._fail(cell.id, f"the cell it requires, {required}, failed")
            elif required in self.in_run:
                waits = True
                continue
            else:
                self._fail(
                    cell.id,
                    f"it requires cell {required}, which is not done and not part of this run "
                    "(run that cell's entry first, or drop --only/--task)",
                )
            return "dropped"
        return "waits" if waits else "ready"


def _bar(total: int, options: RunOptions) -> tqdm:
    return tqdm(
        total=total, unit="cell", desc="cells", disable=not options.progress, file=sys.stderr
    )


def _run_local(
    store: Store, cells: Sequence[Cell], options: RunOptions, on_done: Callable[[dict], None]
) -> _Releases:
    workers = options.workers or os.cpu_count() or 1
    bar = _bar(len(cells), options)
    # On Ctrl-C or SIGTERM each running cell saves its checkpoint and queued ones never start
    # (karel_lang.workers).
    releases = _Releases(store, cells, bar)
    try:
        with worker_pool(min(workers, len(cells))) as pool:
            pending: dict[Future, Cell] = {}

            def submit() -> None:
                for cell in releases.release():
                    pending[pool.submit(run_cell, str(store.root), cell.to_json(), "local")] = cell

            submit()
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    releases.settle(pending.pop(future), future.result, on_done)
                submit()
            releases.close()
    finally:
        bar.close()
    return releases


def _run_ray(
    store: Store, cells: Sequence[Cell], options: RunOptions, on_done: Callable[[dict], None]
) -> _Releases:
    try:
        import ray
    except ImportError:
        raise KarelError(
            "the ray backend needs Ray: pip install 'karel-prl[ray]' (or pip install ray)"
        ) from None
    started_here = not ray.is_initialized()
    if started_here:
        if options.address is not None:
            ray.init(address=options.address, log_to_driver=False)
        else:
            # address="local": a new instance of our own, never a cluster that another process
            # happens to have started on this machine (plain ray.init() would join it).
            ray.init(
                address="local",
                num_cpus=options.workers,
                include_dashboard=False,
                log_to_driver=False,
            )
    task = ray.remote(num_cpus=1, max_retries=options.retries, retry_exceptions=False)(run_cell)
    root = str(store.root.resolve())
    pending: dict[Any, Cell] = {}
    bar = _bar(len(cells), options)
    releases = _Releases(store, cells, bar)

    def submit() -> None:
        for cell in releases.release():
            pending[task.remote(root, cell.to_json(), "ray")] = cell

    try:
        submit()
        while pending:
            finished, _ = ray.wait(list(pending), num_returns=1)
            for ref in finished:
                releases.settle(pending.pop(ref), partial(ray.get, ref), on_done)
            submit()
        releases.close()
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref)
        raise
    finally:
        bar.close()
        if started_here:
            ray.shutdown()
    return releases


def run_cells(store: Store, cells: Sequence[Cell], options: RunOptions) -> RunSummary:
    """Run `cells` (those not done) on the chosen backend; each record goes into the index."""
    if options.backend not in BACKENDS:
        raise KarelError(f"unknown backend {options.backend!r} (choose {', '.join(BACKENDS)})")
    if options.address is not None and options.backend != "ray":
        raise KarelError("--address is the address of a Ray cluster; add --backend ray")
    todo = [cell for cell in cells if store.read_done(cell.id) is None]
    if not todo:
        return RunSummary(0, [])
    ran = 0

    def on_done(record: dict[str, Any]) -> None:
        nonlocal ran
        store.index_records([record])
        ran += 1

    runner = _run_local if options.backend == "local" else _run_ray
    releases = runner(store, todo, options, on_done)
    return RunSummary(ran, releases.failed, releases.busy)
