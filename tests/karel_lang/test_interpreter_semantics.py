"""Known answers for each rule of SPEC §2, checked on both implementations.

Each case gives a program, a `.kworld` start state and a `Semantics`, and states the final
agent, marker counts where they matter, actions, calls and termination reason worked out by
hand from the rules (see `karel_lang/interpreter/reference.py` for their statement).
"""

from __future__ import annotations

from collections.abc import Callable

import numba
import numpy as np
import pytest

from karel_lang.ast import ComposedProgram, Program
from karel_lang.errors import KarelValueError
from karel_lang.interpreter import (
    NO_TASK,
    RunResult,
    TaskHook,
    Termination,
    reference,
    run,
)
from karel_lang.kworld import parse_kworld
from karel_lang.parser import parse, parse_any
from karel_lang.semantics import (
    HPRL_PAPER_ACTION_CAP,
    BlockedMove,
    Counting,
    InvalidMarker,
    MarkerRule,
    Semantics,
)
from karel_lang.world import World

IMPLEMENTATIONS: dict[str, Callable[..., RunResult]] = {
    "reference": reference.run,
    "compiled": run,
}

OPEN = """\
|*****|
|*   *|
|* > *|
|*   *|
|*****|"""

CORRIDOR = """\
|*******|
|*>    *|
|*******|"""

BASE = Semantics.lelis().replace(loop_detector=False)


def both(
    program: str | Program | ComposedProgram,
    world: str | World,
    semantics: Semantics,
    hook: TaskHook = NO_TASK,
    tstate: np.ndarray | None = None,
    params: np.ndarray | None = None,
    *,
    trace: bool = False,
) -> RunResult:
    """Run on both implementations, check they agree exactly, and return the result."""
    tree = parse_any(program) if isinstance(program, str) else program
    start = parse_kworld(world) if isinstance(world, str) else world
    results = [
        impl(tree, start, semantics, hook, tstate, params, trace=trace)
        for impl in IMPLEMENTATIONS.values()
    ]
    first, second = results
    assert (first.reason, first.actions, first.calls, first.programs, first.ret) == (
        second.reason,
        second.actions,
        second.calls,
        second.programs,
        second.ret,
    )
    assert first.world == second.world
    assert np.array_equal(first.tstate, second.tstate)
    if trace:
        assert first.trace is not None and second.trace is not None
        assert first.trace.equals(second.trace)
    return second


def agent(result: RunResult) -> tuple[int, int, int]:
    w = result.world
    return w.row, w.col, w.direction


# --- actions and invalid actions -----------------------------------------------------------


@pytest.mark.parametrize(
    ("blocked", "expected_agent", "reason"),
    [
        (BlockedMove.TURN_AROUND, (1, 5, 3), Termination.FINISHED),
        (BlockedMove.CRASH, (1, 5, 1), Termination.CRASH),
        (BlockedMove.NOTHING, (1, 5, 1), Termination.FINISHED),
    ],
)
def test_blocked_move(blocked: BlockedMove, expected_agent: tuple, reason: Termination) -> None:
    # Four moves reach the east wall; the fifth is blocked.
    result = both(
        "DEF run m( REPEAT R=5 r( move r) m)", CORRIDOR, BASE.replace(blocked_move=blocked)
    )
    assert agent(result) == expected_agent
    assert result.reason is reason
    assert (result.actions, result.calls) == (5, 5)


def test_turn_around_walks_back() -> None:
    result = both("DEF run m( REPEAT R=7 r( move r) m)", CORRIDOR, BASE)
    # 4 moves east, 1 blocked (turns West), 2 moves west.
    assert agent(result) == (1, 3, 3)


def test_turns() -> None:
    result = both("DEF run m( turnLeft turnLeft turnLeft turnRight m)", OPEN, BASE)
    assert agent(result) == (2, 2, 3)  # East, then N, W, S, back to W


@pytest.mark.parametrize(
    ("mode", "reason", "markers"),
    [(InvalidMarker.NOTHING, Termination.FINISHED, 2), (InvalidMarker.CRASH, Termination.CRASH, 2)],
)
def test_put_at_cap(mode: InvalidMarker, reason: Termination, markers: int) -> None:
    result = both(
        "DEF run m( putMarker putMarker putMarker putMarker m)",
        OPEN,
        BASE.replace(marker_cap=2, invalid_marker=mode),
    )
    assert result.reason is reason
    assert result.world.markers[2, 2] == markers
    assert result.actions == (4 if mode is InvalidMarker.NOTHING else 3)


