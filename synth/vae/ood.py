"""Out-of-distribution program reconstruction: HPRL's Table 3 and its appendix protocol.

HPRL (ICML 2023, section 5.4 and appendix "Evaluation Metric for Learning to Synthesize
Out-of-distributional Programs") builds target programs of 25, 50, 75 and 100 primitive actions,
runs each from a start state s1 to get its execution trace, and asks a method for a program
whose trace from s1 matches it; the score is 1 - the normalised Levenshtein distance of the two
traces. The training programs have fewer than 40 tokens, so the longer targets cannot be
written as a program the decoder was trained to produce: the table measures how far a latent
space reaches beyond its data.

- **Targets** (`make_targets`): a random start state of HPRL's generator (8x8, walls and
  markers with probability 0.15, walled border), then a random walk of exactly `length`
  actions, each drawn uniformly among the actions that do something there (a `move` only into
  a free cell, `pickMarker` only on a marker, `putMarker` only below the marker cap; turns
  always) and never the action that undoes the previous one (turnLeft/turnRight,
  pickMarker/putMarker), so no two consecutive states are equal. The target program is
  `DEF run m( a1 ... aL m)`; its run under the rules (HPRL's, by default) is checked to finish
  with exactly those actions.
- **Scores** (`score`): 1 - Lev(a, b) / max(|a|, |b|) over the executed action sequences (the
  issue's measure) and over the state sequences [s1, s after each action] (the paper's text),
  where two states are equal when the agent and every marker count are. A synthesized program
  that crashes or runs out of budget is scored on the part it executed.
- **Methods**: `encode` (the embedding's own reconstruction: the target's tokens through the
  encoder, tanh(mu) decoded greedily; one decode per target) and `cem` (the paper's protocol
  for LEAPS: the cross-entropy method over the latent space, `synth.latent_search.LatentCEM`,
  with the reconstruction score as the return and the paper's per-length settings,
  `RECONSTRUCTION_CEM`). HPRL's own number comes from its meta-policy composing five programs
  per target, trained with this score as a dense reward; that protocol is not implemented here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numba
import numpy as np

from karel_lang.ast import Action, ActionKind, Program
from karel_lang.errors import KarelValueError
from karel_lang.interpreter import Termination, WorldBatch, run_batch
from karel_lang.semantics import Semantics
from karel_lang.vocab import encode_batch
from karel_lang.world import DIRECTION_DELTAS
from synth.api import CEMSettings, SearchProblem
from synth.dataset.worlds import random_start_states

__all__ = [
    "LENGTHS",
    "METHODS",
    "RECONSTRUCTION_CEM",
    "REWARDS",
    "Scores",
    "Target",
    "levenshtein",
    "make_targets",
    "reconstruct",
    "score",
    "similarity",
]

LENGTHS = (25, 50, 75, 100)
"""The paper's target lengths, in primitive actions."""
METHODS = ("encode", "cem")
REWARDS = ("actions", "states")
"""What the CEM maximises: the action-sequence or the state-sequence similarity."""

RECONSTRUCTION_CEM = {
    25: CEMSettings(32, 0.5, 0.05, True, "normal"),
    50: CEMSettings(32, 0.5, 0.2, True, "tiny_normal"),
    75: CEMSettings(64, 0.5, 0.05, True, "tiny_normal"),
    100: CEMSettings(64, 0.5, 0.1, True, "tiny_normal"),
}
"""The paper's LEAPS settings on the reconstruction tasks (appendix table "LEAPS experiment
settings on Program Reconstruction tasks": S, sigma, elite fraction, exp decay, initial
distribution); other lengths use the 100-action row."""

_MOVE, _LEFT, _RIGHT, _PICK, _PUT = range(5)
_UNDOES = {_LEFT: _RIGHT, _RIGHT: _LEFT, _PICK: _PUT, _PUT: _PICK}
_ACTIONS = tuple(ActionKind)  # in world-action order: the index is the action id


@dataclass(frozen=True, eq=False)
class Target:
    """One target program and its run from its start state."""

    start: WorldBatch
    """The start state s1 (a batch of one world)."""
    actions: np.ndarray
    """int8 (L,): the target's actions."""
    states: np.ndarray
    """int16 (L + 1, 3 + H * W): s1 and the state after each action (agent, then markers)."""

    @property
    def program(self) -> Program:
        """`DEF run m( a1 ... aL m)`."""
        return Program(tuple(Action(_ACTIONS[int(a)]) for a in self.actions))


