"""Compositional hill climbing (`chc`): known answers, valid neighbours, exact resume, budgets."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from karel_lang import ActionKind, Program, iter_nodes, parse
from karel_lang.ast import Action, ComposedProgram
from karel_lang.errors import KarelError
from karel_lang.metrics import measure
from karel_lang.parser import parse_any
from karel_lang.printer import to_line
from rl.evaluate import Evaluator, evaluate
from synth.api import AnyProgram, SearchProblem
from synth.compositional import CompositionalHillClimbing, assemble, credited
from synth.evaluator import BudgetedEvaluator, SearchFinished
from synth.hill_climbing import HillClimbing
from synth.runner import RunSpec, run_search

PUT, PICK, LEFT = (
    Action(kind) for kind in (ActionKind.PUT_MARKER, ActionKind.PICK_MARKER, ActionKind.TURN_LEFT)
)
# Spends 7,220 of lelis's 10,000 calls: two of them in one program cross the budget.
SPIN = parse("DEF run m( REPEAT R=19 r( REPEAT R=19 r( " + "turnLeft " * 20 + "r) r) m)")
# Crosses HPRL's 500 statement calls in the inner loop, before its last move.
SPIN_HPRL = parse("DEF run m( REPEAT R=5 r( REPEAT R=5 r( " + "turnLeft " * 8 + "r) r) move m)")


def _parts(program: AnyProgram) -> tuple[Program, ...]:
    return program.programs if isinstance(program, ComposedProgram) else (program,)


def _three_roles(program: AnyProgram) -> float:
    """Known answer that only a sequence reaches: a third for each of the first three programs
    that holds its role's action (put, pick, turnLeft), so one program scores at most 1/3."""
    score = 0.0
    for part, role in zip(_parts(program), (PUT, PICK, LEFT), strict=False):
        score += any(node == role for node in iter_nodes(part)) / 3
    return score


def _never_solved(program: AnyProgram) -> float:
    # A return that keeps rising with the sequence's roles and size: a run spends its budget.
    size = min(measure(program).tokens, 120) / 120
    return 0.9 * _three_roles(program) + 0.09 * size


def test_chc_solves_what_only_a_sequence_solves() -> None:
    spec = RunSpec("chc", SearchProblem("three-roles", "toy"), 5000, 3, {"k": 50})
    result = run_search(spec, _three_roles, progress=False)
    assert result.solved, result
    assert isinstance(result.best_program, ComposedProgram)
    assert _three_roles(result.best_program) == 1.0
    hc = run_search(RunSpec("hc", SearchProblem("three-roles", "toy"), 5000, 3, {}), _three_roles,
                    progress=False)  # fmt: skip
    assert hc.best_return <= 1 / 3 + 1e-12  # one program fills one role at most


@pytest.mark.parametrize(("task", "suite"), [("Maze", "hprl"), ("StairClimber", "lelis")])
def test_chc_solves_an_easy_task_in_a_small_budget(task: str, suite: str) -> None:
    evaluator = Evaluator(task, suite)
    spec = RunSpec("chc", evaluator.search_problem(), 5000, 0, {})
    result = run_search(spec, evaluator, progress=False)
    assert result.solved and result.evaluations < 5000, result
    assert evaluate(result.best_program, task, suite).mean_return == 1.0


def test_chc_with_one_program_is_hc_draw_for_draw() -> None:
    problem = SearchProblem("toy", "hprl")
    hc = run_search(RunSpec("hc", problem, 3000, 4, {"k": 30}), _never_solved, progress=False)
    chc = run_search(
        RunSpec("chc", problem, 3000, 4, {"k": 30, "horizon": 1}), _never_solved, progress=False
    )
    assert chc.history == hc.history and chc.best_program == hc.best_program


