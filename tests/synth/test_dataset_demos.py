"""Demonstration recording without branch coverage (`cover_branches=False`, the earlier recipe):
the compiled recorder against HPRL's rules restated in Python, hand-made cases of each
demonstration rule, and the random start states. The branch-coverage mode (the default) is
tested in test_dataset_cover.py."""

from __future__ import annotations

import numpy as np
import pytest

from karel_lang import parse
from karel_lang.errors import KarelValueError
from karel_lang.interpreter import WorldBatch, run_batch
from karel_lang.printer import to_tokens
from karel_lang.samplers import DatasetSampler
from karel_lang.world import HPRL_CHANNELS, MARKER_DTYPE, World, random_world
from synth.dataset import (
    DatasetConfig,
    Demonstrations,
    DemoRecorder,
    Rejection,
    WorldStream,
    random_start_states,
    reference_record,
    reference_run,
)


def _program(body: str):
    return parse(f"DEF run m( {body} m)")


def _open_world(row: int = 3, col: int = 3, direction: int = 1, marker: bool = False) -> World:
    world = World.empty(8, 8, row, col, direction)
    if marker:
        world.markers[row, col] = 1
    return world


def _replay(worlds: list[World]) -> WorldStream:
    return WorldStream.replay(
        np.stack([w.walls for w in worlds]),
        np.stack([w.markers for w in worlds]),
        np.array([w.agent for w in worlds]),
    )


def _record(body: str, worlds: list[World], **settings) -> Demonstrations | Rejection:
    settings.setdefault("cover_branches", False)
    config = DatasetConfig(**settings)
    return DemoRecorder(config, _replay(worlds)).record(_program(body))


def _same(a: Demonstrations | Rejection, b: Demonstrations | Rejection) -> bool:
    if isinstance(a, Rejection) or isinstance(b, Rejection):
        return a == b
    fields = [(getattr(a, f), getattr(b, f)) for f in ("s_h", "a_h", "s_h_len", "a_h_len")]
    return a.tries == b.tries and all(
        np.array_equal(x, y) and x.dtype == y.dtype for x, y in fields
    )


# -- the layout of one demonstration ---------------------------------------------------------


def test_states_and_actions_in_reference_layout() -> None:
    worlds = [_open_world(3, 3, 1)] * 100
    demos = _record("turnLeft move move", worlds, demos=2, max_tries=100)
    assert isinstance(demos, Demonstrations)
    assert demos.s_h.shape == (2, 4, 8, 8, HPRL_CHANNELS) and demos.s_h.dtype == np.bool_
    assert demos.a_h.dtype == np.int8 and demos.a_h.tolist() == [[1, 0, 0]] * 2
    assert demos.s_h_len.tolist() == [4, 4] and demos.a_h_len.tolist() == [3, 3]
    assert demos.s_h_len.dtype == demos.a_h_len.dtype == np.int16
    expected = [
        _open_world(3, 3, 1),
        _open_world(3, 3, 0),
        _open_world(2, 3, 0),
        _open_world(1, 3, 0),
    ]
    for t, world in enumerate(expected):
        assert np.array_equal(demos.s_h[0, t], world.to_leaps(HPRL_CHANNELS))
    assert demos.tries == 2


def test_padding_is_zero_after_each_demonstration() -> None:
    # Facing east in row 2, the right (south) is clear: three actions. Facing west in row 1,
    # the right (north) is the border: one action.
    east, west = _open_world(2, 3, 1), _open_world(1, 3, 3)
    body = "IFELSE c( rightIsClear c) i( move move turnLeft i) ELSE e( turnLeft e)"
    demos = _record(body, [east, west] * 50, demos=2)
    assert isinstance(demos, Demonstrations)
    assert demos.s_h_len.tolist() == [4, 2]
    assert not demos.s_h[1, 2:].any()
    assert demos.a_h[1].tolist() == [1, 0, 0]  # turnLeft, then the zero padding


# -- the rules of a try ------------------------------------------------------------------------


