"""The compiled core's machinery: compilation, batches, the task-hook contract, input checks."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from karel_lang.ast import Action, ActionKind, Perception, PerceptionKind, Program, While
from karel_lang.errors import KarelValueError
from karel_lang.interpreter import (
    NO_TASK,
    TaskHook,
    Termination,
    WorldBatch,
    compile_program,
    reference,
    run,
    run_batch,
)
from karel_lang.interpreter.compile import OP_ACT, OP_COND, OP_END, OP_JUMP, OP_LOOP
from karel_lang.kworld import parse_kworld
from karel_lang.parser import parse, parse_any
from karel_lang.semantics import Semantics
from karel_lang.world import World, random_world

LELIS = Semantics.lelis()


# --- compilation -----------------------------------------------------------------------------


def test_while_layout_and_jumps() -> None:
    compiled = compile_program(parse("DEF run m( WHILE c( not c( frontIsClear c) c) w( move w) m)"))
    assert compiled.code.tolist() == [
        [OP_COND, 0, 1, 4],  # false -> past the loop (pc 4)
        [OP_LOOP, 0, 0, 0],
        [OP_ACT, 0, 0, 0],
        [OP_JUMP, 0, 0, -3],  # back to the condition
        [OP_END, 0, 0, 0],
    ]
    assert (compiled.n_while, compiled.n_repeat) == (1, 0)
    assert "-> 4" in compiled.disassemble()


def test_compiled_programs_are_cached_by_value() -> None:
    text = "DEF run m( REPEAT R=3 r( move turnLeft r) m)"
    first, second = compile_program(parse(text)), compile_program(parse(text))
    assert first is second
    assert not first.code.flags.writeable
    assert compile_program(parse_any(text + " " + text)).starts.tolist() == [0, 6]


def test_compile_rejects_non_programs() -> None:
    with pytest.raises(KarelValueError, match="Program or ComposedProgram"):
        compile_program(Action(ActionKind.MOVE))  # type: ignore[arg-type]


def test_deeply_nested_program_runs_without_recursion() -> None:
    body: tuple = (Action(ActionKind.TURN_LEFT),)
    for _ in range(2000):
        body = (While(Perception(PerceptionKind.NO_MARKERS_PRESENT), body),)
    program = Program(body)
    result = run(program, World.empty(4, 4), LELIS)
    # The innermost loop spins until the detector sees its fifth iteration start like the first.
    assert result.reason is Termination.LOOP
    assert result.actions == 4


# --- batches -----------------------------------------------------------------------------------


def _worlds(n: int, seed: int = 0) -> list[World]:
    rng = np.random.default_rng(seed)
    return [random_world(rng, 8, 8, marker_prob=0.3, max_markers=3) for _ in range(n)]


def test_batch_matches_single_runs_and_leaves_inputs_alone() -> None:
    program = parse(
        "DEF run m( WHILE c( frontIsClear c) w( IF c( markersPresent c) i( pickMarker i) move w) "
        "turnRight REPEAT R=4 r( putMarker move r) m)"
    )
    worlds = _worlds(16)
    batch = WorldBatch.from_worlds(worlds)
    copies = (batch.walls.copy(), batch.markers.copy(), batch.agent.copy())
    result = run_batch(program, batch, LELIS)
    assert np.array_equal(batch.walls, copies[0])
    assert np.array_equal(batch.markers, copies[1])
    assert np.array_equal(batch.agent, copies[2])
    assert len(result) == 16
    for index, world in enumerate(worlds):
        single = run(program, world, LELIS)
        assert single.world == result.result(index).world
        assert single.calls == int(result.calls[index])
    assert result.mean_return() == 0.0


def test_batch_from_worlds_checks_shapes() -> None:
    with pytest.raises(KarelValueError, match="a batch holds worlds of one size"):
        WorldBatch.from_worlds([World.empty(4, 4), World.empty(5, 4)])
    with pytest.raises(KarelValueError, match="at least one world"):
        WorldBatch.from_worlds([])


def test_batch_checks_agents() -> None:
    walls = np.zeros((1, 3, 3), bool)
    markers = np.zeros((1, 3, 3), np.int16)
    with pytest.raises(KarelValueError, match="outside the 3x3 grid"):
        WorldBatch(walls, markers, np.array([[3, 0, 1]]))
    with pytest.raises(KarelValueError, match="faces no direction"):
        WorldBatch(walls, markers, np.array([[0, 0, 4]]))
    walls[0, 1, 1] = True
    with pytest.raises(KarelValueError, match="stands on a wall"):
        WorldBatch(walls, markers, np.array([[1, 1, 0]]))
    with pytest.raises(KarelValueError, match=r"\(B, 3\)"):
        WorldBatch(walls, markers, np.array([1, 0, 0]))


def test_batch_copies_read_only_or_strided_inputs() -> None:
    walls = np.zeros((2, 6, 6), bool)[:, ::2, ::2]  # strided view
    markers = np.zeros((2, 3, 3), np.int64)  # wrong dtype
    agent = np.array([[0, 0, 1], [1, 1, 2]])
    agent.flags.writeable = False
    batch = WorldBatch(walls, markers, agent)
    assert batch.walls.flags.c_contiguous and batch.markers.dtype == np.int16
    result = run_batch(parse("DEF run m( move m)"), batch, LELIS)
    assert result.agent.tolist() == [[0, 1, 1], [2, 1, 2]]


# --- the hook contract -------------------------------------------------------------------------


@numba.njit(cache=True)
def _reach_marker(walls, markers, agent, tstate, params, action):
    if markers[agent[0], agent[1]] > 0:
        return 1.0, True
    return 0.0, False


@numba.njit(cache=True)
def _count_actions(walls, markers, agent, tstate, params, action):
    """tstate[action] counts each action; reward params[0] / 8 per step; done at params[1]."""
    tstate[action] += 1
    return params[0] / 8.0, tstate[0] + tstate[1] + tstate[2] + tstate[3] + tstate[4] >= params[1]


@numba.njit(cache=True)
def _open_door(walls, markers, agent, tstate, params, action):
    """Picking the key (the marker at params[0], params[1]) opens the door at params[2:4]."""
    if tstate[0] == 0 and markers[params[0], params[1]] == 0:
        walls[params[2], params[3]] = False
        tstate[0] = 1
        return 0.5, False
    return 0.0, False


@numba.njit(cache=True)
def _int_reward(walls, markers, agent, tstate, params, action):
    return 1, action == 0


@numba.njit(cache=True)
def _no_done(walls, markers, agent, tstate, params, action):
    return 0.0


@numba.njit(cache=True)
def _raises(walls, markers, agent, tstate, params, action):
    if action == 4:
        raise ValueError("the task rejects putMarker")
    return 0.0, False


REACH = TaskHook(_reach_marker, name="reach", mutates_markers=False)
COUNT = TaskHook(_count_actions, name="count", mutates_markers=False)
DOOR = TaskHook(_open_door, name="door", mutates_markers=False)

STAIRS = """\
|********|
|*>  1  *|
|********|"""


def test_reach_marker_task_rewards_once_and_ends() -> None:
    program = parse("DEF run m( REPEAT R=19 r( move r) m)")
    for impl in (run, reference.run):
        result = impl(program, parse_kworld(STAIRS), LELIS, REACH)
        assert (result.reason, result.ret, result.actions) == (Termination.TASK_DONE, 1.0, 3)


def test_hook_sees_the_turned_agent_and_counts_every_action() -> None:
    # Blocked moves turn the agent around before the hook runs; the hook is called for every
    # executed action, including the budget-crossing one.
    program = parse("DEF run m( REPEAT R=19 r( move r) m)")
    tstate = np.zeros((1, 5), np.int64)
    params = np.array([1, 1000], np.int64)
    batch = WorldBatch.from_worlds([parse_kworld(STAIRS)])
    result = run_batch(program, batch, LELIS.replace(max_calls=10), COUNT, tstate, params)
    assert result.tstate.tolist() == [[11, 0, 0, 0, 0]]  # 10 moves + the crossing one
    assert result.returns[0] == 11 / 8
    assert tstate.tolist() == [[0, 0, 0, 0, 0]]  # the caller's initial state is untouched
    assert result.reason(0) is Termination.BUDGET


def test_hook_is_called_for_the_crashing_action() -> None:
    program = parse("DEF run m( pickMarker m)")
    tstate = np.zeros((1, 5), np.int64)
    result = run_batch(
        program,
        WorldBatch.from_worlds([parse_kworld(STAIRS)]),
        LELIS.replace(invalid_marker="crash"),
        COUNT,
        tstate,
        np.array([2, 1000], np.int64),
    )
    assert result.reason(0) is Termination.CRASH
    assert result.tstate.tolist() == [[0, 0, 0, 1, 0]]
    assert result.returns[0] == 0.25


def test_done_takes_priority_over_the_budget_and_rewards_stop() -> None:
    program = parse("DEF run m( REPEAT R=19 r( turnLeft r) m)")
    result = run_batch(
        program,
        WorldBatch.from_worlds([parse_kworld(STAIRS)] * 2),
        LELIS.replace(max_calls=4),
        COUNT,
        np.zeros((2, 5), np.int64),
        np.array([1, 5], np.int64),
    )
    # Done at the fifth action, which is also the crossing call.
    assert [result.reason(i) for i in range(2)] == [Termination.TASK_DONE] * 2
    assert result.returns.tolist() == [5 / 8, 5 / 8]


def test_task_can_open_a_door() -> None:
    world = """\
