"""The `leaps` and `hprl` presets against an oracle of their reference executors (issue 11).

`tests/dsl_executor_oracle.py` restates LEAPS's and HPRL's `karel_env/dsl/dsl_parse.py` and
their worlds' marker rules independently of `karel_lang`. Both interpreters (the compiled core
and the AST reference) must agree with it exactly, per world: final markers, agent cell and
direction, the executed action sequence, the counter the executor returns, and whether the
run ran out of budget or crashed. Programs come from both samplers and the hypothesis AST
strategy; worlds include cells holding more markers than the cap; budgets range from tiny
(exhausted inside nested loops) to the presets' own 220 / 500. Each comparison also runs a
mutated oracle (one planted bug) and requires that it disagrees somewhere, so the test would
notice that bug in the presets.
"""

from __future__ import annotations

import numpy as np
import pytest
from dsl_executor_oracle import OracleProgram
from hypothesis import given, settings
from hypothesis import strategies as st

from karel_lang import parse
from karel_lang import testing as kst
from karel_lang.interpreter import Termination, WorldBatch, reference, run_batch
from karel_lang.printer import to_line
from karel_lang.samplers import DatasetSampler, LelisSampler
from karel_lang.semantics import BlockedMove, InvalidMarker, Semantics
from karel_lang.world import World, random_world

# --- the examples ---------------------------------------------------------------------


def _empty(markers_here: int = 0) -> World:
    walls = np.zeros((8, 8), bool)
    markers = np.zeros((8, 8), np.int16)
    markers[3, 3] = markers_here
    return World(walls, markers, 3, 3, 1)


def _both(program: str, world: World, semantics: Semantics):
    ast = parse(program)
    core = run_batch(ast, WorldBatch.from_worlds([world]), semantics).result(0)
    ref = reference.run(ast, world, semantics)
    assert core.world == ref.world and core.actions == ref.actions
    assert core.calls == ref.calls and core.reason == ref.reason
    return core


def test_leaps_refuses_a_tenth_marker() -> None:
    result = _both("DEF run m( REPEAT R=4 r( putMarker r) m)", _empty(7), Semantics.leaps())
    assert result.world.markers[3, 3] == 9 and result.reason is Termination.FINISHED
    crash = Semantics.leaps().replace(invalid_marker=InvalidMarker.CRASH)
    result = _both("DEF run m( REPEAT R=4 r( putMarker r) m)", _empty(7), crash)
    assert result.world.markers[3, 3] == 9 and result.reason is Termination.CRASH


def test_hprl_clips_a_put_on_a_cell_above_the_cap() -> None:
    result = _both("DEF run m( putMarker m)", _empty(2), Semantics.hprl(marker_cap=1))
    assert result.world.markers[3, 3] == 1
    # Clipping is never an error, even with crashing on (HPRL's world has no marker errors).
    crash = Semantics.hprl().replace(invalid_marker=InvalidMarker.CRASH)
    result = _both("DEF run m( pickMarker pickMarker m)", _empty(1), crash)
    assert result.world.markers[3, 3] == 0 and result.reason is Termination.FINISHED


@pytest.mark.parametrize(
    ("semantics", "turns"), [(Semantics.leaps(), 217), (Semantics.hprl(), 497)]
)
def test_while_turn_left_runs_as_the_executor(semantics: Semantics, turns: int) -> None:
    program = "DEF run m( WHILE c( noMarkersPresent c) w( turnLeft w) m)"
    result = _both(program, _empty(), semantics)
    assert result.actions == turns and result.reason is Termination.BUDGET
    assert result.calls == semantics.max_calls + 1


# --- differential tests against the oracle ---------------------------------------------------


def _oracle_reason(run) -> Termination:
    if run.crashed:
        return Termination.CRASH
    return Termination.FINISHED if run.ok else Termination.BUDGET


def _case_semantics(rng: np.random.Generator, preset: str) -> Semantics:
    base = Semantics.leaps() if preset == "leaps" else Semantics.hprl(int(rng.choice([1, 2])))
    limit = int(rng.choice([base.max_calls, int(rng.integers(0, 40)), int(rng.integers(40, 300))]))
    changes: dict = {"max_calls": max(limit, 1)}
    if rng.random() < 0.3:
        changes["blocked_move"] = BlockedMove.CRASH
    if preset == "leaps" and rng.random() < 0.3:
        changes["invalid_marker"] = InvalidMarker.CRASH
    return base.replace(**changes)


def _case_world(rng: np.random.Generator, semantics: Semantics, size=(6, 7)) -> World:
    # Cells above the cap: HPRL's clip rule up to 3 above it; LEAPS's layout holds at most 10
    # markers (one above its cap of 9), and past 10 its rule (a count leaving 0..9 is refused,
    # for picks too) has no state to act on, so LEAPS worlds stop at 10.
    top = 10 if semantics.marker_rule == "refuse" else semantics.marker_cap + 3
    return random_world(
        rng,
        size[0],
        size[1],
        wall_prob=float(rng.choice([0.0, 0.15, 0.3])),
        marker_prob=float(rng.choice([0.15, 0.5])),
        max_markers=top,
    )