@pytest.mark.parametrize("mode", list(InvalidMarker))
def test_pick_on_empty(mode: InvalidMarker) -> None:
    result = both("DEF run m( pickMarker putMarker m)", OPEN, BASE.replace(invalid_marker=mode))
    if mode is InvalidMarker.CRASH:
        assert (result.reason, result.actions, int(result.world.markers[2, 2])) == (
            Termination.CRASH,
            1,
            0,
        )
    else:
        assert (result.reason, result.actions, int(result.world.markers[2, 2])) == (
            Termination.FINISHED,
            2,
            1,
        )


def test_markers_above_the_cap_stay() -> None:
    """A world may start above the cap (e.g. 2 markers under HPRL's cap 1): put is invalid,
    pick still works."""
    world = parse_kworld(OPEN)
    world.markers[2, 2] = 3
    result = both("DEF run m( putMarker pickMarker m)", world, BASE.replace(marker_cap=1))
    assert int(result.world.markers[2, 2]) == 2


def test_perceptions() -> None:
    # Facing East at (1, 1) of a corridor: front clear, left/right walls, no markers.
    world = """\
|*****|
|*>1 *|
|*****|"""
    program = (
        "DEF run m( IF c( frontIsClear c) i( move i) IF c( leftIsClear c) i( turnLeft i) "
        "IF c( rightIsClear c) i( turnRight i) IF c( markersPresent c) i( pickMarker i) "
        "IF c( noMarkersPresent c) i( move i) IF c( not c( noMarkersPresent c) c) i( move i) m)"
    )
    result = both(program, world, BASE)
    # move (to the marker), pick it; then noMarkersPresent: move again; not(...) false.
    assert agent(result) == (1, 3, 1)
    assert (result.actions, result.calls) == (3, 9)
    assert int(result.world.markers.sum()) == 0


def test_grid_edge_is_a_wall() -> None:
    world = World.empty(1, 3, row=0, col=0, direction=1, border=False)
    result = both("DEF run m( move move move m)", world, BASE)
    assert agent(result) == (0, 2, 3)  # two moves east; the third is blocked and turns West


# --- the call budget ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("blocked", "direction"),
    [(BlockedMove.TURN_AROUND, 3), (BlockedMove.NOTHING, 1), (BlockedMove.CRASH, 1)],
)
def test_budget_crossing_move_does_not_move(blocked: BlockedMove, direction: int) -> None:
    result = both(
        "DEF run m( REPEAT R=4 r( move r) m)",
        CORRIDOR,
        BASE.replace(max_calls=2, blocked_move=blocked),
    )
    # Two moves, then the crossing third call: no move (a turn under turn_around).
    assert agent(result) == (1, 3, direction)
    assert (result.actions, result.calls, result.reason) == (3, 3, Termination.BUDGET)


def test_budget_crossing_blocked_move_under_crash_is_a_crash() -> None:
    result = both(
        "DEF run m( REPEAT R=5 r( move r) m)",
        CORRIDOR,
        BASE.replace(max_calls=4, blocked_move=BlockedMove.CRASH),
    )
    assert agent(result) == (1, 5, 1)
    assert result.reason is Termination.CRASH


def test_budget_crossing_actions_still_run() -> None:
    program = "DEF run m( putMarker turnLeft pickMarker putMarker m)"
    # max_calls=1: the crossing turnLeft still turns.
    result = both(program, OPEN, BASE.replace(max_calls=1))
    assert (int(result.world.markers[2, 2]), result.world.direction) == (1, 0)
    assert (result.actions, result.calls, result.reason) == (2, 2, Termination.BUDGET)
    # max_calls=2: the crossing pickMarker still picks.
    result = both(program, OPEN, BASE.replace(max_calls=2))
    assert (int(result.world.markers[2, 2]), result.world.direction) == (0, 0)
    assert (result.actions, result.calls, result.reason) == (3, 3, Termination.BUDGET)


def test_budget_crossing_condition_ends_the_run() -> None:
    result = both(
        "DEF run m( WHILE c( frontIsClear c) w( move w) m)", CORRIDOR, BASE.replace(max_calls=4)
    )
    # cond, move, cond, move, cond (the 5th call crosses).
    assert agent(result) == (1, 3, 1)
    assert (result.actions, result.calls, result.reason) == (2, 5, Termination.BUDGET)


def test_repeat_and_not_are_free() -> None:
    result = both(
        "DEF run m( REPEAT R=3 r( IF c( not c( frontIsClear c) c) i( turnLeft i) r) m)",
        OPEN,
        BASE.replace(max_calls=3),
    )
    assert (result.actions, result.calls, result.reason) == (0, 3, Termination.FINISHED)


def test_exactly_max_calls_finishes() -> None:
    result = both("DEF run m( move move m)", CORRIDOR, BASE.replace(max_calls=2))
    assert result.reason is Termination.FINISHED


# --- the action limit --------------------------------------------------------------------


def test_action_limit() -> None:
    result = both(
        "DEF run m( WHILE c( frontIsClear c) w( turnLeft w) m)",
        OPEN,
        BASE.replace(max_actions=3),
    )
    assert (result.actions, result.calls, result.reason) == (3, 6, Termination.ACTION_LIMIT)


