"""Evaluations per second on the lelis suite, next to the reference implementation's figures.

    .venv/bin/python benchmarks/evaluate.py [--repeats 5] [--min-time 0.3] [--random 200] \
        [--tasks Maze,Harvester] [--sections evaluation,end-to-end] [--reference PATH] \
        [--json PATH]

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

End to end (section `end-to-end`): program text in, returns out, as `karel eval --batch` does it
(`karel_cli.tasks.eval_batch`, which streams one JSON line per program, here into /dev/null):
the --random programs' one-line texts in a file, per task, programs per second (median of
--repeats). The reference's figure per program is its parse + evaluate: measured per task on
this machine when --reference names a checkout of lelis-research/prog_policies (see
`benchmarks/lelis_reference.py`, the same programs and the same 16 start states), else derived
from issue 4 and issue 10: issue 4's random-program range (190-702 evaluations/s, median 250)
plus issue 10's ~32 us parse, compared rank for rank as above. Targets: >= 100x the reference
as the median over the tasks, >= 30x on the task the reference runs fastest.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numba
import numpy as np

from karel_cli.tasks import eval_batch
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
# Issue 10: the reference's hand-written parser, ~32 us per 40-token program on this machine.
REFERENCE_PARSE_S = 32e-6
END_TO_END_TARGET_MEDIAN = 100.0
END_TO_END_TARGET_CHEAPEST = 30.0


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


def end_to_end_rows(
    tasks: list[str], texts: list[str], repeats: int, reference_checkout: str | None
) -> list[dict[str, object]]:
    """Per task: `karel eval --batch`'s programs/s and the reference's parse + evaluate."""
    suite = None
    if reference_checkout is not None:
        from lelis_reference import ReferenceSuite

        suite = ReferenceSuite(reference_checkout)
    rows = []
    with tempfile.TemporaryDirectory() as folder, open(os.devnull, "w") as sink:
        path = os.path.join(folder, "programs.txt")
        Path(path).write_text("\n".join(texts) + "\n", encoding="utf-8")
        for task in tasks:
            evaluator = Evaluator(task, "lelis")
            eval_batch(evaluator, path, sink)  # loads the compiled kernels
            seconds = []
            for _ in range(repeats):
                start = time.perf_counter()
                eval_batch(evaluator, path, sink)
                seconds.append((time.perf_counter() - start) / len(texts))
            ours = statistics.median(seconds)
            row: dict[str, object] = {
                "task": task,
                "programs_per_s": 1.0 / ours,
                "us_per_program": ours * 1e6,
            }
            if suite is not None:
                height, width = evaluator.world_batch.shape
                instances = suite.instances(task, height, width)
                both, parse = suite.seconds_per_program(texts, instances, max(1, repeats // 2))
                row.update(
                    reference_us=both * 1e6,
                    reference_parse_us=parse * 1e6,
                    speedup=both / ours,
                )
            rows.append(row)
    return rows


def end_to_end_summary(rows: list[dict[str, object]]) -> dict[str, object]:
    """The median speedup over the tasks and the one on the reference's cheapest task."""
    ours = sorted(float(r["us_per_program"]) for r in rows)
    if all("reference_us" in r for r in rows):
        cheapest = min(rows, key=lambda r: r["reference_us"])
        summary = {
            "reference": "measured",
            "median_speedup": statistics.median(float(r["speedup"]) for r in rows),
            "cheapest_task": cheapest["task"],
            "cheapest_speedup": cheapest["speedup"],
        }
    else:
        # Rank for rank: our median task against the reference's median figure, our cheapest
        # task against its fastest figure (issue 4's random range plus issue 10's parse).
        high = REFERENCE["random"][1]
        median_ref = 1.0 / REFERENCE_RANDOM_MEDIAN + REFERENCE_PARSE_S
        cheapest_ref = 1.0 / high + REFERENCE_PARSE_S
        summary = {
            "reference": "derived from issues 4 and 10",
            "reference_median_us": median_ref * 1e6,
            "reference_cheapest_us": cheapest_ref * 1e6,
            "median_speedup": median_ref / (statistics.median(ours) * 1e-6),
            "cheapest_task": min(rows, key=lambda r: r["us_per_program"])["task"],
            "cheapest_speedup": cheapest_ref / (ours[0] * 1e-6),
        }
    summary["meets_target"] = (
        summary["median_speedup"] >= END_TO_END_TARGET_MEDIAN
        and summary["cheapest_speedup"] >= END_TO_END_TARGET_CHEAPEST
    )
    return summary


