"""`karel search`: run a synthesis strategy on a task, one seed or many in parallel."""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from karel_lang.config import add_config_arguments, parse_seeds
from karel_lang.errors import KarelError
from karel_lang.fileio import atomic_write_json
from karel_lang.printer import to_indented
from synth.api import SearchResult, get_strategy, strategy_names
from synth.runner import CHECKPOINT_FILE, RunSpec, run_search

__all__ = ["register", "render_best"]


def _score_for(task: str, suite: str):  # -> rl.evaluate.Evaluator (imported lazily)
    from rl.evaluate import Evaluator

    return Evaluator(task, suite)


def render_best(result: SearchResult, path: Path, suite: str, config_index: int = 0) -> None:
    """An animated GIF of the best program running on one start state of the task."""
    from karel_lang.render import render_gif

    evaluator = _score_for(result.task, suite)
    run = evaluator.run(result.best_program, trace=True)
    trace = run.traces[config_index]
    start = evaluator.start_states.world(config_index)
    worlds = [start, *trace.worlds()]
    # Long runs are sampled so the GIF stays small; the first and last frames are kept.
    if len(worlds) > 400:
        stride = len(worlds) // 400 + 1
        worlds = [*worlds[::stride], worlds[-1]]
    render_gif(worlds, path, fps=8)


def _run_one(job: dict[str, Any]) -> dict[str, Any]:
    """One seed's search (also the worker function for --seeds)."""
    spec = RunSpec.from_json(job["spec"])
    out_dir = job["out_dir"]
    score = _score_for(spec.problem.task, spec.problem.suite)
    result = run_search(
        spec, score, out_dir=out_dir, resume=job["resume"], progress=job["progress"]
    )
    if job["gif"] and out_dir is not None and result.best_program is not None:
        render_best(result, Path(out_dir) / "best.gif", spec.problem.suite)
    return result.to_json()


def _method_config(args: argparse.Namespace) -> dict[str, Any]:
    strategy = get_strategy(args.method)
    values: dict[str, Any] = {}
    for name in strategy.Config.__dataclass_fields__:
        value = getattr(args, name, None)
        if value is not None:
            values[name] = value
    return values


def _summary(results: list[dict[str, Any]]) -> dict[str, Any]:
    returns = [r["best_return"] for r in results]
    solved = [r["evaluations_to_solve"] for r in results if r["evaluations_to_solve"]]
    return {
        "seeds": [r["seed"] for r in results],
        "mean_return": statistics.fmean(returns),
        "std_return": statistics.pstdev(returns) if len(returns) > 1 else 0.0,
        "solved": len(solved),
        "median_evaluations_to_solve": statistics.median(solved) if solved else None,
        "results": results,
    }