def test_action_limit_reached_by_the_last_action() -> None:
    # The run ends right after action number max_actions, even if the program is done too.
    result = both("DEF run m( turnLeft turnLeft m)", OPEN, BASE.replace(max_actions=2))
    assert result.reason is Termination.ACTION_LIMIT
    result = both("DEF run m( turnLeft turnLeft m)", OPEN, BASE.replace(max_actions=3))
    assert result.reason is Termination.FINISHED


# --- the WHILE repeat detector -------------------------------------------------------------

DETECT = Semantics.lelis()


def test_loop_detector_ends_a_spinning_loop() -> None:
    result = both("DEF run m( WHILE c( frontIsClear c) w( turnLeft w) m)", OPEN, DETECT)
    # Iterations start in E, N, W, S; the fifth starts in E again.
    assert (result.actions, result.calls, result.reason) == (4, 9, Termination.LOOP)
    off = both("DEF run m( WHILE c( frontIsClear c) w( turnLeft w) m)", OPEN, BASE)
    assert off.reason is Termination.BUDGET


def test_loop_memory_persists_across_reentries() -> None:
    program = (
        "DEF run m( REPEAT R=3 r( WHILE c( noMarkersPresent c) w( putMarker w) pickMarker r) m)"
    )
    result = both(program, OPEN, DETECT)
    # The second entry starts an iteration in the state the first entry's iteration began in.
    assert (result.actions, result.calls, result.reason) == (2, 5, Termination.LOOP)
    assert both(program, OPEN, BASE).reason is Termination.FINISHED


def test_equal_while_loops_keep_separate_memories() -> None:
    loop = "WHILE c( noMarkersPresent c) w( putMarker w)"
    result = both(f"DEF run m( {loop} pickMarker {loop} m)", OPEN, DETECT)
    assert result.reason is Termination.FINISHED
    assert int(result.world.markers[2, 2]) == 1


def test_loop_detector_compares_markers() -> None:
    # Turning on the spot while dropping markers: iterations start in (E, 0), (N, 1), (W, 2),
    # (S, 2), (E, 2), (N, 2) markers; the puts stop at the cap, so the seventh iteration starts
    # in (W, 2) again. Without the marker counts, iteration 5 would already look like 1.
    program = "DEF run m( WHILE c( frontIsClear c) w( putMarker turnLeft w) m)"
    result = both(program, OPEN, DETECT.replace(marker_cap=2))
    assert result.reason is Termination.LOOP
    assert int(result.world.markers[2, 2]) == 2
    assert (result.actions, result.calls) == (12, 19)


def test_same_world_object_twice_in_a_program_still_two_loops() -> None:
    loop = parse("DEF run m( WHILE c( noMarkersPresent c) w( putMarker w) m)").body[0]
    shared = parse("DEF run m( pickMarker m)").body[0]
    program = Program((loop, shared, loop))  # the very same While object twice
    result = both(program, OPEN, DETECT)
    assert result.reason is Termination.FINISHED


@numba.njit(cache=True)
def _left_cell_becomes_wall(walls, markers, agent, tstate, params, action):
    d = (agent[2] + 3) % 4
    row = agent[0] + (-1, 0, 1, 0)[d]
    col = agent[1] + (0, 1, 0, -1)[d]
    if 0 <= row < walls.shape[0] and 0 <= col < walls.shape[1]:
        walls[row, col] = True
    return 0.0, False


LEFT_WALLS = TaskHook(_left_cell_becomes_wall, name="left-walls", mutates_markers=False)


def test_loop_detector_ignores_walls() -> None:
    program = "DEF run m( WHILE c( noMarkersPresent c) w( turnLeft turnLeft turnLeft turnLeft w) m)"
    result = both(program, OPEN, DETECT, LEFT_WALLS)
    # The walls changed during the first iteration, agent and markers did not: a repeat.
    assert (result.actions, result.calls, result.reason) == (4, 6, Termination.LOOP)
    assert result.world.walls[1:4, 1:4].sum() == 4  # the four neighbours became walls


# --- composed programs ----------------------------------------------------------------------


def test_composed_programs_have_their_own_budgets() -> None:
    program = "DEF run m( REPEAT R=5 r( move r) m) DEF run m( move move m)"
    result = both(program, CORRIDOR, BASE.replace(max_calls=2))
    # Sub-program 1: two moves east, the crossing third turns around (BUDGET). Sub-program 2:
    # two calls, both move west.
    assert agent(result) == (1, 1, 3)
    assert (result.actions, result.calls, result.programs) == (5, 5, 2)
    assert result.reason is Termination.FINISHED


