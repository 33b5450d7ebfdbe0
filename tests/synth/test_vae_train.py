"""Training the VAE: learning, reconstruction metrics, checkpoints, resume and the CLI."""

from __future__ import annotations

import csv
import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest
import torch

from karel_cli import main
from karel_lang.interpreter import run_batch
from karel_lang.interrupts import Interrupted
from karel_lang.vocab import decode
from synth.dataset import DatasetConfig, generate_dataset
from synth.dataset.loader import open_dataset
from synth.vae.checkpoint import (
    LAST_FILE,
    METRICS_FILE,
    MODEL_FILE,
    CheckpointError,
    load_checkpoint,
    load_model,
    save_checkpoint,
)
from synth.vae.config import ModelConfig, TrainConfig
from synth.vae.data import Splits, load_split, load_splits, train_texts
from synth.vae.decode import decode_latents
from synth.vae.model import ProgramVAE
from synth.vae.train import METRIC_COLUMNS, batch_losses, reconstruction_metrics, train_vae

torch.set_num_threads(1)

_SMALL = {"hidden": 64, "latent": 16}  # a small model keeps the end-to-end runs fast


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory: pytest.TempPathFactory) -> str:
    directory = tmp_path_factory.mktemp("vae-train-data")
    generate_dataset(DatasetConfig(n=60, seed=11, chunk_size=60), directory, progress=False)
    return str(directory)


@pytest.fixture(scope="module")
def splits(dataset_dir: str) -> Splits:
    return load_splits(dataset_dir, train_programs=24, validation_programs=8)


def test_a_handful_of_programs_is_learned_to_exact_reconstruction(splits: Splits) -> None:
    data = splits.train.take(np.arange(8))
    torch.manual_seed(0)
    model = ProgramVAE(ModelConfig())
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    config = TrainConfig()
    generator = torch.Generator().manual_seed(0)
    batch = data.batch(np.arange(8))
    exact = 0
    for step in range(300):
        model.train()
        losses = batch_losses(model, batch, config, generator)
        optimizer.zero_grad()
        losses.total.backward()
        optimizer.step()
        if step % 25 == 24:
            with torch.no_grad():
                decoded = decode_latents(model, model.embed(batch.tokens, batch.lengths))
            exact = int((decoded.ids == data.tokens).all(axis=1).sum())
            if exact == 8:
                break
    assert exact == 8
    metrics = reconstruction_metrics(model, data, splits.semantics, config)
    assert metrics.program_accuracy == 1.0 and metrics.execution_accuracy == 1.0
    assert metrics.programs == 8


def test_execution_reconstruction_replays_the_demonstrations(splits: Splits) -> None:
    data = splits.validation
    for row in range(len(data)):
        program = decode(data.tokens[row], data.vocab)
        result = run_batch(program, data.start_states(row), splits.semantics, trace=True)
        assert result.traces is not None
        for trace, want in zip(result.traces, data.demo_actions(row), strict=True):
            assert np.array_equal(trace.actions, want)
    model = ProgramVAE(ModelConfig(**_SMALL))
    metrics = reconstruction_metrics(model, data, splits.semantics, TrainConfig())
    assert 0.0 <= metrics.program_accuracy <= metrics.execution_accuracy <= 1.0


def test_checkpoint_round_trip_and_mismatch_errors(tmp_path: Path, splits: Splits) -> None:
    torch.manual_seed(3)
    model = ProgramVAE(ModelConfig(latent=32))
    path = tmp_path / "m.pt"
    save_checkpoint(path, model, epoch=4)
    loaded = load_model(path)
    assert loaded.config == model.config
    for (name, a), (_, b) in zip(
        model.state_dict().items(), loaded.state_dict().items(), strict=True
    ):
        assert torch.equal(a, b), name
    latents = np.random.default_rng(0).standard_normal((10, 32))
    assert np.array_equal(decode_latents(model, latents).ids, decode_latents(loaded, latents).ids)
    assert load_checkpoint(path)["epoch"] == 4

    payload = torch.load(path, weights_only=True)
    payload["model_config"]["grammar_version"] = "0-old"
    torch.save(payload, tmp_path / "grammar.pt")
    with pytest.raises(CheckpointError, match="grammar version"):
        load_model(tmp_path / "grammar.pt")
    payload = torch.load(path, weights_only=True)
    payload["model_config"]["tokens"] = payload["model_config"]["tokens"][::-1]
    torch.save(payload, tmp_path / "vocab.pt")
    with pytest.raises(CheckpointError, match="vocabulary"):
        load_model(tmp_path / "vocab.pt")
    payload = torch.load(path, weights_only=True)
    payload["model_config"]["latent"] = 64  # the weights are 32-d
    torch.save(payload, tmp_path / "shape.pt")
    with pytest.raises(CheckpointError, match="do not fit"):
        load_model(tmp_path / "shape.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable"):
        load_model(tmp_path / "junk.pt")
    with pytest.raises(CheckpointError, match="does not exist"):
        load_model(tmp_path / "missing")


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return load_checkpoint(path)["state_dict"]


