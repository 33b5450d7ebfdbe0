"""Merging stores (`rl.experiments.merge`, `karel experiment merge`): what is copied, what is
never touched, and that an interrupted cell copied elsewhere resumes to the uninterrupted result."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from karel_cli import main
from rl.evaluate import Evaluator
from rl.experiments import CellState, RunOptions, Store, parse_experiment
from rl.experiments.backends import run_cells
from rl.experiments.merge import merge_stores
from rl.experiments.store import LOCK_FILE, hold_cell
from synth.runner import RunSpec, run_search

TINY = """
name = "tiny"
seeds = "0-2"
suites = ["lelis"]
tasks = ["StairClimber"]
checkpoints = [10, 100]

[[methods]]
label = "HC"
method = "hc"
budget = 200
"""

OPTIONS = RunOptions(workers=1, progress=False)


@pytest.fixture
def cells():
    return list(parse_experiment(TINY).cells())


def _stop(store: Store, cell) -> None:
    """Leave the cell as a stopped run does: a checkpoint and no done.json."""
    evaluator = Evaluator(cell.params["task"], "lelis")
    spec = RunSpec("hc", evaluator.search_problem(), cell.params["budget"], cell.seed, {})
    out = store.cell_dir(cell.id) / "run"
    run_search(spec, evaluator, out_dir=out, progress=False, stop_after_steps=1)


def _files(folder: Path) -> set[str]:
    return {str(path.relative_to(folder)) for path in folder.rglob("*") if path.is_file()}


def test_done_cells_are_copied_and_interrupted_ones_resume_in_the_target(cells, tmp_path):
    source, target, straight = (Store(tmp_path / name) for name in ("a", "b", "c"))
    done, stopped = cells[0], cells[1]
    run_cells(source, [done], OPTIONS)
    (source.cell_dir(done.id) / "run" / "hc-3.pt").write_bytes(b"a finished run's blob")
    _stop(source, stopped)
    source.save_experiment(parse_experiment(TINY))

    report = merge_stores(source, target)
    assert report.done == [done.id] and report.unfinished == [stopped.id]
    assert report.interrupted == [] and report.experiments == ["tiny.toml"]
    copied = _files(target.cell_dir(done.id))
    assert "done.json" in copied and "run/result.json" in copied
    assert "run/hc-3.pt" not in copied and LOCK_FILE not in copied
    assert target.state(stopped) == CellState.MISSING
    assert [row["id"] for row in target.query("SELECT id FROM cells")] == [done.id]

    report = merge_stores(source, target, interrupted=True)
    assert report.interrupted == [stopped.id] and report.kept == [done.id]
    assert target.state(stopped) == CellState.INTERRUPTED
    assert _files(target.cell_dir(stopped.id)) == _files(source.cell_dir(stopped.id))

    # The copied checkpoint resumes in the target to what a run without a stop gives.
    assert run_cells(target, [done, stopped], OPTIONS).ran == 1
    run_cells(straight, [stopped], OPTIONS)
    resumed, fresh = target.read_done(stopped.id), straight.read_done(stopped.id)
    for key in ("final_return", "evaluations", "evaluations_to_solve"):
        assert resumed["metrics"][key] == fresh["metrics"][key]


def test_what_the_target_has_further_along_is_never_touched(cells, tmp_path):
    source, target = Store(tmp_path / "a"), Store(tmp_path / "b")
    first, third, second = cells  # seed 1 stops with a checkpoint after one step
    run_cells(source, [first, second], OPTIONS)
    run_cells(target, [first], OPTIONS)
    marker = target.cell_dir(first.id) / "mine.txt"
    marker.write_text("the target's own copy")
    _stop(target, second)  # the target has it unfinished, the source done: replaced
    _stop(source, third)
    _stop(target, third)
    source_checkpoint = source.cell_dir(third.id) / "run" / "checkpoint.json"
    os.utime(source_checkpoint, (1, 1))  # the target's checkpoint is the newer one

    report = merge_stores(source, target, interrupted=True)
    assert marker.exists()
    assert report.done == [second.id] and target.state(second) == CellState.DONE
    assert sorted(report.kept) == sorted([first.id, third.id])

    os.utime(source_checkpoint, None)  # now the source's is newer: it replaces the target's
    os.utime(target.cell_dir(third.id) / "run" / "checkpoint.json", (1, 1))
    assert merge_stores(source, target, interrupted=True).interrupted == [third.id]


def test_running_cells_are_left_out_on_either_side(cells, tmp_path):
    source, target = Store(tmp_path / "a"), Store(tmp_path / "b")
    first, second, _ = cells
    _stop(source, first)
    run_cells(source, [second], OPTIONS)
    with hold_cell(source.cell_dir(first.id)), hold_cell(target.cell_dir(second.id)):
        report = merge_stores(source, target, interrupted=True)
    assert report.running == [first.id] and report.kept == [second.id]
    assert target.state(first) == CellState.MISSING
    assert target.read_done(second.id) is None


def test_differing_experiment_files_are_kept_and_reported(tmp_path, capsys):
    source, target = Store(tmp_path / "a"), Store(tmp_path / "b")
    source.save_experiment(parse_experiment(TINY))
    target.save_experiment(parse_experiment(TINY.replace('seeds = "0-2"', 'seeds = "0-4"')))
    source.cells_dir.mkdir(parents=True)
    report = merge_stores(source, target)
    assert report.differing_experiments == ["tiny.toml"] and report.experiments == []
    assert 'seeds = "0-4"' in (target.experiments_dir / "tiny.toml").read_text()
    assert main(["experiment", "merge", str(source.root), "--into", str(target.root)]) == 0
    err = capsys.readouterr().err
    newer = f"cp {source.experiments_dir / 'tiny.toml'} {target.experiments_dir / 'tiny.toml'}"
    assert "experiments/tiny.toml differs between the stores" in err and newer in err


def test_the_command_lists_what_it_merged_and_what_it_left(cells, tmp_path, capsys):
    source, target = Store(tmp_path / "a"), tmp_path / "b"
    run_cells(source, [cells[0]], OPTIONS)
    _stop(source, cells[1])
    assert main(["experiment", "merge", str(source.root), "--into", str(target)]) == 0
    out = capsys.readouterr()
    assert f"done         {cells[0].id}" in out.out
    assert "1 done and 0 interrupted cells merged" in out.err
    assert "1 interrupted cells left out (--interrupted" in out.err
    assert main(["experiment", "merge", str(source.root), "--into", str(target),
                 "--interrupted"]) == 0  # fmt: skip
    assert f"interrupted  {cells[1].id}" in capsys.readouterr().out
    grid = tmp_path / "tiny.toml"
    grid.write_text(TINY)
    assert main(["experiment", "status", str(grid), "--store", str(target), "--no-progress"]) == 0
    progress = Store(target).progress(cells[1])
    assert f"interrupted ({progress:.0%})" in capsys.readouterr().out
    assert main(["experiment", "merge", str(tmp_path / "nothing"), "--into", str(target)]) != 0
    assert "no results store here" in capsys.readouterr().err
