"""Search in the VAE's program embedding space (SPEC §6): Best-sampled, LEAPS CEM and CEBS.

Each method proposes latents, decodes a whole population greedily in one batched pass
(`synth.vae.decode.decode_latents`, under the grammar masks, so every latent gives a valid
program) and scores the programs through the shared budgeted evaluator, like the program-space
strategies; `karel search --method cem --model MODEL_DIR --task T` writes the same result
files. Every random draw comes from the strategy's numpy Generator and the search state is
kept in float64 numpy arrays, so a checkpoint (`state_dict`) resumes exactly.

As in the references, latents go to the decoder as they are (`--squash` applies tanh first,
the latent cube the decoder was trained on, as HPRL's meta-policy does).

- **Best-sampled** (`best-sampled`): decode `samples` latents drawn from N(0, I), keep the
  best (the evaluator keeps it); the search ends after them.
- **LEAPS CEM** (`cem`, clvrai/leaps `pretrain/CEM.py`): a mean vector starts from the initial
  distribution `init` (`normal` N(0, I), `tiny_normal` N(0, 0.1² I), `ones` 0.01·1, the
  paper's "N(1, 0)"); each iteration decodes the population mean + sigma·N(0, I) (S members),
  takes the top `elite_fraction`·S by return (ties broken by program text, as the reference's
  sort does) and moves the mean to their return-weighted mean
  sum(r z) / (sum(r) + 1e-5) (`reduction=weighted_mean`; `mean` for the plain mean). The new
  mean's own program is then decoded and evaluated too (the reference scores it every
  iteration; it counts toward the budget). With `sigma_decay`, sigma decays exponentially from
  sigma to `final_sigma` over `decay_iterations` iterations, then stays. A run lasts at most
  `max_iterations` iterations; `restart` starts a fresh run (new initial mean) while budget
  remains. The reference also stops once the mean's program has held the maximum return for 10
  iterations; here the shared evaluator ends the search at the first evaluation that reaches
  the maximum, which comes first. S, sigma, elite fraction, decay and init default to the
  task's row of its suite's CEM table (`rl.tasks.table`, carried in `SearchProblem.cem`:
  the HPRL appendix's LEAPS-ours settings), and to `CEM_DEFAULTS` when the task has none.
- **CEBS** (`cebs`, lelis-research/prog_policies `search/latent_cem.py` with the paper's
  arguments): a population of 64 latents from N(0, I); each iteration evaluates it, takes the
  16 best, and builds the next population from uniformly drawn elites + sigma·N(0, I) (sigma
  0.25); when the elites' mean return has not improved on the best since the last restart for
  5 iterations in a row, the population restarts from N(0, I). It runs until the budget ends.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from karel_lang.ast import Program
from karel_lang.config import option
from karel_lang.errors import KarelError, missing_dependency
from karel_lang.printer import to_line
from synth.api import CEMSettings, Strategy
from synth.evaluator import SearchFinished
from synth.vae.shipped import DEFAULT_MODEL, MODEL_HELP, PRETRAINED_DIR, model_directory

__all__ = [
    "CEM_DEFAULTS",
    "DEFAULT_MODEL_DIR",
    "BestSampled",
    "CEMSettings",
    "CrossEntropyBeamSearch",
    "LatentCEM",
    "cem_sigma",
    "initial_mean",
]

DEFAULT_MODEL_DIR = PRETRAINED_DIR / DEFAULT_MODEL
"""The shipped model used when `--model` is not given."""


CEM_DEFAULTS = CEMSettings(384, 1.0, 0.2, False, "normal")
"""For a task without a row: the reference configuration's defaults (HPRL `cfg_option_new_vae`)."""

_INITS = ("normal", "tiny_normal", "ones")


def initial_mean(init: str, size: int, rng: np.random.Generator) -> np.ndarray:
    """The CEM's first mean: N(0, I), N(0, 0.1² I) or 0.01·1 (LEAPS `get_init_vector`)."""
    if init == "normal":
        return rng.standard_normal(size)
    if init == "tiny_normal":
        return 0.1 * rng.standard_normal(size)
    if init == "ones":
        return np.full(size, 0.01)
    raise KarelError(f"unknown CEM init {init!r}; choose one of {', '.join(_INITS)}")


def cem_sigma(
    iteration: int, sigma: float, final_sigma: float, decay_iterations: int, decay: bool
) -> float:
    """sigma at `iteration` (0-based): sigma·(final/sigma)^(k/D) for k < D, then final."""
    if not decay or sigma == final_sigma:
        return sigma
    progress = min(iteration, decay_iterations) / decay_iterations
    return sigma * (final_sigma / sigma) ** progress