class Scores(NamedTuple):
    """1 - normalised Levenshtein distance between a program's run and the target's."""

    actions: float
    states: float


def _state_rows(agent: np.ndarray, markers: np.ndarray) -> np.ndarray:
    """int16 (T, 3 + H * W): one row per state, equal exactly when the states are."""
    cells = markers.reshape(markers.shape[0], int(np.prod(markers.shape[1:])))
    return np.concatenate([agent.astype(np.int16), cells.astype(np.int16)], axis=1)


def _run(program: Program, start: WorldBatch, semantics: Semantics) -> tuple[np.ndarray, ...]:
    """(termination, actions int8 (T,), states int16 (T + 1, ...)) of `program` from `start`."""
    result = run_batch(program, start, semantics, trace=True)
    assert result.traces is not None
    trace = result.traces[0]
    first = _state_rows(start.agent[:1], start.markers[:1])
    states = np.concatenate([first, _state_rows(trace.agent, trace.markers)])
    return result.reasons[0], trace.actions.astype(np.int8), states


def make_targets(
    length: int,
    count: int,
    seed: int,
    *,
    semantics: Semantics | None = None,
    height: int = 8,
    width: int = 8,
    wall_prob: float = 0.15,
    marker_prob: float = 0.15,
) -> list[Target]:
    """`count` target programs of `length` actions (see the module docstring), seeded."""
    if length < 1 or count < 1:
        raise KarelValueError(f"targets need length >= 1 and count >= 1, got {length}, {count}")
    rules = Semantics.hprl() if semantics is None else semantics
    rng = np.random.default_rng([seed, length])
    walls, markers, agent = random_start_states(
        rng, count, height, width, wall_prob=wall_prob, marker_prob=marker_prob
    )
    targets = []
    for index in range(count):
        start = WorldBatch(walls[index : index + 1], markers[index : index + 1],
                           agent[index : index + 1])  # fmt: skip
        actions = _random_walk(rng, walls[index], markers[index].copy(), agent[index].copy(),
                               length, rules.marker_cap)  # fmt: skip
        target = Target(start, actions, np.zeros((0, 0), np.int16))
        reason, done, states = _run(target.program, start, rules)
        if reason != int(Termination.FINISHED) or not np.array_equal(done, actions):
            raise AssertionError(  # the walk's rules disagree with the interpreter's
                f"target {index}: the random walk {actions.tolist()} ran as {done.tolist()} "
                f"({Termination(int(reason)).name}) under {rules}"
            )
        targets.append(Target(start, actions, states))
    return targets


def _random_walk(
    rng: np.random.Generator, walls: np.ndarray, markers: np.ndarray, agent: np.ndarray,
    length: int, cap: int,
) -> np.ndarray:  # fmt: skip
    height, width = walls.shape
    row, col, direction = (int(v) for v in agent)
    actions = np.empty(length, dtype=np.int8)
    previous = -1
    for step in range(length):
        d_row, d_col = DIRECTION_DELTAS[direction]
        ahead = (row + d_row, col + d_col)
        free = 0 <= ahead[0] < height and 0 <= ahead[1] < width and not walls[ahead]
        allowed = [_LEFT, _RIGHT]
        if free:
            allowed.append(_MOVE)
        if markers[row, col] > 0:
            allowed.append(_PICK)
        if markers[row, col] < cap:
            allowed.append(_PUT)
        allowed = [a for a in allowed if _UNDOES.get(previous) != a]
        action = allowed[int(rng.integers(len(allowed)))]
        if action == _MOVE:
            row, col = ahead
        elif action == _LEFT:
            direction = (direction + 3) % 4
        elif action == _RIGHT:
            direction = (direction + 1) % 4
        elif action == _PICK:
            markers[row, col] -= 1
        else:
            markers[row, col] += 1
        actions[step] = action
        previous = action
    return actions


