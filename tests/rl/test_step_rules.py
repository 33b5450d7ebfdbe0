"""The step rules, one event at a time, on start states whose world we edit by hand.

Each test plays the interpreter's part: it changes the world as an action would (the agent
cell, a marker count) and then calls the task's compiled step rule with that action.
"""

from __future__ import annotations

import numpy as np
import pytest

from rl.tasks import get_task

MOVE, LEFT, RIGHT, PICK, PUT = range(5)


class Episode:
    """A start state's mutable arrays plus the task's rule and parameters."""

    def __init__(self, name: str, suite: str, seed: int = 0, **params: object) -> None:
        self.task = get_task(name, suite, **params)
        state = self.task.generate(seed)
        self.walls = state.walls.copy()
        self.markers = state.markers.copy()
        self.agent = np.array([state.row, state.col, state.direction], np.int64)
        self.tstate = state.tstate.copy()
        self.params = self.task.rule_params

    def step(self, action: int) -> tuple[float, bool]:
        return self.task.spec.step(
            self.walls, self.markers, self.agent, self.tstate, self.params, np.int64(action)
        )

    def goto(self, row: int, col: int) -> tuple[float, bool]:
        self.agent[0], self.agent[1] = row, col
        return self.step(MOVE)

    def put(self, row: int, col: int) -> tuple[float, bool]:
        self.agent[0], self.agent[1] = row, col
        self.markers[row, col] += 1
        return self.step(PUT)

    def pick(self, row: int, col: int) -> tuple[float, bool]:
        self.agent[0], self.agent[1] = row, col
        self.markers[row, col] -= 1
        return self.step(PICK)


# ------------------------------------------------------------------------------------ lelis


def test_lelis_stair_climber():
    ep = Episode("StairClimber", "lelis", 0)  # agent (5, 6), marker (4, 7)
    assert ep.step(LEFT) == (0.0, False)
    assert ep.goto(4, 6) == (0.0, False)  # the cell above the stair
    assert ep.goto(4, 7) == (1.0, True)
    ep = Episode("StairClimber", "lelis", 0)
    assert ep.goto(5, 5) == (0.0, False)  # above the stair cell (6, 5)
    assert ep.goto(4, 5) == (-1.0, True)  # off the staircase


def test_lelis_top_off():
    ep = Episode("TopOff", "lelis", 2)  # n = 3 at columns 3, 6, 8 of row 10
    assert ep.put(10, 3) == (pytest.approx(1 / 3), False)
    assert ep.put(10, 3) == (-1.0, True)  # 3 markers: more than correct + n
    ep = Episode("TopOff", "lelis", 2)
    assert ep.pick(10, 6) == (-1.0, True)  # an original marker cell emptied
    ep = Episode("TopOff", "lelis", 2)
    assert ep.put(10, 4) == (-1.0, True)  # a marker where none was
    ep = Episode("TopOff", "lelis", 2)
    rewards = [ep.put(10, c) for c in (3, 6, 8)]
    assert rewards[-1][1] is True
    assert sum(r for r, _ in rewards) == pytest.approx(1.0)


def test_lelis_four_corners_and_harvester():
    ep = Episode("FourCorners", "lelis", 0)
    assert ep.put(1, 1) == (0.25, False)
    assert ep.put(10, 10) == (0.25, False)
    assert ep.put(5, 5) == (-1.0, True)
    ep = Episode("Harvester", "lelis", 0)
    assert ep.pick(6, 2) == (1 / 36, False)
    assert ep.put(6, 2) == (-1.0, True)


def test_lelis_clean_house_counts_the_dustbin():
    ep = Episode("CleanHouse", "lelis", 0)
    assert ep.pick(2, 12) == (1 / 11, False)
    assert ep.put(2, 12) == (-1.0, True)


def test_lelis_door_key():
    ep = Episode("DoorKey", "lelis", 0)  # agent (4, 2), key (5, 2), end (1, 6)
    assert ep.walls[2, 4] and ep.walls[3, 4]
    assert ep.step(MOVE) == (0.0, False)
    assert ep.pick(5, 2) == (0.5, False)
    assert not ep.walls[2, 4] and not ep.walls[3, 4]  # the door opened
    assert ep.put(1, 6) == (0.5, True)
    ep = Episode("DoorKey", "lelis", 0)
    ep.pick(5, 2)
    assert ep.put(3, 3) == (-1.0, True)  # unlocked: a second marker off the target


