"""How often the `default` PPO or SAC preset (and variants of it) solves a task in a short budget.

    .venv/bin/python benchmarks/hprl_presets.py --task StairClimber --budget 20480 \
        --seeds 0-6 --variant 'clip 0.8={"clip_range": 0.8}' \
        --variant 'clip 0.4={"clip_range": 0.4}' \
        --json benchmarks/results/hprl_presets_stairclimber.json

Each variant replaces fields of the `--base` preset (`rl.hprl.agents.PPO_PRESETS`, or
`SAC_PRESETS` with `--method hprl-sac`; `default` unless said) with a JSON object of
`PPOSettings` (`SACSettings`) fields (`default={}` is the base as shipped) and runs the method on
the task for each seed, as `karel search --method hprl-ppo --budget N --seed S` does (a run
stops once its deterministic policy solves the suite's evaluation configurations). The table
gives, per variant, the seeds solved, the mean best evaluation return, the median macro steps to
solve (over solved seeds) and the mean last evaluation return (the deterministic policy's return
at the end of the run: below the best where the policy moved away from its best program). These
are learning outcomes, not timings.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

from karel_lang.config import parse_seeds
from rl.evaluate import Evaluator
from rl.hprl import agents
from synth.runner import RunSpec, run_search

PRESETS: dict[str, dict[str, Any]] = {
    "hprl-ppo": agents.PPO_PRESETS,
    "hprl-sac": agents.SAC_PRESETS,
}


def _variant(text: str) -> tuple[str, dict[str, Any]]:
    name, _, fields = text.partition("=")
    if not fields:
        raise argparse.ArgumentTypeError(f"expected NAME=JSON, got {text!r}")
    return name, json.loads(fields)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="StairClimber")
    parser.add_argument("--suite", default="hprl")
    parser.add_argument("--budget", type=int, default=20480, help="macro steps per run")
    parser.add_argument("--seeds", default="0-6")
    parser.add_argument(
        "--method", choices=sorted(PRESETS), default="hprl-ppo",
        help="the agent whose presets the variants change (default: hprl-ppo)",
    )  # fmt: skip
    parser.add_argument(
        "--variant", type=_variant, action="append",
        help="NAME=JSON: PPOSettings (SACSettings) fields to replace in the --base preset "
        "(repeatable)",
    )  # fmt: skip
    parser.add_argument(
        "--base", default="default",
        help="the preset the variants change (default: default; the PPO pilots measured "
        "before default changed name theirs with --base default-v1)",
    )  # fmt: skip
    parser.add_argument("--json", type=Path, help="write the runs and the table here")
    args = parser.parse_args(argv)
    presets = PRESETS[args.method]
    if args.base not in presets:
        parser.error(f"--base: {args.method} has the presets {', '.join(sorted(presets))}")
    variants = dict(args.variant or [("default", {})])
    shipped = presets["default"]
    base = presets[args.base]
    rows, runs = [], []
    try:
        for name, fields in variants.items():
            presets["default"] = dataclasses.replace(base, **fields)
            outcomes = []
            for seed in parse_seeds(args.seeds):
                score = Evaluator(args.task, args.suite)
                spec = RunSpec(args.method, score.search_problem(), args.budget, seed, {})
                with tempfile.TemporaryDirectory(prefix="hprl-preset-") as out:
                    result = run_search(spec, score, out_dir=out, progress=False)
                    report = json.loads((Path(out) / "result.json").read_text())["report"]
                curve = [[p["macro_steps"], p["evaluation_return"]] for p in report["curve"]]
                outcome = {"variant": name, "fields": fields, "seed": seed,
                           "best_return": result.best_return,
                           "macro_steps_to_solve": result.evaluations_to_solve(),
                           "last_return": curve[-1][1] if curve else None,
                           "curve": curve}  # fmt: skip
                outcomes.append(outcome)
                runs.append(outcome)
            solved = [o["macro_steps_to_solve"] for o in outcomes if o["macro_steps_to_solve"]]
            rows.append({
                "variant": name, "fields": fields, "seeds": len(outcomes), "solved": len(solved),
                "mean_best_return": statistics.fmean(o["best_return"] for o in outcomes),
                "median_macro_steps_to_solve": statistics.median(solved) if solved else None,
                "mean_last_return": statistics.fmean(
                    o["last_return"] for o in outcomes if o["last_return"] is not None
                ) if any(o["last_return"] is not None for o in outcomes) else None,
            })  # fmt: skip
    finally:
        presets["default"] = shipped
    print(f"{args.method}, {args.task} ({args.suite}), {args.budget:,} macro steps per run")
    print(f"{'variant':<16} {'solved':>8} {'mean best':>10} {'median to solve':>16} {'last':>6}")
    for row in rows:
        median = row["median_macro_steps_to_solve"]
        last = row["mean_last_return"]
        print(
            f"{row['variant']:<16} {row['solved']:>4}/{row['seeds']:<3} "
            f"{row['mean_best_return']:>10.3f} {'–' if median is None else f'{median:,.0f}':>16} "
            f"{'–' if last is None else f'{last:.3f}':>6}"
        )
    if args.json:
        payload = {
            "method": args.method, "task": args.task, "suite": args.suite,
            "budget": args.budget, "base": args.base,
            "rows": rows,
            "runs": runs,
            "command": " ".join(["python", "benchmarks/hprl_presets.py", *sys.argv[1:]]),
        }  # fmt: skip
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