def test_blocked_move_discards_the_demonstration() -> None:
    blocked = _open_world(1, 3, 0)  # facing the north border
    free = _open_world(3, 3, 0)
    worlds = [blocked, free] * 50
    demos = _record("move", worlds, demos=10)
    assert isinstance(demos, Demonstrations)
    assert demos.tries == 20  # every other try failed
    assert _record("move", [blocked] * 100) is Rejection.DEMOS


def test_pick_and_put_are_clipped_not_errors() -> None:
    demos = _record("pickMarker move putMarker putMarker", [_open_world(3, 3, 1)] * 100, demos=1)
    assert isinstance(demos, Demonstrations)
    last = World.from_leaps(demos.s_h[0, 4])
    assert last.markers[3, 4] == 1 and last.markers.sum() == 1  # the cap is 1


def test_length_limits() -> None:
    worlds = [_open_world(3, 3, 1)] * 100
    fifty = "REPEAT R=5 r( REPEAT R=5 r( turnLeft turnLeft r) r)"  # 50 actions
    assert _record(fifty, worlds) is Rejection.DEMOS
    # 49 actions: 50 states, the longest kept
    forty_nine = "REPEAT R=4 r( REPEAT R=4 r( turnLeft turnLeft turnLeft r) r) turnLeft"
    demos = _record(forty_nine, worlds)
    assert isinstance(demos, Demonstrations) and demos.s_h_len.tolist() == [50] * 10
    # no action at all: one state, too short
    assert _record("IF c( markersPresent c) i( move i)", worlds) is Rejection.DEMOS


def test_infinite_loop_is_a_timeout() -> None:
    worlds = [_open_world(3, 3, 1)] * 100
    assert _record("WHILE c( noMarkersPresent c) w( turnLeft w)", worlds) is Rejection.DEMOS
    run = reference_run(_program("WHILE c( noMarkersPresent c) w( turnLeft w)"), worlds[0])
    assert run.error == "timeout"


def test_unchanged_rule_demo_and_program() -> None:
    with_marker, without = _open_world(3, 3, 1, marker=True), _open_world(3, 3, 1)
    body = "pickMarker turnLeft turnLeft turnLeft turnLeft"  # changes a state only on a marker
    worlds = [without, with_marker] * 50
    demos = _record(body, worlds, unchanged="demo")
    assert isinstance(demos, Demonstrations) and demos.tries == 20
    everything = _record(body, worlds, unchanged="program")
    assert isinstance(everything, Demonstrations) and everything.tries == 10
    assert _record(body, [without] * 100, unchanged="demo") is Rejection.DEMOS
    assert _record(body, [without] * 100, unchanged="program") is Rejection.UNCHANGED


def test_early_stop_consumes_what_the_reference_tries() -> None:
    stream = _replay([_open_world(1, 3, 0)] * 95 + [_open_world(3, 3, 0)] * 105)
    recorder = DemoRecorder(DatasetConfig(cover_branches=False), stream)
    assert recorder.record(_program("move")) is Rejection.DEMOS
    assert stream.consumed == 100
    demos = recorder.record(_program("move"))
    assert isinstance(demos, Demonstrations) and demos.tries == 10
    assert stream.consumed == 110


def test_replayed_stream_runs_out_with_a_clear_error() -> None:
    with pytest.raises(KarelValueError, match="states left"):
        _record("move", [_open_world(1, 3, 0)] * 5)


# -- the compiled path against the reference's rules -------------------------------------------


@pytest.mark.parametrize("unchanged", ["demo", "program"])
def test_recorder_matches_reference_on_sampled_programs(unchanged: str) -> None:
    config = DatasetConfig(unchanged=unchanged, cover_branches=False)
    sampler = DatasetSampler("hprl", seed=11)
    rng = np.random.default_rng(5)
    kept = rejected = 0
    for _ in range(120):
        program = sampler.program()
        if len(to_tokens(program)) >= config.token_limit:
            continue
        states = random_start_states(rng, config.max_tries)
        worlds = [
            World(states[0][i], states[1][i], *(int(v) for v in states[2][i]))
            for i in range(config.max_tries)
        ]
        ours = DemoRecorder(config, WorldStream.replay(*states)).record(program)
        assert _same(ours, reference_record(program, worlds, config)), str(program)
        kept += isinstance(ours, Demonstrations)
        rejected += isinstance(ours, Rejection)
    assert kept > 30 and rejected > 10


