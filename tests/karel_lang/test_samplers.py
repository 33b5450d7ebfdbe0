"""Samplers: determinism per seed, limits (checked with the metrics), and sample statistics
against the production probabilities of SPEC §1.4 (seeded, with 5-sigma tolerances)."""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Callable, Iterable, Iterator

import numpy as np
import pytest

from karel_lang.ast import (
    Action,
    ActionKind,
    If,
    IfElse,
    Node,
    Not,
    Perception,
    PerceptionKind,
    Program,
    Repeat,
    While,
)
from karel_lang.errors import KarelError, KarelValueError
from karel_lang.metrics import depth, longest_sequence, measure
from karel_lang.printer import to_line
from karel_lang.samplers import DatasetSampler, LelisSampler, Slot
from karel_lang.visitor import iter_nodes

# SPEC §1.4, written out again here so that a typo in samplers.py cannot hide.
DATASET_ROOT = {
    "hprl": {
        "while": 0.15,
        "repeat": 0.03,
        "seq": 0.40,
        "action": 0.30,
        "if": 0.08,
        "ifelse": 0.04,
    },
    "leaps": {
        "while": 0.15,
        "repeat": 0.03,
        "seq": 0.50,
        "action": 0.20,
        "if": 0.08,
        "ifelse": 0.04,
    },
}
LELIS_ROOT = {"while": 0.15, "repeat": 0.03, "seq": 0.5, "if": 0.08, "ifelse": 0.04, "action": 0.2}
PERCEPTIONS = {
    PerceptionKind.FRONT_IS_CLEAR: 0.5,
    PerceptionKind.LEFT_IS_CLEAR: 0.15,
    PerceptionKind.RIGHT_IS_CLEAR: 0.15,
    PerceptionKind.MARKERS_PRESENT: 0.1,
    PerceptionKind.NO_MARKERS_PRESENT: 0.1,
}
ACTIONS = {
    ActionKind.MOVE: 0.5,
    ActionKind.TURN_LEFT: 0.15,
    ActionKind.TURN_RIGHT: 0.15,
    ActionKind.PICK_MARKER: 0.1,
    ActionKind.PUT_MARKER: 0.1,
}
_KIND = {While: "while", Repeat: "repeat", If: "if", IfElse: "ifelse", Action: "action"}


def assert_frequencies(observed: Iterable[object], expected: dict[object, float]) -> None:
    """Every outcome's frequency within 5 standard errors (+0.002) of its probability."""
    counts = Counter(observed)
    n = sum(counts.values())
    assert n > 0
    assert set(counts) <= set(expected), set(counts) - set(expected)
    for outcome, p in expected.items():
        tolerance = 5 * math.sqrt(p * (1 - p) / n) + 0.002
        assert abs(counts[outcome] / n - p) <= tolerance, (outcome, counts[outcome] / n, p)


def root_rule(program: Program) -> str:
    """The production of the program's body statement: `seq` if the body holds several."""
    return "seq" if len(program.body) > 1 else _KIND[type(program.body[0])]


def nodes_of(programs: Iterable[Node]) -> Iterator[Node]:
    for program in programs:
        yield from iter_nodes(program)


def conditions_of(programs: Iterable[Node], kinds: tuple[type, ...]) -> list[object]:
    return [node.cond for node in nodes_of(programs) if isinstance(node, kinds)]


# --- Determinism --------------------------------------------------------------------------------


def test_dataset_sampler_is_deterministic_per_seed() -> None:
    first = [to_line(p) for p in DatasetSampler("hprl", seed=5).programs(60)]
    again = [to_line(p) for p in DatasetSampler("hprl", seed=5).programs(60)]
    other = [to_line(p) for p in DatasetSampler("hprl", seed=6).programs(60)]
    assert first == again
    assert first != other


def test_lelis_sampler_is_deterministic_per_seed() -> None:
    def draws(seed: int) -> list[str]:
        sampler = LelisSampler(seed=seed)
        out = []
        for _ in range(30):
            out.append(to_line(sampler.program()))
            out.append(" ".join(to_line(s) for s in sampler.sequence()))
            out.append(to_line(sampler.statement()))
            out.append(to_line(sampler.condition()))
            out.append(str(sampler.count()))
        return out

    assert draws(9) == draws(9)
    assert draws(9) != draws(10)


@pytest.mark.parametrize("make", [lambda: LelisSampler(seed=7), lambda: DatasetSampler(seed=7)])
def test_state_resumes_exactly(make: Callable[[], LelisSampler | DatasetSampler]) -> None:
    sampler = make()
    for _ in range(700):  # well into the second block of uniforms
        sampler.program()
    state = json.loads(json.dumps(sampler.get_state()))
    expected = [to_line(sampler.program()) for _ in range(300)]
    resumed = make()
    resumed.set_state(state)
    assert [to_line(resumed.program()) for _ in range(300)] == expected


def test_a_generator_is_used_as_given() -> None:
    shared = np.random.default_rng(4)
    a = DatasetSampler("leaps", seed=shared).program()
    b = LelisSampler(seed=shared).program()
    assert isinstance(a, Program) and isinstance(b, Program)
    # Both drew from the same stream, which has moved on.
    assert shared.random() != np.random.default_rng(4).random()


