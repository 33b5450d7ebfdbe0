"""HPRL's rewrite and filter rules (SPEC §4) on hand-made cases and against the token-level
rules as the reference generator states them."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from karel_lang import parse
from karel_lang import testing as kst
from karel_lang.printer import to_line, to_tokens
from karel_lang.samplers import DatasetSampler
from synth.dataset.rules import (
    cancel_contradictions,
    has_contradiction,
    has_forbidden_body,
    has_repeat,
    longest_repeat,
)

_PAIRS = {
    ("turnLeft", "turnRight"),
    ("turnRight", "turnLeft"),
    ("pickMarker", "putMarker"),
    ("putMarker", "pickMarker"),
}


def _reference_merge(tokens: list[str]) -> list[str]:
    """The reference's `merge_turnLR_pickput`, restated: delete the first token of the leftmost
    contradictory pair, then start over."""
    while True:
        for i in range(len(tokens) - 1):
            if (tokens[i], tokens[i + 1]) in _PAIRS:
                tokens = tokens[:i] + tokens[i + 1 :]
                break
        else:
            return tokens


def _reference_longest(tokens: list[object]) -> int:
    """The reference's `find_longest_common_seq`: longest common prefix of two suffixes."""
    longest = 0
    for i in range(len(tokens)):
        for j in range(i + 1, len(tokens)):
            n = 0
            while j + n < len(tokens) and tokens[i + n] == tokens[j + n]:
                n += 1
            longest = max(longest, n)
    return longest


def _body(text: str) -> str:
    return to_line(cancel_contradictions(parse(f"DEF run m( {text} m)")))[len("DEF run m( ") : -3]


@pytest.mark.parametrize(
    ("before", "after"),
    [
        ("turnLeft turnRight", "turnRight"),
        ("turnRight turnLeft", "turnLeft"),
        ("pickMarker putMarker", "putMarker"),
        ("putMarker pickMarker", "pickMarker"),
        # rescan: the survivor pairs with its new left neighbour
        ("turnRight turnLeft turnRight", "turnRight"),
        ("pickMarker putMarker pickMarker putMarker", "putMarker"),
        ("move turnLeft turnRight move", "move turnRight move"),
        ("turnLeft turnLeft turnRight turnRight", "turnRight turnRight"),
        # not pairs: same direction, or other actions between
        ("turnLeft turnLeft", "turnLeft turnLeft"),
        ("turnLeft move turnRight", "turnLeft move turnRight"),
        ("putMarker putMarker", "putMarker putMarker"),
        # tokens of different bodies are never adjacent
        ("IF c( markersPresent c) i( turnLeft i) turnRight", None),
        ("turnLeft REPEAT R=2 r( turnRight r)", None),
        # inside bodies, each on its own
        (
            "WHILE c( frontIsClear c) w( putMarker pickMarker w) turnLeft turnRight",
            "WHILE c( frontIsClear c) w( pickMarker w) turnRight",
        ),
        (
            "IFELSE c( markersPresent c) i( turnRight turnLeft i) ELSE e( pickMarker putMarker e)",
            "IFELSE c( markersPresent c) i( turnLeft i) ELSE e( putMarker e)",
        ),
    ],
)  # fmt: skip
def test_contradictory_pairs_hand_made(before: str, after: str | None) -> None:
    after = before if after is None else after  # None: unchanged
    assert _body(before) == after
    tokens = before.split()
    assert " ".join(_reference_merge(tokens)) == after
    assert has_contradiction(tokens) == (before != after)


def test_rewrite_keeps_unchanged_programs_identical() -> None:
    program = parse("DEF run m( WHILE c( frontIsClear c) w( move turnLeft w) m)")
    assert cancel_contradictions(program) is program


def test_rewrite_matches_token_rule_on_sampled_programs() -> None:
    sampler = DatasetSampler("hprl", seed=7)
    changed = 0
    for _ in range(3000):
        program = sampler.program()
        tokens = to_tokens(program)
        expected = _reference_merge(tokens)
        assert to_tokens(cancel_contradictions(program)) == expected
        changed += expected != tokens
    assert changed > 100  # the sample exercised the rule


@given(kst.programs(max_depth=3, min_count=2, max_count=5))
def test_rewrite_matches_token_rule_on_any_program(program) -> None:
    assert to_tokens(cancel_contradictions(program)) == _reference_merge(to_tokens(program))


@pytest.mark.parametrize(
    ("text", "forbidden"),
    [
        ("WHILE c( frontIsClear c) w( putMarker w)", True),
        ("WHILE c( not c( markersPresent c) c) w( pickMarker w)", True),
        ("move WHILE c( frontIsClear c) w( putMarker move w)", False),
        ("WHILE c( frontIsClear c) w( move putMarker w)", False),
        ("IF c( frontIsClear c) i( putMarker i)", False),
        ("REPEAT R=3 r( pickMarker r)", False),
        ("WHILE c( frontIsClear c) w( WHILE c( leftIsClear c) w( pickMarker w) w)", True),
    ],
)
def test_forbidden_while_bodies(text: str, forbidden: bool) -> None:
    assert has_forbidden_body(to_tokens(parse(f"DEF run m( {text} m)"))) is forbidden


@pytest.mark.parametrize(
    ("tokens", "longest"),
    [
        ("a b c d", 0),
        ("a b a", 1),
        ("a a a a a a a a a", 8),  # overlapping occurrences count
        ("a a a a a a a a a a", 9),
        ("x 1 2 3 4 5 6 7 8 y 1 2 3 4 5 6 7 8", 8),
        ("x 1 2 3 4 5 6 7 8 9 y 1 2 3 4 5 6 7 8 9", 9),
    ],
)
def test_longest_repeat_hand_made(tokens: str, longest: int) -> None:
    items = tokens.split()
    assert longest_repeat(items) == longest == _reference_longest(items)
    ids = bytes(ord(t[0]) for t in items)
    assert has_repeat(ids, 9) is (longest >= 9)


def test_repeat_filter_on_a_program() -> None:
    # `move turnLeft` five times: the 10-token run repeats 8 tokens later (overlapping).
    text = "DEF run m( " + "move turnLeft " * 5 + "m)"
    tokens = to_tokens(parse(text))
    assert longest_repeat(tokens) == 8
    text9 = "DEF run m( " + "move turnLeft " * 6 + "m)"
    assert longest_repeat(to_tokens(parse(text9))) == 10


@given(st.lists(st.integers(0, 3), max_size=40), st.integers(1, 12))
def test_has_repeat_agrees_with_longest_repeat(ids: list[int], length: int) -> None:
    assert longest_repeat(ids) == _reference_longest(ids)
    assert has_repeat(bytes(ids), length) is (longest_repeat(ids) >= length)