def test_lelis_door_key_putting_while_locked():
    ep = Episode("DoorKey", "lelis", 0)
    assert ep.put(4, 1) == (-1.0, True)  # 3 markers > 2 while locked


@pytest.mark.parametrize(("reference", "cells"), [(True, 36), (False, 35)])
def test_lelis_one_stroke(reference, cells):
    ep = Episode("OneStroke", "lelis", 0, reference_count=reference)  # agent (6, 5)
    assert ep.step(RIGHT) == (0.0, False)
    reward, done = ep.goto(6, 6)
    assert reward == 1 / cells and not done
    assert ep.walls[6, 5]  # the cell left became a wall
    assert ep.step(MOVE) == (0.0, False)  # a blocked move (the core turned the agent)


def test_lelis_one_stroke_ends_after_all_cells():
    ep = Episode("OneStroke", "lelis", 0)
    path = [(r, c) for r in range(1, 7) for c in (range(1, 7) if r % 2 else range(6, 0, -1))]
    ep.agent[:2] = path[0]
    ep.tstate[:2] = path[0]
    total = 0.0
    for r, c in path[1:-1]:
        reward, done = ep.goto(r, c)
        total += reward
        assert not done
    reward, done = ep.goto(*path[-1])
    assert done and total + reward >= 1.0


def test_lelis_seeder():
    ep = Episode("Seeder", "lelis", 0)
    assert ep.put(3, 3) == (1 / 36, False)
    assert ep.put(3, 3) == (-1.0, True)
    ep = Episode("Seeder", "lelis", 0)
    ep.put(3, 3)
    assert ep.pick(3, 3) == (-1.0, True)  # the count fell


