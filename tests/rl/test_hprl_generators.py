"""The hprl suite's start states satisfy SPEC §3.1 for many seeds."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.random import RandomState

from rl.tasks import get_task, start_states, task_names
from rl.tasks import hprl as hprl_tasks
from rl.tasks._common import CLEAN_HOUSE_DUSTBIN, clean_house_candidates, clean_house_walls

seeds = st.integers(0, 100_000)
EAST = 1


def _reachable(walls: np.ndarray, start: tuple[int, int]) -> set[tuple[int, int]]:
    seen = {start}
    queue = deque([start])
    while queue:
        r, c = queue.popleft()
        for nr, nc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if not walls[nr, nc] and (nr, nc) not in seen:
                seen.add((nr, nc))
                queue.append((nr, nc))
    return seen


@given(seeds)
def test_stair_climber(seed):
    state = get_task("StairClimber", "hprl").generate(seed)
    (goal_row, goal_col) = (int(v) for v in state.tstate[:2])
    assert state.markers.sum() == 1 and state.markers[goal_row, goal_col] == 1
    assert state.direction == EAST
    # Stair cells are the free cells right above a wall of the staircase.
    for row, col in ((state.row, state.col), (goal_row, goal_col)):
        assert state.walls[row + 1, col] and not state.walls[row, col]
    assert state.col < goal_col and state.row > goal_row  # the agent is below the marker
    assert (goal_row, goal_col) in _reachable(state.walls, (state.row, state.col))


@given(seeds)
def test_four_corner_starts_next_to_a_wall_facing_along_it(seed):
    state = get_task("FourCorners", "hprl").generate(seed)
    options = {
        (5, 6): (0, 2), (6, 2): (1, 3), (2, 1): (2, 0), (1, 5): (3, 1),
    }  # fmt: skip
    assert state.direction in options[(state.row, state.col)]
    assert state.markers.sum() == 0


def test_four_corner_uses_every_start():
    batch = start_states(get_task("FourCorners", "hprl"), range(60))
    assert {tuple(a) for a in batch.agents[:, :2].tolist()} == {(5, 6), (6, 2), (2, 1), (1, 5)}


@given(seeds)
def test_top_off(seed):
    state = get_task("TopOff", "hprl").generate(seed)
    assert (state.row, state.col, state.direction) == (6, 1, EAST)
    assert state.markers[:6].sum() == 0 and state.markers[6, 6] == 0
    assert set(np.unique(state.markers)) <= {0, 1}
    assert state.tstate[2:8].tolist() == state.markers[6, 1:7].tolist()


def test_top_off_marker_rate():
    batch = start_states(get_task("TopOff", "hprl"), range(400))
    rate = batch.markers[:, 6, 1:6].mean()
    assert 0.2 < rate < 0.3  # marker_prob 0.25


@given(seeds)
def test_maze_is_connected_and_the_marker_is_free(seed):
    state = get_task("Maze", "hprl").generate(seed)
    free = {(int(r), int(c)) for r, c in np.argwhere(~state.walls)}
    assert _reachable(state.walls, (6, 1)) == free
    # A perfect maze on the lattice: (cells - 1) passages between 9 lattice cells.
    assert len(free) == 2 * 9 - 1
    (goal,) = {(int(r), int(c)) for r, c in np.argwhere(state.markers)}
    assert goal in free and goal != (6, 1)


@given(seeds)
def test_clean_house(seed):
    state = get_task("CleanHouse", "hprl").generate(seed)
    assert np.array_equal(state.walls, clean_house_walls())
    assert (state.row, state.col, state.direction) == (1, 13, 2)
    assert state.markers[CLEAN_HOUSE_DUSTBIN] == 2
    garbage = {(int(c) // 22, int(c) % 22) for c in state.tstate[1:]}
    assert len(garbage) == 10 and garbage <= set(clean_house_candidates())
    assert all(state.markers[cell] == 1 for cell in garbage)
    assert state.markers.sum() == 12


@given(seeds)
def test_door_key(seed):
    state = get_task("DoorKey", "hprl").generate(seed)
    key, target = (int(state.tstate[1]), int(state.tstate[2]))
    key_cell, target_cell = divmod(key, 8), divmod(target, 8)
    assert 1 <= state.col <= 3 and 1 <= key_cell[1] <= 3 and 5 <= target_cell[1] <= 6
    assert state.walls[:, 4].all()
    assert state.markers[key_cell] == 1 and state.markers[target_cell] == 1
    assert state.markers.sum() == 2


@given(seeds)
def test_one_stroke_harvester_seeder_snake(seed):
    one = get_task("OneStroke", "hprl").generate(seed)
    assert 1 <= one.row <= 6 and 1 <= one.col <= 6 and one.direction == EAST
    harvester = get_task("Harvester", "hprl").generate(seed)
    assert harvester.markers.sum() == 36 and (harvester.row, harvester.col) == (6, 1)
    seeder = get_task("Seeder", "hprl").generate(seed)
    assert seeder.markers.sum() == 0 and (seeder.row, seeder.col) == (6, 1)
    snake = get_task("Snake", "hprl").generate(seed)
    assert (snake.row, snake.col, snake.direction) == (1, 3, EAST)
    assert {(int(r), int(c)) for r, c in np.argwhere(snake.markers == 2)} == {(1, 1), (1, 2)}
    assert {(int(r), int(c)) for r, c in np.argwhere(snake.markers == 1)} == {(1, 6)}


@pytest.mark.parametrize("name", task_names("hprl"))
def test_the_reseeded_random_state_draws_what_a_fresh_one_draws(name, monkeypatch):
    """The generators reseed one RandomState per thread (cheap resets): the start states must
    equal those of a fresh `RandomState(seed)`, also when generated in between."""
    task = get_task(name, "hprl")
    shared = [task.generate(seed) for seed in (5, 0, 5, 123_456, 2**31 - 2)]
    monkeypatch.setattr(hprl_tasks, "legacy_random_state", lambda seed, slot=0: RandomState(seed))
    fresh = [task.generate(seed) for seed in (5, 0, 5, 123_456, 2**31 - 2)]
    for a, b in zip(shared, fresh, strict=True):
        assert np.array_equal(a.walls, b.walls) and np.array_equal(a.markers, b.markers)
        assert (a.row, a.col, a.direction) == (b.row, b.col, b.direction)
        assert np.array_equal(a.tstate, b.tstate)
