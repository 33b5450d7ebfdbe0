"""Hill climbing in program space (lelis HC, SPEC §8) and its LLM-GS scheduled variant.

HC: start from a fresh random program (lelis sampler, depth 4 / sequence 6). Each iteration
draws k neighbours of the current program (one node replaced by a fresh subtree, see
`synth.neighbourhood`), evaluates them in order and moves to the first strictly better one; if
none is better it restarts from a fresh random program (the evaluator keeps the best so far).
Every evaluated program counts toward the budget; the search ends at return 1.0.

Restarts draw fresh programs within the token limit (redrawn until they have at most
`max_tokens` tokens). The reference takes any fresh program, and from an oversized one (its
sampler makes programs of 100+ tokens) nearly every neighbour breaks the 45-token limit, so it
spends up to seconds redrawing neighbours; the issue asks for restarts within the limits.

Scheduled HC (LLM-GS): the same climb, with k chosen at the start of each climb from the
evaluations n used so far out of the budget N: r = log10 n / log10 N,
r' = (sin((2r - 1)π/2) + 1) / 2, k = ceil(2^((1 - r')·log2 k0 + r'·log2 k1)) with k0 = 32 and
k1 = 2048 (k0 at n = 0, k1 from n = N on).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from karel_lang.ast import Program
from karel_lang.config import option
from karel_lang.metrics import token_count
from karel_lang.parser import parse
from karel_lang.printer import to_line
from karel_lang.samplers import LelisSampler
from synth.api import Strategy
from synth.neighbourhood import NeighbourhoodLimits, ProgramNeighbourhood

__all__ = ["HillClimbing", "ScheduledHillClimbing", "scheduled_k"]


def scheduled_k(evaluations: int, budget: int, start_k: int, end_k: int) -> int:
    """LLM-GS's neighbourhood size after `evaluations` of `budget` (log ratio, sine, log2)."""
    if evaluations <= 0:
        return start_k
    if evaluations >= budget:
        return end_k
    ratio = math.log10(evaluations) / math.log10(budget)
    ratio = (math.sin((2 * ratio - 1) * math.pi / 2) + 1) / 2
    low, high = math.log2(start_k), math.log2(end_k)
    return math.ceil(2 ** (low + (high - low) * ratio))


class HillClimbing(Strategy):
    """lelis stochastic hill climbing with restarts (first improvement among k neighbours)."""

    name = "hc"

    @dataclass(frozen=True)
    class Config:
        k: int = option(250, "neighbours drawn per iteration", minimum=1)
        max_depth: int = option(
            4, "neighbours keep depth <= this (program node counts 1)", minimum=1
        )
        max_sequence: int = option(
            6, "neighbours keep every body <= this many statements", minimum=1
        )
        max_tokens: int = option(45, "neighbours keep <= this many tokens", minimum=5)
        initial_program: str | None = option(
            None, "start the first climb from this program (line form) instead of a random one"
        )

    def start(self) -> None:
        self.sampler = LelisSampler(seed=self.rng)
        self.limits = NeighbourhoodLimits(
            self.config.max_depth, self.config.max_sequence, self.config.max_tokens
        )
        first = self.config.initial_program
        self._climb_from(parse(first) if first else self._fresh_program())

    def _fresh_program(self) -> Program:
        """A fresh random program (depth 4 / sequence 6) with at most `max_tokens` tokens."""
        while True:
            program = self.sampler.program(self.config.max_depth, self.config.max_sequence)
            if token_count(program) <= self.config.max_tokens:
                return program

    def _climb_from(self, program: Program) -> None:
        self.current: Program = program
        self.neighbourhood = ProgramNeighbourhood(program, self.sampler, self.limits)
        self.k = self._k_for_climb()
        self.current_return = self.evaluate(program)

    def _k_for_climb(self) -> int:
        return int(self.config.k)

    def step(self) -> None:
        # The reference draws all k neighbours before evaluating any; neighbours are
        # independent draws given the current program, so drawing each one just before it is
        # evaluated yields the same sequence of evaluated programs in distribution, without
        # drawing the ones that a first improvement leaves unused.
        for _ in range(self.k):
            candidate = self.neighbourhood.neighbour()
            value = self.evaluate(candidate)
            if value > self.current_return:
                self.current = candidate
                self.current_return = value
                self.neighbourhood = ProgramNeighbourhood(candidate, self.sampler, self.limits)
                return
        self._climb_from(self._fresh_program())

    def state_dict(self) -> dict[str, Any]:
        return {
            "current": to_line(self.current),
            "current_return": self.current_return,
            "k": self.k,
            "sampler": self.sampler.get_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.sampler = LelisSampler(seed=self.rng)
        self.sampler.set_state(state["sampler"])
        self.limits = NeighbourhoodLimits(
            self.config.max_depth, self.config.max_sequence, self.config.max_tokens
        )
        self.current = parse(state["current"])
        self.current_return = float(state["current_return"])
        self.k = int(state["k"])
        self.neighbourhood = ProgramNeighbourhood(self.current, self.sampler, self.limits)


class ScheduledHillClimbing(HillClimbing):
    """Hill climbing whose k grows from 32 to 2048 over the budget (LLM-GS schedule)."""

    name = "shc"

    @dataclass(frozen=True)
    class Config(HillClimbing.Config):
        start_k: int = option(32, "neighbourhood size at the start of the budget", minimum=1)
        end_k: int = option(2048, "neighbourhood size at the end of the budget", minimum=1)

    def _k_for_climb(self) -> int:
        evaluate = self.evaluate
        return scheduled_k(
            evaluate.evaluations, evaluate.budget, self.config.start_k, self.config.end_k
        )
