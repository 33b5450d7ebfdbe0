"""Data-parallel VAE training on CPU: every batch's gradients computed by several processes.

The VAE's training step cannot use a second core from inside one process: its GRU steps are
too small to share between intra-op threads, and two Python threads share the interpreter
lock between the many small operations (`benchmarks/vae.py`). Processes can. With
`TrainConfig.processes` = W > 1, `train_vae` (rank 0) starts W - 1 helper processes and, for
every batch:

1. broadcasts the batch's rows (and the next batch's, which each helper builds ahead on a
   thread, as rank 0 does), the model's parameters and the whole batch's eps, drawn from rank
   0's generator exactly as a one-process step draws it;
2. every rank builds its slice of the rows (`np.array_split`) from its own copy of the train
   split, and one all-reduce gives the whole batch's counts: target tokens, latent entries
   and demonstration steps;
3. every rank computes its slice's loss with each term normalised by the whole batch's count
   (`shard_gradients`), so that the slices' losses sum to the batch's loss, and backpropagates;
4. one all-reduce sums the gradients and the slices' loss sums; rank 0 takes the Adam step.

So a run with W processes follows the one-process run's training up to float rounding (the
gradients are summed in another order), and resuming is unchanged: the helpers hold no state
but the data, and get the parameters at every step. Rank 0 keeps everything else (optimizer,
eps generator, checkpoints, validation). The helpers load the train split themselves from
the dataset directory (the same first N programs; a fingerprint of the programs checks it),
ignore SIGINT (an interrupt reaches rank 0, which checkpoints as before and stops them), and
exit when rank 0 goes away, since their next collective then fails.
"""

from __future__ import annotations

import contextlib
import datetime
import multiprocessing
import signal
import tempfile
import zlib
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.nn import functional as F
from torch.nn.utils import parameters_to_vector, vector_to_parameters

from karel_lang.errors import KarelError
from synth.vae.config import ModelConfig, TrainConfig
from synth.vae.data import Batch, DemoSet, load_split
from synth.vae.forcing import teacher_forced
from synth.vae.losses import Losses
from synth.vae.memory import retain_freed_memory
from synth.vae.model import ProgramVAE, kl_divergence

__all__ = ["BatchCounts", "GradientShards", "fingerprint", "shard_gradients", "shard_rows"]

_STOP, _STEP = 0, 1
# A helper waits in a collective while rank 0 measures the validation split or writes a
# checkpoint; on the largest datasets that takes minutes, never hours.
_TIMEOUT = datetime.timedelta(hours=3)
_SUMS = 5  # token CE, latent KL, executor CE, correct tokens, correct actions


@dataclass(frozen=True, slots=True)
class BatchCounts:
    """The whole batch's normalisers of the three loss terms."""

    tokens: int
    """Target tokens (the program CE is their mean)."""
    latents: int
    """Latent entries, programs x latent size (the KL is their mean)."""
    steps: int
    """Demonstration steps (the executor CE is their mean; 0 without the executor)."""


def shard_rows(rows: np.ndarray, world: int, rank: int) -> np.ndarray:
    """Rank `rank`'s slice of a batch's rows (contiguous, sizes differing by at most one)."""
    return np.array_split(rows, world)[rank]


def fingerprint(data: DemoSet) -> int:
    """A checksum of a set's programs, to check that a helper loaded the same ones."""
    return zlib.crc32(np.ascontiguousarray(data.tokens).data) ^ len(data)


def local_counts(batch: Batch | None, config: TrainConfig, latent: int) -> list[int]:
    """This slice's contribution to `BatchCounts` (all zero for an empty slice)."""
    if batch is None:
        return [0, 0, 0]
    tokens = int((batch.token_targets >= 0).sum())
    steps = 0
    if config.uses_executor and batch.action_targets is not None:
        steps = int((batch.action_targets >= 0).sum())
    return [tokens, int(batch.tokens.shape[0]) * latent, steps]


