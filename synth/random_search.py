"""Random search: sample fresh programs, evaluate each, keep the best (the evaluator does)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from karel_lang.config import option
from karel_lang.samplers import DatasetSampler, LelisSampler
from synth.api import Strategy

__all__ = ["RandomSearch"]


class RandomSearch(Strategy):
    """Evaluate independent random programs from the lelis (or dataset) sampler."""

    name = "random"

    @dataclass(frozen=True)
    class Config:
        sampler: str = option(
            "lelis",
            "program sampler: lelis (depth 4 / sequence 6) or dataset (HPRL's, hprl vocabulary)",
            choices=("lelis", "dataset"),
        )
        batch: int = option(100, "programs drawn per step (between checkpoints)", minimum=1)

    def start(self) -> None:
        if self.config.sampler == "lelis":
            self.sampler: LelisSampler | DatasetSampler = LelisSampler(seed=self.rng)
        else:
            self.sampler = DatasetSampler(seed=self.rng)

    def step(self) -> None:
        for _ in range(self.config.batch):
            self.evaluate(self.sampler.program())

    def state_dict(self) -> dict[str, Any]:
        return {"sampler": self.sampler.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.start()
        self.sampler.set_state(state["sampler"])