def _oracle_run(text: str, world: World, semantics: Semantics, preset: str, mutation=None):
    oracle = OracleProgram(text, limit=semantics.max_calls, mutation=mutation)
    return oracle.run(
        world.walls,
        world.markers,
        world.row,
        world.col,
        world.direction,
        rule=preset,
        cap=semantics.marker_cap,
        crash_on_block=semantics.blocked_move is BlockedMove.CRASH,
        crash_on_marker=semantics.invalid_marker is InvalidMarker.CRASH,
    )


def _agrees(text: str, worlds: list[World], semantics: Semantics, preset: str, mutation=None):
    """Whether the core and the reference both agree with the oracle on every world (the
    core and reference are asserted equal to each other outright)."""
    program = parse(text)
    batch = WorldBatch.from_worlds(worlds)
    core = run_batch(program, batch, semantics, trace=True)
    same = True
    for i, world in enumerate(worlds):
        ref = reference.run(program, world, semantics, trace=True)
        got = core.result(i)
        assert got.world == ref.world and got.calls == ref.calls and got.reason == ref.reason
        assert got.trace.actions.tolist() == ref.trace.actions.tolist()
        want = _oracle_run(text, world, semantics, preset, mutation)
        actions = got.trace.actions.tolist()
        if want.crashed:
            # The references raise before recording a refused action and return no counter;
            # the project records the crashing step (with the state unchanged) in its trace.
            actions = actions[:-1]
        same &= (
            actions == want.actions
            and np.array_equal(got.world.markers, want.markers)
            and (got.world.row, got.world.col, got.world.direction)
            == (want.row, want.col, want.direction)
            and (want.crashed or got.calls == want.calls)
            and got.reason == _oracle_reason(want)
        )
    return same


def _cases(preset: str, count: int, seed: int):
    rng = np.random.default_rng(seed)
    samplers = [DatasetSampler("hprl", seed=seed), LelisSampler(seed=seed)]
    for index in range(count):
        semantics = _case_semantics(rng, preset)
        program = samplers[index % 2].program()
        size = (int(rng.integers(4, 9)), int(rng.integers(4, 9)))
        worlds = [_case_world(rng, semantics, size) for _ in range(4)]
        yield to_line(program), worlds, semantics


# Programs that exhaust any budget inside nested loops, and bodies long enough that the pair
# chain's counting matters.
_NESTED = [
    "DEF run m( WHILE c( frontIsClear c) w( REPEAT R=5 r( IF c( markersPresent c) i( "
    "pickMarker i) turnLeft r) move w) m)",
    "DEF run m( REPEAT R=19 r( REPEAT R=19 r( IFELSE c( noMarkersPresent c) i( putMarker i) "
    "ELSE e( move turnRight e) r) r) m)",
    "DEF run m( WHILE c( not c( rightIsClear c) c) w( turnLeft move putMarker move pickMarker "
    "w) m)",
    "DEF run m( move move turnLeft putMarker WHILE c( markersPresent c) w( pickMarker move "
    "putMarker w) turnRight m)",
]


@pytest.mark.parametrize("preset", ["leaps", "hprl"])
def test_presets_match_the_executor_oracle(preset: str) -> None:
    for text, worlds, semantics in _cases(preset, 60, seed=11):
        assert _agrees(text, worlds, semantics, preset), (text, semantics.describe())
    rng = np.random.default_rng(5)
    for text in _NESTED:
        for limit in (1, 2, 3, 7, 30, 100, 220, 500):
            semantics = _case_semantics(rng, preset).replace(max_calls=limit)
            worlds = [_case_world(rng, semantics) for _ in range(4)]
            assert _agrees(text, worlds, semantics, preset), (text, limit)


@settings(max_examples=40)
@given(
    program=kst.programs(),
    seed=st.integers(0, 2**32 - 1),
    preset=st.sampled_from(["leaps", "hprl"]),
)
def test_presets_match_the_oracle_on_hypothesis_programs(program, seed: int, preset: str) -> None:
    rng = np.random.default_rng(seed)
    semantics = _case_semantics(rng, preset)
    worlds = [_case_world(rng, semantics) for _ in range(3)]
    assert _agrees(to_line(program), worlds, semantics, preset)


@pytest.mark.parametrize(
    ("preset", "mutation"),
    [
        ("leaps", "off_by_one"),
        ("hprl", "off_by_one"),
        ("leaps", "free_pair"),
        ("hprl", "free_pair"),
        ("leaps", "cap_10"),
        ("hprl", "no_clip"),
    ],
)
def test_a_planted_bug_in_the_oracle_is_caught(preset: str, mutation: str) -> None:
    """The same cases, against an oracle with one deliberate bug: some case must disagree,
    so the differential test above would catch that bug in the presets."""
    caught = any(
        not _agrees(text, worlds, semantics, preset, mutation)
        for text, worlds, semantics in _cases(preset, 60, seed=11)
    )
    assert caught, f"the differential cases cannot tell the {mutation} bug apart"