# --- Dataset sampler ----------------------------------------------------------------------------


@pytest.mark.parametrize("vocab", ["hprl", "leaps"])
def test_dataset_root_productions(vocab: str) -> None:
    programs = DatasetSampler(vocab, seed=21).programs(10_000)
    assert_frequencies((root_rule(p) for p in programs), DATASET_ROOT[vocab])


def _dataset_body_lengths(p_seq: float, max_depth: int = 6) -> dict[int, float]:
    """Exact distribution of a program body's length: `stmt stmt` splits at depths 1, 3, 5."""

    def at(level: int) -> dict[int, float]:
        if level > max_depth:
            return {1: 1.0}
        below = at(level + 2)
        out = {1: 1.0 - p_seq}
        for a, pa in below.items():
            for b, pb in below.items():
                out[a + b] = out.get(a + b, 0.0) + p_seq * pa * pb
        return out

    return at(1)


@pytest.mark.parametrize(("vocab", "p_seq"), [("hprl", 0.4), ("leaps", 0.5)])
def test_dataset_body_lengths_follow_the_depth_rule(vocab: str, p_seq: float) -> None:
    programs = DatasetSampler(vocab, seed=22).programs(4000)
    lengths = [len(p.body) for p in programs]
    assert max(lengths) <= 8
    assert_frequencies(lengths, _dataset_body_lengths(p_seq))


def test_dataset_default_limits() -> None:
    programs = DatasetSampler("leaps", seed=23).programs(3000)
    metrics = [measure(p) for p in programs]
    # Statements at depth 7 are forced to actions: at most 3 nested control structures.
    assert max(m.depth for m in metrics) == 4
    assert max(m.longest_sequence for m in metrics) <= 8


def test_dataset_tight_limits() -> None:
    assert {len(p.body) for p in DatasetSampler(seed=1, max_depth=0).programs(300)} == {1}
    assert all(
        isinstance(p.body[0], Action) for p in DatasetSampler(seed=1, max_depth=0).programs(300)
    )
    shallow = DatasetSampler("leaps", seed=2, max_depth=2).programs(1000)
    assert max(depth(p) for p in shallow) == 2 and max(len(p.body) for p in shallow) == 2
    flat = DatasetSampler("leaps", seed=3, max_nesting=0).programs(1000)
    assert max(depth(p) for p in flat) == 2


def test_dataset_conditions_and_actions() -> None:
    programs = DatasetSampler("leaps", seed=24).programs(3000)
    conds = conditions_of(programs, (While, If, IfElse))
    assert_frequencies((isinstance(c, Not) for c in conds), {True: 0.1, False: 0.9})
    perceptions = [c.perception.kind if isinstance(c, Not) else c.kind for c in conds]
    assert_frequencies(perceptions, PERCEPTIONS)
    actions = [n.kind for n in nodes_of(programs) if isinstance(n, Action)]
    assert_frequencies(actions, ACTIONS)


@pytest.mark.parametrize(("vocab", "counts"), [("hprl", range(2, 6)), ("leaps", range(20))])
def test_dataset_counts_are_uniform_over_the_vocabulary(vocab: str, counts: range) -> None:
    sampler = DatasetSampler(vocab, seed=25)
    repeats: list[int] = []
    while len(repeats) < 2000:
        repeats += [n.count for n in iter_nodes(sampler.program()) if isinstance(n, Repeat)]
    assert_frequencies(repeats, {n: 1 / len(counts) for n in counts})


def test_dataset_statements_entry_point() -> None:
    sampler = DatasetSampler("hprl", seed=26)
    # A `stmt` beyond the depth limit is an action.
    assert all(
        len(body) == 1 and isinstance(body[0], Action)
        for body in (sampler.statements(depth=7) for _ in range(100))
    )
    assert any(len(sampler.statements(1, 0)) > 1 for _ in range(100))


# --- lelis sampler: fresh programs ----------------------------------------------------------------


def test_lelis_root_productions_and_sequence_lengths() -> None:
    programs = LelisSampler(seed=31).programs(10_000)
    assert_frequencies((root_rule(p) for p in programs), LELIS_ROOT)
    # A chain grows with probability 0.5 per link and stops at 6 statements.
    lengths = {1: 0.5, 2: 0.25, 3: 0.125, 4: 0.0625, 5: 0.03125, 6: 0.03125}
    assert_frequencies((len(p.body) for p in programs), lengths)


@pytest.mark.parametrize(("max_depth", "max_seq"), [(4, 6), (2, 4), (3, 2), (1, 3), (6, 8)])
def test_lelis_programs_respect_their_limits(max_depth: int, max_seq: int) -> None:
    programs = LelisSampler(seed=32).programs(1500, max_depth, max_seq)
    metrics = [measure(p) for p in programs]
    assert max(m.depth for m in metrics) <= max_depth
    assert max(m.longest_sequence for m in metrics) <= max_seq


