"""SPEC §3.2's reference returns table, and programs that solve tasks reaching 1.0."""

from __future__ import annotations

import pytest

from karel_lang.parser import parse
from rl.evaluate import Evaluator, evaluate, mean_left_to_right

PROGRAMS = (
    "WHILE c( frontIsClear c) w( move w) turnRight",
    "WHILE c( noMarkersPresent c) w( turnLeft move turnRight move w)",
    "REPEAT R=19 r( putMarker move r)",
)
TASKS = (
    "StairClimber", "Maze", "TopOff", "FourCorners", "Harvester", "CleanHouse", "DoorKey",
    "OneStroke", "Seeder",
)  # fmt: skip
# Rows: PROGRAMS; columns: TASKS (OneStroke in reference-compatible mode).
TABLE = (
    (0, 0.0625, 0, 0, 0, 0, 0, 0.071181, 0),
    (1, 0, 0, 0, 0, 0, 0, 0.135417, 0),
    (-0.9375, 0.0625, -1, -1, -1, -1, -1, 0.079861, -0.909722),
)


def _program(body: str):
    return parse(f"DEF run m( {body} m)")


@pytest.mark.parametrize(("row", "body"), list(enumerate(PROGRAMS)))
def test_reference_returns_table(row, body):
    program = _program(body)
    for column, task in enumerate(TASKS):
        params = {"reference_count": True} if task == "OneStroke" else {}
        result = evaluate(program, task, "lelis", **params)
        assert len(result.returns) == 16
        assert round(result.mean_return, 6) == TABLE[row][column], (task, result.returns)


def test_one_stroke_fixed_count_differs_from_the_reference():
    program = _program(PROGRAMS[0])
    reference = evaluate(program, "OneStroke", "lelis", reference_count=True)
    fixed = evaluate(program, "OneStroke", "lelis")
    # Same moves: the reference gives 1/36 per cell left, LLM-GS's fix 1/35.
    assert reference.mean_return * 36 == pytest.approx(fixed.mean_return * 35)
    assert fixed.mean_return > reference.mean_return


# Programs that solve a task on every configuration; the mean must reach the maximum.
SOLUTIONS = (
    ("lelis", "StairClimber", "WHILE c( noMarkersPresent c) w( turnLeft move turnRight move w)"),
    ("lelis", "Maze", "WHILE c( noMarkersPresent c) w( IFELSE c( rightIsClear c) i( turnRight i) "
     "ELSE e( WHILE c( not c( frontIsClear c) c) w( turnLeft w) e) move w)"),
    ("lelis", "FourCorners", "WHILE c( noMarkersPresent c) w( WHILE c( frontIsClear c) w( move w)"
     " IF c( noMarkersPresent c) i( putMarker turnLeft move i) w)"),
    ("lelis", "TopOff", "WHILE c( frontIsClear c) w( IF c( markersPresent c) i( putMarker i) "
     "move w) IF c( markersPresent c) i( putMarker i)"),
    ("hprl", "StairClimber", "WHILE c( noMarkersPresent c) w( turnLeft move turnRight move w)"),
    ("hprl", "Maze", "WHILE c( noMarkersPresent c) w( IFELSE c( rightIsClear c) i( turnRight i) "
     "ELSE e( WHILE c( not c( frontIsClear c) c) w( turnLeft w) e) move w)"),
    ("hprl", "TopOff", "WHILE c( frontIsClear c) w( IF c( markersPresent c) i( putMarker i) "
     "move w)"),
)  # fmt: skip


@pytest.mark.parametrize(("suite", "task", "body"), SOLUTIONS)
def test_solutions_reach_the_maximum(suite, task, body):
    result = evaluate(_program(body), task, suite)
    assert result.mean_return == 1.0
    assert all(r == pytest.approx(1.0, abs=1e-12) for r in result.returns)
    assert {reason.name for reason in result.reasons} == {"TASK_DONE"}


def test_hprl_top_off_sparse_variant():
    body = "WHILE c( frontIsClear c) w( IF c( markersPresent c) i( putMarker i) move w)"
    assert evaluate(_program(body), "TopOff", "hprl", sparse=True).mean_return == 1.0
    # Stopping one cell short: dense credits the progress, sparse gives nothing.
    short = "REPEAT R=4 r( IF c( markersPresent c) i( putMarker i) move r)"
    dense = evaluate(_program(short), "TopOff", "hprl")
    sparse = evaluate(_program(short), "TopOff", "hprl", sparse=True)
    assert 0 < dense.mean_return < 1
    assert sparse.mean_return == 0


def test_mean_is_summed_left_to_right():
    values = [0.1] * 10 + [0.7, 1e-17, -0.3]
    total = 0.0
    for v in values:
        total += v
    assert mean_left_to_right(values) == total / len(values)
    evaluator = Evaluator("OneStroke", "lelis", reference_count=True)
    program = _program(PROGRAMS[1])
    result = evaluator.evaluate(program)
    assert evaluator(program) == result.mean_return == mean_left_to_right(result.returns)


def test_composed_programs_carry_the_world_over():
    from karel_lang.parser import parse_composed

    composed = parse_composed(
        "DEF run m( WHILE c( frontIsClear c) w( move w) m) DEF run m( turnLeft "
        "WHILE c( frontIsClear c) w( move w) m)"
    )
    result = evaluate(composed, "Maze", "hprl")
    assert len(result.returns) == 10
    single = evaluate(composed.programs[0], "Maze", "hprl")
    assert result.mean_return >= single.mean_return
