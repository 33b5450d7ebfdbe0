"""Reference interpreter vs compiled core on random programs, worlds, semantics and tasks.

Every comparison is exact: per world the final walls, markers and agent, actions, calls,
sub-programs started, termination reason, return (bit for bit), final task state, and the full
trace (action, reward, state after each step). Programs come from both samplers (SPEC §1.4) and
from the hypothesis AST strategies; every categorical semantics setting is covered, with
budgets small enough that the slow reference keeps the whole file to a few seconds.
"""

from __future__ import annotations

import itertools

import numba
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from karel_lang import testing as kst
from karel_lang.ast import ComposedProgram, Program
from karel_lang.errors import KarelValueError
from karel_lang.interpreter import (
    NO_TASK,
    BatchResult,
    RunResult,
    TaskHook,
    WorldBatch,
    reference,
    run_batch,
)
from karel_lang.samplers import DatasetSampler, LelisSampler
from karel_lang.semantics import BlockedMove, Counting, InvalidMarker, MarkerRule, Semantics
from karel_lang.world import World, random_world

# --- test tasks exercising every part of the hook contract -------------------------------------


@numba.njit(cache=True)
def _reach_marker(walls, markers, agent, tstate, params, action):
    """+1 and done on reaching a cell with a marker (after the action)."""
    if markers[agent[0], agent[1]] > 0:
        return 1.0, True
    return 0.0, False


@numba.njit(cache=True)
def _trail(walls, markers, agent, tstate, params, action):
    """Counts steps in tstate[0]; the cell left of the agent becomes a wall; every params[0]-th
    step drops a marker (up to 3) under the agent; rewards puts and punishes picks; done after
    params[1] steps."""
    tstate[0] += 1
    height, width = walls.shape
    left = (agent[2] + 3) % 4
    row = agent[0] + (-1, 0, 1, 0)[left]
    col = agent[1] + (0, 1, 0, -1)[left]
    if 0 <= row < height and 0 <= col < width:
        walls[row, col] = True
    if tstate[0] % params[0] == 0 and markers[agent[0], agent[1]] < 3:
        markers[agent[0], agent[1]] += 1
        tstate[1] += 1
    reward = 0.0
    if action == 4:
        reward = 0.25
    elif action == 3:
        reward = -0.1
    elif action == 0:
        reward = 1.0 / 3.0
    return reward, tstate[0] >= params[1]


REACH_MARKER = TaskHook(_reach_marker, name="reach-marker", mutates_markers=False)
TRAIL = TaskHook(_trail, name="trail", mutates_markers=True)

# --- settings ------------------------------------------------------------------------------

CATEGORICAL = list(
    itertools.product(BlockedMove, InvalidMarker, (False, True), Counting, MarkerRule)
)


def _semantics(rng: np.random.Generator, index: int) -> Semantics:
    """Setting `index` cycles through every categorical combination; numbers are drawn."""
    blocked, invalid, detector, counting, marker_rule = CATEGORICAL[index % len(CATEGORICAL)]
    return Semantics(
        blocked_move=blocked,
        invalid_marker=invalid,
        marker_cap=int(rng.choice([1, 2, 9, 10])),
        max_calls=int(rng.integers(1, 300)),
        max_actions=None if rng.random() < 0.5 else int(rng.integers(1, 60)),
        loop_detector=detector,
        counting=counting,
        marker_rule=marker_rule,
    )


def _world(rng: np.random.Generator, height: int, width: int) -> World:
    """A random world of that size; walls, marker density and counts vary between draws."""
    while True:
        try:
            return random_world(
                rng,
                height,
                width,
                wall_prob=float(rng.choice([0.0, 0.15, 0.4])),
                marker_prob=float(rng.choice([0.0, 0.2, 0.6])),
                max_markers=int(rng.choice([1, 2, 12])),
                border=bool(rng.random() < 0.7),
            )
        except KarelValueError:  # the walls left no free cell: draw again
            continue


def _batch(rng: np.random.Generator, size: int) -> WorldBatch:
    height, width = int(rng.integers(3, 11)), int(rng.integers(3, 11))
    return WorldBatch.from_worlds([_world(rng, height, width) for _ in range(size)])


def _task(rng: np.random.Generator, n_worlds: int):
    """A random choice of (hook, tstate, params) among no task and the two test tasks."""
    choice = int(rng.integers(0, 3))
    if choice == 0:
        return NO_TASK, None, None
    if choice == 1:
        return REACH_MARKER, None, None
    tstate = np.zeros((n_worlds, 2), np.int64)
    tstate[:, 1] = rng.integers(0, 5, n_worlds)
    params = np.array([int(rng.integers(1, 6)), int(rng.integers(5, 150))], np.int64)
    return TRAIL, tstate, params


