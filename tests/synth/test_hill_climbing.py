"""Hill climbing, scheduled hill climbing and random search on known-answer scores."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from karel_lang import ActionKind, Program, iter_nodes, parse
from karel_lang.ast import Action, If, IfElse, Repeat, While
from karel_lang.metrics import measure
from karel_lang.samplers import LelisSampler
from synth.api import SearchProblem
from synth.hill_climbing import scheduled_k
from synth.neighbourhood import NeighbourhoodLimits, ProgramNeighbourhood
from synth.runner import RunSpec, run_search


def _put_markers(program: Program) -> float:
    """Known answer: 1.0 for at least 4 putMarker actions anywhere, else a quarter per one."""
    puts = sum(1 for node in iter_nodes(program) if node == Action(ActionKind.PUT_MARKER))
    return min(puts, 4) / 4


def _lelis_node_count(program: Program) -> int:
    """Nodes of the reference's tree below the root: ours plus n - 1 Concatenates per body."""
    concatenates = 0
    for node in iter_nodes(program):
        if isinstance(node, IfElse):
            bodies = (node.then_body, node.else_body)
        elif isinstance(node, (While, Repeat, If, Program)):
            bodies = (node.body,)
        else:
            bodies = ()
        concatenates += sum(len(body) - 1 for body in bodies)
    return measure(program).nodes + concatenates


def test_scheduled_k_follows_the_llm_gs_schedule() -> None:
    assert scheduled_k(0, 10**6, 32, 2048) == 32
    assert scheduled_k(10**6, 10**6, 32, 2048) == 2048
    assert scheduled_k(1000, 10**6, 32, 2048) == 256  # r = 1/2 -> halfway in log2
    ks = [scheduled_k(n, 10**6, 32, 2048) for n in (1, 10, 100, 10**4, 10**5, 999_999)]
    assert ks == sorted(ks)
    r = math.log10(10) / 6
    expected = math.ceil(2 ** (5 + 6 * (math.sin((2 * r - 1) * math.pi / 2) + 1) / 2))
    assert scheduled_k(10, 10**6, 32, 2048) == expected


@settings(max_examples=30)
@given(seed=st.integers(0, 2**32 - 1))
def test_neighbours_keep_the_limits_and_sites_match_the_reference_tree(seed: int) -> None:
    sampler = LelisSampler(seed=seed)
    program = sampler.program()
    neighbourhood = ProgramNeighbourhood(program, sampler)
    assert len(neighbourhood.sites) == _lelis_node_count(program)
    for _ in range(20):
        neighbour = neighbourhood.neighbour()
        metrics = measure(neighbour)
        assert metrics.tokens <= 45 and metrics.depth <= 4 and metrics.longest_sequence <= 6


def test_programs_beyond_the_limits_are_checked_in_full() -> None:
    # A 7-statement body breaks the sequence limit: every neighbour must be re-measured.
    program = parse("DEF run m( move move move move move move move m)")
    neighbourhood = ProgramNeighbourhood(program, LelisSampler(seed=0), NeighbourhoodLimits())
    for _ in range(20):
        assert measure(neighbourhood.neighbour()).longest_sequence <= 6


@pytest.mark.parametrize("method", ["hc", "shc", "random"])
def test_strategies_solve_a_known_answer_score(method: str) -> None:
    spec = RunSpec(method, SearchProblem("put-markers", "toy"), 20_000, 5, {})
    result = run_search(spec, _put_markers, progress=False)
    assert result.solved, result
    assert _put_markers(result.best_program) == 1.0
    assert result.evaluations == result.evaluations_to_solve()


def test_hill_climbing_resumes_to_the_uninterrupted_result(tmp_path) -> None:
    def score(program: Program) -> float:  # never solved: the run spends its whole budget
        return _put_markers(program) * 0.9 + 0.01 * min(measure(program).tokens, 40) / 40

    spec = RunSpec("hc", SearchProblem("toy", "toy"), 3000, 2, {"k": 20})
    full = run_search(spec, score, progress=False)
    run_search(spec, score, out_dir=tmp_path, progress=False, stop_after_steps=7)
    resumed = run_search(spec, score, out_dir=tmp_path, resume=True, progress=False)
    assert resumed.history == full.history
    assert resumed.best_program == full.best_program
    assert resumed.evaluations == full.evaluations == 3000