|*****|
|*>1**|
|*****|"""
    program = parse("DEF run m( move pickMarker move move m)")
    params = np.array([1, 2, 1, 3], np.int64)
    for impl in (run, reference.run):
        result = impl(program, parse_kworld(world), LELIS, DOOR, np.zeros(1, np.int64), params)
        assert (result.world.row, result.world.col) == (1, 3)  # through the opened door
        assert result.ret == 0.5
        assert not result.world.walls[1, 3]


def test_composed_program_carries_task_state_and_stops_when_done() -> None:
    program = parse_any("DEF run m( move move m) DEF run m( move m) DEF run m( move m)")
    for impl in (run, reference.run):
        result = impl(program, parse_kworld(STAIRS), LELIS, REACH)
        assert (result.reason, result.programs, result.actions, result.ret) == (
            Termination.TASK_DONE,
            2,
            3,
            1.0,
        )


def test_hook_must_be_jitted() -> None:
    with pytest.raises(KarelValueError, match=r"must be a numba\.njit function"):
        TaskHook(lambda *args: (0.0, False))


def test_hook_results_are_converted_to_the_contract_types() -> None:
    # Compiled for the contract's signature, an integer reward becomes a float64.
    hook = TaskHook(_int_reward, name="int-reward")
    for impl in (run, reference.run):
        result = impl(parse("DEF run m( turnLeft move m)"), World.empty(3, 3), LELIS, hook)
        assert (result.ret, result.reason) == (2.0, Termination.TASK_DONE)
        assert isinstance(result.ret, float)


def test_hook_must_fit_the_contract() -> None:
    hook = TaskHook(_no_done, name="no-done")
    with pytest.raises(KarelValueError, match="task 'no-done': its step rule does not compile"):
        run(parse("DEF run m( move m)"), World.empty(3, 3), LELIS, hook)


def test_errors_inside_a_hook_propagate() -> None:
    hook = TaskHook(_raises, name="raises")
    with pytest.raises(ValueError, match="the task rejects putMarker"):
        run(parse("DEF run m( move putMarker m)"), World.empty(3, 4), LELIS, hook)


def test_task_arrays_are_checked() -> None:
    batch = WorldBatch.from_worlds([World.empty(3, 3)] * 2)
    program = parse("DEF run m( move m)")
    with pytest.raises(KarelValueError, match="one initial task state per world"):
        run_batch(program, batch, LELIS, COUNT, np.zeros((3, 5), np.int64))
    with pytest.raises(KarelValueError, match="tstate must be a 2-D int64 array"):
        run_batch(program, batch, LELIS, COUNT, np.zeros(5, np.int64))
    with pytest.raises(KarelValueError, match="params must be a 1-D int64 array"):
        run_batch(program, batch, LELIS, COUNT, np.zeros((2, 5)), np.zeros((1, 2)))


def test_no_task_gives_zero_returns() -> None:
    result = run_batch(
        parse("DEF run m( move putMarker m)"), WorldBatch.from_worlds(_worlds(3)), LELIS, NO_TASK
    )
    assert result.returns.tolist() == [0.0, 0.0, 0.0]
    assert result.tstate.shape == (3, 0)


def test_loop_memory_grows_past_its_first_size() -> None:
    # Every iteration adds a marker, so thousands of distinct states pile up in one WHILE's
    # memory; the core reruns with more room and must agree with the reference.
    program = parse("DEF run m( WHILE c( frontIsClear c) w( putMarker turnLeft w) m)")
    semantics = LELIS.replace(marker_cap=5000, max_calls=6000)
    world = World.empty(5, 5, row=2, col=2)
    got = run(program, world, semantics, trace=True)
    want = reference.run(program, world, semantics, trace=True)
    assert (got.reason, got.actions, got.calls) == (want.reason, want.actions, want.calls)
    assert got.reason is Termination.BUDGET and got.actions == 4000
    assert got.world == want.world
    assert got.trace is not None and want.trace is not None and got.trace.equals(want.trace)
    # With a cap of 4 the states repeat and the detector fires.
    small = run(program, world, semantics.replace(marker_cap=4))
    assert small.reason is Termination.LOOP
