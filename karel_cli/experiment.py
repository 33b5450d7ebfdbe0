"""`karel experiment run|add|status|merge|report|import`: grids, the results store, the report.

    karel experiment run FILE [--store DIR] [--backend local|ray] [--address ADDR] [--workers N]
                              [--only LABEL] [--task TASK] [--seed N]
    karel experiment add FILE... [--store DIR]
    karel experiment status FILE [--store DIR]
    karel experiment merge SOURCE [--into DIR] [--interrupted]
    karel experiment report STORE [--out DIR]
    karel experiment import RESULTS_DIR [--store DIR] [--model MODEL_DIR ...]

`run` runs every cell of the experiment that the store does not hold yet (an interrupted one
resumes from its checkpoint); the library behind it is `rl.experiments`.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter

from tqdm import tqdm

from karel_cli.status import EXIT_OK
from karel_lang.config import positive_int
from karel_lang.errors import KarelError

__all__ = ["register"]

DEFAULT_STORE = "results"


def _chosen_cells(experiment, args: argparse.Namespace) -> list:  # -> list[Cell]
    """The experiment's cells that --only, --task and --seed keep (all of them by default)."""
    cells = list(experiment.cells())
    for flag, values, field in (
        ("--only", args.only, lambda c: c.label),
        ("--task", args.task, lambda c: c.params.get("task")),
        ("--seed", args.seed, lambda c: c.params.get("seed")),
    ):
        if not values:
            continue
        known = sorted({str(field(c)) for c in cells})
        unknown = [v for v in values if v not in known]
        if unknown:
            raise KarelError(
                f"{flag} {', '.join(unknown)}: not in {experiment.name} (it has: "
                f"{', '.join(known)})"
            )
        cells = [c for c in cells if str(field(c)) in values]
    return cells


def _cmd_run(args: argparse.Namespace) -> int:
    from rl.experiments import RunOptions, Store, load_experiment, run_cells

    experiment = load_experiment(args.file)
    store = Store(args.store)
    store.save_experiment(experiment)
    store.reindex()
    cells = _chosen_cells(experiment, args)
    if args.seeds_first:  # a stable sort: the file's order within each seed
        cells.sort(key=lambda cell: int(cell.params.get("seed", 0)))
    options = RunOptions(
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        progress=not args.no_progress,
    )
    todo = sum(store.read_done(cell.id) is None for cell in cells)
    print(
        f"{experiment.name}: {len(cells)} cells, {len(cells) - todo} done, running {todo} "
        f"({args.backend}) into {store.root}",
        file=sys.stderr,
    )
    summary = run_cells(store, cells, options)
    for cell_id, message in summary.busy:
        print(f"karel experiment run: cell {cell_id} skipped: {message}", file=sys.stderr)
    for cell_id, message in summary.failed:
        print(f"karel experiment run: cell {cell_id} failed: {message}", file=sys.stderr)
    if summary.failed:
        raise KarelError(f"{len(summary.failed)} of {todo} cells failed (listed above)")
    if summary.busy:
        print(
            f"{experiment.name}: {summary.ran} cells ran; {len(summary.busy)} left to the other "
            "run (listed above; run again once it ends to check)",
            file=sys.stderr,
        )
    else:
        print(f"{experiment.name}: {summary.ran} cells ran; all {len(cells)} done",
              file=sys.stderr)  # fmt: skip
    return EXIT_OK


def _cmd_add(args: argparse.Namespace) -> int:
    from rl.experiments import Store, load_experiment

    store = Store(args.store)
    for file in args.files:
        experiment = load_experiment(file)
        store.save_experiment(experiment)
        print(f"{experiment.name}: {len(list(experiment.cells()))} cells", file=sys.stderr)
    return EXIT_OK


