"""Merging one results store into another (`karel experiment merge`).

Grids often run into a scratch store (one per machine, or one per batch of background runs)
while the report reads the main one. A cell's id hashes everything it runs, so two stores
never disagree about what a cell is, only about how far it got; merging copies each cell
folder of the source that is further along than the target's:

- a **done** cell the target lacks (or holds only unfinished) is copied, without the lock and
  lease files and without its run's checkpoint blobs (`run/*.pt`: a finished run never reads
  them again; a VAE cell's `model/` keeps `last.pt`, from which its training can be continued);
- with `interrupted=True`, an **interrupted** cell (a checkpoint, no `done.json`) is copied
  whole, but for its lock and lease, where the target's is not done, running, or interrupted
  with a newer checkpoint (file time): a run into the target then resumes it from that
  checkpoint, on another machine or in a later session;
- a cell **running** in the source is left out (its checkpoint may be mid-rotation): stop its
  run first (Ctrl-C saves a checkpoint) and merge again;
- a cell done, or running, in the target is never touched.

Each copy is made beside the target folder and renamed into place, so an interrupted merge
leaves either the old folder or the new one. Experiment files the target lacks are copied; one
that differs is kept as the target has it and reported, since which version is newer is for
the user to say. The target's index is rebuilt at the end.
"""

from __future__ import annotations

import filecmp
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from rl.experiments.store import CHECKPOINTS, LEASE_FILE, LOCK_FILE, CellState, Store

__all__ = ["MergeReport", "merge_stores"]

_NEVER_COPIED = (LOCK_FILE, LEASE_FILE)


@dataclass
class MergeReport:
    """What `merge_stores` did, cell ids (and experiment file names) per outcome."""

    done: list[str] = field(default_factory=list)
    interrupted: list[str] = field(default_factory=list)
    running: list[str] = field(default_factory=list)  # left out: running in the source
    kept: list[str] = field(default_factory=list)  # the target's was as far along, or running
    unfinished: list[str] = field(default_factory=list)  # interrupted, not asked for
    experiments: list[str] = field(default_factory=list)
    differing_experiments: list[str] = field(default_factory=list)


def merge_stores(source: Store, target: Store, *, interrupted: bool = False) -> MergeReport:
    """Copy `source`'s cells that are further along into `target` (module docstring)."""
    report = MergeReport()
    if source.root.resolve() == target.root.resolve():
        return report
    target.cells_dir.mkdir(parents=True, exist_ok=True)
    folders = sorted(source.cells_dir.iterdir()) if source.cells_dir.is_dir() else []
    for folder in folders:
        if not folder.is_dir() or folder.name.startswith("."):
            continue
        cell_id = folder.name
        state = source.state_of(cell_id)
        if state == CellState.MISSING:
            continue
        if state == CellState.RUNNING:
            report.running.append(cell_id)
            continue
        if state == CellState.INTERRUPTED and not interrupted:
            report.unfinished.append(cell_id)
            continue
        held = target.state_of(cell_id)
        both_interrupted = state == held == CellState.INTERRUPTED
        there, here = target.cell_dir(cell_id), folder
        newer_there = both_interrupted and _checkpoint_time(there) >= _checkpoint_time(here)
        if held in (CellState.DONE, CellState.RUNNING) or newer_there:
            report.kept.append(cell_id)
            continue
        _copy_cell(folder, target.cell_dir(cell_id), done=state == CellState.DONE)
        (report.done if state == CellState.DONE else report.interrupted).append(cell_id)
    _merge_experiments(source.experiments_dir, target.experiments_dir, report)
    target.reindex()
    return report


def _checkpoint_time(folder: Path) -> float:
    """When the cell's checkpoint was last written (0 if it has none)."""
    times = [(folder / name).stat().st_mtime for name in CHECKPOINTS if (folder / name).exists()]
    return max(times, default=0.0)


def _copy_cell(source: Path, target: Path, *, done: bool) -> None:
    """Copy one cell folder into place: beside the target first, then renamed over it."""

    def ignored(directory: str, names: list[str]) -> set[str]:
        skip = {name for name in names if name in _NEVER_COPIED}
        if done and Path(directory).name == "run" and Path(directory).parent == source:
            skip |= {name for name in names if name.endswith(".pt")}
        return skip

    staging = target.with_name(f".{target.name}.merging")
    shutil.rmtree(staging, ignore_errors=True)
    shutil.copytree(source, staging, ignore=ignored)
    if target.exists():
        retired = target.with_name(f".{target.name}.replaced")
        shutil.rmtree(retired, ignore_errors=True)
        target.rename(retired)
        staging.rename(target)
        shutil.rmtree(retired)
    else:
        staging.rename(target)


def _merge_experiments(source: Path, target: Path, report: MergeReport) -> None:
    if not source.is_dir():
        return
    target.mkdir(parents=True, exist_ok=True)
    for file in sorted(source.glob("*.toml")):
        mine = target / file.name
        if not mine.exists():
            shutil.copy2(file, mine)
            report.experiments.append(file.name)
        elif not filecmp.cmp(file, mine, shallow=False):
            report.differing_experiments.append(file.name)
