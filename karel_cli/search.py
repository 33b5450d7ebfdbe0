"""`karel search`: run a synthesis strategy on a task, one seed or many in parallel."""

from __future__ import annotations

import argparse
import json
import logging
import os
import statistics
from pathlib import Path
from typing import Any

from karel_lang.config import add_config_arguments, non_negative_int, parse_seeds, positive_int
from karel_lang.errors import KarelError, MissingDependencyError
from karel_lang.fileio import atomic_write_json
from karel_lang.printer import to_indented
from synth.api import SearchResult, get_strategy, strategy_names
from synth.runner import CHECKPOINT_FILE, RESULT_FILE, RunSpec, run_search

__all__ = ["register", "render_best"]

log = logging.getLogger(__name__)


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


GROUP_FILE = "group.json"
SUMMARY_FILE = "summary.json"
# Files whose presence means a folder already holds a run (ours, or one of a seed group).
_RUN_FILES = (CHECKPOINT_FILE, RESULT_FILE, GROUP_FILE, SUMMARY_FILE)
# What --resume may be combined with: how to show the run, not what it computes.
_RESUME_FLAGS = {"resume", "no_progress", "json", "gif", "workers"}


def _refuse_existing_run(out: str, force: bool) -> None:
    """One policy for output folders: another run's files are never silently overwritten."""
    directory = Path(out)
    if directory.exists() and not directory.is_dir():
        raise KarelError(f"--out {out} is a file, not a folder")
    held = [name for name in _RUN_FILES if (directory / name).exists()]
    held += [p.name for p in sorted(directory.glob("seed_*")) if p.is_dir()]
    if held and not force:
        raise KarelError(
            f"--out {out} already holds a run ({', '.join(held)}); continue it with "
            f"`karel search --resume {out}`, or start over with --force"
        )


