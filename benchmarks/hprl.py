"""Throughput of HPRL's meta environment: macro steps per second, decode + run, learning excluded.

    .venv/bin/python benchmarks/hprl.py [--task DoorKey] [--envs 64 16] [--seconds 5]
        [--threads 1] [--seed 0] [--json benchmarks/results/hprl.json]

For each batch size B: the raw decode rate of the shipped VAE (greedy, masked, random latents
tanh(N(0, I)), the rearranged fast path and the plain stepwise path), and the meta
environment's macro steps per second with random Gaussian actions (decode + AST + run from each
env's world + observations + resets: everything of a `MetaVecEnv.step` but the learner). Each
row runs for `--seconds` after one untimed warm-up step. One torch thread by default (the
issue's "one core"). Prints a table and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch

from rl.hprl import MetaBatch, MetaEnvConfig, MetaVecEnv, VaeDecoder
from synth.vae.decode import decode_latents


def _rate(work, items: int, seconds: float) -> float:
    work()
    count = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        work()
        count += items
    return count / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="DoorKey")
    parser.add_argument("--envs", type=int, nargs="+", default=[64, 16])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default="benchmarks/results/hprl.json")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    decoder = VaeDecoder()
    rng = np.random.default_rng(args.seed)
    rows = []
    for n in args.envs:
        latents = np.tanh(rng.normal(size=(n, decoder.latent))).astype(np.float32)
        fast = _rate(lambda z=latents: decode_latents(decoder.model, z), n, args.seconds)
        plain = _rate(
            lambda z=latents: decode_latents(decoder.model, z, stepwise=True), n, args.seconds
        )
        env = MetaVecEnv(MetaBatch(args.task, n, decoder, MetaEnvConfig(), seed=args.seed))
        env.reset()

        def macro_step(env=env, n=n):
            env.step(rng.normal(size=(n, decoder.latent)).astype(np.float32))

        macro = _rate(macro_step, n, args.seconds)
        rows.append(
            {"envs": n, "decode_fast": fast, "decode_stepwise": plain, "macro_steps": macro}
        )
    print(f"task {args.task}, {args.threads} torch thread(s); programs or macro steps per second")
    print(f"{'envs':>5} {'decode fast':>12} {'decode stepwise':>16} {'macro steps/s':>14}")
    for r in rows:
        print(
            f"{r['envs']:>5} {r['decode_fast']:>12.0f} {r['decode_stepwise']:>16.0f} "
            f"{r['macro_steps']:>14.0f}"
        )
    out = {
        "task": args.task, "threads": args.threads, "seconds": args.seconds,
        "machine": platform.processor() or platform.machine(), "rows": rows,
        "command": "python benchmarks/hprl.py " + " ".join(argv or []),
    }  # fmt: skip
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