def assert_same(
    expected: RunResult, batch: BatchResult, index: int, context: str, *, traced: bool
) -> None:
    got = batch.result(index)
    where = f"{context}, world {index}"
    assert got.reason == expected.reason, where
    assert got.actions == expected.actions, where
    assert got.calls == expected.calls, where
    assert got.programs == expected.programs, where
    assert got.ret == expected.ret, where  # same additions in the same order: bit-identical
    assert got.world == expected.world, where
    assert np.array_equal(got.tstate, expected.tstate), where
    if traced:
        assert got.trace is not None and expected.trace is not None, where
        assert got.trace.equals(expected.trace), where
        assert len(got.trace) == got.actions, where


def check_program(
    program: Program | ComposedProgram,
    batch: WorldBatch,
    semantics: Semantics,
    hook: TaskHook = NO_TASK,
    tstate: np.ndarray | None = None,
    params: np.ndarray | None = None,
) -> BatchResult:
    """Compare the implementations on every world, with and without traces."""
    context = f"{program} under {semantics.describe()} with task {hook.name}"
    traced = run_batch(program, batch, semantics, hook, tstate, params, trace=True)
    plain = run_batch(program, batch, semantics, hook, tstate, params)
    expected = reference.run_batch(program, batch, semantics, hook, tstate, params, trace=True)
    for index, want in enumerate(expected):
        assert_same(want, traced, index, context, traced=True)
        assert_same(want, plain, index, context + " (no trace)", traced=False)
    assert plain.traces is None
    return plain


# --- the comparisons -----------------------------------------------------------------------


def test_lelis_sampler_programs() -> None:
    rng = np.random.default_rng(1)
    sampler = LelisSampler(seed=2)
    reasons = set()
    for index in range(96):
        batch = _batch(rng, 3)
        hook, tstate, params = _task(rng, len(batch))
        result = check_program(
            sampler.program(), batch, _semantics(rng, index), hook, tstate, params
        )
        reasons.update(int(r) for r in result.reasons)
    # The cases reach every way a run can end.
    assert reasons == {0, 1, 2, 3, 4, 5}


@pytest.mark.parametrize("vocab", ["hprl", "leaps"])
def test_dataset_sampler_programs(vocab: str) -> None:
    rng = np.random.default_rng(3 if vocab == "hprl" else 4)
    sampler = DatasetSampler(vocab, seed=5)
    for index in range(48):
        batch = _batch(rng, 3)
        hook, tstate, params = _task(rng, len(batch))
        check_program(sampler.program(), batch, _semantics(rng, index), hook, tstate, params)


def test_composed_programs_of_sampled_parts() -> None:
    rng = np.random.default_rng(6)
    sampler = LelisSampler(seed=7)
    for index in range(36):
        program = ComposedProgram(tuple(sampler.programs(int(rng.integers(1, 5)))))
        batch = _batch(rng, 3)
        hook, tstate, params = _task(rng, len(batch))
        check_program(program, batch, _semantics(rng, index), hook, tstate, params)


def test_full_lelis_budget() -> None:
    """The paper settings themselves, 10,000 calls, on WHILE-heavy programs."""
    rng = np.random.default_rng(8)
    sampler = LelisSampler(seed=9)
    programs = [p for p in sampler.programs(60) if "WHILE" in str(p)][:3]
    for semantics in (Semantics.lelis(), Semantics.lelis().replace(loop_detector=False)):
        for program in programs:
            check_program(program, _batch(rng, 2), semantics)


def test_while_programs_on_open_worlds() -> None:
    """Long runs: WHILE programs on open worlds with budgets up to 2,000 calls, where the
    repeat detector, the budget and task rules that rewrite the world all come into play."""
    rng = np.random.default_rng(10)
    sampler = LelisSampler(seed=11)
    programs = [p for p in sampler.programs(200) if "WHILE" in str(p)][:40]
    reasons = set()
    for index, program in enumerate(programs):
        size = int(rng.integers(5, 13))
        worlds = [
            random_world(rng, size, size, wall_prob=0.05, marker_prob=0.1, max_markers=3)
            for _ in range(2)
        ]
        batch = WorldBatch.from_worlds(worlds)
        semantics = _semantics(rng, index).replace(max_calls=int(rng.integers(200, 2000)))
        hook, tstate, params = _task(rng, len(batch))
        result = check_program(program, batch, semantics, hook, tstate, params)
        reasons.update(int(r) for r in result.reasons)
    assert {1, 4} <= reasons  # budget and loop detector both reached


@given(
    program=st.one_of(
        kst.programs(max_depth=4, max_body=3),
        kst.composed_programs(max_programs=3, max_depth=3, max_body=3),
    ),
    seed=st.integers(0, 2**32 - 1),
)
def test_hypothesis_programs(program: Program | ComposedProgram, seed: int) -> None:
    rng = np.random.default_rng(seed)
    batch = _batch(rng, 2)
    hook, tstate, params = _task(rng, len(batch))
    check_program(program, batch, _semantics(rng, int(rng.integers(0, 12))), hook, tstate, params)