def shard_gradients(
    model: ProgramVAE,
    batch: Batch,
    config: TrainConfig,
    noise: torch.Tensor,
    counts: BatchCounts,
) -> torch.Tensor:
    """Backpropagate one slice's share of its batch's loss; return the slice's sums.

    Each term is a sum over the slice divided by the whole batch's count, so the shares of a
    batch's slices add up to `batch_losses(...).total` of the whole batch and their gradients
    to its gradient. `noise` is the slice's rows of the batch's eps. The returned float64
    tensor holds the slice's token CE sum, KL sum, executor CE sum, correct tokens and correct
    actions (`losses_from_sums` turns the batch's totals into its `Losses`).
    """
    demos = batch.demos if config.uses_executor else None
    forced = teacher_forced(
        model, batch.tokens, batch.lengths, batch.token_masks, batch.token_targets, demos,
        batch.action_targets if demos is not None else None, noise=noise,
    )  # fmt: skip
    reconstruction = F.cross_entropy(forced.token_logits, forced.token_targets, reduction="sum")
    mu, log_sigma = forced.mu, forced.log_sigma
    kl = kl_divergence(mu, log_sigma) * mu.numel()  # the sum over the slice's entries
    share = reconstruction / counts.tokens + config.beta * kl / counts.latents
    executor = torch.zeros((), dtype=reconstruction.dtype)
    correct_actions = torch.zeros(())
    if forced.action_logits is not None and counts.steps > 0:
        assert forced.action_targets is not None
        executor = F.cross_entropy(forced.action_logits, forced.action_targets, reduction="sum")
        share = share + config.executor_weight * executor / counts.steps
        with torch.no_grad():
            correct_actions = (forced.action_logits.argmax(-1) == forced.action_targets).sum()
    share.backward()
    with torch.no_grad():
        targets = forced.token_targets
        valid = targets >= 0
        correct_tokens = (forced.token_logits.argmax(-1)[valid] == targets[valid]).sum()
    values = (reconstruction, kl, executor, correct_tokens, correct_actions)
    return torch.tensor([float(v.detach()) for v in values], dtype=torch.float64)


def losses_from_sums(sums: torch.Tensor, counts: BatchCounts, config: TrainConfig) -> Losses:
    """The batch's `Losses` (0-d tensors) from the all-reduced slice sums."""
    token_ce, kl_sum, action_ce, tokens_right, actions_right = sums.tolist()
    reconstruction = token_ce / counts.tokens
    kl = kl_sum / counts.latents
    executor = action_ce / counts.steps if counts.steps else 0.0
    token_accuracy = tokens_right / counts.tokens
    action_accuracy = actions_right / counts.steps if counts.steps else 0.0
    total = reconstruction + config.beta * kl
    if counts.steps:
        total += config.executor_weight * executor
    return Losses(*(torch.tensor(v, dtype=torch.float64) for v in (
        total, reconstruction, kl, executor, token_accuracy, action_accuracy
    )))  # fmt: skip


def _gradient_vector(model: ProgramVAE) -> torch.Tensor:
    return torch.cat([
        (p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1)
        for p in model.parameters()
    ])  # fmt: skip


def _set_gradients(model: ProgramVAE, vector: torch.Tensor) -> None:
    offset = 0
    for parameter in model.parameters():
        size = parameter.numel()
        parameter.grad = vector[offset : offset + size].view_as(parameter).clone()
        offset += size


class _Header:
    """The int64 message that starts a step: command, then this batch's and the next batch's
    row counts, then both batches' rows (each padded to the batch size)."""

    def __init__(self, batch_size: int) -> None:
        self.batch_size = batch_size
        self.tensor = torch.zeros(3 + 2 * batch_size, dtype=torch.int64)

    def pack(self, command: int, rows: np.ndarray, following: np.ndarray | None) -> None:
        self.tensor.zero_()
        self.tensor[0] = command
        self.tensor[1] = rows.size
        self.tensor[3 : 3 + rows.size] = torch.from_numpy(rows)
        if following is not None:
            self.tensor[2] = following.size
            start = 3 + self.batch_size
            self.tensor[start : start + following.size] = torch.from_numpy(following)

    def unpack(self) -> tuple[int, np.ndarray, np.ndarray | None]:
        values = self.tensor.numpy()
        command, size, following = int(values[0]), int(values[1]), int(values[2])
        rows = values[3 : 3 + size].copy()
        start = 3 + self.batch_size
        return command, rows, values[start : start + following].copy() if following else None


