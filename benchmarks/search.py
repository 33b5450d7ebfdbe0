"""Search on every task: best-so-far return vs evaluations, and throughput.

For each task of a suite and each seed, runs a search method (HC by default) with a budget of
evaluations and reports, over seeds, the mean best-so-far return at 10^2 ... 10^6 evaluations,
the final mean ± standard deviation, the median evaluations to reach 1.0 (seeds that never
reach it count as not solved) and the search throughput (evaluations per second, one core per
run), next to the published row of that method and suite: HC and CEBS on the lelis suite
(Carvalho et al. 2024; SPEC §9), Best-sampled and LEAPS-ours CEM on the hprl suite (HPRL's
Tables 1-2, five seeds). The latent methods (best-sampled, cem, cebs) take `--model MODEL_DIR`
(default: the shipped VAE).

Runs go to RUNS_DIR/<suite>/<method>/<task>/seed_<k>/ and finished runs are reused, so an
interrupted benchmark continues where it stopped. Example:

    .venv/bin/python benchmarks/search.py --suite lelis --seeds 0-7 --budget 1000000 \
        --json benchmarks/results/search_lelis_hc.json
    .venv/bin/python benchmarks/search.py --suite hprl --method cem --seeds 0-4 \
        --budget 20000 --json benchmarks/results/search_hprl_cem.json
"""

from __future__ import annotations

import argparse
import dataclasses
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
from synth.api import SearchResult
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
# HPRL (ICML 2023) Tables 1-2: mean over five seeds (hprl suite protocol).
PUBLISHED_BEST_SAMPLED = {
    "StairClimber": 1.00, "FourCorners": 0.25, "TopOff": 0.60, "Maze": 1.00,
    "CleanHouse": 0.05, "Harvester": 0.17,
    "DoorKey": 0.50, "OneStroke": 0.55, "Seeder": 0.17, "Snake": 0.20,
}  # fmt: skip
PUBLISHED_LEAPS_OURS = {
    "StairClimber": 1.00, "FourCorners": 0.50, "TopOff": 0.82, "Maze": 1.00,
    "CleanHouse": 0.28, "Harvester": 0.82,
    "DoorKey": 0.50, "OneStroke": 0.72, "Seeder": 0.57, "Snake": 0.25,
}  # fmt: skip
# Carvalho et al. 2024 (lelis suite), CEBS column of SPEC §9.
PUBLISHED_CEBS = {
    "StairClimber": 1.00, "Maze": 1.00, "TopOff": 1.00, "FourCorners": 1.00,
    "Harvester": 1.00, "CleanHouse": 1.00,
    "DoorKey": 0.50, "OneStroke": 0.90, "Seeder": 1.00, "Snake": 0.26,
}  # fmt: skip
LATENT_METHODS = ("best-sampled", "cem", "cebs")
CHECKPOINTS = (10**2, 10**3, 10**4, 10**5, 10**6)


def published(suite: str, method: str, task: str) -> tuple[float | None, int | None]:
    """The published final return (and median evaluations to 1.0, where known) to compare."""
    if suite == "lelis" and method in ("hc", "shc"):
        return PUBLISHED_HC.get(task, (None, None))
    table = {
        ("lelis", "cebs"): PUBLISHED_CEBS,
        ("hprl", "best-sampled"): PUBLISHED_BEST_SAMPLED,
        ("hprl", "cem"): PUBLISHED_LEAPS_OURS,
    }.get((suite, method), {})
    return table.get(task), None


def _run(job: tuple[str, str, str, int, int, str, dict]) -> dict:
    task, suite, method, seed, budget, out_dir, config = job
    from rl.evaluate import Evaluator

    evaluator = Evaluator(task, suite)
    spec = RunSpec(method, evaluator.search_problem(), budget, seed, config)
    resume = (Path(out_dir) / "checkpoint.json").exists()
    result = run_search(spec, evaluator, out_dir=out_dir, resume=resume, progress=False)
    return result.to_json()