def _evaluated(strategy_class, config: dict, budget: int, seed: int) -> list[tuple]:
    """Every (program, return) a strategy evaluates, in order (no cache: repeats show)."""
    trace: list[tuple[AnyProgram, float]] = []

    def traced(program: AnyProgram) -> float:
        trace.append((program, value := _never_solved(program)))
        return value

    evaluator = BudgetedEvaluator(traced, budget, cache_size=0)
    strategy = strategy_class(
        strategy_class.Config(**config), SearchProblem("toy", "hprl"), evaluator,
        np.random.default_rng(seed),
    )  # fmt: skip
    try:
        strategy.start()
        while True:
            strategy.step()
    except SearchFinished:
        return trace


def _first_climb_length(values: list[float], k: int) -> int:
    """Evaluations of HC's first climb: its start, then iterations until k misses in a row."""
    current, misses = values[0], 0
    for i, value in enumerate(values[1:], start=2):
        if value > current:
            current, misses = value, 0
        else:
            misses += 1
            if misses == k:
                return i
    raise AssertionError("the first climb never stalled")


def test_chc_when_stuck_is_hc_until_hc_restarts_then_composes() -> None:
    k = 30
    hc = _evaluated(HillClimbing, {"k": k}, 3000, 4)
    chc = _evaluated(CompositionalHillClimbing, {"k": k, "compose": "when-stuck"}, 3000, 4)
    first = _first_climb_length([value for _, value in hc], k)
    assert first < 2000  # the toy score makes HC restart well inside the budget
    assert chc[:first] == hc[:first]
    # where HC restarts, chc goes on from the same sequence, appending programs
    assert chc[first][0] != hc[first][0]
    assert not any(isinstance(program, ComposedProgram) for program, _ in chc[:first])
    assert any(isinstance(program, ComposedProgram) for program, _ in chc[first:])


@pytest.mark.parametrize(
    "config",
    [
        {"k": 40},
        {"k": 40, "program_choice": "credit"},
        {"k": 40, "compose": "when-stuck"},
        {"schedule": "llm-gs", "start_k": 8, "end_k": 64, "restart_programs": 2},
    ],
)
def test_chc_resumes_to_the_uninterrupted_result(tmp_path, config: dict) -> None:
    spec = RunSpec("chc", SearchProblem("toy", "hprl"), 4000, 2, config)
    full = run_search(spec, _never_solved, progress=False)
    assert full.evaluations == 4000 and not full.solved
    run_search(spec, _never_solved, out_dir=tmp_path, progress=False, stop_after_steps=9)
    resumed = run_search(spec, _never_solved, out_dir=tmp_path, resume=True, progress=False)
    assert resumed.history == full.history
    assert resumed.best_program == full.best_program
    assert resumed.evaluations == full.evaluations


def _strategy(
    config: dict, suite: str = "hprl", seed: int = 0, score=_never_solved
) -> CompositionalHillClimbing:
    evaluator = BudgetedEvaluator(score, 10**9)
    rng = np.random.default_rng(seed)
    chc = CompositionalHillClimbing(
        CompositionalHillClimbing.Config(**config), SearchProblem("toy", suite), evaluator, rng
    )
    return chc


@settings(max_examples=25)
@given(
    seed=st.integers(0, 2**32 - 1),
    length=st.integers(1, 5),
    whole_limits=st.booleans(),
    credit=st.booleans(),
)
def test_neighbour_moves_keep_programs_valid(
    seed: int, length: int, whole_limits: bool, credit: bool
) -> None:
    config = {
        "p_append": 0.2, "p_delete": 0.2, "p_swap": 0.2, "p_duplicate": 0.1,
        "whole_limits": whole_limits,
        "program_choice": "credit" if credit else "uniform",
    }  # fmt: skip
    chc = _strategy(config, suite="lelis" if whole_limits else "hprl", seed=seed)
    chc.start()
    parts = tuple(chc._fresh_program() for _ in range(length))  # each within HC's limits
    while not chc._fits(parts):  # and the whole within them too, with whole_limits
        parts = parts[:-1] if len(parts) > 1 else (chc._fresh_program(),)
    chc._climb_from(parts)
    if credit:
        chc._credit_moved()
    for _ in range(40):
        candidate = chc._neighbour()
        assert 1 <= len(candidate) <= 5  # (a mutation may redraw the same subtree, as in HC)
        assert all(isinstance(part, Program) for part in candidate)
        for part in candidate:
            metrics = measure(part)
            assert metrics.tokens <= 45 and metrics.depth <= 4 and metrics.longest_sequence <= 6
        whole = assemble(candidate, chc.composition)
        assert parse_any(to_line(whole)) == whole  # an ordinary, printable program
        if whole_limits:
            metrics = measure(whole)
            assert metrics.tokens <= 45 and metrics.depth <= 4 and metrics.longest_sequence <= 6