def _exchange(
    model: ProgramVAE,
    batch: Batch | None,
    config: TrainConfig,
    noise: torch.Tensor,
) -> tuple[torch.Tensor, BatchCounts]:
    """Steps 2-4 of the module docstring on any rank: count, backpropagate, sum."""
    latent = noise.shape[1]
    counts_tensor = torch.tensor(local_counts(batch, config, latent), dtype=torch.int64)
    dist.all_reduce(counts_tensor)
    counts = BatchCounts(*(int(v) for v in counts_tensor.tolist()))
    model.zero_grad(set_to_none=True)
    if batch is not None:
        sums = shard_gradients(model, batch, config, noise, counts)
    else:
        sums = torch.zeros(_SUMS, dtype=torch.float64)
    message = torch.cat([_gradient_vector(model).double(), sums])
    dist.all_reduce(message)
    return message, counts


class GradientShards:
    """Rank 0's side: the helper processes and the collectives of a data-parallel step."""

    def __init__(
        self,
        train: DemoSet,
        directory: str,
        model_config: ModelConfig,
        config: TrainConfig,
    ) -> None:
        if config.processes < 2:
            raise ValueError("GradientShards needs processes >= 2")
        if torch.device(config.device).type != "cpu":
            raise KarelError(
                f"--processes {config.processes} trains on CPU cores; on {config.device} "
                "train with --processes 1"
            )
        self.world = config.processes
        self.config = config
        self._header = _Header(config.batch_size)
        self._scratch = tempfile.TemporaryDirectory(prefix="karel-vae-ddp-")
        init = f"file://{Path(self._scratch.name) / 'rendezvous'}"
        context = multiprocessing.get_context("spawn")
        checksum = fingerprint(train)
        self._helpers = []
        replies = []
        for rank in range(1, self.world):
            receive, send = context.Pipe(duplex=False)
            arguments = (init, rank, self.world, directory, len(train), checksum, model_config,
                         config, send)  # fmt: skip
            self._helpers.append(
                context.Process(
                    target=_helper_main, args=arguments, name=f"vae-shard-{rank}", daemon=True
                )
            )
            replies.append(receive)
        self._open = True
        try:
            for helper in self._helpers:
                helper.start()
            # Each helper says when its data is loaded (or why it cannot train) before the
            # rendezvous, which would otherwise wait for a dead helper until its timeout.
            for helper, reply in zip(self._helpers, replies, strict=True):
                while not reply.poll(1.0):
                    if not helper.is_alive():
                        raise KarelError(
                            f"the training helper process {helper.name} exited (code "
                            f"{helper.exitcode}) before it was ready; train with --processes 1"
                        )
                problem = reply.recv()
                if problem is not None:
                    raise KarelError(f"the training helper process {helper.name}: {problem}")
            dist.init_process_group("gloo", init_method=init, rank=0, world_size=self.world,
                                    timeout=_TIMEOUT)  # fmt: skip
        except BaseException:
            self.abort()
            raise

    @property
    def helper_pids(self) -> list[int]:
        """The helper processes' ids."""
        return [helper.pid for helper in self._helpers if helper.pid is not None]

    def rows(self, rows: np.ndarray) -> np.ndarray:
        """Rank 0's slice of a batch."""
        return shard_rows(rows, self.world, 0)

    def step(
        self,
        model: ProgramVAE,
        rows: np.ndarray,
        following: np.ndarray | None,
        batch: Batch | None,
        generator: torch.Generator,
    ) -> Losses:
        """The gradients of the whole batch `rows` into `model`'s `.grad`, and its `Losses`.

        `batch` is rank 0's slice (`rows(rows)`; None if empty), `following` the next batch's
        rows for the helpers to build ahead.
        """
        latent = model.config.latent
        dtype = next(model.parameters()).dtype
        noise = torch.randn((rows.size, latent), generator=generator, dtype=dtype)
        self._header.pack(_STEP, rows, following)
        dist.broadcast(self._header.tensor, src=0)
        with torch.no_grad():
            state = torch.cat([parameters_to_vector(model.parameters()), noise.reshape(-1)])
        dist.broadcast(state, src=0)
        mine = noise[: self.rows(rows).size]
        message, counts = _exchange(model, batch, self.config, mine)
        total = message.numel() - _SUMS
        with torch.no_grad():
            _set_gradients(model, message[:total].to(next(model.parameters()).dtype))
        return losses_from_sums(message[total:], counts, self.config)

    def close(self) -> None:
        """Stop the helpers (after a normal end: a broken run terminates them)."""
        if not self._open:
            return
        try:
            self._header.pack(_STOP, np.zeros(0, dtype=np.int64), None)
            dist.broadcast(self._header.tensor, src=0)
            for helper in self._helpers:
                helper.join(timeout=30)
        finally:
            self.abort()

    def abort(self) -> None:
        """Terminate the helpers still running (all of them when rank 0 fails, without the
        stop message) and release the process group."""
        if not self._open:
            return
        self._open = False
        running = [helper for helper in self._helpers if helper.pid is not None]
        for helper in running:
            if helper.is_alive():
                helper.terminate()
            helper.join()
        if dist.is_initialized():
            with contextlib.suppress(Exception):
                dist.destroy_process_group()
        self._scratch.cleanup()