def test_lelis_default_limits_are_reached() -> None:
    metrics = [measure(p) for p in LelisSampler(seed=33).programs(3000)]
    assert max(m.depth for m in metrics) == 4
    assert max(m.longest_sequence for m in metrics) == 6


def test_lelis_at_the_depth_limit_only_sequences_and_actions() -> None:
    # max_depth 1: the body slot is at the limit, so it is a sequence (.5/.7) or an action.
    programs = LelisSampler(seed=34).programs(3000, max_depth=1, max_seq=6)
    assert all(isinstance(s, Action) for p in programs for s in p.body)
    assert_frequencies((len(p.body) == 1 for p in programs), {True: 2 / 7, False: 5 / 7})


def test_lelis_conditions_actions_and_counts() -> None:
    sampler = LelisSampler(seed=35)
    programs = sampler.programs(3000)
    guarded = conditions_of(programs, (While, If))
    assert_frequencies((isinstance(c, Not) for c in guarded), {True: 0.1, False: 0.9})
    ifelse = conditions_of(programs, (IfElse,))
    assert len(ifelse) > 100 and all(isinstance(c, Perception) for c in ifelse)
    perceptions = [c.perception.kind if isinstance(c, Not) else c.kind for c in guarded + ifelse]
    assert_frequencies(perceptions, PERCEPTIONS)
    actions = [n.kind for n in nodes_of(programs) if isinstance(n, Action)]
    assert_frequencies(actions, ACTIONS)
    counts = [sampler.count() for _ in range(4000)]
    assert_frequencies(counts, {n: 1 / 20 for n in range(20)})


# --- lelis sampler: mutation subtrees -----------------------------------------------------------


def test_lelis_sequence_slot() -> None:
    sampler = LelisSampler(seed=41)
    sequences = [sampler.sequence() for _ in range(4000)]
    # As in the reference: the root is drawn unrestricted and the chain starts at 0 links, so a
    # sequence slot receives up to max_seq + 1 = 5 statements.
    lengths = {1: 0.5, 2: 0.25, 3: 0.125, 4: 0.0625, 5: 0.0625}
    assert_frequencies((len(s) for s in sequences), lengths)
    singles = [_KIND[type(s[0])] for s in sequences if len(s) == 1]
    assert_frequencies(singles, {k: p / 0.5 for k, p in LELIS_ROOT.items() if k != "seq"})
    for statements in sequences:
        body = Program(statements)
        # The root may be a control structure and its children one more: 2 nested at most.
        assert depth(body) <= 3
        # Bodies inside the subtree start their own chain: at most max_seq statements.
        inner = [measure(s).longest_sequence for s in statements]
        assert max(inner) <= 4


def test_lelis_statement_slot() -> None:
    sampler = LelisSampler(seed=42)
    statements = [sampler.statement() for _ in range(4000)]
    expected = {k: p / 0.5 for k, p in LELIS_ROOT.items() if k != "seq"}
    assert_frequencies((_KIND[type(s)] for s in statements), expected)
    assert max(depth(s) for s in statements) == 2
    assert max(longest_sequence(s) for s in statements) <= 4
    # With max_depth 1 only the root may be a control structure.
    assert max(depth(sampler.statement(max_depth=1)) for _ in range(500)) == 1


def test_lelis_subtree_by_slot() -> None:
    sampler = LelisSampler(seed=43)
    for _ in range(200):
        sequence = sampler.subtree(Slot.SEQUENCE)
        assert isinstance(sequence, tuple) and len(sequence) >= 1
        assert isinstance(sampler.subtree(Slot.STATEMENT), (Action, While, Repeat, If, IfElse))
        assert isinstance(sampler.subtree(Slot.CONDITION), (Perception, Not))
        assert isinstance(sampler.subtree(Slot.PERCEPTION), Perception)
        count = sampler.subtree(Slot.COUNT)
        assert isinstance(count, int) and 0 <= count <= 19
    negated = [isinstance(sampler.condition(), Not) for _ in range(4000)]
    assert_frequencies(negated, {True: 0.1, False: 0.9})
    assert not any(isinstance(sampler.condition(allow_not=False), Not) for _ in range(500))


# --- Bad settings --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("max_depth", "max_seq"), [(0, 6), (4, 1), (True, 6), (4, 2.5), (51, 6), (4, 10_000)]
)
def test_lelis_bad_limits(max_depth: object, max_seq: object) -> None:
    with pytest.raises(KarelValueError, match="max_"):
        LelisSampler(seed=0).program(max_depth, max_seq)  # type: ignore[arg-type]
    with pytest.raises(KarelValueError, match="max_"):
        LelisSampler(seed=0).sequence(max_depth, max_seq)  # type: ignore[arg-type]


def test_dataset_bad_settings() -> None:
    with pytest.raises(KarelError):
        DatasetSampler("hprI", seed=0)
    with pytest.raises(KarelValueError, match="max_depth"):
        DatasetSampler(seed=0, max_depth=-1)
    with pytest.raises(KarelValueError, match="max_nesting"):
        DatasetSampler(seed=0, max_nesting=1.5)  # type: ignore[arg-type]