def test_each_move_changes_the_sequence_as_it_says() -> None:
    a, b, c = (parse(f"DEF run m( {word} m)") for word in ("move", "putMarker", "turnLeft"))
    chc = _strategy({"p_append": 0.25, "p_delete": 0.25, "p_swap": 0.25})
    chc.start()
    chc._climb_from((a, b, c))
    kinds = set()
    for _ in range(400):
        candidate = chc._try_move()
        assert candidate is not None  # three different programs: every swap is a neighbour
        if len(candidate) == 4:
            kinds.add("append")
            assert candidate[:3] == (a, b, c)
        elif len(candidate) == 2:
            kinds.add("delete")
            assert candidate in ((b, c), (a, c), (a, b))
        elif sorted(map(to_line, candidate)) == sorted(map(to_line, (a, b, c))):
            kinds.add("swap" if candidate != (a, b, c) else "same")
        else:
            kinds.add("mutate")
            assert sum(x != y for x, y in zip(candidate, (a, b, c), strict=True)) <= 1
    assert {"append", "delete", "swap", "mutate"} <= kinds


def test_duplicate_puts_a_copy_right_after_the_original() -> None:
    a, b, c = (parse(f"DEF run m( {word} m)") for word in ("move", "putMarker", "turnLeft"))
    chc = _strategy({"p_append": 0, "p_delete": 0, "p_swap": 0, "p_duplicate": 0.5})
    chc.start()
    chc._climb_from((a, b, c))
    copies = set()
    for _ in range(200):
        candidate = chc._try_move()
        assert candidate is not None
        if len(candidate) == 4:
            assert candidate in ((a, a, b, c), (a, b, b, c), (a, b, c, c))
            copies.add(candidate)
    assert len(copies) == 3  # each program is the one copied, sometimes
    chc._climb_from((a, b, c, a, b))
    assert all(len(chc._try_move() or ()) == 5 for _ in range(100))  # at the horizon: mutate


# A right-hand wall follower: 0.43 of HPRL's CleanHouse in one program's 500 calls; two copies
# run one after the other clean 0.68, three 0.94, four the whole house.
WALL_FOLLOWER = (
    "DEF run m( REPEAT R=19 r( REPEAT R=19 r( pickMarker IFELSE c( rightIsClear c) i( turnRight "
    "move i) ELSE e( IFELSE c( frontIsClear c) i( move i) ELSE e( turnLeft e) e) r) r) m)"
)


def test_duplicating_a_wall_follower_cleans_the_whole_house() -> None:
    score = Evaluator("CleanHouse", "hprl")
    problem = score.search_problem()
    config = {"initial_program": WALL_FOLLOWER, "k": 40, "p_duplicate": 0.25}
    result = run_search(RunSpec("chc", problem, 2000, 0, config), score, progress=False)
    assert result.solved, result.best_return
    assert isinstance(result.best_program, ComposedProgram)
    assert evaluate(result.best_program, "CleanHouse", "hprl").mean_return == 1.0
    without = run_search(
        RunSpec("chc", problem, 2000, 0, {**config, "p_duplicate": 0.0}), score, progress=False
    )
    assert not without.solved  # the same climb without the move stays below a clean house