def _cmd_status(args: argparse.Namespace) -> int:
    from rl.experiments import CellState, Store, load_experiment
    from rl.experiments.forecast import forecast

    experiment = load_experiment(args.file)
    store = Store(args.store)
    cells = _chosen_cells(experiment, args)
    states = {cell.id: store.state(cell) for cell in cells}
    if not args.summary:
        width = max(len(cell.id) for cell in cells)
        for cell in cells:
            progress = store.progress(cell) if states[cell.id] != CellState.DONE else None
            shown = states[cell.id] + ("" if progress is None else f" ({progress:.0%})")
            print(f"{cell.id:<{width}}  {cell.label:<14} {shown}")
    counts = Counter(states.values())
    order = (CellState.DONE, CellState.RUNNING, CellState.INTERRUPTED, CellState.MISSING)
    print(
        f"{experiment.name}: " + ", ".join(f"{counts[s]} {s}" for s in order),
        file=sys.stderr,
    )
    print(f"{experiment.name}: {forecast(store, cells).describe()}", file=sys.stderr)
    bar = tqdm(total=len(cells), initial=counts[CellState.DONE], unit="cell", desc="done",
               file=sys.stderr, disable=args.no_progress)  # fmt: skip
    bar.close()
    return EXIT_OK


def _cmd_merge(args: argparse.Namespace) -> int:
    from rl.experiments import Store
    from rl.experiments.merge import merge_stores

    source, target = Store(args.source), Store(args.into)
    if not source.cells_dir.is_dir():
        raise KarelError(f"{source.root}: no results store here (no cells/ folder)")
    report = merge_stores(source, target, interrupted=args.interrupted)
    for cell_id in report.done:
        print(f"done         {cell_id}")
    for cell_id in report.interrupted:
        print(f"interrupted  {cell_id}")
    for name in report.experiments:
        print(f"experiment   {name}")
    lines = [
        f"{len(report.done)} done and {len(report.interrupted)} interrupted cells merged "
        f"into {args.into}",
        f"{len(report.kept)} kept as {args.into} has them (done, running or a newer checkpoint)",
    ]
    if report.unfinished:
        lines.append(f"{len(report.unfinished)} interrupted cells left out (--interrupted "
                     "copies them with their checkpoints)")  # fmt: skip
    if report.running:
        lines.append(f"{len(report.running)} cells running in {args.source} left out: stop "
                     "that run (Ctrl-C saves a checkpoint) and merge again: "
                     + ", ".join(report.running))  # fmt: skip
    for name in report.differing_experiments:
        # The report lays its tables out from the store's copy: a stale one hides new entries.
        lines.append(f"experiments/{name} differs between the stores: {args.into}'s is kept; "
                     f"if {args.source}'s is the newer, copy it over (cp "
                     f"{source.experiments_dir / name} {target.experiments_dir / name}) "
                     "before the report")  # fmt: skip
    for line in lines:
        print(line, file=sys.stderr)
    return EXIT_OK


def _cmd_report(args: argparse.Namespace) -> int:
    from rl.experiments import Store
    from rl.experiments.report import build_report

    store = Store(args.store)
    if not store.root.is_dir():
        raise KarelError(f"{store.root}: no results store here (karel experiment run makes one)")
    written = build_report(store, args.out, title=args.title, shown_store=args.store)
    for path in written[:2]:
        print(path)
    print(f"{len(written) - 2} figures in {args.out}/figures", file=sys.stderr)
    return EXIT_OK


def _cmd_import(args: argparse.Namespace) -> int:
    from rl.experiments import Store
    from rl.experiments.importer import import_benchmarks

    count = import_benchmarks(Store(args.store), args.results, tuple(args.model or ()))
    print(f"imported {count} records into {args.store}", file=sys.stderr)
    return EXIT_OK


