"""Evaluations per second on the lelis suite, next to the reference implementation's figures.

    .venv/bin/python benchmarks/evaluate.py [--repeats 5] [--min-time 0.3] [--random 200] \
        [--tasks Maze,Harvester] [--json PATH]

One evaluation = one program's mean return over the 16 lelis start states
(`rl.evaluate.Evaluator.__call__`: one batched interpreter call plus the left-to-right mean),
the unit a search's budget counts. Rows, per lelis task:

- the three programs of issue 4 (each wrapped in `DEF run m( ... m)`): the evaluator is called
  repeatedly until --min-time seconds pass; evaluations/s over that time;
- `random`: --random fresh programs of the lelis sampler (seed 1) evaluated once each, the
  hill-climbing workload; the interpreter's compile caches (programs and subtrees) are cleared
  before each measurement so every program is compiled from scratch. (A search compiles less:
  a neighbour shares all but one subtree with its parent, whose code is cached.)

Each figure is the median of --repeats measurements, single thread. The reference figures are
issue 4's (the lelis reference implementation on this machine, one core): a range over the
tasks per program (and a median for random programs). Per row, `x(max)` divides our figure by
the top of that range and `x(min)` by its bottom. The summary compares rank for rank, since
the issue gives no per-task reference figures: per program, our slowest task against the
reference's slowest figure, our fastest against its fastest, and our median over the tasks
against the reference's median where the issue gives one (random programs). The ≥ 100× target
is checked on those ratios. (A program's cost depends on the task far more than on the
implementation: `repeat-19` ends after a few calls on StairClimber and runs its 11,856 calls on
Harvester, so our Harvester row against the reference's StairClimber-like top figure is not a
like-for-like ratio.)
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numba
import numpy as np

from karel_lang.interpreter.compile import clear_compile_cache
from karel_lang.parser import parse
from karel_lang.printer import to_line
from karel_lang.samplers import LelisSampler
from rl.evaluate import Evaluator
from rl.tasks import task_names

PROGRAMS = {
    "while-move": "WHILE c( frontIsClear c) w( move w) turnRight",
    "nested-while": (
        "WHILE c( noMarkersPresent c) w( WHILE c( frontIsClear c) w( move w) turnRight w)"
    ),
    "repeat-19": (
        "REPEAT R=19 r( REPEAT R=19 r( IFELSE c( frontIsClear c) i( move i) ELSE e( turnLeft e) "
        "r) turnRight r)"
    ),
}
# Issue 4: the reference's evaluations/s on this machine (one core), min and max over tasks.
REFERENCE = {
    "random": (190, 702),
    "while-move": (188, 1_376),
    "nested-while": (20, 2_169),
    "repeat-19": (33, 1_438),
}
REFERENCE_RANDOM_MEDIAN = 250
TARGET = 100.0


def measure(call: Callable[[], int], repeats: int, min_time: float) -> float:
    """Median over `repeats` of evaluations per second; `call` returns how many it ran."""
    rates = []
    for _ in range(repeats):
        count = 0
        start = time.perf_counter()
        while True:
            count += call()
            elapsed = time.perf_counter() - start
            if elapsed >= min_time:
                break
        rates.append(count / elapsed)
    return statistics.median(rates)


def task_rows(
    task: str, random_programs: list, repeats: int, min_time: float
) -> list[dict[str, object]]:
    evaluator = Evaluator(task, "lelis")
    rows: list[dict[str, object]] = []
    for name, body in PROGRAMS.items():
        program = parse(f"DEF run m( {body} m)")
        mean = evaluator(program)  # compiles (or loads) the kernel for this task's hook

        def call(program=program) -> int:
            evaluator(program)
            return 1

        rows.append(_row(task, name, measure(call, repeats, min_time), mean))

    def call_random() -> int:
        clear_compile_cache()  # compile every program and subtree from scratch
        for program in random_programs:
            evaluator(program)
        return len(random_programs)

    means = [evaluator(p) for p in random_programs]
    rows.append(_row(task, "random", measure(call_random, repeats, 0.0), float(np.mean(means))))
    return rows


def _row(task: str, program: str, rate: float, mean: float) -> dict[str, object]:
    low, high = REFERENCE[program]
    return {
        "task": task,
        "program": program,
        "evals_per_s": rate,
        "mean_return": mean,
        "reference_min": low,
        "reference_max": high,
        "speedup_vs_max": rate / high,
        "speedup_vs_min": rate / low,
        "meets_target": rate / high >= TARGET,
    }


def print_table(rows: list[dict[str, object]]) -> None:
    header = (
        f"{'task':<13} {'program':<13} {'evals/s':>10} {'reference':>12} "
        f"{'x(max)':>8} {'x(min)':>8}  mean return"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        reference = f"{r['reference_min']}-{r['reference_max']}"
        print(
            f"{r['task']:<13} {r['program']:<13} {r['evals_per_s']:>10,.0f} {reference:>12} "
            f"{r['speedup_vs_max']:>7.0f}x {r['speedup_vs_min']:>7.0f}x  {r['mean_return']:.6f}"
        )


def rank_matched(rows: list[dict[str, object]]) -> list[dict[str, object]]:
    """Per program: our slowest, median and fastest task next to the reference's figures."""
    out = []
    for program in [*PROGRAMS, "random"]:
        rates = sorted(float(r["evals_per_s"]) for r in rows if r["program"] == program)
        if not rates:
            continue
        low, high = REFERENCE[program]
        slowest = next(
            r["task"] for r in rows if r["program"] == program and r["evals_per_s"] == rates[0]
        )
        fastest = next(
            r["task"] for r in rows if r["program"] == program and r["evals_per_s"] == rates[-1]
        )
        median = statistics.median(rates)
        reference_median = REFERENCE_RANDOM_MEDIAN if program == "random" else None
        ratios = [rates[0] / low, rates[-1] / high]
        if reference_median is not None:
            ratios.append(median / reference_median)
        out.append(
            {
                "program": program,
                "slowest_task": slowest,
                "slowest": rates[0],
                "median": median,
                "fastest_task": fastest,
                "fastest": rates[-1],
                "reference_min": low,
                "reference_max": high,
                "reference_median": reference_median,
                "slowest_ratio": rates[0] / low,
                "fastest_ratio": rates[-1] / high,
                "median_ratio": None if reference_median is None else median / reference_median,
                "meets_target": min(ratios) >= TARGET,
            }
        )
    return out


