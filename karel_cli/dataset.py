"""`karel dataset` (generate HPRL's program dataset) and `karel dataset-stats` (describe one)."""

from __future__ import annotations

import argparse
import sys

from karel_lang.config import add_config_arguments, config_from_args, positive_int
from karel_lang.fileio import atomic_write_json
from synth.dataset.config import DatasetConfig
from synth.dataset.generate import generate_dataset
from synth.dataset.loader import open_dataset
from synth.dataset.stats import dataset_stats, format_stats

__all__ = ["register"]


def _cmd_dataset(args: argparse.Namespace) -> int:
    config = config_from_args(DatasetConfig, args)
    result = generate_dataset(config, args.out, workers=args.workers, progress=not args.no_progress)
    rate = (
        f" ({result.programs_made} programs made, {result.programs_per_second:.0f}/s)"
        if result.generated
        else ""
    )
    print(
        f"{result.programs} programs ({result.train} train / {result.validation} validation) "
        f"in {result.directory}; {len(result.generated)} of {len(result.chunks)} chunks "
        f"generated now in {result.seconds:.1f} s{rate}"
    )
    return 0


def _cmd_dataset_stats(args: argparse.Namespace) -> int:
    dataset = open_dataset(args.directory, vocab=args.vocab)
    with dataset:
        stats = dataset_stats(dataset)
    sys.stdout.write(format_stats(stats))
    if args.json:
        atomic_write_json(args.json, stats.to_json(), parents=False)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "dataset",
        help="generate HPRL's program dataset (programs + demonstrations, HDF5)",
        description="Sample programs with the dataset sampler, apply HPRL's rewrite and filter "
        "rules, record 10 demonstrations per program on random 8x8 states as HPRL's generator "
        "really runs (until they cover every branch; --no-cover-branches: the earlier recipe), "
        "and write HDF5 chunks (--reference-groups adds HPRL's per-program groups), plus "
        "programs.txt, split.json and manifest.json. Rerunning the same command after an "
        "interruption finishes the same dataset.",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="dataset directory")
    parser.add_argument(
        "--workers", type=positive_int, default=1, metavar="W",
        help="processes generating chunks in parallel (default 1; at most --lag are busy at "
        "once); the dataset does not depend on it",
    )  # fmt: skip
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_config_arguments(parser, DatasetConfig)
    parser.set_defaults(handler=_cmd_dataset)

    stats = subparsers.add_parser(
        "dataset-stats",
        help="statistics of a program dataset (ours, LEAPS or HPRL)",
        description="Share of programs containing IFELSE / IF / WHILE / REPEAT next to the "
        "HPRL paper's numbers, program and demonstration length distributions, and the "
        "generator's rejection counts.",
    )
    stats.add_argument("directory", metavar="DIR", help="dataset directory")
    stats.add_argument(
        "--vocab", choices=("hprl", "leaps"), default=None,
        help="vocabulary of a reference dataset (default: detected)",
    )  # fmt: skip
    stats.add_argument("--json", metavar="PATH", help="also write the statistics as JSON")
    stats.set_defaults(handler=_cmd_dataset_stats)