def _throughput(task: str, suite: str, method: str, budget: int, seed: int, config: dict) -> float:
    """Evaluations/s of one warm search that never stops early (the maximum return is +inf)."""
    from rl.evaluate import Evaluator

    evaluator = Evaluator(task, suite)
    problem = dataclasses.replace(evaluator.search_problem(), max_return=math.inf)
    warm = RunSpec(method, problem, 200, seed, config)
    run_search(warm, evaluator, progress=False)  # compiles the kernel and the task's rule
    spec = RunSpec(method, problem, budget, seed, config)
    result = run_search(spec, evaluator, progress=False)
    return result.evaluations / result.wall_time


def _load(path: Path, budget: int, config: dict) -> SearchResult | None:
    """The finished run in `path` if it had this budget and these settings."""
    try:
        data = json.loads((path / RESULT_FILE).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    stored = data.get("spec", {}).get("config", {})
    if data.get("budget") != budget or any(stored.get(k) != v for k, v in config.items()):
        return None
    return SearchResult.from_json(data)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", default="lelis", help="task suite (default lelis)")
    parser.add_argument("--method", default="hc", help="search method (default hc)")
    parser.add_argument(
        "--model",
        metavar="MODEL_DIR",
        help="VAE of the latent methods (best-sampled, cem, cebs); default: the shipped one",
    )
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
    config: dict = {}
    if args.model is not None:
        if args.method not in LATENT_METHODS:
            parser.error(f"--model is for the latent methods ({', '.join(LATENT_METHODS)})")
        config["model"] = str(Path(args.model).resolve())
    if args.throughput:
        rows = []
        print("task | evaluations/s | 10^6 evaluations (min)")
        print("--- | --- | ---")
        for task in tasks:
            rate = _throughput(task, args.suite, args.method, args.throughput, 0, config)
            rows.append({"task": task, "evaluations_per_second": rate})
            print(f"{task} | {rate:,.0f} | {1e6 / rate / 60:.1f}")
        if args.json:
            atomic_write_json(
                args.json,
                {"suite": args.suite, "method": args.method, "budget": args.throughput,
                 "config": config, "rows": rows},
            )  # fmt: skip
        return 0
    seeds = parse_seeds(args.seeds)
    root = Path(args.runs_dir) / args.suite / args.method
    results: dict[str, list[SearchResult]] = {task: [] for task in tasks}
    jobs = []
    for task in tasks:
        for seed in seeds:
            out = root / task / f"seed_{seed}"
            done = _load(out, args.budget, config)
            if done is not None:
                results[task].append(done)
            else:
                jobs.append((task, args.suite, args.method, seed, args.budget, str(out), config))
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
        reference = published(args.suite, args.method, task)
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
                "published_final": reference[0],
                "published_median_evaluations": reference[1],
            }
        )

    header = ["task", "seeds", *[f"@1e{int(math.log10(n))}" for n in checkpoints]]
    header += ["final ± std", "solved", "median evals", "published", "evals/s"]
    print(" | ".join(header))
    print(" | ".join("---" for _ in header))
    for row in rows:
        median = row["median_evaluations_to_solve"]
        pub_final, pub_median = row["published_final"], row["published_median_evaluations"]
        shown = "-" if pub_final is None else f"{pub_final:.2f}"
        if pub_median is not None:
            shown += f" ({pub_median:,})"
        cells = [row["task"], str(row["seeds"])]
        cells += [f"{row['mean_best_at'][str(n)]:.3f}" for n in checkpoints]
        cells += [
            f"{row['final_mean']:.3f} ± {row['final_std']:.3f}",
            f"{row['solved']}/{row['seeds']}",
            "-" if median is None else f"{median:,.0f}",
            shown,
            f"{row['evaluations_per_second']:,.0f}",
        ]
        print(" | ".join(cells))
    if args.json:
        atomic_write_json(
            args.json,
            {"suite": args.suite, "method": args.method, "budget": args.budget,
             "config": config, "seeds": seeds, "rows": rows},
        )  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