def _cmd_search(args: argparse.Namespace) -> int:
    if args.resume:
        checkpoint = Path(args.resume) / CHECKPOINT_FILE
        try:
            stored = json.loads(checkpoint.read_text(encoding="utf-8"))["spec"]
        except (OSError, json.JSONDecodeError, KeyError) as error:
            raise KarelError(
                f"--resume {args.resume}: no readable {CHECKPOINT_FILE} ({error})"
            ) from None
        jobs = [
            {"spec": stored, "out_dir": args.resume, "resume": True,
             "progress": not args.no_progress, "gif": args.gif}
        ]  # fmt: skip
    else:
        if args.task is None:
            raise KarelError("--task is required (see `karel tasks` for the names)")
        if args.gif and args.out is None:
            raise KarelError("--gif writes OUT/best.gif: give --out DIR too")
        seeds = parse_seeds(args.seeds) if args.seeds else [args.seed]
        evaluator = _score_for(args.task, args.suite)  # validates the task name early
        problem = evaluator.search_problem()
        config = _method_config(args)
        jobs = []
        for seed in seeds:
            out_dir = args.out
            if out_dir is not None and len(seeds) > 1:
                out_dir = str(Path(out_dir) / f"seed_{seed}")
            spec = RunSpec(args.method, problem, args.budget, seed, config)
            jobs.append(
                {"spec": spec.to_json(), "out_dir": out_dir, "resume": False,
                 "progress": not args.no_progress and len(seeds) == 1, "gif": args.gif}
            )  # fmt: skip
    if len(jobs) == 1:
        try:
            results = [_run_one(jobs[0])]
        except KeyboardInterrupt:
            where = jobs[0]["out_dir"]
            if where is not None and (Path(where) / CHECKPOINT_FILE).exists():
                print(f"interrupted; continue with: karel search --resume {where}", file=sys.stderr)
            raise
    else:
        workers = args.workers or os.cpu_count() or 1
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
            results = []
            for result in pool.map(_run_one, jobs):
                results.append(result)
                if not args.json:
                    print(
                        f"seed {result['seed']}: return {result['best_return']:.4f} after "
                        f"{result['evaluations']} evaluations ({result['wall_time']:.1f} s)",
                        file=sys.stderr,
                    )
    summary = _summary(results)
    if args.out is not None and len(results) > 1:
        atomic_write_json(Path(args.out) / "summary.json", summary)
    if args.json:
        print(json.dumps(summary if len(results) > 1 else results[0], indent=2))
        return 0
    for result in results:
        if len(results) == 1:
            from karel_lang.parser import parse_any

            program = result["best_program"]
            print(to_indented(parse_any(program)) if program else "(no program evaluated)")
        solved = result["evaluations_to_solve"]
        status = f"solved after {solved} evaluations" if solved else "not solved"
        print(
            f"seed {result['seed']}: {result['method']} on {result['task']} ({result['suite']}): "
            f"return {result['best_return']:.4f}, {status}, {result['evaluations']} evaluations "
            f"in {result['wall_time']:.1f} s"
        )
    if len(results) > 1:
        median = summary["median_evaluations_to_solve"]
        print(
            f"{len(results)} seeds: mean return {summary['mean_return']:.4f} ± "
            f"{summary['std_return']:.4f}; solved {summary['solved']}/{len(results)}"
            + (f", median {median:g} evaluations to solve" if median is not None else "")
        )
    if jobs[0]["out_dir"] is not None:
        print(f"results in {args.out or args.resume}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "search",
        help="synthesise a program for a task",
        description="Search for a program that solves a task with one of the synthesis "
        "strategies, under a budget of program evaluations (every evaluated program counts, "
        "as in the reference). Writes OUT/result.json, OUT/best.karel (and OUT/best.gif with "
        "--gif); with several seeds, one folder per seed and OUT/summary.json.",
    )
    parser.add_argument("--task", help="task name (see `karel tasks`), e.g. CleanHouse")
    parser.add_argument(
        "--suite", default="hprl", help="task suite: hprl (the paper's, default) or lelis"
    )
    parser.add_argument(
        "--method", default="hc", choices=strategy_names(), help="search strategy (default hc)"
    )
    parser.add_argument(
        "--budget", type=int, default=1_000_000,
        help="program evaluations allowed (default 1000000, the HC paper's); for hprl-ppo and "
        "hprl-sac: macro steps (decoded and executed sub-programs)",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument(
        "--seeds", help="several seeds, e.g. 1-32 or 0,3,5-7: run in parallel, report mean ± std"
    )
    parser.add_argument(
        "--workers", type=int, help="worker processes for --seeds (default: all CPU cores)"
    )
    parser.add_argument("--out", help="directory for results and checkpoints")
    parser.add_argument(
        "--resume", metavar="DIR", help="continue the interrupted run whose checkpoint is in DIR"
    )
    parser.add_argument("--gif", action="store_true", help="also write OUT/best.gif")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    seen: set[str] = set()
    configs = {name: get_strategy(name).Config for name in strategy_names()}
    for name, config in configs.items():
        fields = set(config.__dataclass_fields__)
        sharing = [
            other
            for other, other_config in configs.items()
            if other != name and fields & set(other_config.__dataclass_fields__)
        ]
        note = f"(some also apply to: {', '.join(sharing)})" if sharing else None
        group = parser.add_argument_group(f"--method {name} options", note)
        add_config_arguments(group, config, seen=seen)
    parser.set_defaults(handler=_cmd_search)