def _add_filters(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--only", action="append", metavar="LABEL",
        help="only the cells of this method (or model) label; repeatable",
    )  # fmt: skip
    parser.add_argument("--task", action="append", metavar="TASK",
                        help="only the cells of this task (repeatable)")  # fmt: skip
    parser.add_argument("--seed", action="append", metavar="N",
                        help="only the cells of this seed (repeatable), e.g. to run a later "
                        "seed before an earlier one")  # fmt: skip


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "experiment",
        help="run experiment grids into a results store, and report on them",
        description="Experiment files (TOML: methods × suites × tasks × seeds × budgets), the "
        "results store (one folder per cell, an SQLite index) and the report.",
    )
    commands = parser.add_subparsers(dest="experiment_command", metavar="ACTION", required=True)

    run = commands.add_parser(
        "run", help="run every cell of an experiment that the store does not hold",
        description="Run the missing cells of FILE; interrupted cells resume from their "
        "checkpoint; Ctrl-C lets each running cell save a checkpoint first. Cells that another "
        "run into the same store is running are skipped (each worker locks its cell), so two "
        "runs of one file share its cells.",
    )  # fmt: skip
    run.add_argument("file", metavar="FILE", help="experiment file (TOML)")
    run.add_argument("--store", default=DEFAULT_STORE, help=f"store folder ({DEFAULT_STORE})")
    run.add_argument("--backend", choices=("local", "ray"), default="local",
                     help="local: a process pool here; ray: Ray tasks (pip install "
                     "'karel-prl[ray]')")  # fmt: skip
    run.add_argument("--address", help="a running Ray cluster (ray start --head); the store "
                     "must be on a path every node reaches")  # fmt: skip
    run.add_argument(
        "--workers",
        type=positive_int,
        help="local: processes; ray without --address: CPUs (default: all)",
    )
    run.add_argument(
        "--seeds-first", action="store_true",
        help="run the cells seed by seed (every entry and task with the lowest seed first, "
        "then the next seed), so that each table cell gets a first result early; default: "
        "the file's order (method, suite, task, budget, seed)",
    )  # fmt: skip
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_filters(run)
    run.set_defaults(handler=_cmd_run)

    add = commands.add_parser(
        "add", help="keep experiment files in a store without running them (for the report)",
    )  # fmt: skip
    add.add_argument("files", nargs="+", metavar="FILE", help="experiment files (TOML)")
    add.add_argument("--store", default=DEFAULT_STORE, help=f"store folder ({DEFAULT_STORE})")
    add.set_defaults(handler=_cmd_add)

    status = commands.add_parser(
        "status",
        help="list done, running, interrupted and missing cells, and how long the missing ones "
        "should take (judged by like cells done)",
    )  # fmt: skip
    status.add_argument("file", metavar="FILE", help="experiment file (TOML)")
    status.add_argument("--store", default=DEFAULT_STORE, help=f"store folder ({DEFAULT_STORE})")
    status.add_argument("--summary", action="store_true", help="only the counts")
    status.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_filters(status)
    status.set_defaults(handler=_cmd_status)

    merge = commands.add_parser(
        "merge", help="copy another store's finished (and, if asked, interrupted) cells into "
        "this one",
        description="Copy the cells of SOURCE that are further along than --into's: done "
        "cells it lacks (without their runs' checkpoint blobs) and, with --interrupted, "
        "interrupted ones with their checkpoints, so that a run into --into resumes them. "
        "Cells done or running in --into are never touched; cells running in SOURCE are left "
        "out. Experiment files --into lacks are copied.",
    )  # fmt: skip
    merge.add_argument("source", metavar="SOURCE", help="the store to copy from")
    merge.add_argument("--into", default=DEFAULT_STORE,
                       help=f"the store to copy into ({DEFAULT_STORE})")  # fmt: skip
    merge.add_argument("--interrupted", action="store_true",
                       help="also copy interrupted cells with their checkpoints")  # fmt: skip
    merge.set_defaults(handler=_cmd_merge)

    report = commands.add_parser(
        "report", help="Markdown and HTML report (tables next to published numbers, figures)",
    )  # fmt: skip
    report.add_argument("store", metavar="STORE", help="store folder")
    report.add_argument("--out", default="report", help="output folder (default report)")
    report.add_argument("--title", default="Results", help="the report's title")
    report.set_defaults(handler=_cmd_report)

    importing = commands.add_parser(
        "import", help="import results measured before the store existed",
        description="Import benchmarks/results search and ablation JSON files (as summaries "
        "marked imported) and trained VAE folders (metrics.csv, config.json) into a store.",
    )  # fmt: skip
    importing.add_argument("results", metavar="RESULTS_DIR", help="benchmark results folder")
    importing.add_argument("--store", default=DEFAULT_STORE, help=f"store ({DEFAULT_STORE})")
    importing.add_argument("--model", action="append", metavar="MODEL_DIR",
                           help="a trained VAE folder to import (repeatable)")  # fmt: skip
    importing.set_defaults(handler=_cmd_import)