@numba.njit(cache=True)
def _levenshtein_codes(a: np.ndarray, b: np.ndarray) -> int:  # pragma: no cover - compiled
    previous = np.arange(b.shape[0] + 1)
    current = np.empty_like(previous)
    for i in range(1, a.shape[0] + 1):
        current[0] = i
        for j in range(1, b.shape[0] + 1):
            cost = 0 if a[i - 1] == b[j - 1] else 1
            current[j] = min(previous[j] + 1, current[j - 1] + 1, previous[j - 1] + cost)
        previous, current = current, previous
    return int(previous[b.shape[0]])


def _flat_rows(array: np.ndarray) -> np.ndarray:
    return array.reshape(array.shape[0], int(np.prod(array.shape[1:])))


def levenshtein(a: np.ndarray | Sequence[Any], b: np.ndarray | Sequence[Any]) -> int:
    """The edit distance (insertions, deletions, substitutions) between two sequences of
    numbers, or of rows of a 2-d array (rows compare by equality)."""
    first, second = np.asarray(a), np.asarray(b)
    if first.ndim > 1 or second.ndim > 1:
        rows = np.concatenate([_flat_rows(first), _flat_rows(second)])
        _, codes = np.unique(rows, axis=0, return_inverse=True)
        codes = codes.reshape(-1)
        first, second = codes[: first.shape[0]], codes[first.shape[0] :]
    return _levenshtein_codes(first.astype(np.int64), second.astype(np.int64))


def similarity(a: np.ndarray | Sequence[Any], b: np.ndarray | Sequence[Any]) -> float:
    """1 - Lev(a, b) / max(|a|, |b|) (1 for two empty sequences)."""
    longest = max(len(a), len(b))
    return 1.0 if longest == 0 else 1.0 - levenshtein(a, b) / longest


def score(program: Program, target: Target, semantics: Semantics | None = None) -> Scores:
    """How well `program`, run from the target's start state, reproduces the target's run."""
    rules = Semantics.hprl() if semantics is None else semantics
    _, actions, states = _run(program, target.start, rules)
    return Scores(similarity(actions, target.actions), similarity(states, target.states))


def reconstruct(
    method: str,
    model_dir: str | None,
    targets: Sequence[Target],
    *,
    semantics: Semantics | None = None,
    budget: int = 2000,
    seed: int = 0,
    reward: str = "actions",
    cem: CEMSettings | None = None,
) -> list[Program]:
    """The program `method` finds for each target (see the module docstring).

    `model_dir` is a VAE model directory (None: the shipped model). For `cem`, `budget` is the
    evaluations per target, `reward` which similarity it maximises, `cem` its settings
    (default: the paper's row for the targets' length).
    """
    if method not in METHODS:
        raise KarelValueError(f"unknown reconstruction method {method!r}; choose one of "
                              f"{', '.join(METHODS)}")  # fmt: skip
    if reward not in REWARDS:
        raise KarelValueError(f"reward must be one of {', '.join(REWARDS)}, got {reward!r}")
    rules = Semantics.hprl() if semantics is None else semantics
    if method == "encode":
        return _encode_decode(model_dir, targets)
    from synth.runner import RunSpec, run_search

    programs = []
    for index, target in enumerate(targets):
        length = int(target.actions.shape[0])
        settings = cem or RECONSTRUCTION_CEM.get(length, RECONSTRUCTION_CEM[100])
        problem = SearchProblem(f"reconstruct-{length}", "ood", 1.0, settings)

        def reward_of(program: Any, target: Target = target) -> float:
            return getattr(score(program, target, rules), reward)

        spec = RunSpec("cem", problem, budget, seed * 100_003 + index, {"model": model_dir})
        result = run_search(spec, reward_of, progress=False)
        assert isinstance(result.best_program, Program)
        programs.append(result.best_program)
    return programs


def _encode_decode(model_dir: str | None, targets: Sequence[Target]) -> list[Program]:
    import torch

    from synth.vae.checkpoint import load_model
    from synth.vae.decode import decode_latents
    from synth.vae.shipped import model_directory

    model = load_model(model_directory(model_dir))
    ids = encode_batch([t.program for t in targets], model.vocab)
    lengths = (ids != model.vocab.pad_id).sum(axis=1)
    with torch.no_grad():
        latents = model.embed(torch.from_numpy(ids.astype(np.int64)), torch.from_numpy(lengths))
    return decode_latents(model, latents).programs()
