"""Metrics: a hand table, and agreement with the lelis reference's own definitions.

The oracle below rebuilds a program the way lelis (prog_policies/base/dsl.py) parses it, with
sequences as right-leaning chains of binary `Concatenate` nodes, and measures it with lelis's
`get_max_depth`, `get_max_sequence` (search/stochastic_hill_climbing2.py) and `get_size`
(node sizes 1 except Program and Concatenate, node depths 1 for Program/While/Repeat/If/ITE).
It works on tokens, independently of our AST, and recurses (fine for the shallow test programs).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest
from hypothesis import given

from karel_lang import testing as kst
from karel_lang.ast import ComposedProgram, Program
from karel_lang.errors import KarelValueError
from karel_lang.metrics import (
    ProgramMetrics,
    depth,
    longest_sequence,
    measure,
    node_count,
    token_count,
)
from karel_lang.parser import parse, parse_composed
from karel_lang.printer import to_tokens
from karel_lang.samplers import DatasetSampler, LelisSampler

ACTIONS = {"move", "turnLeft", "turnRight", "pickMarker", "putMarker"}
FEATURES = {"frontIsClear", "leftIsClear", "rightIsClear", "markersPresent", "noMarkersPresent"}


@dataclass
class LelisNode:
    kind: str
    children: list[LelisNode] = field(default_factory=list)

    @property
    def node_depth(self) -> int:
        return 1 if self.kind in ("Program", "While", "Repeat", "If", "ITE") else 0

    @property
    def node_size(self) -> int:
        return 0 if self.kind in ("Program", "Concatenate") else 1


def _close(tokens: list[str], start: int, char: str) -> int:
    """Index of the bracket closing tokens[start] (== char + '(')."""
    level = 0
    for i in range(start, len(tokens)):
        if tokens[i] == char + "(":
            level += 1
        elif tokens[i] == char + ")":
            level -= 1
            if level == 0:
                return i
    raise AssertionError("unbalanced")


def lelis_tree(tokens: list[str]) -> LelisNode:
    """Like lelis's parse_str_list_to_node: a statement list becomes a Concatenate chain."""
    head = tokens[0]
    if head == "DEF":
        return LelisNode("Program", [lelis_tree(tokens[3:-1])])
    if head in FEATURES:
        return LelisNode("BoolFeature")
    if head == "not":
        return LelisNode("Not", [lelis_tree(tokens[2:-1])])
    if head in ACTIONS:
        node, end = LelisNode("Action"), 0
    elif head == "REPEAT":
        end = _close(tokens, 2, "r")
        node = LelisNode("Repeat", [LelisNode("ConstInt"), lelis_tree(tokens[3:end])])
    else:
        c_end = _close(tokens, 1, "c")
        cond = lelis_tree(tokens[2:c_end])
        if head == "IFELSE":
            i_end = _close(tokens, c_end + 1, "i")
            end = _close(tokens, i_end + 2, "e")
            then_body = lelis_tree(tokens[c_end + 2 : i_end])
            node = LelisNode("ITE", [cond, then_body, lelis_tree(tokens[i_end + 3 : end])])
        else:
            bracket = "w" if head == "WHILE" else "i"
            end = _close(tokens, c_end + 1, bracket)
            kind = "While" if head == "WHILE" else "If"
            node = LelisNode(kind, [cond, lelis_tree(tokens[c_end + 2 : end])])
    if end == len(tokens) - 1:
        return node
    return LelisNode("Concatenate", [node, lelis_tree(tokens[end + 1 :])])


def lelis_max_depth(node: LelisNode) -> int:
    return node.node_depth + max((lelis_max_depth(c) for c in node.children), default=0)


def lelis_max_sequence(node: LelisNode, current: int = 1, best: int = 0) -> int:
    current = current + 1 if node.kind == "Concatenate" else 1
    best = max(best, current)
    for child in node.children:
        best = max(best, lelis_max_sequence(child, current, best))
    return best


def lelis_size(node: LelisNode) -> int:
    return node.node_size + sum(lelis_size(c) for c in node.children)


def lelis_metrics(program: Program) -> ProgramMetrics:
    tokens = to_tokens(program)
    tree = lelis_tree(tokens)
    return ProgramMetrics(
        len(tokens), lelis_size(tree), lelis_max_depth(tree), lelis_max_sequence(tree)
    )


# (program, tokens, nodes, depth, longest sequence)
TABLE = [
    ("DEF run m( move m)", 5, 1, 1, 1),
    ("DEF run m( move turnLeft move m)", 7, 3, 1, 3),
    ("DEF run m( WHILE c( frontIsClear c) w( move w) m)", 11, 3, 2, 1),
    ("DEF run m( WHILE c( not c( frontIsClear c) c) w( move w) m)", 14, 4, 2, 1),
    ("DEF run m( REPEAT R=3 r( move turnLeft r) m)", 10, 4, 2, 2),
    (
        "DEF run m( move WHILE c( frontIsClear c) w( move turnLeft putMarker w) m)",
        14,
        6,
        2,
        3,
    ),
    (
        "DEF run m( IFELSE c( leftIsClear c) i( move i) ELSE e( turnLeft turnLeft e) m)",
        16,
        5,
        2,
        2,
    ),
    (
        "DEF run m( WHILE c( frontIsClear c) w( IF c( markersPresent c) i( REPEAT R=2 r( "
        "pickMarker r) i) w) move move m)",
        23,
        9,
        4,
        3,
    ),
]


@pytest.mark.parametrize(("text", "tokens", "nodes", "deep", "seq"), TABLE)
def test_table(text: str, tokens: int, nodes: int, deep: int, seq: int) -> None:
    program = parse(text)
    assert measure(program) == ProgramMetrics(tokens, nodes, deep, seq)
    assert token_count(program) == tokens
    assert node_count(program) == nodes
    assert depth(program) == deep
    assert longest_sequence(program) == seq
    assert measure(program) == lelis_metrics(program)


def test_statements_and_conditions() -> None:
    program = parse(
        "DEF run m( WHILE c( not c( frontIsClear c) c) w( IF c( leftIsClear c) i( move i) w) m)"
    )
    loop = program.body[0]
    assert measure(loop) == ProgramMetrics(16, 6, 2, 1)
    assert measure(loop.cond) == ProgramMetrics(4, 2, 0, 1)
    assert measure(loop.body[0].body[0]) == ProgramMetrics(1, 1, 0, 1)


def test_composed() -> None:
    composed = parse_composed(
        "DEF run m( move m) DEF run m( WHILE c( frontIsClear c) w( move move w) m)"
    )
    assert isinstance(composed, ComposedProgram)
    assert measure(composed) == ProgramMetrics(5 + 12, 1 + 4, 2, 2)


def test_text_is_refused() -> None:
    with pytest.raises(KarelValueError, match="parse program text first"):
        measure("DEF run m( move m)")  # type: ignore[arg-type]


@given(kst.programs(max_depth=5, max_body=4))
def test_agrees_with_lelis_definitions_on_strategy_programs(program: Program) -> None:
    assert measure(program) == lelis_metrics(program)


def test_agrees_with_lelis_definitions_on_sampled_programs() -> None:
    lelis = LelisSampler(seed=11)
    dataset = DatasetSampler("leaps", seed=12)
    for _ in range(150):
        for program in (lelis.program(), dataset.program()):
            assert measure(program) == lelis_metrics(program)
