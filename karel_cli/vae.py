"""`karel train-vae` and `karel eval-vae`: train the program-embedding VAE on a program dataset
(SPEC §5) and measure a trained one.

    karel train-vae --data DIR --out MODEL_DIR [--latent 64] [--epochs 30] [--resume] ...
    karel eval-vae --data DIR [--model MODEL_DIR] [--split validation] [--programs N]

Reads the dataset's train and validation splits into memory (`karel dataset` directories, or
the published LEAPS / HPRL files), trains, and writes MODEL_DIR/model.pt (the best validation
checkpoint), last.pt (for --resume), config.json and metrics.csv. Every model and training
setting has its own flag (`karel train-vae --help`). PyTorch is imported only when the command
runs, so other subcommands start without it.

Recipes (throughput: `benchmarks/vae.py`; about 290-420 programs/s on one core of the shared
2-core machine, batch 256 with demonstrations):

    # the shipped model (synth/vae/pretrained/hprl-64): 170k programs x 5 epochs, 87 min
    karel dataset --n 200000 --out data/hprl-200k --workers 2
    karel train-vae --data data/hprl-200k --out models/hprl-64 --latent 64 --epochs 5 \
        --validation-programs 5000 --threads 1

    # HPRL's full training, the shipped hprl-64-1m: 1M programs (850k train), 30 epochs
    # (about 600 programs/s on one core, so ~11 h; 12.7 GB of memory; on a GPU add
    # --device cuda); the run is committed in checkpoints/, continue it with --resume
    karel dataset --n 1000000 --out data/hprl-1m --workers 2
    karel train-vae --data data/hprl-1m --out checkpoints/vae/hprl-64-1m --latent 64 \
        --epochs 30 --validation-programs 5000 --threads 1
    karel train-vae --out checkpoints/vae/hprl-64-1m --resume

    # LEAPS's VAE (no compression, 256-d latent; see `--preset`), for `karel search --method
    # cem --model models/leaps`
    karel train-vae --data data/hprl-1m --out models/leaps --preset leaps
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
from pathlib import Path
from typing import Any, TypeVar

from karel_lang.config import (
    add_config_arguments,
    non_negative_int,
    positive_int,
    validate_config,
)
from karel_lang.errors import KarelError, missing_dependency
from karel_lang.interrupts import Interrupted
from synth.vae.config import PRESETS, ModelConfig, TrainConfig, preset
from synth.vae.shipped import MODEL_HELP

C = TypeVar("C")

__all__ = ["register"]

log = logging.getLogger(__name__)


def _require_torch(command: str) -> None:
    try:
        import torch  # noqa: F401 - only checks that the optional package is there
    except ModuleNotFoundError as error:
        raise missing_dependency(error, f"karel {command}") from None


def _cmd_train_vae(args: argparse.Namespace) -> int:
    _require_torch("train-vae")
    from synth.vae.checkpoint import LAST_FILE, MODEL_FILE
    from synth.vae.data import load_splits
    from synth.vae.train import train_vae

    if args.resume:
        if args.preset is not None:
            raise KarelError(
                "--resume continues the run with the settings stored in its last.pt; drop --preset"
            )
        model_config, train_config, data = _resumed_settings(args)
        args.data = data
    else:
        if args.data is None:
            raise KarelError("--data DIR is required (a dataset of `karel dataset`)")
        chosen = preset(args.preset or "hprl")
        model_config = _with_flags(ModelConfig, chosen.model, args)
        train_config = _with_flags(TrainConfig, chosen.train, args)
    out = Path(args.out)
    if not args.resume and ((out / LAST_FILE).exists() or (out / MODEL_FILE).exists()):
        raise KarelError(
            f"{out} already holds a trained model; pass --resume to continue its run, or "
            "choose another --out"
        )
    splits = load_splits(
        args.data,
        max_len=model_config.max_len,
        train_programs=train_config.train_programs,
        validation_programs=train_config.validation_programs,
        progress=not args.no_progress,
    )
    if splits.train.vocab != model_config.vocabulary:
        raise KarelError(
            f"{args.data} uses the {splits.train.vocab.name} vocabulary; pass --vocab "
            f"{splits.train.vocab.name} to train on it"
        )
    log.info(
        "training on %d programs, validating on %d (%s) into %s",
        len(splits.train), len(splits.validation), args.data, args.out,
    )  # fmt: skip
    try:
        result = train_vae(
            splits,
            args.out,
            model_config,
            train_config,
            resume=args.resume,
            progress=not args.no_progress,
            log=log.info,
        )
    except Interrupted:
        log.info(
            "stopped after its step; %s holds it: `karel train-vae --out %s --resume` continues",
            out / LAST_FILE, out,
        )  # fmt: skip
        raise
    best = result.best
    summary = {
        "out": result.out_dir,
        "epochs": result.epochs_done,
        "best_epoch": result.best_epoch,
        "program_accuracy": None if best is None else best["program_accuracy"],
        "execution_accuracy": None if best is None else best["execution_accuracy"],
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    elif best is not None:
        print(
            f"{Path(result.out_dir) / 'model.pt'}: epoch {result.best_epoch}, program "
            f"reconstruction {100 * best['program_accuracy']:.2f}%, execution reconstruction "
            f"{100 * best['execution_accuracy']:.2f}% (validation, {len(splits.validation)} "
            "programs)"
        )
    return 0


def _with_flags(config_type: type[C], values: dict[str, Any], args: argparse.Namespace) -> C:
    """`config_type` from a preset's `values`, with the flags given on the command line
    winning over them."""
    given = {
        f.name: getattr(args, f.name)
        for f in dataclasses.fields(config_type)  # type: ignore[arg-type]
        if getattr(args, f.name, None) is not None
    }
    return validate_config(config_type(**{**values, **given}))


def _resumed_settings(args: argparse.Namespace) -> tuple[ModelConfig, TrainConfig, str]:
    """The model, training settings and data of the run in --out, from its last.pt.

    Flags given on the command line must agree with them, except the ones a resumed run may
    change (--epochs, --threads, --device, --eval-batch, --checkpoint-minutes,
    --split-step, --processes).
    """
    from synth.vae.checkpoint import LAST_FILE, load_checkpoint, stored_model_config
    from synth.vae.train import RESUME_FREE_SETTINGS

    last = Path(args.out) / LAST_FILE
    if not last.exists():
        raise KarelError(f"--resume: {last} does not exist; there is no training run to resume")
    stored = load_checkpoint(last)
    model_values = dataclasses.asdict(stored_model_config(last, stored["model_config"]))
    # Checkpoints of older versions hold only the settings that must match; the free ones then
    # take their defaults unless given.
    train_values = dict(stored.get("run_config") or stored["train_config"])
    data = str(stored["data"]["directory"])
    conflicts = []
    if args.data is not None and Path(args.data).resolve() != Path(data).resolve():
        conflicts.append(f"--data {args.data} (the run trains on {data})")
    for config_type, values in ((ModelConfig, model_values), (TrainConfig, train_values)):
        for f in dataclasses.fields(config_type):
            given = getattr(args, f.name, None)
            if given is None:
                continue
            if f.name in RESUME_FREE_SETTINGS or f.name not in values:
                values[f.name] = given
            elif values[f.name] != given:
                flag = "--" + f.name.replace("_", "-")
                conflicts.append(f"{flag} {given} (the run has {values[f.name]})")
    if conflicts:
        raise KarelError(
            f"--resume continues the run in {args.out} with the settings in its {LAST_FILE}; "
            f"these flags disagree with them: {'; '.join(conflicts)}. Drop them, or train "
            "into another --out"
        )
    return ModelConfig(**model_values), TrainConfig(**train_values), data


def _cmd_eval_vae(args: argparse.Namespace) -> int:
    _require_torch("eval-vae")
    import torch

    from synth.vae.checkpoint import load_model
    from synth.vae.data import load_split, train_texts
    from synth.vae.shipped import model_directory
    from synth.vae.train import reconstruction_metrics

    if args.threads:
        torch.set_num_threads(args.threads)
    model_dir = str(model_directory(args.model))
    model = load_model(model_dir)
    data, semantics = load_split(
        args.data,
        args.split,
        max_len=model.config.max_len,
        programs=args.programs,
        progress=not args.no_progress,
        exclude=train_texts(args.unseen_by),
    )
    if data.vocab != model.vocab:
        raise KarelError(
            f"{args.data} uses the {data.vocab.name} vocabulary but {model_dir} was trained on "
            f"{model.vocab.name}"
        )
    config = TrainConfig(eval_batch=args.eval_batch)
    metrics = reconstruction_metrics(model, data, semantics, config, seed=args.seed)
    summary = {
        "model": model_dir,
        "data": args.data,
        "split": args.split,
        "unseen_by": list(args.unseen_by),
        "programs": metrics.programs,
        "program_accuracy": metrics.program_accuracy,
        "execution_accuracy": metrics.execution_accuracy,
        "token_accuracy": metrics.losses.token_accuracy,
        "action_accuracy": metrics.losses.action_accuracy,
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        unseen = f", none in {' or '.join(args.unseen_by)}'s train split" if args.unseen_by else ""
        print(
            f"{model_dir} on {args.data} ({args.split}, {metrics.programs} programs{unseen}): "
            f"program reconstruction {100 * metrics.program_accuracy:.2f}%, execution "
            f"reconstruction {100 * metrics.execution_accuracy:.2f}%"
        )
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    _register_eval(subparsers)
    parser = subparsers.add_parser(
        "train-vae",
        help="train the program-embedding VAE (HPRL) on a program dataset",
        description="Train HPRL's program VAE (GRU encoder, grammar-masked GRU decoder, neural "
        "program executor; loss = program CE + beta KL + lambda executor CE) on the train split "
        "of DIR, measuring program and execution reconstruction on its validation split after "
        "every epoch. Writes MODEL_DIR/model.pt (best validation checkpoint), last.pt, "
        "config.json and metrics.csv; --resume continues an interrupted run.",
    )
    _add_data_argument(parser, required=False)
    parser.add_argument("--out", required=True, metavar="MODEL_DIR", help="model directory")
    parser.add_argument(
        "--resume", action="store_true",
        help="continue the run in MODEL_DIR with the settings and data stored in its last.pt "
        "(only --epochs, --threads, --device, --eval-batch, --checkpoint-minutes, --split-step "
        "and --processes may change)",
    )  # fmt: skip
    parser.add_argument(
        "--preset", choices=tuple(PRESETS),
        help="start from a named model and training (default hprl; the flags below override "
        "its values): "
        + "; ".join(f"{p.name}: {p.description}" for p in PRESETS.values()),
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    model = parser.add_argument_group("model")
    add_config_arguments(model, ModelConfig)
    training = parser.add_argument_group("training")
    add_config_arguments(training, TrainConfig)
    parser.set_defaults(handler=_cmd_train_vae)


def _register_eval(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval-vae",
        help="measure a trained VAE's program and execution reconstruction on a dataset",
        description="Encode every program of one split of DIR, decode the mean embedding "
        "greedily under the grammar masks and report program reconstruction (the decoded "
        "tokens equal the program's) and execution reconstruction (the decoded program "
        "performs the program's demonstrated actions from each demonstration's start state), "
        "as HPRL's Table 4 does.",
    )
    _add_data_argument(parser)
    parser.add_argument("--model", metavar="MODEL", help=MODEL_HELP)
    parser.add_argument(
        "--split", default="validation", choices=("train", "validation"),
        help="which split to measure (default: validation)",
    )  # fmt: skip
    parser.add_argument(
        "--programs", type=positive_int, metavar="N",
        help="measure the first N programs of the split only (default: all)",
    )  # fmt: skip
    parser.add_argument(
        "--unseen-by", nargs="+", default=[], metavar="DATA_DIR",
        help="leave out the programs that the train split of any of these datasets holds, so "
        "that models trained on different datasets meet on programs none of them saw "
        "(applied before --programs)",
    )  # fmt: skip
    parser.add_argument(
        "--eval-batch", type=positive_int, default=1024, metavar="B",
        help="programs per batch (default: 1024)",
    )  # fmt: skip
    parser.add_argument(
        "--seed", type=non_negative_int, default=0, help="seed of the loss terms' eps (default: 0)"
    )
    parser.add_argument(
        "--threads", type=non_negative_int, default=1,
        help="torch CPU threads (0: torch's default; default: 1)",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(handler=_cmd_eval_vae)


def _add_data_argument(parser: argparse.ArgumentParser, required: bool = True) -> None:
    parser.add_argument(
        "--data", required=required, metavar="DIR",
        help="dataset directory (`karel dataset`, or LEAPS / HPRL HDF5 files)"
        + ("" if required else "; required unless --resume"),
    )  # fmt: skip
