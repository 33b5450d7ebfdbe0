"""Training the program-embedding VAE (SPEC §5), and its reconstruction metrics (paper Table 4).

One step: encode a batch of programs, sample z, decode it teacher-forced under the grammar
masks, run the executor teacher-forced over the programs' demonstrations, and minimise

    loss = CE(program tokens, masked logits) + beta * KL + lambda * CE(executor actions)

with Adam (lr 1e-3), batch 256, StepLR (every 10 epochs x 0.95); HPRL trains 30 epochs. The
program CE is the mean over target tokens (each program's tokens after `DEF` and the `<pad>`
that ends it, whose masked logit is certain and costs nothing); the executor CE is the mean over
demonstration steps (each action, then stop at the last state).

After each epoch the validation split gives the paper's two reconstruction accuracies:

- **program**: greedy decoding of the encoded mean tanh(mu) gives the program token for token;
- **execution**: the decoded program, run by the compiled interpreter from the program's
  demonstration start states under the demonstrations' rules, finishes normally and executes
  exactly the demonstrated action sequence from every one of them (an exact decode counts).

and the teacher-forced losses (eps drawn from a fixed seed, so epochs compare). The checkpoint
with the best validation program accuracy (then execution accuracy, then lower loss) becomes
`model.pt`. `last.pt` (weights, optimizer, scheduler, eps generator, position in the epoch) is
rewritten atomically after every epoch and every `checkpoint_minutes`, so `--resume` continues
an interrupted run: each epoch's order is drawn from (seed, epoch), so a resumed run visits the
same batches in the same order as an uninterrupted one.

With `processes` > 1 every batch's gradients are computed by that many processes, each on its
slice of the batch (`synth.vae.parallel`): the same training, up to float rounding, on more
cores.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torch.nn import functional as F
from tqdm import tqdm

from karel_lang.errors import KarelError
from karel_lang.fileio import atomic_write_bytes
from karel_lang.interpreter import Termination, run_batch
from karel_lang.interpreter.from_tokens import compile_ids
from karel_lang.interrupts import deferred_interrupts
from karel_lang.semantics import Semantics
from karel_lang.vocab import decode
from synth.vae.checkpoint import (
    LAST_FILE,
    METRICS_FILE,
    MODEL_FILE,
    CheckpointError,
    load_checkpoint,
    save_checkpoint,
    stored_model_config,
    write_config,
)
from synth.vae.config import ModelConfig, TrainConfig
from synth.vae.data import Batch, DemoSet, Splits
from synth.vae.decode import decode_latents
from synth.vae.forcing import decoder_logits, encode, executor_logits, packing, teacher_forced
from synth.vae.losses import Losses
from synth.vae.memory import retain_freed_memory
from synth.vae.model import ProgramVAE, kl_divergence, masked_logits
from synth.vae.parallel import GradientShards, gradient_shards

__all__ = [
    "METRIC_COLUMNS",
    "Losses",
    "ReconstructionMetrics",
    "TrainConfig",
    "TrainResult",
    "batch_losses",
    "reconstruction_metrics",
    "step_gradients",
    "train_vae",
]


def batch_losses(
    model: ProgramVAE,
    batch: Batch,
    config: TrainConfig,
    generator: torch.Generator | None = None,
    *,
    reference: bool = False,
) -> Losses:
    """The loss of one batch (a tensor to backpropagate) and its parts.

    The pass runs over the real positions only (`synth.vae.forcing`); `reference=True` runs
    `ProgramVAE.forward` over the padded batch instead (the same values, slower: the path the
    fast one is tested against).
    """
    demos = batch.demos if config.uses_executor else None
    if reference:
        output = model(batch.tokens, batch.lengths, batch.token_masks, demos, generator)
        logits = output.token_logits.flatten(0, 1)
        targets = batch.token_targets.flatten()
        mu, log_sigma = output.mu, output.log_sigma
        action_logits = None if output.action_logits is None else output.action_logits.flatten(0, 1)
        action_targets = None if batch.action_targets is None else batch.action_targets.flatten()
    else:
        forced = teacher_forced(
            model, batch.tokens, batch.lengths, batch.token_masks, batch.token_targets, demos,
            batch.action_targets if demos is not None else None, generator,
        )  # fmt: skip
        logits, targets = forced.token_logits, forced.token_targets
        mu, log_sigma = forced.mu, forced.log_sigma
        action_logits, action_targets = forced.action_logits, forced.action_targets
    reconstruction = F.cross_entropy(logits, targets)
    kl = kl_divergence(mu, log_sigma)
    total = reconstruction + config.beta * kl
    with torch.no_grad():
        valid = targets >= 0
        token_accuracy = (logits.argmax(-1)[valid] == targets[valid]).float().mean()
    executor = action_accuracy = torch.zeros(())
    if action_logits is not None:
        assert action_targets is not None
        executor = F.cross_entropy(action_logits, action_targets)
        total = total + config.executor_weight * executor
        with torch.no_grad():
            steps = action_targets >= 0
            predicted = action_logits.argmax(-1)[steps]
            action_accuracy = (predicted == action_targets[steps]).float().mean()
    return Losses(total, reconstruction, kl, executor, token_accuracy, action_accuracy)


_POOLS: dict[str, ThreadPoolExecutor] = {}


def _thread(name: str) -> ThreadPoolExecutor:
    """A one-thread pool of this process (`vae-batches`: the next training batch is built on
    it during a step; `vae-executor`: the executor's half of split steps)."""
    pool = _POOLS.get(name)
    if pool is None:
        pool = _POOLS[name] = ThreadPoolExecutor(max_workers=1, thread_name_prefix=name)
    return pool


# A forked child has none of its parent's threads: pools copied with it would never run a task.
os.register_at_fork(after_in_child=_POOLS.clear)


def step_gradients(
    model: ProgramVAE,
    batch: Batch,
    config: TrainConfig,
    generator: torch.Generator | None = None,
    *,
    split: bool = False,
) -> Losses:
    """The losses of one batch, their gradients accumulated into the parameters' `.grad`.

    With `split`, the executor's part (its CNN, GRU and loss, over a detached copy of z) runs
    on a second thread while this one runs the decoder's: PyTorch releases the GIL in its
    operations, so with one intra-op thread each the two parts use two cores. The gradient
    reaching z from both is then passed through the encoder once. The values are those of
    `batch_losses(...).total.backward()` up to float rounding (the two gradients of z are
    summed in another order).
    """
    demos = batch.demos if config.uses_executor else None
    if not split or demos is None:
        losses = batch_losses(model, batch, config, generator)
        losses.total.backward()
        return losses
    action_targets = batch.action_targets
    assert action_targets is not None
    pack = packing(batch.lengths, batch.tokens.device)
    mu, log_sigma = encode(model.encoder, batch.tokens, pack)
    z = model.sample_latent(mu, log_sigma, generator)
    side_z = z.detach().requires_grad_()

    def executor_part() -> tuple[Tensor, Tensor]:
        demo_pack = packing(demos["steps"], side_z.device)
        logits = executor_logits(model.executor, side_z, demos, demo_pack)
        targets = action_targets[demo_pack.rows, demo_pack.steps]
        loss = F.cross_entropy(logits, targets)
        (config.executor_weight * loss).backward()
        with torch.no_grad():
            accuracy = (logits.argmax(-1) == targets).float().mean()
        return loss.detach(), accuracy

    side = _thread("vae-executor").submit(executor_part)
    logits = decoder_logits(model.decoder, z, batch.tokens, pack)
    logits = masked_logits(logits, batch.token_masks[pack.rows, pack.steps])
    targets = batch.token_targets[pack.rows, pack.steps]
    reconstruction = F.cross_entropy(logits, targets)
    decoder_parameters = [p for p in model.decoder.parameters() if p.requires_grad]
    grad_z, *grads = torch.autograd.grad(reconstruction, [z, *decoder_parameters])
    for parameter, grad in zip(decoder_parameters, grads, strict=True):
        parameter.grad = grad if parameter.grad is None else parameter.grad + grad
    kl = kl_divergence(mu, log_sigma)
    executor, action_accuracy = side.result()
    assert side_z.grad is not None
    torch.autograd.backward([z, config.beta * kl], [grad_z + side_z.grad, torch.ones_like(kl)])
    with torch.no_grad():
        token_accuracy = (logits.argmax(-1) == targets).float().mean()
        total = reconstruction + config.beta * kl + config.executor_weight * executor
    return Losses(total, reconstruction.detach(), kl.detach(), executor, token_accuracy,
                  action_accuracy)  # fmt: skip


@dataclass(frozen=True, slots=True)
class ReconstructionMetrics:
    """Validation metrics; accuracies are fractions in [0, 1]."""

    programs: int
    program_accuracy: float
    """Greedy decode of tanh(mu) equals the program, token for token."""
    execution_accuracy: float
    """The decoded program executes the demonstrated actions from every start state."""
    losses: Losses
    """Teacher-forced losses (floats, means over the programs' batches)."""


def _execution_matches(program_ids: np.ndarray, data: DemoSet, row: int, rules: Semantics) -> bool:
    # The ids compile straight to the interpreter's code, in the layout of the rules' budget
    # counter; only ids that are no program (which the decoding masks rule out) go through
    # `decode`, which raises the syntax error.
    compiled = compile_ids(program_ids, data.vocab, rules.counting)
    program = compiled if compiled is not None else decode(program_ids, data.vocab)
    result = run_batch(program, data.start_states(row), rules, trace=True)
    assert result.traces is not None
    if (result.reasons != int(Termination.FINISHED)).any():
        return False
    expected = data.demo_actions(row)
    return all(
        np.array_equal(trace.actions, want)
        for trace, want in zip(result.traces, expected, strict=True)
    )


def reconstruction_metrics(
    model: ProgramVAE,
    data: DemoSet,
    semantics: Semantics,
    config: TrainConfig,
    *,
    seed: int = 0,
) -> ReconstructionMetrics:
    """Program and execution reconstruction accuracies and the losses over `data`."""
    model.eval()
    device = next(model.parameters()).device
    generator = torch.Generator(device=device).manual_seed(seed)
    exact = executed = 0
    sums = dict.fromkeys(("total", "reconstruction", "kl", "executor", "tokens", "actions"), 0.0)
    rows = np.arange(len(data))
    for begin in range(0, len(data), config.eval_batch):
        chunk = rows[begin : begin + config.eval_batch]
        batch = data.batch(chunk, demos=config.uses_executor).to(device)
        with torch.no_grad():
            losses = batch_losses(model, batch, config, generator)
            latents = model.embed(batch.tokens, batch.lengths)
        weight = chunk.size
        sums["total"] += float(losses.total) * weight
        sums["reconstruction"] += float(losses.reconstruction) * weight
        sums["kl"] += float(losses.kl) * weight
        sums["executor"] += float(losses.executor) * weight
        sums["tokens"] += float(losses.token_accuracy) * weight
        sums["actions"] += float(losses.action_accuracy) * weight
        decoded = decode_latents(model, latents, max_len=data.max_len)
        same = (decoded.ids == data.tokens[chunk]).all(axis=1)
        exact += int(same.sum())
        executed += int(same.sum())
        for offset in np.flatnonzero(~same).tolist():
            row = int(chunk[offset])
            executed += _execution_matches(decoded.ids[offset], data, row, semantics)
    count = len(data)
    mean = {key: value / count for key, value in sums.items()}
    losses = Losses(
        mean["total"], mean["reconstruction"], mean["kl"], mean["executor"], mean["tokens"],
        mean["actions"],
    )  # fmt: skip
    return ReconstructionMetrics(count, exact / count, executed / count, losses)


METRIC_COLUMNS = (
    "epoch",
    "lr",
    "train_loss",
    "train_reconstruction",
    "train_kl",
    "train_executor",
    "train_token_accuracy",
    "train_action_accuracy",
    "val_loss",
    "val_reconstruction",
    "val_kl",
    "val_executor",
    "val_token_accuracy",
    "val_action_accuracy",
    "program_accuracy",
    "execution_accuracy",
    "epoch_seconds",
    "programs_per_second",
)
"""The columns of `metrics.csv` (one row per epoch; accuracies are fractions)."""


@dataclass(frozen=True, slots=True)
class TrainResult:
    """What a training run ended with."""

    out_dir: str
    epochs_done: int
    best_epoch: int | None
    best: dict[str, float] | None
    """The metrics row of the selected checkpoint (`model.pt`)."""
    history: list[dict[str, float]]
    """The metrics rows of the epochs done (`epoch` is an int, the rest floats)."""
    interrupted: bool


def _loss_values(losses: Losses) -> tuple[Any, ...]:
    return (
        losses.total, losses.reconstruction, losses.kl, losses.executor, losses.token_accuracy,
        losses.action_accuracy,
    )  # fmt: skip


def _selection_key(row: dict[str, float]) -> tuple[float, float, float]:
    return (row["program_accuracy"], row["execution_accuracy"], -row["val_loss"])


def _write_metrics(path: Path, history: list[dict[str, float]]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=METRIC_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in history:
        writer.writerow({key: row[key] for key in METRIC_COLUMNS})
    atomic_write_bytes(path, buffer.getvalue().encode("utf-8"))


def _tensorboard(directory: Path) -> Any:
    """A TensorBoard writer if the tensorboard package is installed, else None."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is optional
        return None
    return SummaryWriter(log_dir=str(directory / "tensorboard"))


# Training settings a resumed run may change: how long it trains, and where and how fast.
RESUME_FREE_SETTINGS = (
    "epochs", "threads", "eval_batch", "checkpoint_minutes", "device", "split_step",
    "processes",
)  # fmt: skip


def _comparable(config: TrainConfig) -> dict[str, Any]:
    """The settings a resumed run must share with the stored one (epochs may grow)."""
    values = dataclasses.asdict(config)
    for free in RESUME_FREE_SETTINGS:
        values.pop(free)
    return values


def train_vae(
    splits: Splits,
    out_dir: str | Path,
    model_config: ModelConfig,
    config: TrainConfig,
    *,
    resume: bool = False,
    progress: bool = True,
    stop_after_steps: int | None = None,
    log: Callable[[str], None] = print,
) -> TrainResult:
    """Train a VAE on `splits` into `out_dir` (see the module docstring for the files).

    Args:
        splits: the training and validation programs (`synth.vae.data.load_splits`).
        out_dir: the model directory.
        model_config: the architecture (must match the stored one when resuming).
        config: the training settings.
        resume: continue from `out_dir/last.pt`.
        progress: show a progress bar per epoch.
        stop_after_steps: stop after this many optimizer steps (leaving `last.pt`), to
            simulate an interruption in tests.
        log: where the per-epoch summary lines go.
    """
    directory = Path(out_dir)
    if config.threads:
        torch.set_num_threads(config.threads)
    if torch.device(config.device).type == "cpu":
        retain_freed_memory()
    train, validation = splits.train, splits.validation
    if train.vocab != model_config.vocabulary or train.max_len > model_config.max_len:
        raise KarelError(
            f"the data ({train.vocab.name} vocabulary, programs up to {train.max_len} tokens) "
            f"does not fit the model ({model_config.vocab}, max_len {model_config.max_len})"
        )
    torch.manual_seed(config.seed)
    device = torch.device(config.device)
    model = ProgramVAE(model_config).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    scheduler = torch.optim.lr_scheduler.StepLR(optimizer, config.lr_step, config.lr_gamma)
    generator = torch.Generator(device=device).manual_seed(config.seed)
    epoch, step, elapsed = 0, 0, 0.0
    # Running sums of the epoch in progress: the six loss terms (weighted by programs), programs
    # seen, training seconds; kept in last.pt so a resumed epoch reports the whole epoch.
    partial: list[float] = [0.0] * 8
    history: list[dict[str, float]] = []
    best_epoch: int | None = None
    data_info = {
        "directory": splits.directory,
        "train_programs": len(train),
        "validation_programs": len(validation),
    }
    last = directory / LAST_FILE
    if resume:
        if not last.exists():
            raise CheckpointError(f"{last} does not exist: there is no training run to resume")
        stored = load_checkpoint(last)
        if stored_model_config(last, stored["model_config"]) != model_config:
            raise CheckpointError(
                f"{last} trains another model ({stored['model_config']}); resume with the same "
                "model settings or use another --out"
            )
        if stored["train_config"] != _comparable(config) or stored["data"] != data_info:
            raise CheckpointError(
                f"{last} was trained with other settings or data ({stored['train_config']}, "
                f"{stored['data']}); resume with the same ones (only --epochs may change)"
            )
        model.load_state_dict(stored["state_dict"])
        optimizer.load_state_dict(stored["optimizer"])
        scheduler.load_state_dict(stored["scheduler"])
        generator.set_state(stored["generator"])  # a CPU ByteTensor for every device
        epoch, step, elapsed = int(stored["epoch"]), int(stored["step"]), float(stored["elapsed"])
        partial = [float(value) for value in stored["partial"]]
        history = list(stored["history"])
        best_epoch = stored["best_epoch"]
    elif last.exists() or (directory / MODEL_FILE).exists():
        raise KarelError(
            f"{directory} already holds a trained model; pass --resume to continue its run, "
            "or choose another --out"
        )
    write_config(
        directory,
        {"model": model_config.to_json(), "train": dataclasses.asdict(config), "data": data_info},
    )
    board = _tensorboard(directory)

    def save_last(at_epoch: int, at_step: int, seconds: float) -> None:
        save_checkpoint(
            last, model,
            optimizer=optimizer.state_dict(), scheduler=scheduler.state_dict(),
            generator=generator.get_state(), epoch=at_epoch, step=at_step, elapsed=seconds,
            partial=partial, history=history, best_epoch=best_epoch,
            train_config=_comparable(config), run_config=dataclasses.asdict(config),
            data=data_info,
        )  # fmt: skip

    steps_per_epoch = math.ceil(len(train) / config.batch_size)
    total_steps = 0
    interrupted = False
    started = time.perf_counter()
    last_save = started

    def build(rows: np.ndarray) -> Batch | None:
        # With helper processes this process builds only its own slice of the batch.
        part = rows if shards is None else shards.rows(rows)
        return train.batch(part, demos=config.uses_executor) if part.size else None

    shards: GradientShards | None
    # Ctrl-C or SIGTERM ends the step in progress, saves last.pt there and then stops, so a
    # resumed run loses nothing (a second signal stops at once, losing the partial epoch).
    with (
        deferred_interrupts() as signals,
        gradient_shards(train, splits.directory, model_config, config) as shards,
    ):
        while epoch < config.epochs and not signals.requested:
            order = np.random.default_rng([config.seed, epoch]).permutation(len(train))
            epoch_start = time.perf_counter()
            sums = np.array(partial[:6])
            seen = int(partial[6])
            before = partial[7]
            bar = tqdm(
                total=steps_per_epoch, initial=step, disable=not progress, unit="batch",
                desc=f"epoch {epoch + 1}/{config.epochs}", dynamic_ncols=True,
            )  # fmt: skip
            model.train()

            def rows_of(at: int, order: np.ndarray = order) -> np.ndarray:
                return order[at * config.batch_size : (at + 1) * config.batch_size]

            # The next batch is built on the loader thread while this step runs.
            pending = _thread("vae-batches").submit(build, rows_of(step))
            while step < steps_per_epoch:
                rows = rows_of(step)
                built = pending.result()
                following = rows_of(step + 1) if step + 1 < steps_per_epoch else None
                if following is not None:
                    pending = _thread("vae-batches").submit(build, following)
                optimizer.zero_grad(set_to_none=True)
                if shards is None:
                    assert built is not None
                    batch = built.to(device)
                    losses = step_gradients(
                        model, batch, config, generator, split=config.split_step
                    )
                else:
                    losses = shards.step(model, rows, following, built, generator)
                optimizer.step()
                step += 1
                total_steps += 1
                seen += rows.size
                sums += rows.size * np.array([float(v.detach()) for v in _loss_values(losses)])
                bar.update(1)
                bar.set_postfix(loss=f"{losses.total.item():.3f}", refresh=False)
                now = time.perf_counter()
                interrupted = signals.requested or (
                    stop_after_steps is not None and total_steps >= stop_after_steps
                )
                if interrupted or (
                    now - last_save >= 60.0 * config.checkpoint_minutes and step < steps_per_epoch
                ):
                    partial = [*sums.tolist(), float(seen), before + now - epoch_start]
                    save_last(epoch, step, elapsed + now - started)
                    last_save = now
                if interrupted:
                    break
            bar.close()
            if interrupted:
                break
            train_seconds = before + time.perf_counter() - epoch_start
            metrics = reconstruction_metrics(
                model, validation, splits.semantics, config, seed=config.seed
            )
            lr = optimizer.param_groups[0]["lr"]
            scheduler.step()
            means = sums / max(seen, 1)
            v = metrics.losses
            row = {
                "epoch": epoch + 1, "lr": lr,
                "train_loss": means[0], "train_reconstruction": means[1], "train_kl": means[2],
                "train_executor": means[3], "train_token_accuracy": means[4],
                "train_action_accuracy": means[5],
                "val_loss": v.total, "val_reconstruction": v.reconstruction, "val_kl": v.kl,
                "val_executor": v.executor, "val_token_accuracy": v.token_accuracy,
                "val_action_accuracy": v.action_accuracy,
                "program_accuracy": metrics.program_accuracy,
                "execution_accuracy": metrics.execution_accuracy,
                "epoch_seconds": train_seconds,
                "programs_per_second": seen / train_seconds if train_seconds > 0 else 0.0,
            }  # fmt: skip
            row = {key: float(value) for key, value in row.items()} | {"epoch": epoch + 1}
            history.append(row)
            if best_epoch is None or _selection_key(row) > _selection_key(history[best_epoch - 1]):
                best_epoch = epoch + 1
                save_checkpoint(directory / MODEL_FILE, model, epoch=epoch + 1, metrics=row)
            epoch += 1
            step = 0
            partial = [0.0] * 8
            _write_metrics(directory / METRICS_FILE, history)
            save_last(epoch, step, elapsed + time.perf_counter() - started)
            last_save = time.perf_counter()
            if board is not None:
                for key, value in row.items():
                    if key != "epoch":
                        board.add_scalar(key, value, epoch)
                board.flush()
            log(
                f"epoch {epoch}/{config.epochs}: train loss {row['train_loss']:.4f}, val loss "
                f"{row['val_loss']:.4f}, program reconstruction "
                f"{100 * row['program_accuracy']:.2f}%, execution reconstruction "
                f"{100 * row['execution_accuracy']:.2f}% "
                f"({row['programs_per_second']:.0f} programs/s)"
            )
    if board is not None:
        board.close()
    signals.raise_if_requested()
    best = history[best_epoch - 1] if best_epoch is not None else None
    return TrainResult(str(directory), epoch, best_epoch, best, history, interrupted)
