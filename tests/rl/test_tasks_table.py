"""The task table: names, lookups and errors, parameters, and sane start states for every row."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from karel_lang.errors import KarelError
from karel_lang.world import World
from rl.tasks import SUITES, TASKS, get_spec, get_task, start_states, task_names

ALL_NAMES = (
    "StairClimber", "FourCorners", "TopOff", "Maze", "CleanHouse", "Harvester", "DoorKey",
    "OneStroke", "Seeder", "Snake",
)  # fmt: skip


def test_every_task_in_both_suites_once():
    assert {(t.suite, t.name) for t in TASKS} == {(s, n) for s in SUITES for n in ALL_NAMES}
    assert len(TASKS) == 2 * len(ALL_NAMES)
    assert set(task_names("hprl")) == set(task_names("lelis")) == set(ALL_NAMES)
    assert task_names() == task_names("hprl")
    assert len({t.gym_id for t in TASKS}) == len(TASKS)


@pytest.mark.parametrize(
    ("alias", "name"),
    [("maze", "Maze"), ("four-corners", "FourCorners"), ("FourCorner", "FourCorners"),
     ("stair_climber", "StairClimber"), ("MazeSparse", "Maze"), ("randomMaze", "Maze")],
)  # fmt: skip
def test_aliases(alias, name):
    assert get_spec(alias, "lelis").name == name


@pytest.mark.parametrize(
    ("call", "hint"),
    [
        (lambda: get_task("Harvestr"), "did you mean 'Harvester'"),
        (lambda: get_task("Maze", "leliss"), "did you mean 'lelis'"),
        (lambda: get_task("TopOff", "hprl", sprase=True), "did you mean 'sparse'"),
        (lambda: get_task("TopOff", "hprl", sparse="maybe"), "takes true or false"),
        (lambda: get_task("Maze", "lelis", height="tall"), "takes an integer"),
        (lambda: get_task("Maze", "lelis", height=2), "at least 4x4"),
        (lambda: get_task("CleanHouse", "lelis", height=10), "has no parameter"),
        (lambda: get_task("TopOff", "hprl", marker_prob=1.5), "marker_prob must be in"),
    ],
)
def test_errors_say_how_to_fix(call, hint):
    with pytest.raises(KarelError, match=hint):
        call()


def test_parameters_are_typed_and_documented():
    for spec in TASKS:
        for param in spec.params:
            assert param.doc and type(param.default) in (bool, int, float)
    task = get_task("TopOff", "hprl", sparse="true", marker_prob="0.5")
    assert task.params["sparse"] is True and task.params["marker_prob"] == 0.5
    assert task.rule_params.tolist() == [1]
    assert "sparse=True" in task.describe()


def test_semantics_per_suite():
    for spec in TASKS:
        sem = spec.semantics
        assert sem.marker_cap == spec.marker_cap
        if spec.suite == "lelis":
            assert (sem.max_calls, sem.max_actions, sem.loop_detector) == (10_000, None, True)
            assert sem.marker_cap == 10
        else:
            # HPRL's code: dsl_parse.py's statement counter, 500 per sub-program, no action
            # cap (the paper's 100-action cap is an option), markers clipped to the cap.
            assert (sem.max_calls, sem.max_actions, sem.loop_detector) == (500, None, False)
            assert (sem.counting, sem.marker_rule) == ("statements", "clip")
            expected = 2 if spec.name in ("TopOff", "DoorKey", "Seeder") else 1
            assert sem.marker_cap == expected


def test_start_states_are_cached_and_read_only():
    task = get_task("Maze", "lelis")
    first = start_states(task)
    assert start_states(task) is first
    assert start_states(get_task("Maze", "lelis")) is first  # equal tasks share the cache
    assert len(first) == 16 and first.seeds == tuple(range(16))
    assert len(start_states(get_task("Maze"))) == 10
    with pytest.raises(ValueError):
        first.markers[0, 0, 0] = 1
    assert start_states(task, [3, 1]).seeds == (3, 1)
    with pytest.raises(KarelError):
        start_states(task, [])


@given(index=st.integers(0, len(TASKS) - 1), seed=st.integers(0, 10_000))
def test_start_states_are_valid_worlds(index, seed):
    spec = TASKS[index]
    task = get_task(spec.name, spec.suite)
    state = task.generate(seed)
    world = state.world()  # validates: agent in the grid, not on a wall, counts >= 0
    assert isinstance(world, World)
    assert world.shape == task.shape
    assert state.tstate.dtype == np.int64 and state.tstate.ndim == 1
    # Borders are walls in every task.
    assert state.walls[0].all() and state.walls[-1].all()
    assert state.walls[:, 0].all() and state.walls[:, -1].all()
    # Counts respect the cap, except HPRL's drawn 2-marker body and dustbin (cap 1 tasks).
    limit = 2 if spec.suite == "hprl" else spec.marker_cap
    assert state.markers.max() <= limit
    again = task.generate(seed)
    assert np.array_equal(again.walls, state.walls)
    assert np.array_equal(again.markers, state.markers)
    assert np.array_equal(again.tstate, state.tstate)
    assert (again.row, again.col, again.direction) == (state.row, state.col, state.direction)


@pytest.mark.parametrize("size", [6, 10])
def test_grid_size_parameter(size):
    for name in ("Maze", "Harvester", "Seeder", "OneStroke", "FourCorners"):
        for suite in ("hprl", "lelis"):
            task = get_task(name, suite, height=size, width=size)
            assert task.generate(1).walls.shape == (size, size)


def test_cem_rows_are_the_papers_and_every_suite_chooses_explicitly():
    from rl.evaluate import Evaluator

    hprl = SUITES["hprl"].cem
    assert hprl["Maze"] == (64, 0.1, 0.2, False, "ones")
    assert hprl["Snake"] == (32, 0.25, 0.05, False, "tiny_normal")
    assert set(hprl) == set(ALL_NAMES)
    for suite in SUITES.values():
        assert suite.cem_source  # each suite says where its rows come from
        assert set(suite.cem) <= set(task_names(suite.name))
    problem = Evaluator("TopOff", "lelis").search_problem()
    assert (problem.task, problem.suite, problem.cem) == ("TopOff", "lelis", hprl["TopOff"])


def test_suite_facts_reach_environments_and_registration():
    import gymnasium as gym

    import rl.registration  # noqa: F401 - registers the ids
    from rl.envs import KarelEnv

    for suite in SUITES.values():
        env = KarelEnv("Maze", suite.name)
        assert env.observation_space.shape[0] == suite.channels
        spec = gym.spec(get_spec("Maze", suite.name).gym_id)
        assert spec.max_episode_steps == suite.max_episode_steps