def test_train_writes_files_and_resume_equals_uninterrupted(tmp_path: Path, splits: Splits) -> None:
    model_config = ModelConfig(**_SMALL)
    config = TrainConfig(epochs=2, batch_size=8, seed=2, threads=1)
    whole = train_vae(splits, tmp_path / "whole", model_config, config, progress=False,
                      log=lambda _: None)  # fmt: skip
    assert whole.epochs_done == 2 and not whole.interrupted and whole.best_epoch in (1, 2)
    rows = list(csv.DictReader((tmp_path / "whole" / METRICS_FILE).open()))
    assert [r["epoch"] for r in rows] == ["1", "2"]
    assert set(rows[0]) == set(METRIC_COLUMNS)
    config_json = json.loads((tmp_path / "whole" / "config.json").read_text())
    assert config_json["model"]["latent"] == 16 and config_json["data"]["train_programs"] == 24

    # 24 programs / 8 per batch = 3 steps an epoch: stop inside the second epoch, then resume.
    part = train_vae(splits, tmp_path / "split", model_config, config, progress=False,
                     stop_after_steps=4, log=lambda _: None)  # fmt: skip
    assert part.interrupted and part.epochs_done == 1
    rest = train_vae(splits, tmp_path / "split", model_config, config, resume=True,
                     progress=False, log=lambda _: None)  # fmt: skip
    assert rest.epochs_done == 2 and rest.best_epoch == whole.best_epoch
    timing = {"epoch_seconds", "programs_per_second"}
    for mine, theirs in zip(rest.history, whole.history, strict=True):
        assert {k: v for k, v in mine.items() if k not in timing} == {
            k: v for k, v in theirs.items() if k not in timing
        }
    for name in (LAST_FILE, MODEL_FILE):
        a, b = _weights(tmp_path / "whole" / name), _weights(tmp_path / "split" / name)
        assert all(torch.equal(a[k], b[k]) for k in a), name

    changed = TrainConfig(epochs=3, batch_size=4, seed=2, threads=1)
    with pytest.raises(CheckpointError, match="other settings"):
        train_vae(splits, tmp_path / "split", model_config, changed, resume=True, progress=False)


