"""Training speed of `drl` and `drl-abs`: the libraries' original agents against this project's
faster ones, environment steps per CPU second, interleaved in one process.

    .venv/bin/python benchmarks/drl_training.py [--task Maze] [--suite hprl]
        [--runs drl:paper drl:fast drl-abs:paper drl-abs:fast] [--repeats 5]
        [--clock cpu] [--json benchmarks/results/drl_training.json]

For each method and preset, two `PolicyTrainer`s with the same seed are built: `reference`
(`make_agent(reference=True)`: SB3's / sb3-contrib's own policy and Adam loop) and `fast` (what
the strategies train: fused Adam and, for the LSTM, `rl.recurrent.WholeSequenceLstmPolicy`).
After one warm-up rollout each (numba's and oneDNN's first calls), they alternate, one
`train()` (a rollout of n_envs x n_steps environment steps and its PPO update) at a time,
`--repeats` times, so a change in the machine's load hits both alike. Reported per variant:
the median of environment steps per second (rollouts and updates, as the runs' reports count
`env_steps_per_cpu_s`), the median seconds of the rollout and of the update of one `train()`,
the CPU time 2M steps would take at that speed, and one evaluation's seconds (the
deterministic and the stochastic policy on the suite's evaluation configurations, as every
`--eval-every` steps), after the timed rollouts. One torch thread (the strategies' default).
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

import torch

from rl.baselines.agents import settings_for
from rl.baselines.trainer import PolicyTrainer
from rl.evaluate import resolve_task

CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}
METHODS = {"drl": (False, "grid"), "drl-abs": (True, "perceptions")}
VARIANTS = ("reference", "fast")
TABLE_STEPS = 2_000_000  # the baselines table's budget per run


def _timed(model: Any, spent: dict[str, float], now: Any) -> None:
    """Accumulate the model's rollout and update seconds into `spent`."""
    for name, attribute in (("rollout", "collect_rollouts"), ("update", "train")):
        function = getattr(model, attribute)

        def wrapper(*args: Any, _f: Any = function, _n: str = name, **kwargs: Any) -> Any:
            start = now()
            try:
                return _f(*args, **kwargs)
            finally:
                spent[_n] += now() - start

        setattr(model, attribute, wrapper)


def _measure(
    task: str, suite: str, method: str, preset: str, repeats: int, clock: str, seed: int
) -> dict[str, Any]:
    now = CLOCKS[clock]
    recurrent, observation = METHODS[method]
    settings = settings_for(preset, recurrent)
    problem = resolve_task(task, suite)
    trainers, spent = {}, {}
    for variant in VARIANTS:
        trainer = PolicyTrainer(
            problem, settings, recurrent=recurrent, observation=observation, seed=seed,
            reference=variant == "reference",
        )  # fmt: skip
        trainer.train()  # warm-up
        spent[variant] = {"rollout": 0.0, "update": 0.0}
        _timed(trainer.model, spent[variant], now)
        trainers[variant] = trainer
    samples: dict[str, list[dict[str, float]]] = {v: [] for v in VARIANTS}
    for _ in range(repeats):
        for variant in VARIANTS:
            parts = spent[variant]
            parts["rollout"] = parts["update"] = 0.0
            start = now()
            steps = trainers[variant].train()
            seconds = now() - start
            samples[variant].append(
                {"env_steps": steps, "seconds": seconds, **parts, "rate": steps / seconds}
            )
    row: dict[str, Any] = {"method": method, "preset": preset, "chunk": trainers["fast"].chunk}
    for variant in VARIANTS:
        runs = samples[variant]
        start = now()
        trainers[variant].evaluate()
        rate = statistics.median(r["rate"] for r in runs)
        row[variant] = {
            "env_steps_per_s": rate,
            "rollout_s": statistics.median(r["rollout"] for r in runs),
            "update_s": statistics.median(r["update"] for r in runs),
            "hours_for_2M": TABLE_STEPS / rate / 3600,
            "evaluation_s": now() - start,
            "runs": runs,
        }
    row["speedup"] = row["fast"]["env_steps_per_s"] / row["reference"]["env_steps_per_s"]
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="Maze")
    parser.add_argument("--suite", default="hprl")
    parser.add_argument(
        "--runs", nargs="+", default=["drl:paper", "drl:fast", "drl-abs:paper", "drl-abs:fast"],
        help="METHOD:PRESET pairs",
    )  # fmt: skip
    parser.add_argument("--repeats", type=int, default=5, help="timed rollouts per variant")
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="write the rows here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    pairs = []
    for text in args.runs:
        method, _, preset = text.partition(":")
        if method not in METHODS or not preset:
            parser.error(f"--runs takes METHOD:PRESET with METHOD in {', '.join(METHODS)}")
        settings_for(preset, METHODS[method][0])  # an unknown preset fails here
        pairs.append((method, preset))

    unit = "CPU s" if args.clock == "cpu" else "s"
    print(
        f"{'method':<8} {'preset':<6} {'variant':<9} {'steps/' + unit:>12} {'rollout':>8} "
        f"{'update':>8} {'2M steps':>9} {'eval':>6} {'speedup':>8}"
    )
    rows = []
    for method, preset in pairs:
        row = _measure(args.task, args.suite, method, preset, args.repeats, args.clock, args.seed)
        rows.append(row)
        for variant in VARIANTS:
            v = row[variant]
            shown = f"{row['speedup']:.2f}x" if variant == "fast" else ""
            print(
                f"{method:<8} {preset:<6} {variant:<9} {v['env_steps_per_s']:>12,.0f} "
                f"{v['rollout_s']:>7.2f}s {v['update_s']:>7.2f}s {v['hours_for_2M']:>8.2f}h "
                f"{v['evaluation_s']:>5.1f}s {shown:>8}",
                flush=True,
            )
    if args.json:
        payload = {
            "task": args.task, "suite": args.suite, "clock": args.clock, "threads": 1,
            "repeats": args.repeats, "machine": platform.machine(),
            "torch": torch.__version__, "rows": rows,
            "command": " ".join(["python", "benchmarks/drl_training.py", *sys.argv[1:]]),
        }  # fmt: skip
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
