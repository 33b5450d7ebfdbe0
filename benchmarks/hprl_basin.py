"""How wide is a solution's basin in the latent space? The return of Gaussian samples around it.

    .venv/bin/python benchmarks/hprl_basin.py [--tasks TopOff CleanHouse] [--store results]
        [--methods hc] [--max-programs 8] [--sigmas 0 0.1 0.2 0.3 0.45 0.6]
        [--samples 256] [--model hprl-64] [--json benchmarks/results/hprl_basin.json]

HPRL's PPO samples z ~ N(mu, sigma^2) per latent dimension and decodes tanh(z). PPO maximises
the return of its samples, not the return of its mean. If sigma is wider than the basin of
latents that decode to a solving program, the samples around that program's latent score low,
and the policy's gradient prefers any broad basin of mediocre programs to the sharp solving one.

For each task this takes the single programs that solved it in the results store (the
`best.karel` of done, solved cells of `--methods`; composed solutions are skipped, because one
macro step runs one sub-program), at most `--max-programs` of them, fits a latent that decodes
to each (`synth.vae.reach.latent_reach`, the squashed model's latent in tanh's range), and for
each sigma draws `--samples` pre-tanh samples around atanh(latent). Each sample is decoded as
the meta environment decodes an action and runs as one macro step (horizon 1, HPRL's
sub-program budget) on each of the suite's evaluation configurations. The table gives, per
task and sigma, the mean return of the samples and the fraction that solve every configuration
(averaged over the programs). Learning-relevant numbers, not timings.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np
from vae_reach import solutions_from_store  # benchmarks/ is the script's own directory

from rl.evaluate import Evaluator
from rl.experiments.store import Store
from rl.hprl.config import MetaEnvConfig
from rl.hprl.decoders import VaeDecoder
from rl.hprl.meta_env import MetaBatch
from synth.vae.checkpoint import load_model
from synth.vae.reach import latent_reach, why_inexpressible
from synth.vae.shipped import DEFAULT_MODEL, model_directory

SOLVED = 1.0 - 1e-9


def basin_rows(task: str, programs: list[str], args: argparse.Namespace) -> list[dict[str, Any]]:
    """One row per sigma: the samples' mean return and solving fraction around each program."""
    model = load_model(model_directory(args.model))
    candidates = [p for p in programs if why_inexpressible(model, p) is None]
    reaches = latent_reach(model, candidates)
    latents = [r.latent for r in reaches if r.reached]
    if not latents:
        return []
    decoder = VaeDecoder(args.model, sample=False, seed=1)
    seeds = Evaluator(task, args.suite).seeds
    n_configs = len(seeds)
    batch = MetaBatch(
        task, args.samples * n_configs, decoder, MetaEnvConfig(horizon=1, squash=True),
        suite=args.suite,
    )  # fmt: skip
    rng = np.random.default_rng(args.seed)
    rows = []
    for sigma in args.sigmas:
        means, solving = [], []
        for latent in latents:
            centre = np.arctanh(np.clip(latent, -0.999999, 0.999999)).astype(np.float32)
            for env in range(batch.n_envs):
                batch.reset_env(env, seeds[env % n_configs])
            noise = rng.normal(size=(args.samples, centre.size)).astype(np.float32)
            actions = np.repeat(centre[None] + sigma * noise, n_configs, axis=0)
            returns = batch.step(actions).rewards.reshape(args.samples, n_configs).mean(axis=1)
            means.append(float(returns.mean()))
            solving.append(float(np.mean(returns >= SOLVED)))
        rows.append({
            "task": task, "model": args.model, "sigma": sigma, "programs": len(latents),
            "mean_return": float(np.mean(means)), "solving_fraction": float(np.mean(solving)),
            "per_program_mean_return": means,
        })  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="*", default=["TopOff"], help="default: TopOff")
    parser.add_argument("--store", default="results", help="results store (default: results)")
    parser.add_argument("--suite", default="hprl", help="default: hprl")
    parser.add_argument(
        "--methods", nargs="*", default=["hc"],
        help="methods whose solving cells give the programs (default: hc)",
    )  # fmt: skip
    parser.add_argument("--max-programs", type=int, default=8,
                        help="programs per task, the shortest first (default: 8)")  # fmt: skip
    parser.add_argument("--sigmas", nargs="*", type=float,
                        default=[0.0, 0.1, 0.2, 0.3, 0.45, 0.6],
                        help="pre-tanh standard deviations (default: 0 0.1 0.2 0.3 0.45 0.6; "
                        "0.45 is the default preset's initial sigma)")  # fmt: skip
    parser.add_argument("--samples", type=int, default=256, help="samples per program and sigma")
    parser.add_argument("--model", default=DEFAULT_MODEL, help=f"default: {DEFAULT_MODEL}")
    parser.add_argument("--seed", type=int, default=0, help="seed of the samples (default: 0)")
    parser.add_argument("--json", type=Path, help="write the rows here")
    args = parser.parse_args(argv)
    found = solutions_from_store(Store(args.store), args.suite, set(args.methods), set(args.tasks))
    rows = []
    print("| task | programs | sigma | mean return of the samples | samples solving |")
    print("|---|---|---|---|---|")
    for task in args.tasks:
        singles = sorted((s[0] for s in found.get(task, ()) if len(s) == 1), key=len)
        for row in basin_rows(task, singles[: args.max_programs], args):
            rows.append(row)
            print(
                f"| {task} | {row['programs']} | {row['sigma']:g} | {row['mean_return']:.3f} "
                f"| {row['solving_fraction']:.2f} |"
            )
    if args.json:
        payload = {
            "command": " ".join(["benchmarks/hprl_basin.py", *sys.argv[1:]]),
            "machine": platform.platform(),
            "rows": rows,
        }
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
