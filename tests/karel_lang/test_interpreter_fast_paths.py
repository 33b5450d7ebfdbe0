"""The core's fast paths give exactly the plain results.

- Compiled subtrees are cached and reused: a program's code is the same whether it is compiled
  cold, from cached fragments (a neighbour of a compiled program) or with the identity memo.
- `BoundBatch.mean_return` equals the left-to-right mean of `run_batch(...).returns` and leaves
  the same per-world returns, including when its loop memory or counters must grow.
- `TaskHook.step_actions`: skipping a rule after actions it ignores changes nothing.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest

from karel_lang.ast import Action, ActionKind, Program, Repeat
from karel_lang.errors import KarelValueError
from karel_lang.interpreter import (
    NO_TASK,
    BoundBatch,
    TaskHook,
    WorldBatch,
    compile_program,
    reference,
    run_batch,
)
from karel_lang.interpreter import compile as compiler
from karel_lang.parser import parse, parse_any
from karel_lang.samplers import LelisSampler
from karel_lang.semantics import Semantics
from karel_lang.world import World, random_world
from rl.evaluate import mean_left_to_right

LELIS = Semantics.lelis()
PROGRAMS = LelisSampler(seed=11).programs(60)


def _worlds(n: int, seed: int, size: int = 8) -> WorldBatch:
    rng = np.random.default_rng(seed)
    return WorldBatch.from_worlds(
        [random_world(rng, size, size, marker_prob=0.3, max_markers=3) for _ in range(n)]
    )


@numba.njit(cache=True)
def _moves_and_marks(walls, markers, agent, tstate, params, action):
    """Rewards moves onto marked cells and each put; never looks at turns or picks."""
    if action == 1 or action == 2 or action == 3:
        return 0.0, False
    tstate[0] += 1
    if action == 4:
        return 0.125, tstate[0] >= params[0]
    if markers[agent[0], agent[1]] > 0:
        return 0.5, tstate[0] >= params[0]
    return 0.0, tstate[0] >= params[0]


EVERY = TaskHook(_moves_and_marks, name="every-action", mutates_markers=False)
SKIPPING = TaskHook(
    _moves_and_marks, name="moves-and-puts", mutates_markers=False, step_actions=(0, 4)
)


# --- compilation ---------------------------------------------------------------------------


def _cold(program: Program) -> np.ndarray:
    return compiler._compile(program, {}).code


def test_cached_fragments_give_the_cold_code() -> None:
    compiler.clear_compile_cache()
    for program in PROGRAMS:
        warm = compile_program(program)
        assert np.array_equal(warm.code, _cold(program)), program
        assert np.array_equal(warm.code, compiler._compile(program, compiler._IdentityMemo()).code)
        assert not warm.code.flags.writeable and warm.code.dtype == np.int32


def test_a_neighbour_reuses_its_parents_subtrees() -> None:
    parent = parse(
        "DEF run m( WHILE c( frontIsClear c) w( REPEAT R=3 r( move r) turnLeft w) "
        "IF c( markersPresent c) i( pickMarker i) m)"
    )
    compile_program(parent)
    loop = parent.body[0]
    assert compiler._FRAGMENTS.get(loop) is not None
    child = Program((loop, Repeat(2, (Action(ActionKind.PUT_MARKER),))))
    compiled = compile_program(child)
    assert np.array_equal(compiled.code, _cold(child))
    assert (compiled.n_while, compiled.n_repeat) == (1, 2)
    text = "DEF run m( REPEAT R=2 r( move r) m) DEF run m( WHILE c( leftIsClear c) w( move w) m)"
    composed = compile_program(parse_any(text))
    assert composed.starts.tolist() == [0, 5]  # RINIT RNEXT ACT JUMP END
    assert (composed.n_while, composed.n_repeat) == (1, 1)


def test_clear_compile_cache_forgets_programs_and_subtrees() -> None:
    program = PROGRAMS[0]
    first = compile_program(program)
    compiler.clear_compile_cache()
    assert not compiler._FRAGMENTS
    second = compile_program(program)
    assert second is not first and np.array_equal(second.code, first.code)


# --- BoundBatch ----------------------------------------------------------------------------


def _check_bound(bound: BoundBatch, batch: WorldBatch, semantics: Semantics, *task) -> None:
    for program in PROGRAMS:
        compiled = compile_program(program)
        want = run_batch(compiled, batch, semantics, *task)
        mean = bound.mean_return(compiled)
        assert mean == mean_left_to_right(want.returns), program  # bit for bit
        assert np.array_equal(bound.returns(), want.returns)


def test_bound_batch_matches_run_batch_without_a_task() -> None:
    batch = _worlds(7, seed=1)
    for semantics in (LELIS, Semantics.hprl(), LELIS.replace(loop_detector=False, max_calls=300)):
        _check_bound(BoundBatch(batch, semantics), batch, semantics)


def test_bound_batch_matches_run_batch_with_a_task() -> None:
    batch = _worlds(5, seed=2)
    tstate = np.zeros((5, 1), np.int64)
    params = np.array([40], np.int64)
    bound = BoundBatch(batch, LELIS, SKIPPING, tstate, params)
    _check_bound(bound, batch, LELIS, EVERY, tstate, params)


def test_bound_batch_grows_its_loop_memory_and_counters() -> None:
    # Thousands of distinct WHILE states (a marker more each iteration) overflow the first
    # loop memory; a program of 3,000 instructions outgrows the first counters.
    program = parse("DEF run m( WHILE c( frontIsClear c) w( putMarker turnLeft w) m)")
    semantics = LELIS.replace(marker_cap=5000, max_calls=6000)
    batch = WorldBatch.from_worlds([World.empty(5, 5, row=2, col=2)] * 2)
    bound = BoundBatch(batch, semantics)
    assert bound.mean_return(compile_program(program)) == 0.0
    assert bound._memory.capacity > 512
    want = reference.run_batch(program, batch, semantics)
    assert run_batch(program, batch, semantics).actions.tolist() == [r.actions for r in want]
    long = Program(tuple(Repeat(2, (Action(ActionKind.TURN_LEFT),)) for _ in range(750)))
    assert compile_program(long).code.shape[0] > 1024
    hook_batch = _worlds(3, seed=3)
    tstate = np.zeros((3, 1), np.int64)
    params = np.array([10**6], np.int64)
    bound = BoundBatch(hook_batch, LELIS, SKIPPING, tstate, params)
    assert bound.mean_return(compile_program(long)) == 0.0
    assert bound._counters.shape[0] >= compile_program(long).code.shape[0]
    assert np.array_equal(
        bound.returns(), run_batch(long, hook_batch, LELIS, EVERY, tstate, params).returns
    )


def test_bound_batch_checks_its_task_arrays() -> None:
    batch = _worlds(2, seed=4)
    with pytest.raises(KarelValueError, match="one initial task state per world"):
        BoundBatch(batch, LELIS, EVERY, np.zeros((3, 1), np.int64))


# --- step_actions --------------------------------------------------------------------------


def test_skipped_actions_change_nothing() -> None:
    batch = _worlds(6, seed=5)
    tstate = np.zeros((6, 1), np.int64)
    params = np.array([25], np.int64)
    for semantics in (LELIS, Semantics.hprl(), LELIS.replace(invalid_marker="crash")):
        for program in PROGRAMS:
            every = run_batch(program, batch, semantics, EVERY, tstate, params, trace=True)
            skipping = run_batch(program, batch, semantics, SKIPPING, tstate, params, trace=True)
            for name in ("walls", "markers", "agent", "tstate", "actions", "calls", "reasons"):
                assert np.array_equal(getattr(every, name), getattr(skipping, name)), name
            assert every.returns.tobytes() == skipping.returns.tobytes()
            assert every.traces is not None and skipping.traces is not None
            assert all(a.equals(b) for a, b in zip(every.traces, skipping.traces, strict=True))


def test_step_actions_are_validated_and_normalised() -> None:
    assert SKIPPING.step_actions == (0, 4) and SKIPPING.action_mask == 0b10001
    assert TaskHook(_moves_and_marks, step_actions=[4, 0, 4]).step_actions == (0, 4)
    assert EVERY.action_mask == 0b11111 and NO_TASK.step_actions == ()
    for bad in ((5,), (-1,), ("move",), 3, (True,)):
        with pytest.raises(KarelValueError, match="step_actions must be action indices"):
            TaskHook(_moves_and_marks, step_actions=bad)  # type: ignore[arg-type]
