"""The embedding-dimension ablation (HPRL's Table 4): reconstruction for latent sizes 16..256.

For each latent size, trains a VAE with `karel train-vae` into OUT/latent-<d> (the compression
layer and the executor's GRU tied to the latent size, as HPRL's code does; 64 is exactly the
shipped architecture), or resumes or reuses a finished run there, then prints the program and
execution reconstruction of the best epoch on the validation programs next to the paper's:

    .venv/bin/python benchmarks/vae_ablation.py --data data/hprl-200k \\
        --out models/ablation-60k --train-programs 60000 --epochs 3 \\
        --validation-programs 2000 --json benchmarks/results/vae_ablation.json
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from karel_cli import main as karel
from karel_lang.config import positive_int
from karel_lang.fileio import atomic_write_json
from synth.vae.checkpoint import LAST_FILE, METRICS_FILE

# HPRL (ICML 2023) Table 4: program / execution reconstruction (%), 1M programs, 30 epochs.
PUBLISHED = {
    16: (81.70, 63.21),
    32: (94.46, 86.00),
    64: (97.81, 95.58),
    128: (99.12, 98.76),
    256: (99.65, 99.11),
}


def _history(directory: Path) -> list[dict[str, str]]:
    try:
        with open(directory / METRICS_FILE, encoding="utf-8", newline="") as file:
            return list(csv.DictReader(file))
    except FileNotFoundError:
        return []


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, help="dataset directory (karel dataset)")
    parser.add_argument("--out", required=True, help="directory of the ablation's models")
    parser.add_argument(
        "--latents", default="16,32,64,128,256", help="latent sizes (default 16,32,64,128,256)"
    )
    parser.add_argument("--epochs", type=positive_int, default=3, help="epochs per model")
    parser.add_argument("--train-programs", type=positive_int, help="first N training programs")
    parser.add_argument(
        "--validation-programs", type=positive_int, default=2000, help="validation programs"
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads per training")
    parser.add_argument("--json", help="write the table as JSON here")
    args = parser.parse_args(argv)
    rows = []
    for latent in (int(value) for value in args.latents.split(",")):
        directory = Path(args.out) / f"latent-{latent}"
        if len(_history(directory)) < args.epochs:
            command = [
                "train-vae", "--data", args.data, "--out", str(directory),
                "--latent", str(latent), "--compressed", str(latent),
                "--executor-hidden", str(latent), "--epochs", str(args.epochs),
                "--validation-programs", str(args.validation_programs),
                "--threads", str(args.threads),
            ]  # fmt: skip
            if args.train_programs:
                command += ["--train-programs", str(args.train_programs)]
            if (directory / LAST_FILE).exists():
                command.append("--resume")
            if karel(command) != 0:
                return 1
        history = _history(directory)[: args.epochs]
        # The epoch `karel train-vae` selects for model.pt (train.py's _selection_key).
        best = max(
            history,
            key=lambda r: (
                float(r["program_accuracy"]),
                float(r["execution_accuracy"]),
                -float(r["val_loss"]),
            ),
        )
        seconds = sum(float(row["epoch_seconds"]) for row in history)
        rows.append(
            {
                "latent": latent,
                "best_epoch": int(best["epoch"]),
                "program_accuracy": float(best["program_accuracy"]),
                "execution_accuracy": float(best["execution_accuracy"]),
                "train_seconds": seconds,
                "programs_per_second": sum(float(r["programs_per_second"]) for r in history)
                / len(history),
                "published": PUBLISHED.get(latent),
            }
        )
    print("latent | program reconstruction | execution reconstruction | paper | training")
    print("--- | --- | --- | --- | ---")
    for row in rows:
        paper = row["published"]
        shown = "-" if paper is None else f"{paper[0]:.2f}% / {paper[1]:.2f}%"
        print(
            f"{row['latent']} | {100 * row['program_accuracy']:.2f}% | "
            f"{100 * row['execution_accuracy']:.2f}% | {shown} | "
            f"{row['train_seconds'] / 60:.0f} min ({row['programs_per_second']:.0f} programs/s)"
        )
    if args.json:
        atomic_write_json(
            args.json,
            {"data": args.data, "train_programs": args.train_programs, "epochs": args.epochs,
             "validation_programs": args.validation_programs, "rows": rows},
        )  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
