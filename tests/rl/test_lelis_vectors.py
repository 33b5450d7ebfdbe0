"""The lelis suite reproduces the reference's 16 start states (issue 4's vectors, SPEC §3.4)."""

from __future__ import annotations

import numpy as np
import pytest

from rl.tasks import get_task, start_states
from rl.tasks._common import CLEAN_HOUSE_DUSTBIN, clean_house_candidates, clean_house_walls
from rl.tasks.lelis import CLEAN_HOUSE_LISTS

SEEDS = range(16)


def _cells(mask: np.ndarray) -> set[tuple[int, int]]:
    return {(int(r), int(c)) for r, c in np.argwhere(mask)}


def _batch(name: str):
    return start_states(get_task(name, "lelis"), SEEDS)


def test_stair_climber_agent_and_marker():
    expected = [
        ((5, 6), (4, 7)), ((5, 6), (1, 10)), ((2, 9), (1, 10)), ((2, 9), (1, 10)),
        ((3, 8), (1, 10)), ((7, 4), (1, 10)), ((7, 4), (2, 9)), ((6, 5), (4, 7)),
        ((7, 4), (2, 9)), ((5, 6), (2, 9)), ((6, 5), (5, 6)), ((10, 1), (8, 3)),
        ((4, 7), (2, 9)), ((8, 3), (7, 4)), ((2, 9), (1, 10)), ((2, 9), (1, 10)),
    ]  # fmt: skip
    batch = _batch("StairClimber")
    assert batch.walls.shape == (16, 12, 12)
    for i, (agent, marker) in enumerate(expected):
        assert tuple(batch.agents[i]) == (*agent, 1)
        assert _cells(batch.markers[i] > 0) == {marker}
        assert batch.markers[i][marker] == 1


def test_stair_climber_walls_are_the_staircase():
    walls = _batch("StairClimber").walls[0].copy()
    assert walls[0].all() and walls[-1].all() and walls[:, 0].all() and walls[:, -1].all()
    expected = set()
    for i in range(1, 12 - 2):  # SPEC §3.2: (H-i-1, i+1) and (H-i-1, i+2)
        expected |= {(12 - i - 1, i + 1), (12 - i - 1, i + 2)}
    walls[0] = walls[-1] = walls[:, 0] = walls[:, -1] = False
    assert _cells(walls) == {(r, c) for r, c in expected if 0 < c < 11}


def test_four_corners_and_harvester_agent_columns():
    four = _batch("FourCorners")
    assert [int(c) for c in four.agents[:, 1]] == [6, 7, 2, 4, 4, 5, 4, 9, 5, 8, 3, 3, 5, 4, 5, 2]
    assert set(four.agents[:, 0].tolist()) == {10}
    assert four.markers.sum() == 0
    harvester = _batch("Harvester")
    assert [int(c) for c in harvester.agents[:, 1]] == [
        2, 3, 2, 4, 4, 5, 4, 5, 5, 4, 3, 3, 5, 4, 5, 2,
    ]  # fmt: skip
    assert set(harvester.agents[:, 0].tolist()) == {6}
    assert (harvester.markers[:, 1:-1, 1:-1] == 1).all()
    assert harvester.markers.sum() == 16 * 36


def test_maze_goal_cells():
    expected = [
        (7, 9), (4, 5), (2, 7), (7, 1), (6, 9), (4, 4), (10, 9), (8, 8),
        (8, 5), (7, 7), (8, 9), (6, 6), (2, 6), (4, 7), (10, 2), (6, 8),
    ]  # fmt: skip
    batch = _batch("Maze")
    for i, goal in enumerate(expected):
        assert _cells(batch.markers[i] > 0) == {goal}
        assert tuple(batch.agents[i]) == (10, 1, 1)
        assert not batch.walls[i][goal]


def test_top_off_marker_columns():
    expected = [
        {3, 4, 6, 8, 9, 10}, {10}, {3, 6, 8}, {4, 6, 8, 9}, {4, 5, 6, 8, 10},
        {2, 3, 4, 6, 7, 9, 10}, {3, 10}, {2, 4, 5, 7, 8, 9, 10}, {9}, {10}, {10},
        {4, 6, 7, 8, 9, 10}, {2, 3, 4, 5, 6, 9, 10}, {3, 5, 6}, {2, 3, 4, 5, 7, 9},
        set(range(2, 10)),
    ]  # fmt: skip
    batch = _batch("TopOff")
    for i, columns in enumerate(expected):
        assert _cells(batch.markers[i] > 0) == {(10, c) for c in columns}
        assert batch.tstate[i, 1] == len(columns)  # n
        assert tuple(batch.agents[i]) == (10, 1, 1)