def print_summary(summary: list[dict[str, object]]) -> None:
    header = (
        f"{'program':<13} {'slowest task (evals/s)':>28} {'/ref min':>9} "
        f"{'fastest task (evals/s)':>28} {'/ref max':>9} {'median':>9} {'/ref median':>12}"
    )
    print(header)
    print("-" * len(header))
    for s in summary:
        slow = f"{s['slowest_task']} {s['slowest']:,.0f}"
        fast = f"{s['fastest_task']} {s['fastest']:,.0f}"
        ratio = "-" if s["median_ratio"] is None else f"{s['median_ratio']:.0f}x"
        print(
            f"{s['program']:<13} {slow:>28} {s['slowest_ratio']:>8.0f}x {fast:>28} "
            f"{s['fastest_ratio']:>8.0f}x {s['median']:>9,.0f} {ratio:>12}"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="measurements per row (median)")
    parser.add_argument("--min-time", type=float, default=0.3, help="seconds per measurement")
    parser.add_argument("--random", type=int, default=200, help="random lelis programs")
    parser.add_argument("--tasks", default=None, help="comma-separated tasks (default: all)")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)

    tasks = args.tasks.split(",") if args.tasks else list(task_names("lelis"))
    random_programs = LelisSampler(seed=1).programs(args.random)
    numba.set_num_threads(1)
    rows: list[dict[str, object]] = []
    for task in tasks:
        rows.extend(task_rows(task, random_programs, args.repeats, args.min_time))
    print_table(rows)
    summary = rank_matched(rows)
    print()
    print_summary(summary)
    worst = min(rows, key=lambda r: r["speedup_vs_max"])
    print(
        f"\nrank-matched target {TARGET:.0f}x: "
        f"{'met' if all(s['meets_target'] for s in summary) else 'NOT met'} for every program; "
        f"per row against the reference's fastest figure the worst is "
        f"{worst['speedup_vs_max']:.0f}x ({worst['task']}, {worst['program']})"
    )
    if args.json:
        payload = {
            "command": "benchmarks/evaluate.py " + " ".join(sys.argv[1:] if argv is None else argv),
            "machine": {
                "platform": platform.platform(),
                "python": platform.python_version(),
                "numba": numba.__version__,
            },
            "programs": {name: f"DEF run m( {body} m)" for name, body in PROGRAMS.items()},
            "random_programs": [to_line(p) for p in random_programs[:5]],
            "repeats": args.repeats,
            "min_time": args.min_time,
            "rows": rows,
            "summary": summary,
        }
        Path(args.json).write_text(json.dumps(payload, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
