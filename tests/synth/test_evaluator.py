"""The shared budgeted evaluator: counting, caching, best-so-far history, stopping."""

from __future__ import annotations

import pytest

from karel_lang import parse
from synth.evaluator import BudgetedEvaluator, SearchFinished

A = parse("DEF run m( move m)")
B = parse("DEF run m( move move m)")
C = parse("DEF run m( turnLeft m)")


def _score(program) -> float:
    return {A: 0.25, B: 0.5, C: 1.0}[program]


def test_counts_every_evaluation_including_cache_hits() -> None:
    calls = []

    def score(program) -> float:
        calls.append(program)
        return _score(program)

    evaluate = BudgetedEvaluator(score, budget=10)
    assert evaluate(A) == 0.25
    assert evaluate(A) == 0.25
    assert evaluate(B) == 0.5
    assert evaluate.evaluations == 3
    assert calls == [A, B]  # the second A came from the cache
    assert evaluate.cache_hits == 1
    assert evaluate.state.history == [(1, 0.25), (3, 0.5)]
    assert evaluate.best_program == B


def test_budget_ends_the_search_after_the_last_evaluation() -> None:
    evaluate = BudgetedEvaluator(_score, budget=2)
    evaluate(A)
    with pytest.raises(SearchFinished):
        evaluate(B)
    assert evaluate.evaluations == 2
    assert evaluate.best_return == 0.5  # the last evaluation still counts
    with pytest.raises(SearchFinished):
        evaluate(C)
    assert evaluate.evaluations == 2


def test_reaching_the_maximum_return_ends_the_search() -> None:
    evaluate = BudgetedEvaluator(_score, budget=100, max_return=1.0)
    evaluate(A)
    with pytest.raises(SearchFinished):
        evaluate(C)
    assert evaluate.finished
    assert evaluate.state.history[-1] == (2, 1.0)


def test_state_round_trips_through_json() -> None:
    from synth.evaluator import EvaluatorState

    evaluate = BudgetedEvaluator(_score, budget=10)
    evaluate(A)
    evaluate(B)
    state = EvaluatorState.from_json(evaluate.state.to_json())
    assert state == evaluate.state
    again = BudgetedEvaluator(_score, budget=10)
    again.restore(state)
    assert again.best_program == B and again.evaluations == 2


def test_a_return_within_rounding_of_the_maximum_is_the_maximum() -> None:
    from karel_lang import parse
    from synth.evaluator import BudgetedEvaluator, SearchFinished

    eleven = sum([1 / 11] * 11)
    assert eleven > 1.0  # the float sum the lelis CleanHouse reward gives
    scores = {"over": eleven, "under": 1.0 - 2e-16, "near": 0.9999}
    programs = {name: parse(f"DEF run m( {'move ' * (i + 1)}m)") for i, name in enumerate(scores)}
    lookup = {program: scores[name] for name, program in programs.items()}
    for name in ("over", "under"):
        evaluator = BudgetedEvaluator(lookup.__getitem__, 10, max_return=1.0)
        with pytest.raises(SearchFinished):
            evaluator(programs[name])
        assert evaluator.best_return == 1.0 and evaluator.finished
    evaluator = BudgetedEvaluator(lookup.__getitem__, 10, max_return=1.0)
    assert evaluator(programs["near"]) == 0.9999  # a real shortfall stays
