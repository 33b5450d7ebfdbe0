"""Data-parallel VAE training (`TrainConfig.processes`): the same training as one process."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from karel_lang.errors import KarelValueError
from synth.dataset import DatasetConfig, generate_dataset
from synth.vae.checkpoint import LAST_FILE, load_checkpoint
from synth.vae.config import ModelConfig, TrainConfig
from synth.vae.data import Batch, Splits, load_splits
from synth.vae.model import ProgramVAE
from synth.vae.parallel import (
    BatchCounts,
    local_counts,
    losses_from_sums,
    shard_gradients,
    shard_rows,
)
from synth.vae.train import step_gradients, train_vae

torch.set_num_threads(1)

_TINY = {"hidden": 32, "latent": 8, "compressed": 8, "executor_hidden": 16}


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory: pytest.TempPathFactory) -> str:
    directory = tmp_path_factory.mktemp("vae-parallel-data")
    generate_dataset(DatasetConfig(n=60, seed=21, chunk_size=60), directory, progress=False)
    return str(directory)


def _double(batch: Batch) -> Batch:
    assert batch.demos is not None
    demos = {k: v.double() if v.is_floating_point() else v for k, v in batch.demos.items()}
    return dataclasses.replace(batch, demos=demos)


def _gradients(model: ProgramVAE) -> dict[str, torch.Tensor]:
    return {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}


@pytest.mark.parametrize("world", [2, 3])
@pytest.mark.parametrize("executor_weight", [0.7, 0.0])
def test_the_slices_gradients_sum_to_the_batch_gradient(
    dataset_dir: str, world: int, executor_weight: float
) -> None:
    """The decomposition every rank computes, in one process and in float64: the slices'
    shares of the loss sum to the batch's loss, and their gradients to its gradient."""
    data = load_splits(dataset_dir).train
    torch.manual_seed(4)
    model = ProgramVAE(ModelConfig(**_TINY)).double()
    config = TrainConfig(beta=0.3, executor_weight=executor_weight)
    rows = np.arange(16)
    model.zero_grad()
    want = step_gradients(model, _double(data.batch(rows)), config,
                          torch.Generator().manual_seed(2))  # fmt: skip
    want_grads = _gradients(model)
    # eps as the one-process step draws it (in the model's dtype).
    noise = torch.randn((rows.size, 8), generator=torch.Generator().manual_seed(2),
                        dtype=torch.float64)  # fmt: skip
    slices = [shard_rows(rows, world, rank) for rank in range(world)]
    batches = [_double(data.batch(part)) for part in slices]
    counts = BatchCounts(*np.sum([local_counts(b, config, 8) for b in batches], axis=0).tolist())
    totals: dict[str, torch.Tensor] = {}
    sums = torch.zeros(5, dtype=torch.float64)
    start = 0
    for part, batch in zip(slices, batches, strict=True):
        model.zero_grad()
        sums += shard_gradients(model, batch, config, noise[start : start + part.size], counts)
        start += part.size
        for name, grad in _gradients(model).items():
            totals[name] = totals[name] + grad if name in totals else grad
    got = losses_from_sums(sums, counts, config)
    for field in ("total", "reconstruction", "kl", "executor", "token_accuracy",
                  "action_accuracy"):  # fmt: skip
        # The one-process step's accuracies are float32 means.
        rtol = 1e-6 if field.endswith("accuracy") else 1e-9
        np.testing.assert_allclose(float(getattr(got, field)), float(getattr(want, field).detach()),
                                   rtol=rtol, atol=1e-12, err_msg=field)  # fmt: skip
    assert totals.keys() == want_grads.keys()
    for name, grad in want_grads.items():
        torch.testing.assert_close(totals[name], grad, rtol=1e-9, atol=1e-12, msg=name)


def test_rows_are_split_into_contiguous_slices() -> None:
    rows = np.array([7, 3, 9, 1, 4])
    parts = [shard_rows(rows, 2, rank) for rank in range(2)]
    assert [p.tolist() for p in parts] == [[7, 3, 9], [1, 4]]
    assert shard_rows(np.array([5]), 2, 1).size == 0


def test_processes_and_the_split_step_exclude_each_other() -> None:
    with pytest.raises(KarelValueError, match="choose one"):
        TrainConfig(processes=2, split_step=True)
    with pytest.raises(KarelValueError, match="processes must be a positive integer"):
        TrainConfig(processes=0)


def _parameters(directory: Path) -> dict[str, torch.Tensor]:
    return load_checkpoint(directory / LAST_FILE)["state_dict"]


def test_two_processes_train_as_one_process(tmp_path: Path, dataset_dir: str) -> None:
    """End to end, with a helper process: after an epoch and a half (the last batch of each
    epoch is short, 21 = 2 x 8 + 5), an interruption and a resume, the weights and the
    logged losses are the one-process run's up to float32 rounding."""
    splits: Splits = load_splits(dataset_dir, train_programs=21, validation_programs=4)
    model_config = ModelConfig(**_TINY)
    runs = {}
    for processes in (1, 2):
        out = tmp_path / f"p{processes}"
        config = TrainConfig(epochs=2, batch_size=8, processes=processes, seed=3)
        first = train_vae(splits, out, model_config, config, progress=False,
                          stop_after_steps=4, log=lambda line: None)  # fmt: skip
        assert first.interrupted
        done = train_vae(splits, out, model_config, config, resume=True, progress=False,
                         log=lambda line: None)  # fmt: skip
        assert done.epochs_done == 2 and not done.interrupted
        runs[processes] = (_parameters(out), done.history)
    (one, one_history), (two, two_history) = runs[1], runs[2]
    assert one.keys() == two.keys()
    for name in one:
        torch.testing.assert_close(two[name], one[name], rtol=1e-4, atol=1e-5, msg=name)
    for want, got in zip(one_history, two_history, strict=True):
        for key in ("train_loss", "train_reconstruction", "train_kl", "train_executor",
                    "val_loss", "program_accuracy"):  # fmt: skip
            assert got[key] == pytest.approx(want[key], rel=1e-4, abs=1e-6), key


def test_a_helper_that_reads_other_data_stops_the_run_with_a_clear_error(
    tmp_path: Path, dataset_dir: str
) -> None:
    """The helper loads the train split itself; if it finds other programs than the trainer
    holds, the start fails at once with the reason (no rendezvous waiting for it)."""
    from karel_lang.errors import KarelError
    from synth.vae.parallel import GradientShards

    other = tmp_path / "other-data"
    generate_dataset(DatasetConfig(n=30, seed=99, chunk_size=30), other, progress=False)
    train = load_splits(str(other)).train
    config = TrainConfig(batch_size=8, processes=2)
    with pytest.raises(KarelError, match="other training programs"):
        GradientShards(train, dataset_dir, ModelConfig(**_TINY), config)
    assert not torch.distributed.is_initialized()