@functools.lru_cache(maxsize=4)
def _cached_model(path: str, stamp: int) -> Any:
    from synth.vae.checkpoint import load_model

    return load_model(path)


def _load_model(directory: str | None) -> Any:
    """The VAE of `directory` (default: the shipped one), loaded once per process."""
    from synth.vae.checkpoint import model_file

    if directory is None and not (DEFAULT_MODEL_DIR / "model.pt").exists():
        raise KarelError(
            "latent search needs a trained VAE: pass --model MODEL_DIR (train one with "
            f"`karel train-vae --data DIR --out MODEL_DIR`); no shipped model at "
            f"{DEFAULT_MODEL_DIR}"
        )
    file = model_file(model_directory(directory))
    stamp = file.stat().st_mtime_ns if file.exists() else 0
    return _cached_model(str(file.resolve()), stamp)


class _LatentStrategy(Strategy):
    """What the latent methods share: the model, decoding populations, evaluating them."""

    def _setup(self) -> None:
        try:
            import torch
        except ModuleNotFoundError as error:
            raise missing_dependency(error, f"search method {self.name!r}") from None

        torch.set_num_threads(1)  # populations are small; parallel seeds use the cores
        self.model = _load_model(self.config.model)
        self.latent = int(self.model.config.latent)

    def _programs(self, latents: np.ndarray) -> list[Program]:
        from synth.vae.decode import decode_latents

        values = np.tanh(latents) if self.config.squash else latents
        return decode_latents(self.model, values.astype(np.float32)).programs()

    def _normal(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal((*shape, self.latent))


_MODEL_HELP = MODEL_HELP
_SQUASH_HELP = "apply tanh to latents before decoding (the references decode them as they are)"
_POPULATION_HELP = "latents per iteration (None: cem the paper's per-task S, cebs 64)"
_SIGMA_HELP = "standard deviation of the sampling noise (None: cem per task, cebs 0.25)"


class BestSampled(_LatentStrategy):
    """Decode random latents from N(0, I) and keep the best program."""

    name = "best-sampled"

    @dataclass(frozen=True)
    class Config:
        model: str | None = option(None, _MODEL_HELP)
        squash: bool = option(False, _SQUASH_HELP)
        samples: int = option(1000, "latents to decode and evaluate", minimum=1)
        batch: int = option(250, "latents decoded per step (between checkpoints)", minimum=1)

    def start(self) -> None:
        self._setup()
        self.drawn = 0

    def step(self) -> None:
        count = min(self.config.batch, self.config.samples - self.drawn)
        if count <= 0:
            raise SearchFinished
        programs = self._programs(self._normal(count))
        self.drawn += count
        self.evaluate.evaluate_all(programs)

    def state_dict(self) -> dict[str, Any]:
        return {"drawn": self.drawn}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._setup()
        self.drawn = int(state["drawn"])


class LatentCEM(_LatentStrategy):
    """LEAPS's cross-entropy method over the latent space (see the module docstring)."""

    name = "cem"

    @dataclass(frozen=True)
    class Config:
        model: str | None = option(None, _MODEL_HELP)
        squash: bool = option(False, _SQUASH_HELP)
        population: int | None = option(None, _POPULATION_HELP, minimum=1)
        sigma: float | None = option(None, _SIGMA_HELP, above=0)
        elite_fraction: float | None = option(
            None,
            "share of the population kept as elites (None: the paper's per-task value)",
            above=0,
            maximum=1,
        )
        sigma_decay: bool | None = option(
            None, "decay sigma exponentially to final_sigma (None: the paper's per-task value)"
        )
        init: str | None = option(
            None,
            "initial mean: normal, tiny_normal or ones (None: the paper's per-task value)",
            choices=_INITS,
        )
        final_sigma: float = option(0.1, "sigma after the decay", above=0)
        decay_iterations: int = option(500, "iterations over which sigma decays", minimum=1)
        max_iterations: int = option(1000, "iterations of one CEM run", minimum=1)
        reduction: str = option(
            "weighted_mean",
            "new mean from the elites: weighted_mean (by return) or mean",
            choices=("weighted_mean", "mean"),
        )
        restart: bool = option(False, "start a new run when one ends, while budget remains")

    def settings(self) -> CEMSettings:
        """The task's table row with every explicitly given setting applied on top."""
        base = self.problem.cem or CEM_DEFAULTS
        given = {
            field: getattr(self.config, field)
            for field in CEMSettings._fields
            if getattr(self.config, field) is not None
        }
        return base._replace(**given)

    def start(self) -> None:
        self._setup()
        self.resolved = self.settings()
        if self.resolved.population < 1 or not 0 < self.resolved.elite_fraction <= 1:
            raise KarelError(
                f"CEM needs population >= 1 and 0 < elite_fraction <= 1, got {self.resolved}"
            )
        self.runs = 0
        self._new_run()

    def _new_run(self) -> None:
        self.runs += 1
        self.iteration = 0
        self.mean = initial_mean(self.resolved.init, self.latent, self.rng)

    @property
    def n_elite(self) -> int:
        return max(1, round(self.resolved.population * self.resolved.elite_fraction))

    def step(self) -> None:
        settings = self.resolved
        sigma = cem_sigma(
            self.iteration, settings.sigma, self.config.final_sigma,
            self.config.decay_iterations, settings.sigma_decay,
        )  # fmt: skip
        population = self.mean + sigma * self._normal(settings.population)
        programs = self._programs(population)
        returns = np.array(self.evaluate.evaluate_all(programs))
        texts = [to_line(program) for program in programs]
        order = sorted(range(len(programs)), key=lambda i: (returns[i], texts[i]), reverse=True)
        elites = np.array(order[: self.n_elite])
        if self.config.reduction == "mean":
            self.mean = population[elites].mean(axis=0)
        else:
            weights = returns[elites]
            self.mean = (weights[:, None] * population[elites]).sum(axis=0) / (weights.sum() + 1e-5)
        self.iteration += 1
        self.evaluate(self._programs(self.mean[None, :])[0])  # the mean's own program
        if self.iteration >= self.config.max_iterations:
            if not self.config.restart:
                raise SearchFinished
            self._new_run()

    def state_dict(self) -> dict[str, Any]:
        return {
            "mean": self.mean.tolist(),
            "iteration": self.iteration,
            "runs": self.runs,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._setup()
        self.resolved = self.settings()
        self.mean = np.array(state["mean"], dtype=np.float64)
        self.iteration = int(state["iteration"])
        self.runs = int(state["runs"])


class CrossEntropyBeamSearch(_LatentStrategy):
    """CEBS (lelis): elites resampled with Gaussian noise, restarts when the elites stall."""

    name = "cebs"

    @dataclass(frozen=True)
    class Config:
        model: str | None = option(None, _MODEL_HELP)
        squash: bool = option(False, _SQUASH_HELP)
        population: int | None = option(None, _POPULATION_HELP, minimum=1)
        elites: int = option(16, "best latents kept per iteration", minimum=1)
        sigma: float | None = option(None, _SIGMA_HELP, above=0)
        restart_after: int = option(
            5, "restart after this many iterations without elite-mean improvement", minimum=1
        )

    @property
    def size(self) -> int:
        """The population size (64 unless given)."""
        return 64 if self.config.population is None else int(self.config.population)

    @property
    def sigma(self) -> float:
        return 0.25 if self.config.sigma is None else float(self.config.sigma)

    def start(self) -> None:
        self._setup()
        if not 1 <= self.config.elites <= self.size:
            raise KarelError(
                f"CEBS needs 1 <= elites <= population, got {self.config.elites} and {self.size}"
            )
        self._restart()
        self.restarts = 0

    def _restart(self) -> None:
        self.population = self._normal(self.size)
        self.best_elite_mean = -math.inf
        self.stalled = 0

    def step(self) -> None:
        config = self.config
        returns = np.array(self.evaluate.evaluate_all(self._programs(self.population)))
        # Best first; equal returns keep population order (a stable sort).
        elites = np.argsort(-returns, kind="stable")[: config.elites]
        elite_mean = float(returns[elites].mean())
        if elite_mean <= self.best_elite_mean:
            self.stalled += 1
        else:
            self.stalled = 0
            self.best_elite_mean = elite_mean
        if self.stalled >= config.restart_after:
            self.restarts += 1
            self._restart()
            return
        parents = self.rng.integers(0, config.elites, size=self.size)
        self.population = self.population[elites][parents] + self.sigma * self._normal(self.size)

    def state_dict(self) -> dict[str, Any]:
        return {
            "population": self.population.tolist(),
            "best_elite_mean": self.best_elite_mean
            if math.isfinite(self.best_elite_mean)
            else None,
            "stalled": self.stalled,
            "restarts": self.restarts,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._setup()
        self.population = np.array(state["population"], dtype=np.float64)
        best = state["best_elite_mean"]
        self.best_elite_mean = -math.inf if best is None else float(best)
        self.stalled = int(state["stalled"])
        self.restarts = int(state["restarts"])