def print_end_to_end(rows: list[dict[str, object]], summary: dict[str, object]) -> None:
    header = f"{'task':<13} {'programs/s':>11} {'us/program':>11}"
    measured = summary["reference"] == "measured"
    if measured:
        header += f" {'reference us':>13} {'(its parse)':>11} {'speedup':>8}"
    print("end to end: program text in, returns out (karel eval --batch)")
    print(header)
    print("-" * len(header))
    for r in rows:
        line = f"{r['task']:<13} {r['programs_per_s']:>11,.0f} {r['us_per_program']:>11.1f}"
        if measured:
            line += (
                f" {r['reference_us']:>13,.0f} {r['reference_parse_us']:>11.1f}"
                f" {r['speedup']:>7.0f}x"
            )
        print(line)
    if not measured:
        print(
            f"reference (derived): median {summary['reference_median_us']:,.0f} us, "
            f"cheapest {summary['reference_cheapest_us']:,.0f} us per program"
        )
    print(
        f"median over tasks {summary['median_speedup']:.0f}x (target "
        f"{END_TO_END_TARGET_MEDIAN:.0f}x), cheapest task {summary['cheapest_task']} "
        f"{summary['cheapest_speedup']:.0f}x (target {END_TO_END_TARGET_CHEAPEST:.0f}x): "
        f"{'met' if summary['meets_target'] else 'NOT met'} ({summary['reference']})"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="measurements per row (median)")
    parser.add_argument("--min-time", type=float, default=0.3, help="seconds per measurement")
    parser.add_argument("--random", type=int, default=200, help="random lelis programs")
    parser.add_argument("--tasks", default=None, help="comma-separated tasks (default: all)")
    parser.add_argument(
        "--sections",
        default="evaluation,end-to-end",
        help="which tables: evaluation, end-to-end (comma-separated; default both)",
    )
    parser.add_argument(
        "--reference",
        metavar="PATH",
        help="a checkout of lelis-research/prog_policies: measure its parse + evaluate",
    )
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)
    sections = set(args.sections.split(","))
    if not sections <= {"evaluation", "end-to-end"}:
        parser.error(f"--sections takes evaluation and/or end-to-end, got {args.sections!r}")

    tasks = args.tasks.split(",") if args.tasks else list(task_names("lelis"))
    random_programs = LelisSampler(seed=1).programs(args.random)
    numba.set_num_threads(1)
    rows: list[dict[str, object]] = []
    summary: list[dict[str, object]] = []
    if "evaluation" in sections:
        for task in tasks:
            rows.extend(task_rows(task, random_programs, args.repeats, args.min_time))
        print_table(rows)
        summary = rank_matched(rows)
        print()
        print_summary(summary)
        worst = min(rows, key=lambda r: r["speedup_vs_max"])
        print(
            f"\nrank-matched target {TARGET:.0f}x: "
            f"{'met' if all(s['meets_target'] for s in summary) else 'NOT met'} for every "
            f"program; per row against the reference's fastest figure the worst is "
            f"{worst['speedup_vs_max']:.0f}x ({worst['task']}, {worst['program']})"
        )
    e2e_rows: list[dict[str, object]] = []
    e2e_summary: dict[str, object] = {}
    if "end-to-end" in sections:
        texts = [to_line(p) for p in random_programs]
        e2e_rows = end_to_end_rows(tasks, texts, args.repeats, args.reference)
        e2e_summary = end_to_end_summary(e2e_rows)
        print()
        print_end_to_end(e2e_rows, e2e_summary)
    if args.json:
        payload = {
            "command": "benchmarks/evaluate.py " + " ".join(sys.argv[1:] if argv is None else argv),
            "machine": {
                "platform": platform.platform(),
                "python": platform.python_version(),
                "numba": numba.__version__,
                # Other jobs on the machine slow both sides of every ratio; say how many.
                "load_average": list(os.getloadavg()),
            },
            "programs": {name: f"DEF run m( {body} m)" for name, body in PROGRAMS.items()},
            "random_programs": [to_line(p) for p in random_programs[:5]],
            "repeats": args.repeats,
            "min_time": args.min_time,
            "rows": rows,
            "summary": summary,
            "end_to_end": {"rows": e2e_rows, "summary": e2e_summary},
        }
        Path(args.json).write_text(json.dumps(payload, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