@contextlib.contextmanager
def gradient_shards(
    train: DemoSet, directory: str, model_config: ModelConfig, config: TrainConfig
) -> Iterator[GradientShards | None]:
    """`GradientShards` for `config.processes` > 1 (None for one process), stopped on exit."""
    if config.processes < 2:
        yield None
        return
    shards = GradientShards(train, directory, model_config, config)
    try:
        yield shards
    except BaseException:
        shards.abort()
        raise
    shards.close()


def _helper_main(
    init: str,
    rank: int,
    world: int,
    directory: str,
    programs: int,
    expected: int,
    model_config: ModelConfig,
    config: TrainConfig,
    ready: Connection,
) -> None:
    """A helper process: build its slices and compute their gradients until told to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    torch.set_num_threads(config.threads or 1)
    retain_freed_memory()
    try:
        train, _ = load_split(directory, "train", max_len=model_config.max_len, programs=programs)
    except KarelError as error:
        ready.send(str(error))
        return
    if fingerprint(train) != expected:
        ready.send(
            f"{directory}: it read other training programs than the trainer (has the dataset "
            "changed since the run started?)"
        )
        return
    ready.send(None)
    ready.close()
    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=world,
                            timeout=_TIMEOUT)  # fmt: skip
    model = ProgramVAE(model_config)
    model.train()
    header = _Header(config.batch_size)
    parameters = sum(p.numel() for p in model.parameters())
    loader = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vae-shard-batches")
    pending: Future[Batch] | None = None
    pending_rows: np.ndarray | None = None

    def build(rows: np.ndarray) -> Batch:
        return train.batch(rows, demos=config.uses_executor)

    try:
        while True:
            dist.broadcast(header.tensor, src=0)
            command, rows, following = header.unpack()
            if command == _STOP:
                break
            mine = shard_rows(rows, world, rank)
            latent = model_config.latent
            message = torch.empty(parameters + rows.size * latent, dtype=torch.float32)
            dist.broadcast(message, src=0)
            with torch.no_grad():
                vector_to_parameters(message[:parameters], model.parameters())
            noise = message[parameters:].view(rows.size, latent)
            start = shard_rows(np.arange(rows.size), world, rank)
            if (
                pending is not None
                and pending_rows is not None
                and np.array_equal(pending_rows, mine)
            ):
                batch: Batch | None = pending.result()
            else:
                batch = build(mine) if mine.size else None
            pending = pending_rows = None
            if following is not None:
                pending_rows = shard_rows(following, world, rank)
                if pending_rows.size:
                    pending = loader.submit(build, pending_rows)
            slice_noise = noise[start[0] : start[0] + start.size] if start.size else noise[:0]
            _exchange(model, batch, config, slice_noise)
    finally:
        loader.shutdown(wait=False, cancel_futures=True)
        dist.destroy_process_group()