def test_composed_program_stops_at_a_crash() -> None:
    program = "DEF run m( REPEAT R=5 r( move r) m) DEF run m( turnLeft m)"
    result = both(program, CORRIDOR, BASE.replace(blocked_move=BlockedMove.CRASH))
    assert (result.programs, result.reason, result.world.direction) == (1, Termination.CRASH, 1)


def test_composed_program_continues_after_loop_and_limit() -> None:
    program = (
        "DEF run m( WHILE c( frontIsClear c) w( turnLeft w) m) "
        "DEF run m( turnRight turnRight turnRight m) DEF run m( turnLeft m)"
    )
    result = both(program, OPEN, DETECT.replace(max_actions=2))
    # 1: the limit of 2 actions ends the spinning loop before it repeats; 2: two of its three
    # turns (limit again); 3: one turn, finished.
    assert result.programs == 3
    assert result.actions == 5
    assert result.reason is Termination.FINISHED
    trace = both(program, OPEN, DETECT.replace(max_actions=2), trace=True).trace
    assert trace is not None
    assert trace.programs.tolist() == [0, 0, 1, 1, 2]


# --- traces ----------------------------------------------------------------------------------


def test_trace_records_the_state_after_each_action() -> None:
    result = both("DEF run m( move putMarker turnLeft move m)", OPEN, BASE, trace=True)
    trace = result.trace
    assert trace is not None
    assert trace.actions.tolist() == [0, 4, 1, 0]
    assert trace.agent.tolist() == [[2, 3, 1], [2, 3, 1], [2, 3, 0], [1, 3, 0]]
    assert trace.markers[:, 2, 3].tolist() == [0, 1, 1, 1]
    assert trace.world(3) == result.world
    assert len(list(trace.worlds())) == 4


def test_empty_trace() -> None:
    result = both("DEF run m( REPEAT R=0 r( move r) m)", OPEN, BASE, trace=True)
    assert result.trace is not None and len(result.trace) == 0
    assert result.trace.markers.shape == (0, 5, 5)


# --- semantics values ----------------------------------------------------------------------


def test_presets() -> None:
    lelis = Semantics.lelis()
    assert (lelis.max_calls, lelis.marker_cap, lelis.loop_detector) == (10_000, 10, True)
    assert (lelis.counting, lelis.marker_rule) == (Counting.CALLS, MarkerRule.REFUSE)
    hprl = Semantics.hprl(marker_cap=2)
    assert (hprl.max_calls, hprl.max_actions, hprl.marker_cap, hprl.loop_detector) == (
        500,
        None,
        2,
        False,
    )
    assert (hprl.counting, hprl.marker_rule) == (Counting.STATEMENTS, MarkerRule.CLIP)
    assert Semantics.hprl(max_actions=HPRL_PAPER_ACTION_CAP).max_actions == 100
    leaps = Semantics.leaps()
    assert (leaps.max_calls, leaps.marker_cap, leaps.counting, leaps.marker_rule) == (
        220,
        9,
        Counting.STATEMENTS,
        MarkerRule.REFUSE,
    )
    assert Semantics.preset("leaps") == Semantics.leaps()
    assert Semantics() == Semantics.lelis()
    assert hash(Semantics.hprl()) == hash(Semantics.hprl(1))
    assert Semantics("crash", "crash").blocked_move is BlockedMove.CRASH


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"marker_cap": 0}, "marker_cap must be in 1..32767"),
        ({"max_calls": 0}, "max_calls must be at least 1"),
        ({"max_actions": 0}, "max_actions must be at least 1"),
        ({"max_calls": 2.5}, "max_calls must be an integer"),
        ({"blocked_move": "bounce"}, "blocked_move must be one of turn_around, crash, nothing"),
        ({"invalid_marker": "ignore"}, "invalid_marker must be one of nothing, crash"),
        ({"loop_detector": "yes"}, "loop_detector must be True or False"),
        ({"counting": "tokens"}, "counting must be one of calls, statements"),
        ({"marker_rule": "wrap"}, "marker_rule must be one of refuse, clip"),
    ],
)
def test_invalid_semantics(changes: dict, message: str) -> None:
    with pytest.raises(KarelValueError, match=message):
        Semantics(**changes)


def test_unknown_preset_names_the_choices() -> None:
    with pytest.raises(KarelValueError, match="choose one of lelis, hprl, leaps"):
        Semantics.preset("hprI")


def test_semantics_pickle_and_replace_keep_the_packed_form() -> None:
    import pickle

    semantics = Semantics.hprl(marker_cap=2).replace(blocked_move=BlockedMove.CRASH)
    restored = pickle.loads(pickle.dumps(semantics))
    assert restored == semantics
    assert restored.packed.tolist() == semantics.packed.tolist() == [1, 0, 2, 500, -1, 0, 1, 1]
    assert not semantics.packed.flags.writeable
