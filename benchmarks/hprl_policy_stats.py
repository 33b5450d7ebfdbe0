"""What an `open-loop` hprl-ppo policy has become: its Gaussian's mean and spread per macro step.

    .venv/bin/python benchmarks/hprl_policy_stats.py RUN_DIR --task TopOff [--preset default]

RUN_DIR is a run folder of `karel search --method hprl-ppo` (or a grid cell's `run/` folder)
holding its checkpoints (`hprl-N.pt`; the newest is read). For each of the horizon's macro
steps it prints the mean |mu| and max |mu| of the 64-d action mean, how many of its dimensions
lie beyond |mu| > 2 (where tanh, which the decoder's input goes through, is saturated: samples
there all decode to nearly the same latent), the mean sigma, the mean |feature| of the shared
CNN that actor and critic read, and the critic's value (the return the critic predicts from
that step; true returns lie in [-1, 1]); then the deterministic policy's composed program.
`--preset` must be the run's own (it fixes the network's head).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from karel_lang.printer import to_line
from rl.evaluate import Evaluator
from rl.hprl.strategy import HprlPPO
from rl.sb3_state import load_blob, restore_training_state
from synth.evaluator import BudgetedEvaluator


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", type=Path, help="the run folder with hprl-N.pt checkpoints")
    parser.add_argument("--task", required=True, help="the run's task")
    parser.add_argument("--suite", default="hprl", help="the run's suite")
    parser.add_argument("--preset", default="default", help="the run's PPO preset")
    parser.add_argument("--json", type=Path, help="also write the table here")
    args = parser.parse_args(argv)
    checkpoints = sorted(args.run.glob("hprl-*.pt"), key=lambda p: int(p.stem.split("-")[1]))
    if not checkpoints:
        parser.error(f"{args.run}: no hprl-N.pt checkpoint (was the run made with --out?)")
    score = Evaluator(args.task, args.suite)
    budget = BudgetedEvaluator(score, 1, max_return=float("inf"))
    config = HprlPPO.Config(preset=args.preset)
    strategy = HprlPPO(config, score.search_problem(), budget, np.random.default_rng(0))
    strategy.start()  # the network and env of the run's settings; the weights come next
    restore_training_state(strategy.model, load_blob(checkpoints[-1]))
    images = torch.as_tensor(strategy.batch._open_loop[: strategy.batch.config.horizon]).float()
    policy = strategy.model.policy
    with torch.no_grad():
        gaussian = policy.get_distribution(images).distribution
        features = policy.extract_features(images, policy.pi_features_extractor)
        values = policy.predict_values(images).flatten().numpy()
    mean, sigma = gaussian.mean.abs().numpy(), gaussian.stddev.numpy()
    feature_size = features.abs().mean(dim=1).numpy()
    rows = [
        {"step": step, "mean_abs_mu": float(m.mean()), "max_abs_mu": float(m.max()),
         "saturated_dims": int((m > 2).sum()), "mean_sigma": float(s.mean()),
         "mean_abs_feature": float(f), "value": float(v)}
        for step, (m, s, f, v) in enumerate(zip(mean, sigma, feature_size, values, strict=True))
    ]  # fmt: skip
    print(f"{checkpoints[-1]}  ({args.task}, preset {args.preset})")
    print(f"{'step':>4} {'mean |mu|':>12} {'max |mu|':>12} {'|mu|>2':>7} {'sigma':>7} "
          f"{'|feature|':>12} {'value':>12}")  # fmt: skip
    for row in rows:
        print(f"{row['step']:>4} {row['mean_abs_mu']:>12.4g} {row['max_abs_mu']:>12.4g} "
              f"{row['saturated_dims']:>7} {row['mean_sigma']:>7.3f} "
              f"{row['mean_abs_feature']:>12.4g} {row['value']:>12.4g}")  # fmt: skip
    program = to_line(strategy.policy_program())
    print("deterministic policy:", program)
    if args.json:
        blob = {"checkpoint": str(checkpoints[-1]), "task": args.task, "rows": rows,
                "program": program, "command": " ".join(sys.argv)}  # fmt: skip
        args.json.write_text(json.dumps(blob, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