def _flags_given_with_resume(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list:
    """The options of `args` that differ from their defaults and --resume does not allow."""
    given = []
    for action in parser._actions:
        if action.dest in _RESUME_FLAGS or action.dest == "help":
            continue
        if getattr(args, action.dest, action.default) != action.default:
            given.append(action.option_strings[0] if action.option_strings else action.dest)
    return given


def _read_json(path: Path, what: str) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise KarelError(f"{path}: not a readable {what} ({error})") from None
    if not isinstance(data, dict):
        raise KarelError(f"{path}: not a {what} (a JSON object was expected)")
    return data


def _resume_jobs(args: argparse.Namespace) -> tuple[list[dict[str, Any]], list[dict], str]:
    """Jobs that continue the run (or seed group) in --resume DIR, and the finished results."""
    directory = Path(args.resume)
    group = directory / GROUP_FILE
    if group.exists():
        stored = _read_json(group, "seed group file")
        try:
            base, seeds = stored["spec"], [int(seed) for seed in stored["seeds"]]
        except (KeyError, TypeError, ValueError) as error:
            raise KarelError(f"{group}: not a seed group file (missing {error})") from None
        jobs: list[dict[str, Any]] = []
        finished: list[dict] = []
        for seed in seeds:
            out_dir = directory / f"seed_{seed}"
            if (out_dir / RESULT_FILE).exists():
                finished.append(_read_json(out_dir / RESULT_FILE, "result file"))
                continue
            resume = (out_dir / CHECKPOINT_FILE).exists()
            jobs.append(
                {"spec": {**base, "seed": seed}, "out_dir": str(out_dir), "resume": resume,
                 "progress": False, "gif": args.gif}
            )  # fmt: skip
        return jobs, finished, "group"
    checkpoint = directory / CHECKPOINT_FILE
    if not checkpoint.exists():
        done = " (it has finished: see result.json)" if (directory / RESULT_FILE).exists() else ""
        raise KarelError(f"--resume {args.resume}: no {CHECKPOINT_FILE} to resume{done}")
    stored = _read_json(checkpoint, "checkpoint")
    try:
        RunSpec.from_json(stored["spec"])
    except (KeyError, KarelError) as error:
        raise KarelError(f"{checkpoint}: damaged ({error}); start again with --force") from None
    job = {"spec": stored["spec"], "out_dir": args.resume, "resume": True,
           "progress": not args.no_progress, "gif": args.gif}  # fmt: skip
    return [job], [], "single"


def _run_parallel(jobs: list[dict[str, Any]], workers: int, quiet: bool) -> list[dict]:
    """Run jobs in worker processes; on Ctrl-C or SIGTERM the running ones checkpoint and
    queued seeds never start (karel_lang.workers)."""
    from karel_lang.workers import worker_pool

    results = []
    with worker_pool(min(workers, len(jobs))) as pool:
        futures = [pool.submit(_run_one, job) for job in jobs]
        for future in futures:
            result = future.result()
            results.append(result)
            if not quiet:
                log.info(
                    "seed %s: return %.4f after %s evaluations (%.1f s)",
                    result["seed"], result["best_return"], result["evaluations"],
                    result["wall_time"],
                )  # fmt: skip
    return results


def _cmd_search(args: argparse.Namespace) -> int:
    parser = args.parser
    if args.resume:
        conflicting = _flags_given_with_resume(parser, args)
        if conflicting:
            raise KarelError(
                f"--resume takes the run's settings from its checkpoint; drop "
                f"{', '.join(conflicting)} (only --no-progress, --json, --gif and --workers "
                "go with --resume)"
            )
        jobs, finished, kind = _resume_jobs(args)
        group_dir = args.resume if kind == "group" else None
    else:
        if args.task is None:
            raise KarelError("--task is required (see `karel tasks` for the names)")
        if args.gif and args.out is None:
            raise KarelError("--gif writes OUT/best.gif: give --out DIR too")
        if args.out is not None:
            _refuse_existing_run(args.out, args.force)
        seeds = parse_seeds(args.seeds) if args.seeds else [args.seed]
        evaluator = _score_for(args.task, args.suite)  # validates the task name early
        problem = evaluator.search_problem()
        config = _method_config(args)
        jobs, finished = [], []
        group_dir = args.out if args.out is not None and len(seeds) > 1 else None
        for seed in seeds:
            out_dir = args.out
            if group_dir is not None:
                out_dir = str(Path(group_dir) / f"seed_{seed}")
            spec = RunSpec(args.method, problem, args.budget, seed, config)
            jobs.append(
                {"spec": spec.to_json(), "out_dir": out_dir, "resume": False,
                 "progress": not args.no_progress and len(seeds) == 1, "gif": args.gif}
            )  # fmt: skip
        if group_dir is not None:
            base = RunSpec(args.method, problem, args.budget, seeds[0], config).to_json()
            Path(group_dir).mkdir(parents=True, exist_ok=True)
            atomic_write_json(Path(group_dir) / GROUP_FILE, {"spec": base, "seeds": seeds})
    where = group_dir if group_dir is not None else (jobs[0]["out_dir"] if jobs else None)
    try:
        if len(jobs) == 1 and group_dir is None:
            results = [_run_one(jobs[0])]
        elif jobs:
            results = _run_parallel(jobs, args.workers or os.cpu_count() or 1, args.json)
        else:
            results = []
    except KeyboardInterrupt:
        if where is not None:
            log.warning("interrupted; continue with: karel search --resume %s", where)
        raise
    results = sorted(finished + results, key=lambda r: r["seed"])
    summary = _summary(results)
    if group_dir is not None:
        atomic_write_json(Path(group_dir) / SUMMARY_FILE, summary)
    if args.json:
        print(
            json.dumps(
                summary if group_dir is not None or len(results) > 1 else results[0], indent=2
            )
        )
        return 0
    for result in results:
        if len(results) == 1 and group_dir is None:
            from karel_lang.parser import parse_any

            program = result["best_program"]
            if program:
                print(to_indented(parse_any(program)))
            elif get_strategy(result["method"]).result_kind == "policy":
                from rl.baselines.drl import BEST_POLICY

                print(f"(a policy, not a program: {BEST_POLICY} in the run folder with --out)")
            elif (result.get("config") or {}).get("observation") == "state":
                print(
                    "(a closed-loop policy: one composed program per evaluation "
                    "configuration, in policy-programs.txt in the run folder with --out)"
                )
            else:
                print("(no program evaluated)")
        solved = result["evaluations_to_solve"]
        status = f"solved after {solved} evaluations" if solved else "not solved"
        print(
            f"seed {result['seed']}: {result['method']} on {result['task']} ({result['suite']}): "
            f"return {result['best_return']:.4f}, {status}, {result['evaluations']} evaluations "
            f"in {result['wall_time']:.1f} s"
        )
    if group_dir is not None or len(results) > 1:
        median = summary["median_evaluations_to_solve"]
        print(
            f"{len(results)} seeds: mean return {summary['mean_return']:.4f} ± "
            f"{summary['std_return']:.4f}; solved {summary['solved']}/{len(results)}"
            + (f", median {median:g} evaluations to solve" if median is not None else "")
        )
    if where is not None:
        print(f"results in {where}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "search",
        help="synthesise a program for a task",
        description="Search for a program that solves a task with one of the synthesis "
        "strategies, under a budget of program evaluations (every evaluated program counts, "
        "as in the reference). Writes OUT/result.json, OUT/best.karel (and OUT/best.gif with "
        "--gif); with several seeds, one folder per seed and OUT/summary.json. The deep-RL "
        "baselines drl and drl-abs train a policy instead (OUT/best_policy.zip, an SB3 "
        "archive; no best.karel); viper distils one into a decision tree and writes it as "
        "OUT/best.karel.",
    )
    parser.add_argument("--task", help="task name (see `karel tasks`), e.g. CleanHouse")
    parser.add_argument(
        "--suite", default="hprl", help="task suite: hprl (the paper's, default) or lelis"
    )
    parser.add_argument(
        "--method", default="hc", choices=strategy_names(), help="search strategy (default hc)"
    )
    parser.add_argument(
        "--budget", type=positive_int, default=1_000_000,
        help="program evaluations allowed (default 1000000, the HC paper's); for hprl-ppo and "
        "hprl-sac: macro steps (decoded and executed sub-programs); for drl, drl-abs and "
        "viper: environment steps (one action of one environment; the papers' DRL runs used "
        "2000000)",
    )  # fmt: skip
    parser.add_argument("--seed", type=non_negative_int, default=0, help="random seed (default 0)")
    parser.add_argument(
        "--seeds", help="several seeds, e.g. 1-32 or 0,3,5-7: run in parallel, report mean ± std"
    )
    parser.add_argument(
        "--workers", type=positive_int,
        help="worker processes for --seeds (default: all CPU cores)",
    )  # fmt: skip
    parser.add_argument(
        "--out", help="directory for results and checkpoints (refused if it holds another run)"
    )
    parser.add_argument(
        "--force", action="store_true", help="with --out: overwrite the run already there"
    )
    parser.add_argument(
        "--resume", metavar="DIR",
        help="continue the interrupted run (or seed group) in DIR, with its own settings; "
        "finished seeds are kept",
    )  # fmt: skip
    parser.add_argument("--gif", action="store_true", help="also write OUT/best.gif")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    seen: set[str] = set()
    configs = {}
    for name in strategy_names():
        try:
            configs[name] = get_strategy(name).Config
        except MissingDependencyError:  # listed; choosing it says what to install
            continue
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
