"""Program-space search on every task: best-so-far return vs evaluations, and throughput.

For each task of a suite and each seed, runs a search method (HC by default) with a budget of
evaluations and reports, over seeds, the mean best-so-far return at 10^2 ... 10^6 evaluations,
the median evaluations to reach 1.0 (seeds that never reach it count as not solved) and the
search throughput (evaluations per second, one core per run), next to the published HC numbers
(Carvalho et al. 2024, 10^6 evaluations, 32 seeds; SPEC §9).

Runs go to RUNS_DIR/<suite>/<method>/<task>/seed_<k>/ and finished runs are reused, so an
interrupted benchmark continues where it stopped. Example:

    .venv/bin/python benchmarks/search.py --suite lelis --seeds 0-7 --budget 1000000 \
        --json benchmarks/results/search_lelis_hc.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from karel_lang.config import parse_seeds
from karel_lang.fileio import atomic_write_json
from synth.api import SearchProblem, SearchResult
from synth.runner import RESULT_FILE, RunSpec, run_search

# Published HC (10^6 evaluations, 32 seeds): final mean return and median evaluations to 1.0.
PUBLISHED_HC = {
    "StairClimber": (1.00, 290),
    "Maze": (1.00, 127),
    "TopOff": (1.00, 3347),
    "FourCorners": (1.00, 1099),
    "Harvester": (1.00, 1941),
    "CleanHouse": (1.00, 775),
    "DoorKey": (0.84, None),
    "OneStroke": (0.95, None),
    "Seeder": (1.00, 16723),
    "Snake": (0.65, None),
}
CHECKPOINTS = (10**2, 10**3, 10**4, 10**5, 10**6)


def _run(job: tuple[str, str, str, int, int, str]) -> dict:
    task, suite, method, seed, budget, out_dir = job
    from rl.evaluate import Evaluator

    evaluator = Evaluator(task, suite)
    spec = RunSpec(method, SearchProblem(task, suite, evaluator.max_return), budget, seed, {})
    resume = (Path(out_dir) / "checkpoint.json").exists()
    result = run_search(spec, evaluator, out_dir=out_dir, resume=resume, progress=False)
    return result.to_json()


def _throughput(task: str, suite: str, method: str, budget: int, seed: int) -> float:
    """Evaluations/s of one warm search that never stops early (the maximum return is +inf)."""
    from rl.evaluate import Evaluator

    evaluator = Evaluator(task, suite)
    warm = RunSpec(method, SearchProblem(task, suite, math.inf), 200, seed, {})
    run_search(warm, evaluator, progress=False)  # compiles the kernel and the task's rule
    spec = RunSpec(method, SearchProblem(task, suite, math.inf), budget, seed, {})
    result = run_search(spec, evaluator, progress=False)
    return result.evaluations / result.wall_time


def _load(path: Path, budget: int) -> SearchResult | None:
    try:
        data = json.loads((path / RESULT_FILE).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    return SearchResult.from_json(data) if data.get("budget") == budget else None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", default="lelis", help="task suite (default lelis)")
    parser.add_argument("--method", default="hc", help="search method (default hc)")
    parser.add_argument("--tasks", help="comma-separated task names (default: all)")
    parser.add_argument("--seeds", default="0-7", help="seeds, e.g. 0-31 (default 0-7)")
    parser.add_argument("--budget", type=int, default=10**6, help="evaluations per run")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--runs-dir", default="runs/benchmark-search", help="where runs go")
    parser.add_argument("--json", help="write the table as JSON here")
    parser.add_argument(
        "--throughput",
        type=int,
        metavar="N",
        help="instead: time one warm N-evaluation search per task on one core (no early stop) "
        "and print evaluations/s and the projected time of 10^6 evaluations",
    )
    args = parser.parse_args(argv)

    from rl.tasks import task_names

    tasks = args.tasks.split(",") if args.tasks else list(task_names(args.suite))
    if args.throughput:
        rows = []
        print("task | evaluations/s | 10^6 evaluations (min)")
        print("--- | --- | ---")
        for task in tasks:
            rate = _throughput(task, args.suite, args.method, args.throughput, 0)
            rows.append({"task": task, "evaluations_per_second": rate})
            print(f"{task} | {rate:,.0f} | {1e6 / rate / 60:.1f}")
        if args.json:
            atomic_write_json(
                args.json,
                {"suite": args.suite, "method": args.method, "budget": args.throughput,
                 "rows": rows},
            )  # fmt: skip
        return 0
    seeds = parse_seeds(args.seeds)
    root = Path(args.runs_dir) / args.suite / args.method
    results: dict[str, list[SearchResult]] = {task: [] for task in tasks}
    jobs = []
    for task in tasks:
        for seed in seeds:
            out = root / task / f"seed_{seed}"
            done = _load(out, args.budget)
            if done is not None:
                results[task].append(done)
            else:
                jobs.append((task, args.suite, args.method, seed, args.budget, str(out)))
    started = time.perf_counter()
    if jobs:
        print(f"running {len(jobs)} searches on {args.workers} workers...", file=sys.stderr)
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            futures = {pool.submit(_run, job): job for job in jobs}
            for count, future in enumerate(as_completed(futures), 1):
                data = future.result()
                result = SearchResult.from_json(data)
                results[result.task].append(result)
                elapsed = time.perf_counter() - started
                print(
                    f"[{count}/{len(jobs)} {elapsed:.0f}s] {result.task} seed {result.seed}: "
                    f"{result.best_return:.4f} after {result.evaluations} evaluations "
                    f"({result.evaluations / max(result.wall_time, 1e-9):.0f}/s)",
                    file=sys.stderr,
                )

    rows = []
    checkpoints = [c for c in CHECKPOINTS if c <= args.budget]
    for task in tasks:
        runs = sorted(results[task], key=lambda r: r.seed)
        at = {n: statistics.fmean(r.best_at(n) for r in runs) for n in checkpoints}
        to_solve = [r.evaluations_to_solve() for r in runs]
        solved = sorted(n for n in to_solve if n is not None)
        # The median over all seeds, unsolved seeds counting as infinitely many evaluations.
        median = statistics.median([n if n is not None else math.inf for n in to_solve])
        rate = statistics.fmean(r.evaluations / max(r.wall_time, 1e-9) for r in runs)
        published = PUBLISHED_HC.get(task, (None, None)) if args.suite == "lelis" else (None, None)
        rows.append(
            {
                "task": task,
                "seeds": len(runs),
                "mean_best_at": {str(n): at[n] for n in checkpoints},
                "final_mean": statistics.fmean(r.best_return for r in runs),
                "final_std": statistics.pstdev([r.best_return for r in runs]),
                "solved": len(solved),
                "median_evaluations_to_solve": None if math.isinf(median) else median,
                "evaluations_per_second": rate,
                "published_final": published[0],
                "published_median_evaluations": published[1],
            }
        )

    header = ["task", "seeds", *[f"@1e{int(math.log10(n))}" for n in checkpoints]]
    header += ["final ± std", "solved", "median evals", "published", "evals/s"]
    print(" | ".join(header))
    print(" | ".join("---" for _ in header))
    for row in rows:
        median = row["median_evaluations_to_solve"]
        pub_final, pub_median = row["published_final"], row["published_median_evaluations"]
        published = "-" if pub_final is None else f"{pub_final:.2f}"
        if pub_median is not None:
            published += f" ({pub_median:,})"
        cells = [row["task"], str(row["seeds"])]
        cells += [f"{row['mean_best_at'][str(n)]:.3f}" for n in checkpoints]
        cells += [
            f"{row['final_mean']:.3f} ± {row['final_std']:.3f}",
            f"{row['solved']}/{row['seeds']}",
            "-" if median is None else f"{median:,.0f}",
            published,
            f"{row['evaluations_per_second']:,.0f}",
        ]
        print(" | ".join(cells))
    if args.json:
        atomic_write_json(
            args.json,
            {"suite": args.suite, "method": args.method, "budget": args.budget,
             "seeds": seeds, "rows": rows},
        )  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