def test_a_signal_stops_training_after_its_step_and_loses_nothing(
    tmp_path: Path, splits: Splits, monkeypatch
) -> None:
    # SIGINT arrives in the middle of the fifth step (second epoch): that step finishes, last.pt
    # is saved after it, and the resumed run ends where an uninterrupted one does.
    import synth.vae.train as train_module

    model_config = ModelConfig(**_SMALL)
    config = TrainConfig(epochs=2, batch_size=8, seed=2, threads=1)
    whole = train_vae(splits, tmp_path / "whole", model_config, config, progress=False,
                      log=lambda _: None)  # fmt: skip
    original = train_module.step_gradients
    calls = []

    def signalled(*args, **kwargs):
        calls.append(1)
        if len(calls) == 5:
            os.kill(os.getpid(), signal.SIGINT)
        return original(*args, **kwargs)

    monkeypatch.setattr(train_module, "step_gradients", signalled)
    with pytest.raises(Interrupted):
        train_vae(splits, tmp_path / "split", model_config, config, progress=False,
                  log=lambda _: None)  # fmt: skip
    stored = load_checkpoint(tmp_path / "split" / LAST_FILE)
    assert (stored["epoch"], stored["step"]) == (1, 2) and len(calls) == 5
    monkeypatch.setattr(train_module, "step_gradients", original)
    rest = train_vae(splits, tmp_path / "split", model_config, config, resume=True,
                     progress=False, log=lambda _: None)  # fmt: skip
    assert rest.epochs_done == 2 and rest.best_epoch == whole.best_epoch
    a, b = _weights(tmp_path / "whole" / LAST_FILE), _weights(tmp_path / "split" / LAST_FILE)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_cli_trains_and_refuses_to_overwrite(tmp_path: Path, dataset_dir: str, capsys) -> None:
    out = tmp_path / "model"
    argv = ["train-vae", "--data", dataset_dir, "--out", str(out), "--epochs", "1",
            "--hidden", "32", "--latent", "8", "--train-programs", "16",
            "--validation-programs", "4", "--threads", "1", "--no-progress", "--json"]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["epochs"] == 1 and summary["best_epoch"] == 1
    assert load_model(out).config.latent == 8
    assert main(argv) == 2
    assert "--resume" in capsys.readouterr().err
    assert main([*argv[:6], "2", *argv[7:], "--resume"]) == 0
    assert json.loads(capsys.readouterr().out)["epochs"] == 2
    # --resume takes everything else from last.pt: the data, the model, the training settings.
    assert main(["train-vae", "--out", str(out), "--resume", "--epochs", "3", "--no-progress",
                 "--json"]) == 0  # fmt: skip
    assert json.loads(capsys.readouterr().out)["epochs"] == 3
    assert load_model(out).config.latent == 8
    assert main(["train-vae", "--out", str(out), "--resume", "--latent", "16", "--lr", "0.5",
                 "--epochs", "4"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "--latent 16 (the run has 8)" in err and "--lr 0.5 (the run has 0.001)" in err
    assert len(err.strip().splitlines()) == 1
    assert main(["train-vae", "--out", str(tmp_path / "fresh")]) == 2
    assert "--data DIR is required" in capsys.readouterr().err


def test_eval_vae_reports_the_validation_metrics_of_a_model(
    tmp_path: Path, dataset_dir: str, splits: Splits, capsys
) -> None:
    torch.manual_seed(3)
    model = ProgramVAE(ModelConfig(**_SMALL))
    save_checkpoint(tmp_path / MODEL_FILE, model)
    argv = ["eval-vae", "--data", dataset_dir, "--model", str(tmp_path), "--programs", "8",
            "--no-progress", "--json"]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    expected = reconstruction_metrics(model, splits.validation, splits.semantics, TrainConfig())
    assert summary["programs"] == 8 == expected.programs
    assert summary["program_accuracy"] == expected.program_accuracy
    assert summary["execution_accuracy"] == expected.execution_accuracy
    assert main(["eval-vae", "--data", dataset_dir, "--model", str(tmp_path / "none")]) == 2
    assert "model.pt" in capsys.readouterr().err


def test_eval_vae_unseen_by_leaves_out_what_another_datasets_train_split_holds(
    tmp_path: Path, dataset_dir: str, capsys
) -> None:
    # Another seed's dataset of the same generator: short programs recur in both.
    other = tmp_path / "other"
    generate_dataset(DatasetConfig(n=200, seed=12, chunk_size=200), other, progress=False)
    seen = train_texts([str(other)])
    dataset = open_dataset(dataset_dir)
    validation = [int(i) for i in dataset.split("validation")]
    unseen = [i for i in validation if dataset.texts[i] not in seen]
    assert 0 < len(unseen) < len(validation)  # the check below must leave some out, not all
    torch.manual_seed(3)
    model = ProgramVAE(ModelConfig(**_SMALL))
    save_checkpoint(tmp_path / MODEL_FILE, model)
    argv = ["eval-vae", "--data", dataset_dir, "--model", str(tmp_path), "--no-progress",
            "--json", "--unseen-by", str(other)]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["programs"] == len(unseen) and summary["unseen_by"] == [str(other)]
    data, _ = load_split(dataset_dir, "validation", exclude=seen)
    assert len(data) == len(unseen)
    for row, index in enumerate(unseen):  # the same programs, in the split's order
        assert data.tokens[row, : data.lengths[row]].tolist() == dataset.tokens(index).tolist()


def test_a_damaged_or_foreign_config_json_stops_loading(tmp_path: Path) -> None:
    torch.manual_seed(3)
    model = ProgramVAE(ModelConfig(**_SMALL))
    save_checkpoint(tmp_path / MODEL_FILE, model)
    side = tmp_path / "config.json"
    side.write_text(json.dumps({"model": model.config.to_json()}))
    assert load_model(tmp_path).config == model.config
    side.write_bytes(b"\x00{not json")
    with pytest.raises(CheckpointError, match=r"config\.json is damaged"):
        load_model(tmp_path)
    side.write_text(json.dumps({"model": {**model.config.to_json(), "latent": 999}}))
    with pytest.raises(CheckpointError, match="does not describe"):
        load_model(tmp_path)
    side.unlink()
    assert load_model(tmp_path).config == model.config
