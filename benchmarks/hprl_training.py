"""Training throughput of `hprl-ppo`: macro steps per second with learning, and where it goes.

    .venv/bin/python benchmarks/hprl_training.py [--task CleanHouse StairClimber]
        [--macro-steps 8192] [--repeats 3] [--clock cpu] [--seed 0]
        [--json benchmarks/results/hprl_training.json]

`benchmarks/hprl.py` times the meta environment alone (issue 12's target excludes learning);
this one times what a training run really does per macro step with the project's default PPO
preset (16 envs x 32 steps, 10 epochs of 4 minibatches): the strategy's own loop (rollout,
PPO update, scoring the deterministic policy's composed program), one torch thread. For each
task it reports the median over `--repeats` runs of `--macro-steps` macro steps after one warm-up
chunk (numba's and the mask table's first calls), split into

- `rollout`: collecting the chunk (the policy's forward passes, decode + run of the sub-programs);
- `update`: SB3's `PPO.train` (the epochs of minibatch gradient steps);
- `rest`: scoring the policy's program after each chunk and SB3's bookkeeping.

`--clock cpu` (the default) times the process's CPU time, less disturbed by other processes on
a shared machine than the wall clock.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from karel_lang.config import validate_config
from rl.evaluate import Evaluator
from rl.hprl.strategy import HprlPPO
from synth.evaluator import BudgetedEvaluator

CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


def _run(task: str, macro_steps: int, seed: int, clock: str) -> dict[str, float]:
    """Seconds spent in rollouts, updates and the rest over `macro_steps` macro steps."""
    now = CLOCKS[clock]
    evaluator = Evaluator(task, "hprl")
    problem = evaluator.search_problem()
    config = validate_config(HprlPPO.Config())
    # No return ends the run: solving the task must not stop the timing.
    budget = BudgetedEvaluator(evaluator, 10 * macro_steps, max_return=float("inf"))
    strategy = HprlPPO(config, problem, budget, np.random.default_rng(seed))
    strategy.start()
    model = strategy.model
    spent = {"rollout": 0.0, "update": 0.0}
    train, collect = model.train, model.collect_rollouts

    def timed(name: str, function: Any) -> Any:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            start = now()
            try:
                return function(*args, **kwargs)
            finally:
                spent[name] += now() - start

        return wrapper

    strategy.step()  # warm-up: compiled code and the mask table's first rows
    model.train, model.collect_rollouts = timed("update", train), timed("rollout", collect)
    start_steps, start = model.num_timesteps, now()
    while model.num_timesteps - start_steps < macro_steps:
        strategy.step()
    total = now() - start
    done = model.num_timesteps - start_steps
    return {
        "macro_steps": done,
        "seconds": total,
        "rollout": spent["rollout"],
        "update": spent["update"],
        "rest": total - spent["rollout"] - spent["update"],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", nargs="+", default=["CleanHouse", "StairClimber"])
    parser.add_argument("--macro-steps", type=int, default=8192, help="per timed run")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="write the rows here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    rows = []
    print(f"{'task':<14} {'macro steps/s':>14} {'rollout s':>10} {'update s':>9} {'rest s':>7}")
    for task in args.task:
        runs = [
            _run(task, args.macro_steps, args.seed + i, args.clock) for i in range(args.repeats)
        ]
        rates = [r["macro_steps"] / r["seconds"] for r in runs]
        middle = runs[rates.index(statistics.median(rates))] if len(runs) % 2 else runs[0]
        row = {"task": task, "macro_steps_per_s": statistics.median(rates), "runs": runs}
        rows.append(row)
        print(
            f"{task:<14} {row['macro_steps_per_s']:>14,.0f} {middle['rollout']:>10.1f} "
            f"{middle['update']:>9.1f} {middle['rest']:>7.1f}"
        )
    if args.json:
        payload = {
            "preset": "default", "clock": args.clock, "threads": 1, "repeats": args.repeats,
            "macro_steps": args.macro_steps, "machine": platform.machine(), "rows": rows,
            "command": " ".join(["python", "benchmarks/hprl_training.py", *sys.argv[1:]]),
        }  # fmt: skip
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
