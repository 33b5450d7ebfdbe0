"""Throughput of HPRL's meta environment: macro steps per second, decode + run, learning excluded.

    .venv/bin/python benchmarks/hprl.py [--task DoorKey] [--envs 64 16] [--batches 40]
        [--repeats 5] [--clock cpu] [--threads 1] [--seed 0] [--json benchmarks/results/hprl.json]

For each batch size B, three rates, each the median over `--repeats` runs of `--batches`
batches:

- `decode fast`: programs/s of `synth.vae.decode.decode_latents` (greedy, masked, the shipped
  VAE) on `--batches` batches of random latents tanh(N(0, I)), the path the meta environment
  uses;
- `decode stepwise`: the same decode on the plain `Decoder.step` + `BatchMasker` path the fast
  one is tested against (fewer batches: it is slow);
- `macro steps/s`: `MetaVecEnv.step` with random Gaussian actions (PPO's squashed form): decode,
  compile from the token ids, run from each env's world, observations, auto-resets with fresh
  start states: everything but the learner.

Before timing, random latents are decoded until the grammar-mask table (filled lazily, bounded
by the grammar) stops growing, as it does in the first seconds of a training run. One torch
thread by default (the issue's "one core"); `--clock cpu` (the default) times the process's
CPU time, which on a shared machine is less disturbed by other processes than the wall clock.
Issue 12's targets: 3,000 macro steps/s with 64 envs, 1,500 with 16.
"""

from __future__ import annotations

import argparse
import itertools
import json
import platform
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import torch

from karel_lang.masks import mask_table
from rl.hprl import MetaBatch, MetaEnvConfig, MetaVecEnv, VaeDecoder
from synth.vae.decode import decode_latents

CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}
TARGETS = {64: 3000, 16: 1500}


def _rate(work: Callable[[], object], items: int, batches: int, repeats: int, clock: str) -> float:
    """Median items/s of `batches` calls of `work` (each handling `items`), after one call."""
    now = CLOCKS[clock]
    work()
    rates = []
    for _ in range(repeats):
        start = now()
        for _ in range(batches):
            work()
        rates.append(items * batches / (now() - start))
    return statistics.median(rates)


def _warm_masks(decoder: VaeDecoder, rng: np.random.Generator) -> int:
    """Decode random latents until the mask table stops growing; its number of keys."""
    table = mask_table(decoder.model.vocab)
    before = -1
    while len(table) != before:
        before = len(table)
        for scale in (0.5, 1.0, 2.0, 4.0):
            for _ in range(4):
                latents = np.tanh(scale * rng.normal(size=(256, decoder.latent)))
                decode_latents(decoder.model, latents.astype(np.float32))
    return len(table)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="DoorKey", help="hprl task of the meta environment")
    parser.add_argument("--envs", type=int, nargs="+", default=[64, 16], help="batch sizes")
    parser.add_argument("--batches", type=int, default=40, help="batches per timed run")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs (median reported)")
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="cpu")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default="benchmarks/results/hprl.json", help="output file")
    args = parser.parse_args(argv)
    decoder = VaeDecoder()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    keys = _warm_masks(decoder, rng)
    rows = []
    for n in args.envs:
        pool = np.tanh(rng.normal(size=(args.batches, n, decoder.latent))).astype(np.float32)
        lengths = np.concatenate([decode_latents(decoder.model, z).lengths for z in pool])
        batches = itertools.cycle(pool)

        def fast_decode(b: Iterator[np.ndarray] = batches) -> None:
            decode_latents(decoder.model, next(b))

        def plain_decode(b: Iterator[np.ndarray] = batches) -> None:
            decode_latents(decoder.model, next(b), stepwise=True)

        fast = _rate(fast_decode, n, args.batches, args.repeats, args.clock)
        plain = _rate(plain_decode, n, max(1, args.batches // 4), args.repeats, args.clock)
        env = MetaVecEnv(MetaBatch(args.task, n, decoder, MetaEnvConfig(), seed=args.seed))
        env.reset()

        def macro_step(env: MetaVecEnv = env, n: int = n) -> None:
            env.step(rng.normal(size=(n, decoder.latent)).astype(np.float32))

        macro = _rate(macro_step, n, args.batches, args.repeats, args.clock)
        rows.append(
            {
                "envs": n, "decode_fast": fast, "decode_stepwise": plain, "macro_steps": macro,
                "target": TARGETS.get(n), "mean_tokens": float(lengths.mean()),
            }
        )  # fmt: skip
    print(
        f"task {args.task}, {args.threads} torch thread(s), {args.clock} clock, median of "
        f"{args.repeats} x {args.batches} batches; mask table {keys} keys"
    )
    header = ("envs", "decode fast", "decode stepwise", "macro steps/s", "target")
    print(" ".join(f"{h:>{w}}" for h, w in zip(header, (5, 12, 16, 14, 7), strict=True)))
    for r in rows:
        target = "" if r["target"] is None else f"{r['target']:,}"
        print(
            f"{r['envs']:>5} {r['decode_fast']:>12,.0f} {r['decode_stepwise']:>16,.0f} "
            f"{r['macro_steps']:>14,.0f} {target:>7}"
        )
    out = {
        "task": args.task, "threads": args.threads, "clock": args.clock,
        "batches": args.batches, "repeats": args.repeats, "mask_keys": keys,
        "machine": platform.processor() or platform.machine(), "rows": rows,
        "command": " ".join(["python benchmarks/hprl.py", *(argv or sys.argv[1:])]),
    }  # fmt: skip
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