def test_credit_is_the_program_after_which_the_return_stopped_rising() -> None:
    assert credited([0.2, 0.5, 0.5, 0.9]) == 1
    assert credited([0.2, 0.1, 0.9]) == 0
    assert credited([0.0, 0.5]) == 0  # never rose: the first program
    assert credited([0.1, 0.2, 0.3]) == 2


def test_credit_mutates_the_credited_program_and_counts_its_prefixes() -> None:
    good = parse("DEF run m( putMarker m)")
    stall = parse("DEF run m( move m)")
    config = {"program_choice": "credit", "p_append": 0, "p_delete": 0, "p_swap": 0}
    chc = _strategy(config, score=_three_roles)
    chc.start()
    before = chc.evaluate.evaluations
    chc._climb_from((good, stall, stall))
    assert not chc._credit_moved()
    assert chc.evaluate.evaluations == before + 3  # the sequence and its two prefixes
    assert chc.prefix_returns is not None and credited(chc.prefix_returns) == 0
    for _ in range(50):
        candidate = chc._neighbour()
        assert candidate[1:] == (stall, stall)


def test_budgets_per_program_on_hprl_and_shared_on_lelis() -> None:
    # hprl: each program of the sequence has its own 500 calls, so the second one runs too.
    composed = assemble((SPIN_HPRL, SPIN_HPRL), "sequence")
    assert isinstance(composed, ComposedProgram)
    hprl = evaluate(composed, "Maze", "hprl")
    assert hprl.calls.tolist() == [2 * 501] * 10
    # lelis: the sequence is one program whose body is the concatenation: one budget.
    concatenated = assemble((SPIN, SPIN), "concatenate")
    assert concatenated == Program(SPIN.body + SPIN.body)
    lelis = evaluate(concatenated, "Maze", "lelis")
    assert lelis.calls.tolist() == [10_001] * 16
    assert evaluate(SPIN, "Maze", "lelis").calls.tolist() == [7220] * 16


@pytest.mark.parametrize(("suite", "kind"), [("hprl", ComposedProgram), ("lelis", Program)])
def test_the_suite_decides_what_is_evaluated(suite: str, kind: type) -> None:
    seen: list[type] = []

    def score(program: AnyProgram) -> float:
        seen.append(type(program))
        return _never_solved(program)

    spec = RunSpec("chc", SearchProblem("toy", suite), 2000, 1, {"k": 20, "p_append": 0.5})
    run_search(spec, score, progress=False)
    assert kind in seen
    if suite == "lelis":
        assert set(seen) == {Program}


def test_bad_settings_say_what_to_change() -> None:
    problem = SearchProblem("toy", "hprl")
    for config, message in (
        ({"p_append": 0.6, "p_delete": 0.3, "p_swap": 0.3}, "at most 1"),
        ({"restart_programs": 6}, "exceeds the horizon"),
        ({"whole_limits": True}, "concatenate only"),
        ({"initial_program": "DEF run m( move m) " * 6}, "raise --horizon"),
    ):
        with pytest.raises(KarelError, match=message):
            run_search(RunSpec("chc", problem, 100, 0, config), _three_roles, progress=False)


def test_a_composed_initial_program_is_the_first_state() -> None:
    start = "DEF run m( putMarker m) DEF run m( pickMarker m) DEF run m( turnLeft m)"
    spec = RunSpec("chc", SearchProblem("toy", "hprl"), 100, 0, {"initial_program": start})
    result = run_search(spec, _three_roles, progress=False)
    assert result.evaluations == 1 and result.best_program == parse_any(start)


def test_a_better_prefix_becomes_the_current_sequence() -> None:
    def score(program: AnyProgram) -> float:  # the later programs undo what the first did
        return 0.5 if len(_parts(program)) == 1 else 0.1

    chc = _strategy({"program_choice": "credit"}, score=score)
    chc.start()
    a, b = parse("DEF run m( move m)"), parse("DEF run m( turnLeft m)")
    chc._climb_from((a, b))
    assert chc._credit_moved()
    assert chc.current == (a,) and chc.current_return == 0.5
