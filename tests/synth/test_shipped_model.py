"""The VAE shipped in the repository: it loads, reconstructs programs and drives `karel search`."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch

from karel_cli import main
from karel_lang.grammar import GRAMMAR_VERSION
from synth.dataset import DatasetConfig, generate_dataset
from synth.latent_search import DEFAULT_MODEL_DIR
from synth.vae.checkpoint import (
    CONFIG_FILE,
    LAST_FILE,
    METRICS_FILE,
    MODEL_FILE,
    load_checkpoint,
    load_model,
)
from synth.vae.config import TrainConfig
from synth.vae.data import load_split
from synth.vae.train import reconstruction_metrics

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def model():
    return load_model(DEFAULT_MODEL_DIR)


@pytest.fixture(scope="module")
def fresh_programs(tmp_path_factory: pytest.TempPathFactory):
    """170 programs of the training distribution from another generator seed (the train split
    of a 200-program dataset), with their demonstration rules: no shipped model has seen them."""
    directory = tmp_path_factory.mktemp("fresh-programs")
    generate_dataset(DatasetConfig(n=200, seed=20261213, chunk_size=200), directory, progress=False)
    return load_split(str(directory), "train")


def test_the_shipped_model_is_the_64d_hprl_model_of_this_grammar(model) -> None:
    payload = load_checkpoint(DEFAULT_MODEL_DIR)
    assert payload["model_config"]["grammar_version"] == GRAMMAR_VERSION
    assert model.config.latent == 64 and model.vocab.name == "hprl"
    assert (DEFAULT_MODEL_DIR / MODEL_FILE).stat().st_size < 8_000_000  # a few MB
    stored = json.loads((DEFAULT_MODEL_DIR / CONFIG_FILE).read_text(encoding="utf-8"))
    assert stored["model"]["latent"] == 64 and stored["data"]["train_programs"] > 0
    with open(DEFAULT_MODEL_DIR / METRICS_FILE, encoding="utf-8", newline="") as file:
        rows = list(csv.DictReader(file))
    best = max(float(row["program_accuracy"]) for row in rows)
    assert best == pytest.approx(payload["metrics"]["program_accuracy"])


def test_the_shipped_model_reconstructs_fresh_dataset_programs(model, fresh_programs) -> None:
    # Programs of the training distribution it has not seen (another generator seed); the
    # shipped model measured 89.8% / 91.9% on its 5,000 validation programs.
    data, semantics = fresh_programs
    metrics = reconstruction_metrics(model, data, semantics, TrainConfig())
    assert metrics.programs == 170
    assert metrics.program_accuracy >= 0.75
    assert metrics.execution_accuracy >= metrics.program_accuracy


def test_karel_search_cem_uses_the_shipped_model_by_default(tmp_path: Path, capsys) -> None:
    argv = ["search", "--method", "cem", "--task", "StairClimber", "--budget", "300",
            "--seed", "0", "--out", str(tmp_path), "--no-progress", "--json"]  # fmt: skip
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["method"] == "cem" and 0 < result["evaluations"] <= 300
    assert result["config"]["model"] is None  # the default: the shipped model
    assert (tmp_path / "best.karel").exists()


def test_a_model_option_takes_a_shipped_models_name_or_a_path(tmp_path: Path, monkeypatch) -> None:
    from synth.vae.shipped import PRETRAINED_DIR, model_directory, shipped_models

    assert "hprl-64" in shipped_models()
    assert model_directory(None) == DEFAULT_MODEL_DIR == PRETRAINED_DIR / "hprl-64"
    monkeypatch.chdir(tmp_path)
    assert model_directory("hprl-64") == PRETRAINED_DIR / "hprl-64"
    (tmp_path / "hprl-64").mkdir()  # a local directory of that name wins over the shipped one
    assert model_directory("hprl-64") == Path("hprl-64")
    assert model_directory("no-such-model") == Path("no-such-model")  # the loader names it
    assert model_directory("models/hprl-64") == Path("models/hprl-64")  # a path, not a name


@pytest.mark.parametrize("name", ["hprl-64", "hprl-64-1m", "leaps-256"])
def test_karel_search_cem_takes_a_shipped_model_by_name(name, tmp_path: Path, capsys) -> None:
    argv = ["search", "--method", "cem", "--task", "StairClimber", "--budget", "100",
            "--seed", "0", "--model", name, "--out", str(tmp_path / "run"),
            "--no-progress", "--json"]  # fmt: skip
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["config"]["model"] == name and 0 < result["evaluations"] <= 100
    assert (tmp_path / "run" / "best.karel").exists()


LEAPS_DIR = DEFAULT_MODEL_DIR.parent / "leaps-256"
LEAPS_FLOOR = 0.9  # measured 0.971 (165 of 170) on these programs; 96.3% on its validation split


def test_the_shipped_leaps_model_is_leapss_256d_model_without_compression() -> None:
    leaps = load_model(LEAPS_DIR)
    assert leaps.config.latent == leaps.config.hidden == leaps.config.executor_hidden == 256
    assert leaps.config.compressed == 0 and not leaps.config.squash
    assert leaps.config.latent_std == 1.0 and leaps.vocab.name == "hprl"
    assert (LEAPS_DIR / MODEL_FILE).stat().st_size < 8_000_000  # a few MB
    with open(LEAPS_DIR / METRICS_FILE, encoding="utf-8", newline="") as file:
        rows = list(csv.DictReader(file))
    best = max(float(row["program_accuracy"]) for row in rows)
    assert best == pytest.approx(load_checkpoint(LEAPS_DIR)["metrics"]["program_accuracy"])


def test_the_shipped_leaps_model_reconstructs_fresh_dataset_programs(fresh_programs) -> None:
    data, semantics = fresh_programs
    leaps = load_model(LEAPS_DIR)
    metrics = reconstruction_metrics(leaps, data, semantics, TrainConfig())
    assert metrics.program_accuracy >= LEAPS_FLOOR
    assert metrics.execution_accuracy >= metrics.program_accuracy


SCALE_DIR = DEFAULT_MODEL_DIR.parent / "hprl-64-1m"
SCALE_RUN = Path(__file__).resolve().parents[2] / "checkpoints" / "vae" / "hprl-64-1m"
SCALE_FLOOR = 0.9  # measured 0.971 (165 of 170) on these programs; 98.5% on its validation split


def test_the_1m_model_is_hprls_64d_model_trained_on_a_million_programs() -> None:
    scale = load_model(SCALE_DIR)
    default = load_model(DEFAULT_MODEL_DIR)
    assert scale.config == default.config  # the same model; only the training differs
    assert (SCALE_DIR / MODEL_FILE).stat().st_size < 8_000_000  # a few MB
    stored = json.loads((SCALE_DIR / CONFIG_FILE).read_text(encoding="utf-8"))
    assert stored["data"]["train_programs"] == 850_000
    with open(SCALE_DIR / METRICS_FILE, encoding="utf-8", newline="") as file:
        rows = list(csv.DictReader(file))
    best = max(float(row["program_accuracy"]) for row in rows)
    assert best == pytest.approx(load_checkpoint(SCALE_DIR)["metrics"]["program_accuracy"])
    assert best >= 0.97  # the target, on its 5,000 validation programs


def test_the_1m_models_training_run_is_committed_resumable() -> None:
    # `karel train-vae --out checkpoints/vae/hprl-64-1m --resume` continues it: its last.pt
    # holds the optimiser, the scheduler, the eps generator and the position in the epoch,
    # and the shipped model is that run's best checkpoint.
    last = load_checkpoint(SCALE_RUN / LAST_FILE)
    assert {"optimizer", "scheduler", "generator", "epoch", "step"} <= set(last)
    assert last["data"] == {
        "directory": "data/hprl-1m",
        "train_programs": 850_000,
        "validation_programs": 5000,
    }
    assert len(last["history"]) == last["epoch"] >= 1
    assert (SCALE_RUN / MODEL_FILE).read_bytes() == (SCALE_DIR / MODEL_FILE).read_bytes()
    shipped_metrics = (SCALE_DIR / METRICS_FILE).read_text(encoding="utf-8")
    assert (SCALE_RUN / METRICS_FILE).read_text(encoding="utf-8") == shipped_metrics


def test_the_1m_model_reconstructs_fresh_dataset_programs(fresh_programs) -> None:
    data, semantics = fresh_programs
    metrics = reconstruction_metrics(load_model(SCALE_DIR), data, semantics, TrainConfig())
    assert metrics.program_accuracy >= SCALE_FLOOR
    assert metrics.execution_accuracy >= metrics.program_accuracy