def test_door_key_agent_key_and_end():
    text = (
        "(4,2);(5,2);(1,6) | (2,2);(6,1);(1,6) | (4,3);(1,2);(1,5) | (1,1);(3,1);(2,6) | "
        "(1,1);(3,3);(6,6) | (1,2);(4,3);(6,5) | (3,1);(3,2);(4,5) | (1,2);(5,2);(4,6) | "
        "(6,3);(4,1);(2,6) | (1,3);(5,3);(6,5) | (1,2);(2,2);(5,6) | (6,1);(2,1);(4,6) | "
        "(3,1);(4,3);(6,6) | (2,1);(3,1);(3,5) | (2,3);(4,1);(5,5) | (1,1);(1,2);(5,6)"
    )
    expected = [
        [tuple(int(v) for v in cell.strip("()").split(",")) for cell in item.split(";")]
        for item in text.split(" | ")
    ]
    batch = _batch("DoorKey")
    for i, (agent, key, end) in enumerate(expected):
        assert tuple(batch.agents[i]) == (*agent, 1)
        assert _cells(batch.markers[i] > 0) == {key, end}
        assert batch.tstate[i, 1] == key[0] * 8 + key[1]
        assert batch.tstate[i, 2] == end[0] * 8 + end[1]
        assert batch.walls[i][:, 4].all()  # the locked wall column


def test_one_stroke_and_seeder_agents():
    one_stroke = [
        (6, 5), (4, 6), (6, 1), (1, 3), (6, 3), (6, 4), (2, 3), (2, 5),
        (5, 4), (6, 5), (6, 2), (1, 2), (4, 4), (1, 3), (1, 4), (6, 1),
    ]  # fmt: skip
    seeder = [
        (6, 2), (4, 3), (6, 2), (1, 4), (6, 4), (6, 5), (2, 4), (5, 5),
        (5, 5), (5, 4), (6, 3), (1, 3), (4, 5), (1, 4), (1, 5), (6, 2),
    ]  # fmt: skip
    assert [tuple(a[:2]) for a in _batch("OneStroke").agents.tolist()] == one_stroke
    assert [tuple(a[:2]) for a in _batch("Seeder").agents.tolist()] == seeder


@pytest.mark.parametrize("reference_bugs", [False, True])
def test_snake_agent_and_first_food(reference_bugs):
    expected = [
        ((6, 2), (1, 4)), ((4, 3), (5, 1)), ((6, 2), (1, 4)), ((1, 4), (2, 4)),
        ((6, 4), (2, 1)), ((6, 5), (1, 2)), ((2, 4), (4, 5)), ((5, 5), (2, 4)),
        ((5, 5), (2, 2)), ((5, 4), (6, 1)), ((6, 3), (5, 1)), ((1, 3), (4, 2)),
        ((4, 5), (6, 2)), ((1, 4), (3, 1)), ((1, 5), (5, 2)), ((6, 2), (5, 6)),
    ]  # fmt: skip
    batch = start_states(get_task("Snake", "lelis", reference_bugs=reference_bugs), SEEDS)
    for i, (agent, food) in enumerate(expected):
        assert tuple(batch.agents[i]) == (*agent, 1)
        assert _cells(batch.markers[i] > 0) == {food}


def test_snake_food_draws_follow_the_reference_streams():
    fixed = get_task("Snake", "lelis").generate(3).tstate
    buggy = get_task("Snake", "lelis", reference_bugs=True).generate(3).tstate
    draws_at = int(fixed[2])
    # LLM-GS restarts RandomState(seed) every episode: the first draws repeat the generator's.
    rng = np.random.RandomState(3)
    first = rng.randint(1, 7) * 8 + rng.randint(1, 7)
    assert fixed[draws_at] == first
    # The reference continues the generator's stream after the agent and food draws.
    rng = np.random.RandomState(3)
    rng.randint(2, 6), rng.randint(1, 7)
    while True:
        food = (rng.randint(1, 7), rng.randint(1, 7))
        if food != (1, 4):
            break
    assert buggy[draws_at] == rng.randint(1, 7) * 8 + rng.randint(1, 7)


def test_clean_house_markers_are_the_spec_lists():
    batch = _batch("CleanHouse")
    walls = clean_house_walls()
    for i in SEEDS:
        assert _cells(batch.markers[i] > 0) == set(CLEAN_HOUSE_LISTS[i])
        assert batch.markers[i].sum() == 11
        assert np.array_equal(batch.walls[i], walls)
        assert tuple(batch.agents[i]) == (1, 13, 2)
    assert CLEAN_HOUSE_LISTS[0][:3] == ((2, 7), (2, 12), (3, 16))
    assert CLEAN_HOUSE_LISTS[15][-1] == (10, 10)


def test_clean_house_candidates_and_later_seeds():
    candidates = clean_house_candidates()
    assert len(candidates) == 121
    assert candidates == sorted(candidates)
    walls = clean_house_walls()
    assert not any(walls[cell] for cell in candidates)
    for lst in CLEAN_HOUSE_LISTS:
        assert set(lst) - {CLEAN_HOUSE_DUSTBIN} <= set(candidates)
    task = get_task("CleanHouse", "lelis")
    later = [task.generate(seed) for seed in (16, 17, 16)]
    assert np.array_equal(later[0].markers, later[2].markers)  # deterministic
    assert not np.array_equal(later[0].markers, later[1].markers)
    for state in later:
        cells = _cells(state.markers > 0)
        assert len(cells) == 11 and CLEAN_HOUSE_DUSTBIN in cells
        assert cells - {CLEAN_HOUSE_DUSTBIN} <= set(candidates)