# -- random start states -----------------------------------------------------------------------


def test_start_states_have_the_reference_distribution() -> None:
    walls, markers, agent = random_start_states(np.random.default_rng(0), 20000)
    rng = np.random.default_rng(1)
    reference = [random_world(rng) for _ in range(4000)]
    ref_walls = np.stack([w.walls for w in reference])
    ref_markers = np.stack([w.markers for w in reference])
    ref_agent = np.array([w.agent for w in reference])
    inner = (slice(None), slice(1, -1), slice(1, -1))
    assert walls[:, [0, -1], :].all() and walls[:, :, [0, -1]].all()
    assert abs(walls[inner].mean() - ref_walls[inner].mean()) < 0.01
    assert abs(walls[inner].mean() - 0.15) < 0.005
    assert not walls[np.arange(len(agent)), agent[:, 0], agent[:, 1]].any()
    assert not (markers.astype(bool) & walls).any() and markers.max() == 1
    free = ~walls
    assert abs(markers[free].mean() - 0.15) < 0.005
    assert abs(markers[free].mean() - ref_markers[~ref_walls].mean()) < 0.01
    on_marker = markers[np.arange(len(agent)), agent[:, 0], agent[:, 1]].mean()
    ref_on_marker = ref_markers[np.arange(len(ref_agent)), ref_agent[:, 0], ref_agent[:, 1]].mean()
    assert abs(on_marker - 0.15) < 0.01 and abs(on_marker - ref_on_marker) < 0.03
    assert np.allclose(np.bincount(agent[:, 2], minlength=4) / len(agent), 0.25, atol=0.01)
    # the agent is uniform over free cells: the rows' shares match the reference's
    ours_rows = np.bincount(agent[:, 0], minlength=8) / len(agent)
    ref_rows = np.bincount(ref_agent[:, 0], minlength=8) / len(ref_agent)
    assert np.abs(ours_rows - ref_rows).max() < 0.02
    assert markers.dtype == MARKER_DTYPE and agent.dtype == np.int64


def test_world_stream_is_seeded_and_peek_does_not_consume() -> None:
    a = WorldStream(np.random.default_rng(3), block=64)
    b = WorldStream(np.random.default_rng(3), block=64)
    first = [x.copy() for x in a.peek(10)]
    assert all(np.array_equal(x, y) for x, y in zip(first, a.peek(10), strict=True))
    a.advance(7)
    b.advance(3)
    b.advance(4)
    for x, y in zip(a.peek(100), b.peek(100), strict=True):  # across a block refill
        assert np.array_equal(x, y)
    assert np.array_equal(a.peek(3)[2], first[2][7:10])
    assert a.consumed == b.consumed == 7
    other = WorldStream(np.random.default_rng(4), block=64)
    assert not np.array_equal(other.peek(10)[0], first[0])


def test_batches_of_a_validated_stream_equal_checked_ones() -> None:
    stream = WorldStream(np.random.default_rng(8), block=256)
    fast = stream.batch(10, 60)
    checked = WorldBatch(*(x[10:60] for x in stream.peek(60)))
    program = _program("WHILE c( frontIsClear c) w( move w) putMarker")
    config = DatasetConfig()
    for name in ("walls", "markers", "agent"):
        assert np.array_equal(getattr(fast, name), getattr(checked, name))
        assert getattr(fast, name).flags.c_contiguous
    a = run_batch(program, fast, config.semantics())
    b = run_batch(program, checked, config.semantics())
    assert np.array_equal(a.reasons, b.reasons) and np.array_equal(a.markers, b.markers)
