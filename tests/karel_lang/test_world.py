"""World: reference array layouts (LEAPS/HPRL H×W×C, lelis C×H×W), state keys, random worlds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from karel_lang.errors import KarelError, KarelValueError
from karel_lang.world import (
    HPRL_CHANNELS,
    LEAPS_CHANNELS,
    World,
    max_count_for_channels,
    random_world,
)


@st.composite
def worlds(draw: st.DrawFn, max_side: int = 8, max_count: int = 10) -> World:
    """Arbitrary worlds: any walls, any counts up to `max_count` (walls included), any agent."""
    height = draw(st.integers(1, max_side))
    width = draw(st.integers(1, max_side))
    walls = draw(hnp.arrays(np.bool_, (height, width)))
    markers = draw(hnp.arrays(np.int16, (height, width), elements=st.integers(0, max_count)))
    row = draw(st.integers(0, height - 1))
    col = draw(st.integers(0, width - 1))
    walls[row, col] = False
    return World(walls, markers, row, col, draw(st.integers(0, 3)))


# A small LEAPS/HPRL state written out by hand in the reference's own style: every cell carries
# exactly one count channel (channel 5 = no markers, also on walls), the agent one direction bit.
#     row 0  *****
#     row 1  *1 v*     agent at (1, 3) facing South, standing on 2 markers
#     row 2  * * *
#     row 3  *****
def _hand_built_leaps(channels: int) -> np.ndarray:
    state = np.zeros((4, 5, channels), dtype=bool)
    for r in range(4):
        for c in range(5):
            state[r, c, 4] = r in (0, 3) or c in (0, 4) or (r, c) == (2, 2)
            state[r, c, 5] = True
    state[1, 1, 5], state[1, 1, 6] = False, True  # 1 marker
    state[1, 3, 5], state[1, 3, 7] = False, True  # 2 markers, under the agent
    state[1, 3, 2] = True  # the agent faces South
    return state


def _expected_hand_built() -> World:
    walls = np.ones((4, 5), dtype=bool)
    walls[1, 1:4] = False
    walls[2, 1] = walls[2, 3] = False
    markers = np.zeros((4, 5), dtype=np.int16)
    markers[1, 1] = 1
    markers[1, 3] = 2
    return World(walls, markers, 1, 3, 2)


@pytest.mark.parametrize("channels", [LEAPS_CHANNELS, HPRL_CHANNELS])
def test_hand_built_leaps_array_imports_and_exports_exactly(channels: int) -> None:
    state = _hand_built_leaps(channels)
    world = World.from_leaps(state)
    assert world == _expected_hand_built()
    exported = world.to_leaps(channels)
    assert exported.dtype == np.bool_
    assert np.array_equal(exported, state)


def test_hand_built_lelis_array_imports_and_exports_exactly() -> None:
    # prog_policies stores the same channels first: state[channel, row, col].
    state = np.moveaxis(_hand_built_leaps(16), -1, 0).copy()
    world = World.from_lelis(state)
    assert world == _expected_hand_built()
    exported = world.to_lelis()
    assert exported.shape == (16, 4, 5)
    assert exported.flags["C_CONTIGUOUS"]
    assert np.array_equal(exported, state)


def test_cell_without_count_channel_reads_as_zero_markers() -> None:
    # prog_policies' from_string leaves walls without any count channel; HPRL's Harvester
    # generator sets channel 6 only. Either way an unset cell holds no markers.
    state = _hand_built_leaps(16)
    state[:, :, 5] = False
    world = World.from_leaps(state)
    assert world == _expected_hand_built()
    assert world.markers[0, 0] == 0 and world.markers[2, 1] == 0


def test_numeric_zero_one_arrays_are_accepted() -> None:
    state = _hand_built_leaps(8)
    assert World.from_leaps(state.astype(np.uint8)) == _expected_hand_built()
    assert World.from_leaps(state.astype(np.float32)) == _expected_hand_built()


@given(worlds(max_count=10))
def test_leaps_and_lelis_round_trip(world: World) -> None:
    assert World.from_leaps(world.to_leaps()) == world
    assert World.from_lelis(world.to_lelis()) == world
    leaps = world.to_leaps()
    # One agent bit, one count channel per cell, walls as given.
    assert leaps[:, :, :4].sum() == 1
    assert (leaps[:, :, 5:].sum(axis=-1) == 1).all()
    assert np.array_equal(leaps[:, :, 4], world.walls)
    assert np.array_equal(world.to_lelis(), np.moveaxis(leaps, -1, 0))


@given(worlds(max_count=2))
def test_hprl_round_trip(world: World) -> None:
    state = world.to_leaps(HPRL_CHANNELS)
    assert state.shape[-1] == 8
    assert World.from_leaps(state) == world


def test_export_refuses_counts_the_layout_cannot_hold() -> None:
    world = World.empty(4, 4)
    world.markers[2, 1] = 3
    with pytest.raises(KarelValueError, match=r"cell \(2, 1\) holds 3 markers.*counts 0\.\.2"):
        world.to_leaps(HPRL_CHANNELS)
    world.to_leaps(LEAPS_CHANNELS)  # 3 fits in 0..10
    world.markers[2, 1] = 11
    with pytest.raises(KarelValueError, match="holds 11 markers"):
        world.to_leaps()
    with pytest.raises(KarelValueError, match="holds 11 markers"):
        world.to_lelis()


def test_channel_counts() -> None:
    assert max_count_for_channels(16) == 10
    assert max_count_for_channels(8) == 2
    for bad in (5, 0, 2.5, True):
        with pytest.raises(KarelValueError):
            max_count_for_channels(bad)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda s: s.__setitem__((1, 3, 2), False), "no agent channel"),
        (lambda s: s.__setitem__((1, 1, 0), True), "set 2 times"),
        (lambda s: s.__setitem__((1, 3, 1), True), "set 2 times"),
        (lambda s: s.__setitem__((1, 1, 5), True), r"cell \(1, 1\).*several marker-count"),
        (lambda s: s.__setitem__((1, 3, 4), True), "also a wall"),
    ],
)
def test_import_rejects_malformed_states(mutate, message: str) -> None:
    state = _hand_built_leaps(16)
    mutate(state)
    with pytest.raises(KarelValueError, match=message):
        World.from_leaps(state)
    with pytest.raises(KarelValueError, match=message):
        World.from_lelis(np.moveaxis(state, -1, 0))


def test_import_rejects_bad_shapes_and_values() -> None:
    with pytest.raises(KarelValueError, match="3-D"):
        World.from_leaps(np.zeros((4, 16), dtype=bool))
    with pytest.raises(KarelValueError, match="3-D"):
        World.from_lelis(np.zeros((16, 4), dtype=bool))
    with pytest.raises(KarelValueError, match=r"at least 6 channels.*from_lelis"):
        World.from_leaps(np.zeros((4, 4, 5), dtype=bool))
    state = _hand_built_leaps(16).astype(np.float32)
    state[0, 0, 4] = 0.5
    with pytest.raises(KarelValueError, match="one-hot booleans"):
        World.from_leaps(state)
    # A lelis array handed to the LEAPS importer: the error says which importer to use.
    lelis = _expected_hand_built().to_lelis()
    with pytest.raises(KarelValueError, match="from_lelis"):
        World.from_leaps(lelis)
    assert issubclass(KarelValueError, KarelError)


def test_state_key_ignores_walls_only() -> None:
    world = _expected_hand_built()
    key = world.state_key()
    assert isinstance(key, bytes)
    assert world.copy().state_key() == key
    other = world.copy()
    other.walls[2, 3] = True
    assert other.state_key() == key  # walls are not part of the detector's state
    for change in ("row", "direction", "marker"):
        changed = world.copy()
        if change == "row":
            changed.row = 2
            changed.col = 1
        elif change == "direction":
            changed.direction = 0
        else:
            changed.markers[1, 1] += 1
        assert changed.state_key() != key, change
    assert len({world.state_key(), other.state_key()}) == 1


@given(
    worlds(max_side=5, max_count=3),
    st.sampled_from(["same", "walls", "direction", "marker", "position"]),
    st.data(),
)
def test_state_key_equality_matches_agent_and_markers(
    world: World, change: str, data: st.DataObject
) -> None:
    other = world.copy()
    others = [
        (r, c)
        for r in range(world.shape[0])
        for c in range(world.shape[1])
        if (r, c) != (world.row, world.col)
    ]
    if change == "walls" and others:
        r, c = data.draw(st.sampled_from(others))
        other.walls[r, c] = not other.walls[r, c]
    elif change == "direction":
        other.direction = (world.direction + data.draw(st.integers(1, 3))) % 4
    elif change == "marker":
        r = data.draw(st.integers(0, world.shape[0] - 1))
        c = data.draw(st.integers(0, world.shape[1] - 1))
        other.markers[r, c] += 1
    elif change == "position":
        free = [(r, c) for r, c in others if not world.walls[r, c]]
        if not free:
            return
        other.row, other.col = data.draw(st.sampled_from(free))
    same = other.agent == world.agent and np.array_equal(other.markers, world.markers)
    assert same == (change in ("same", "walls"))
    assert (other.state_key() == world.state_key()) == same


def _reference_demo_state(seed: int, h: int, w: int, wall_prob: float) -> np.ndarray:
    """The HPRL demonstration-state sampling (SPEC §4), written out as a test oracle."""
    rng = np.random.RandomState(seed)
    state = np.zeros((h, w, 8), dtype=bool)
    state[:, :, 4] = rng.rand(h, w) > 1 - wall_prob
    state[0, :, 4] = state[h - 1, :, 4] = state[:, 0, 4] = state[:, w - 1, 4] = True
    while True:
        y, x = rng.randint(0, h), rng.randint(0, w)
        if not state[y, x, 4]:
            state[y, x, rng.randint(0, 4)] = True
            break
    state[:, :, 6] = (rng.rand(h, w) > 0.85) & ~state[:, :, 4]
    state[:, :, 5] = ~state[:, :, 6]
    return state


@pytest.mark.parametrize("seed", range(12))
def test_random_world_reproduces_reference_sampling_with_random_state(seed: int) -> None:
    world = random_world(np.random.RandomState(seed), 8, 8, wall_prob=0.15, marker_prob=0.15)
    assert np.array_equal(world.to_leaps(HPRL_CHANNELS), _reference_demo_state(seed, 8, 8, 0.15))


def test_random_world_demonstration_states() -> None:
    rng = np.random.default_rng(20240601)
    interior_walls = markers = free = agent_on_marker = 0
    directions = set()
    for _ in range(300):
        world = random_world(rng)
        assert world.shape == (8, 8)
        assert world.walls[0].all() and world.walls[-1].all()
        assert world.walls[:, 0].all() and world.walls[:, -1].all()
        assert not world.walls[world.row, world.col]
        assert set(np.unique(world.markers)) <= {0, 1}
        assert not world.markers[world.walls].any()
        interior_walls += int(world.walls[1:-1, 1:-1].sum())
        free += int((~world.walls).sum())
        markers += int(world.markers.sum())
        agent_on_marker += int(world.markers[world.row, world.col])
        directions.add(world.direction)
    assert directions == {0, 1, 2, 3}
    assert abs(interior_walls / (300 * 36) - 0.15) < 0.02
    assert abs(markers / free - 0.15) < 0.02
    assert agent_on_marker > 0  # as in the reference, the agent's cell may hold a marker


def test_random_world_is_seeded_and_general_options_work() -> None:
    a = random_world(np.random.default_rng(7), 6, 9, max_markers=5, border=False)
    b = random_world(np.random.default_rng(7), 6, 9, max_markers=5, border=False)
    assert a == b and a.shape == (6, 9)
    assert a.markers.max() <= 5
    counts = set()
    rims_open = 0
    for seed in range(40):
        world = random_world(
            np.random.default_rng(seed), 6, 6, marker_prob=0.5, max_markers=5, border=False
        )
        counts |= set(int(n) for n in np.unique(world.markers))
        rim = np.concatenate([world.walls[0], world.walls[-1], world.walls[:, 0]])
        rims_open += int((~rim).sum())
        assert not world.markers[world.walls].any()
    assert counts == {0, 1, 2, 3, 4, 5}
    assert rims_open > 0
    # The default stream is unchanged by max_markers: same walls, agent and marked cells.
    one = random_world(np.random.default_rng(3))
    many = random_world(np.random.default_rng(3), max_markers=4)
    assert np.array_equal(one.walls, many.walls) and one.agent == many.agent
    assert np.array_equal(one.markers > 0, many.markers > 0)


def test_random_world_rejects_bad_arguments() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(KarelValueError, match="no free cell"):
        random_world(rng, 2, 2)
    with pytest.raises(KarelValueError, match="no free cell"):
        random_world(rng, 5, 5, wall_prob=1.0, border=False)
    with pytest.raises(KarelValueError, match="rng must be"):
        random_world(0, 8, 8)  # type: ignore[arg-type]
    with pytest.raises(KarelValueError, match="probabilities"):
        random_world(rng, wall_prob=1.5)
    with pytest.raises(KarelValueError, match="max_markers"):
        random_world(rng, max_markers=0)
    with pytest.raises(KarelValueError, match="at least one cell"):
        random_world(rng, 0, 4)


def test_str_is_the_framed_kworld_text() -> None:
    assert str(_expected_hand_built()) == "|*****|\n|*1 v*|\n|* * *|\n|*****|\nagent-markers: 2\n"


def test_huge_random_worlds_and_images_are_refused() -> None:
    from karel_lang.render import render_png

    with pytest.raises(KarelValueError, match="larger than"):
        random_world(np.random.default_rng(0), 8, 10**12)
    with pytest.raises(KarelValueError, match="use a smaller --cell"):
        render_png(random_world(np.random.default_rng(0), 8, 8), cell=10**6)