def test_lelis_snake_fixed_marks_food_and_body():
    ep = Episode("Snake", "lelis", 0)  # agent (6, 2), food (1, 4)
    start = ep.markers.copy()
    assert ep.goto(6, 3) == (0.0, False)
    assert ep.markers[6, 2] == 1  # the neck is a marker the perceptions see
    assert ep.goto(6, 4) == (0.0, False)
    assert ep.markers[6, 2] == 0 and ep.markers[6, 3] == 1  # the tail moved
    assert ep.markers.sum() == start.sum() + 1
    ep.goto(5, 4), ep.goto(4, 4), ep.goto(3, 4), ep.goto(2, 4)
    reward, done = ep.goto(1, 4)
    assert reward == 1 / 20 and not done
    assert ep.markers[1, 4] == 0  # eaten
    food = int(ep.tstate[1])
    assert ep.markers[food // 8, food % 8] == 1  # the new food is a marker
    assert ep.goto(2, 4) == (-1.0, True)  # back into the body


def test_lelis_snake_reference_leaves_the_grid_alone():
    ep = Episode("Snake", "lelis", 0, reference_bugs=True)
    start = ep.markers.copy()
    for cell in [(6, 3), (6, 4), (5, 4), (4, 4), (3, 4), (2, 4)]:
        assert ep.goto(*cell) == (0.0, False)
    assert ep.goto(1, 4) == (1 / 20, False)
    assert np.array_equal(ep.markers, start)


def test_lelis_snake_reaching_twenty():
    ep = Episode("Snake", "lelis", 0, foods=1)
    for cell in [(6, 3), (6, 4), (5, 4), (4, 4), (3, 4), (2, 4)]:
        ep.goto(*cell)
    assert ep.goto(1, 4) == (1.0, True)


# ------------------------------------------------------------------------------------- hprl


def test_hprl_reach_marker():
    ep = Episode("StairClimber", "hprl", 0)
    goal = tuple(int(v) for v in ep.tstate[:2])
    assert ep.step(LEFT) == (0.0, False)
    assert ep.goto(*goal) == (1.0, True)


def test_hprl_four_corner():
    ep = Episode("FourCorners", "hprl", 0)
    assert ep.put(1, 1) == (0.25, False)
    assert ep.put(3, 3) == (0.0, True)  # a marker elsewhere ends with no gain
    ep = Episode("FourCorners", "hprl", 0)
    rewards = [ep.put(r, c) for r, c in ((1, 1), (6, 1), (6, 6), (1, 6))]
    assert rewards[-1] == (0.25, True)
    assert sum(r for r, _ in rewards) == 1.0


def test_hprl_top_off_progress_and_bonus():
    ep = Episode("TopOff", "hprl", 0)
    marked = [c for c in range(1, 7) if ep.markers[6, c]]
    # The first step credits the already-correct cells up to the agent's column.
    first, _ = ep.step(LEFT)
    assert first == (0 if 1 in marked else 1 / 7)
    total = first
    for c in range(1, 7):
        if c in marked:
            total += ep.put(6, c)[0]
        if c < 6:
            reward, done = ep.goto(6, c + 1)
            total += reward
    assert done and total == pytest.approx(1.0)


def test_hprl_top_off_going_back_loses_progress():
    ep = Episode("TopOff", "hprl", 1, marker_prob=0.0)
    ep.goto(6, 2)
    ep.goto(6, 3)
    reward, done = ep.goto(6, 2)
    assert reward == pytest.approx(-1 / 7) and not done


def test_hprl_top_off_generator_keeps_the_last_cell_empty():
    task = get_task("TopOff", "hprl", marker_prob=1.0)
    assert task.generate(0).markers[6, 1:6].all() and task.generate(0).markers[6, 6] == 0
    task = get_task("TopOff", "hprl", marker_prob=1.0, marker_last_cell=True)
    assert task.generate(0).markers[6, 6] == 1


def test_hprl_harvester_seeder_clean_house():
    ep = Episode("Harvester", "hprl")
    assert ep.pick(6, 1) == (1 / 36, False)
    ep = Episode("Seeder", "hprl")
    assert ep.put(6, 1) == (1 / 36, False)
    assert ep.put(6, 1) == (pytest.approx(-1 / 36), True)  # a cell with 2 ends the episode
    ep = Episode("CleanHouse", "hprl", 0)
    assert ep.pick(2, 12) == (0.0, False)  # the dustbin is no garbage
    cell = int(ep.tstate[1])
    assert ep.pick(cell // 22, cell % 22) == (pytest.approx(0.1), False)


def test_hprl_door_key():
    ep = Episode("DoorKey", "hprl", 0)
    key, target = int(ep.tstate[1]), int(ep.tstate[2])
    assert ep.pick(key // 8, key % 8) == (0.5, False)
    assert not ep.walls[2, 4] and not ep.walls[3, 4]
    assert ep.put(target // 8, target % 8) == (0.5, True)  # the target now holds 2
    ep = Episode("DoorKey", "hprl", 0)
    assert ep.put(target // 8, target % 8) == (0.0, False)  # no credit while the key is there


def test_hprl_one_stroke():
    ep = Episode("OneStroke", "hprl", 0)
    row, col = int(ep.agent[0]), int(ep.agent[1])
    assert ep.step(LEFT) == (1 / 36, False)  # the start cell counts
    reward, done = ep.goto(row, col + 1 if col < 6 else col - 1)
    assert reward == pytest.approx(1 / 36) and not done
    assert ep.walls[row, col]
    assert ep.step(MOVE) == (0.0, True)  # a blocked move ends it


def test_hprl_snake():
    ep = Episode("Snake", "hprl")
    assert ep.markers[1, 1] == ep.markers[1, 2] == 2 and ep.markers[1, 6] == 1
    assert ep.goto(1, 4) == (0.0, False)
    assert ep.markers[1, 1] == 0 and ep.markers[1, 3] == 2  # tail cleared, neck drawn
    ep.goto(1, 5)
    assert ep.goto(1, 6) == (0.05, False)
    assert ep.markers[6, 6] == 1  # the first free cell of the food cycle
    assert ep.markers[1, 3] == ep.markers[1, 4] == ep.markers[1, 5] == 2  # grown: tail stayed
    assert ep.goto(2, 6) == (0.0, False)
    assert ep.markers[1, 3] == 0
    ep.goto(2, 5)
    assert ep.goto(1, 5) == (0.0, True)  # into the body
