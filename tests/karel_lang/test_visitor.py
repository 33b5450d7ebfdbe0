"""The traversal mechanism: children, replace, iter_nodes, Visitor dispatch, Transformer."""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import given

from karel_lang import testing as kst
from karel_lang.ast import (
    Action,
    ActionKind,
    ComposedProgram,
    IfElse,
    Node,
    Not,
    Perception,
    PerceptionKind,
    Program,
    While,
)
from karel_lang.errors import KarelValueError
from karel_lang.parser import parse, parse_composed
from karel_lang.printer import to_line, to_tokens
from karel_lang.visitor import Transformer, Visitor, children, iter_nodes, replace

PROGRAM = parse(
    "DEF run m( WHILE c( not c( frontIsClear c) c) w( turnLeft w) "
    "IFELSE c( markersPresent c) i( pickMarker move i) ELSE e( REPEAT R=2 r( putMarker r) e) m)"
)


def test_children_in_field_order() -> None:
    loop, branch = PROGRAM.body
    assert children(PROGRAM) == (loop, branch)
    assert children(loop) == (loop.cond, *loop.body)
    assert children(loop.cond) == (Perception(PerceptionKind.FRONT_IS_CLEAR),)
    assert children(branch) == (branch.cond, *branch.then_body, *branch.else_body)
    assert children(branch.else_body[0]) == branch.else_body[0].body  # counts are no nodes
    assert children(Action(ActionKind.MOVE)) == ()


def test_iter_nodes_is_preorder() -> None:
    kinds = [type(n).__name__ for n in iter_nodes(PROGRAM)]
    assert kinds == [
        "Program",
        "While",
        "Not",
        "Perception",
        "Action",
        "IfElse",
        "Perception",
        "Action",
        "Action",
        "Repeat",
        "Action",
    ]


def test_replace_validates() -> None:
    loop = PROGRAM.body[0]
    assert replace(loop, body=[Action(ActionKind.MOVE)]).body == (Action(ActionKind.MOVE),)
    with pytest.raises(KarelValueError, match="empty"):
        replace(loop, body=())
    with pytest.raises(KarelValueError, match="fields are cond, body"):
        replace(loop, then_body=())
    with pytest.raises(KarelValueError, match="Repeat count"):
        replace(PROGRAM.body[1].else_body[0], count=20)
    with pytest.raises(KarelValueError, match="negation does not nest"):
        replace(loop.cond, perception=loop.cond)


class Recorder(Visitor[str]):
    """Records what each handler receives: single results vs tuples per field."""

    def visit_Action(self, node: Action) -> str:
        return node.kind.value

    def visit_Perception(self, node: Perception) -> str:
        return node.kind.value

    def visit_IfElse(self, node: IfElse, cond: str, then: tuple[str, ...], other: Any) -> str:
        assert isinstance(cond, str) and isinstance(then, tuple) and isinstance(other, tuple)
        return f"ifelse[{cond}|{','.join(then)}|{','.join(other)}]"

    def generic_visit(self, node: Node, *fields: Any) -> str:
        parts = [",".join(f) if isinstance(f, tuple) else f for f in fields]
        return f"{type(node).__name__.lower()}[{'|'.join(parts)}]"


def test_visitor_dispatch_and_field_grouping() -> None:
    assert Recorder().visit(PROGRAM) == (
        "program[while[not[frontIsClear]|turnLeft],"
        "ifelse[markersPresent|pickMarker,move|repeat[putMarker]]]"
    )
    composed = parse_composed("DEF run m( move m) DEF run m( turnLeft m)")
    assert Recorder().visit(composed) == "composedprogram[program[move],program[turnLeft]]"
    assert Recorder().visit(Perception(PerceptionKind.LEFT_IS_CLEAR)) == "leftIsClear"


def test_visitor_without_a_handler() -> None:
    class Empty(Visitor[int]):
        pass

    with pytest.raises(NotImplementedError, match="visit_Action"):
        Empty().visit(Action(ActionKind.MOVE))


class CountTokens(Visitor[int]):
    def visit_Action(self, node: Action) -> int:
        return 1

    def visit_Perception(self, node: Perception) -> int:
        return 1

    def generic_visit(self, node: Node, *fields: Any) -> int:
        # Every node kind's punctuation, plus its children's tokens.
        extra = {
            "Not": 3,
            "While": 5,
            "Repeat": 4,
            "If": 5,
            "IfElse": 8,
            "Program": 4,
            "ComposedProgram": 0,
        }[type(node).__name__]
        return extra + sum(sum(f) if isinstance(f, tuple) else f for f in fields)


@given(kst.composed_programs())
def test_visitor_agrees_with_the_printer(composed: ComposedProgram) -> None:
    assert CountTokens().visit(composed) == len(to_tokens(composed))
    assert sum(1 for _ in iter_nodes(composed)) == 1 + sum(
        sum(1 for _ in iter_nodes(p)) for p in composed.programs
    )


def test_transformer_identity_and_sharing() -> None:
    assert Transformer().visit(PROGRAM) is PROGRAM

    class NegateWhile(Transformer):
        def visit_While(self, node: While, cond: Any, body: Any) -> Node:
            rebuilt = self.generic_visit(node, cond, body)
            inner = rebuilt.cond.perception if isinstance(rebuilt.cond, Not) else Not(rebuilt.cond)
            return replace(rebuilt, cond=inner)

    changed = NegateWhile().visit(PROGRAM)
    assert to_line(changed) == to_line(PROGRAM).replace(
        "WHILE c( not c( frontIsClear c) c)", "WHILE c( frontIsClear c)"
    )
    # The untouched IFELSE is the very same object.
    assert changed.body[1] is PROGRAM.body[1]


@given(kst.programs())
def test_transformer_rewrites_every_action(program: Program) -> None:
    class AllMoves(Transformer):
        def visit_Action(self, node: Action) -> Node:
            return Action(ActionKind.MOVE)

    moved = AllMoves().visit(program)
    expected = [
        "move" if word in ("turnLeft", "turnRight", "pickMarker", "putMarker") else word
        for word in to_tokens(program)
    ]
    assert to_tokens(moved) == expected
    # Nodes without actions below them are reused, not rebuilt.
    for old, new in zip(iter_nodes(program), iter_nodes(moved), strict=True):
        if not any(isinstance(n, Action) for n in iter_nodes(old)):
            assert new is old
