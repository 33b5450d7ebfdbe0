"""Best-sampled, LEAPS CEM and CEBS on the strategy API, with a tiny randomly initialised VAE."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from karel_cli import main
from karel_lang.ast import Program
from karel_lang.errors import KarelError
from karel_lang.printer import to_tokens
from synth.api import CEMSettings, SearchProblem, get_strategy
from synth.latent_search import (
    CEM_DEFAULTS,
    LatentCEM,
    cem_sigma,
    initial_mean,
)
from synth.runner import RESULT_FILE, RunSpec, run_search
from synth.vae.checkpoint import save_checkpoint
from synth.vae.config import ModelConfig
from synth.vae.model import ProgramVAE

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory: pytest.TempPathFactory) -> str:
    directory = tmp_path_factory.mktemp("vae-model")
    torch.manual_seed(0)
    save_checkpoint(directory / "model.pt", ProgramVAE(ModelConfig(latent=16, hidden=32)))
    return str(directory)


def _score(program: Program) -> float:
    """A deterministic toy return in [0, 0.9]: rewards programs of about 12 tokens with moves."""
    tokens = to_tokens(program)
    return 0.9 * tokens.count("move") / len(tokens) * min(len(tokens), 12) / 12


def _spec(method: str, budget: int, model_dir: str, seed: int = 1, **config: object) -> RunSpec:
    problem = SearchProblem("StairClimber", "hprl")
    return RunSpec(method, problem, budget, seed, {"model": model_dir, **config})


@pytest.mark.parametrize(
    ("method", "config"),
    [
        ("best-sampled", {"samples": 500, "batch": 64}),
        ("cem", {"population": 16, "sigma_decay": False}),
        ("cebs", {"population": 16, "elites": 4}),
    ],
)
def test_each_latent_strategy_respects_the_budget(
    method: str, config: dict, model_dir: str
) -> None:
    result = run_search(_spec(method, 150, model_dir, **config), _score, progress=False)
    assert result.evaluations == 150  # the toy return never reaches 1.0
    assert result.best_program is not None and result.best_return == _score(result.best_program)
    assert result.history[-1][1] == result.best_return


def test_best_sampled_ends_after_its_samples(model_dir: str) -> None:
    spec = _spec("best-sampled", 10_000, model_dir, samples=70, batch=32)
    assert run_search(spec, _score, progress=False).evaluations == 70


def test_cem_run_length_and_restart(model_dir: str) -> None:
    # Each iteration evaluates the population and the new mean's program.
    spec = _spec("cem", 10_000, model_dir, population=8, max_iterations=3)
    assert run_search(spec, _score, progress=False).evaluations == 3 * (8 + 1)
    spec = _spec("cem", 40, model_dir, population=8, max_iterations=2, restart=True)
    assert run_search(spec, _score, progress=False).evaluations == 40


@pytest.mark.parametrize(
    ("method", "config"),
    [("cem", {"population": 12}), ("cebs", {"population": 12, "elites": 3}),
     ("best-sampled", {"batch": 20})],
)  # fmt: skip
def test_resume_equals_uninterrupted(
    method: str, config: dict, model_dir: str, tmp_path: Path
) -> None:
    spec = _spec(method, 130, model_dir, seed=7, **config)
    whole = run_search(spec, _score, progress=False)
    part = run_search(spec, _score, out_dir=tmp_path, progress=False, stop_after_steps=3)
    assert part.evaluations < whole.evaluations
    resumed = run_search(spec, _score, out_dir=tmp_path, resume=True, progress=False)
    assert resumed.best_program == whole.best_program
    assert resumed.history == whole.history and resumed.evaluations == whole.evaluations
    assert json.loads((tmp_path / RESULT_FILE).read_text())["evaluations"] == 130


def test_cem_settings_come_from_the_problem_unless_given(model_dir: str) -> None:
    row = CEMSettings(64, 0.25, 0.05, True, "tiny_normal")

    def settings(cem: CEMSettings | None, **config: object) -> tuple:
        strategy = LatentCEM(
            LatentCEM.Config(model=model_dir, **config),  # type: ignore[arg-type]
            SearchProblem("TopOff", "hprl", cem=cem),
            None,  # type: ignore[arg-type]
            np.random.default_rng(0),
        )
        return strategy.settings()

    assert settings(row) == row
    assert settings(row, sigma=0.7, init="normal") == (64, 0.7, 0.05, True, "normal")
    assert settings(None) == CEM_DEFAULTS


def test_cem_sigma_schedule_and_initial_means() -> None:
    assert cem_sigma(0, 0.5, 0.1, 500, True) == 0.5
    assert cem_sigma(250, 0.5, 0.1, 500, True) == pytest.approx(0.5 * 0.2**0.5)
    assert cem_sigma(500, 0.5, 0.1, 500, True) == pytest.approx(0.1)
    assert cem_sigma(900, 0.5, 0.1, 500, True) == pytest.approx(0.1)
    assert cem_sigma(900, 0.5, 0.1, 500, False) == 0.5
    rng = np.random.default_rng(0)
    assert np.array_equal(initial_mean("ones", 4, rng), np.full(4, 0.01))
    assert initial_mean("tiny_normal", 10_000, rng).std() == pytest.approx(0.1, rel=0.05)
    assert initial_mean("normal", 10_000, rng).std() == pytest.approx(1.0, rel=0.05)
    with pytest.raises(KarelError, match="init"):
        initial_mean("zeros", 4, rng)


def test_karel_search_cli_runs_cem_with_a_model(model_dir: str, tmp_path: Path, capsys) -> None:
    argv = ["search", "--method", "cem", "--model", model_dir, "--task", "Maze",
            "--budget", "60", "--population", "10", "--out", str(tmp_path), "--no-progress",
            "--json"]  # fmt: skip
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["method"] == "cem" and result["evaluations"] <= 60
    assert result["config"]["model"] == model_dir and result["config"]["population"] == 10
    assert (tmp_path / RESULT_FILE).exists() and (tmp_path / "best.karel").exists()


def test_a_missing_model_is_a_clear_error(tmp_path: Path) -> None:
    spec = RunSpec("cem", SearchProblem("Maze", "hprl"), 10, 0, {"model": str(tmp_path)})
    with pytest.raises(KarelError, match="does not exist"):
        run_search(spec, _score, progress=False)
    assert get_strategy("cebs").name == "cebs"
