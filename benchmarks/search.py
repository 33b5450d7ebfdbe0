"""Search throughput: evaluations per second of one warm search per task, on one core.

The comparison grids (methods × tasks × seeds, next to the published numbers) are experiment
files now (`experiments/*.toml`, `karel experiment run|report`); this script only times the
search loop. Each task runs one warm N-evaluation search that never stops early (the maximum
return is +inf), and prints evaluations/s and the projected time of 10^6 evaluations:

    .venv/bin/python benchmarks/search.py --suite lelis --throughput 50000 \
        --json benchmarks/results/search_throughput_lelis.json
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

from karel_lang.config import positive_int
from karel_lang.fileio import atomic_write_json
from synth.runner import RunSpec, run_search


def _throughput(task: str, suite: str, method: str, budget: int, config: dict) -> float:
    from rl.evaluate import Evaluator

    evaluator = Evaluator(task, suite)
    problem = dataclasses.replace(evaluator.search_problem(), max_return=math.inf)
    warm = RunSpec(method, problem, 200, 0, config)
    run_search(warm, evaluator, progress=False)  # compiles the kernel and the task's rule
    result = run_search(RunSpec(method, problem, budget, 0, config), evaluator, progress=False)
    return result.evaluations / result.wall_time


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", default="lelis", help="task suite (default lelis)")
    parser.add_argument("--method", default="hc", help="search method (default hc)")
    parser.add_argument("--model", metavar="MODEL_DIR", help="VAE of a latent method")
    parser.add_argument("--tasks", help="comma-separated task names (default: all)")
    parser.add_argument(
        "--throughput", type=positive_int, default=50000, metavar="N",
        help="evaluations per timed search (default 50000)",
    )  # fmt: skip
    parser.add_argument("--json", help="write the table as JSON here")
    args = parser.parse_args(argv)

    from rl.tasks import task_names

    tasks = args.tasks.split(",") if args.tasks else list(task_names(args.suite))
    config = {} if args.model is None else {"model": str(Path(args.model).resolve())}
    rows = []
    print("task | evaluations/s | 10^6 evaluations (min)")
    print("--- | --- | ---")
    for task in tasks:
        rate = _throughput(task, args.suite, args.method, args.throughput, config)
        rows.append({"task": task, "evaluations_per_second": rate})
        print(f"{task} | {rate:,.0f} | {1e6 / rate / 60:.1f}")
    if args.json:
        atomic_write_json(
            args.json,
            {"suite": args.suite, "method": args.method, "budget": args.throughput,
             "config": config, "rows": rows},
        )  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
