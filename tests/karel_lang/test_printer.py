"""Printer: parse(print(p)) == p in both styles over the AST strategies, and the layouts' shape."""

from __future__ import annotations

import re

from hypothesis import given

from karel_lang import testing as kst
from karel_lang.ast import (
    Action,
    ActionKind,
    ComposedProgram,
    Not,
    Perception,
    PerceptionKind,
    Program,
    Stmt,
    While,
)
from karel_lang.parser import parse, parse_any, parse_composed
from karel_lang.printer import to_indented, to_line, to_tokens


@given(kst.programs())
def test_round_trip_line(program: Program) -> None:
    assert parse(to_line(program)) == program


@given(kst.programs())
def test_round_trip_indented(program: Program) -> None:
    assert parse(to_indented(program)) == program


@given(kst.programs(max_depth=3, min_count=2, max_count=5))
def test_round_trip_hprl_counts(program: Program) -> None:
    text = to_line(program)
    assert parse(text) == program
    assert all(int(n) in range(2, 6) for n in re.findall(r"R=(\d+)", text))


@given(kst.composed_programs())
def test_round_trip_composed(composed: ComposedProgram) -> None:
    assert parse_composed(to_line(composed)) == composed
    assert parse_composed(to_indented(composed)) == composed
    expected = composed.programs[0] if len(composed.programs) == 1 else composed
    assert parse_any(to_indented(composed)) == expected


@given(kst.programs())
def test_line_form_is_single_spaced_tokens(program: Program) -> None:
    text = to_line(program)
    assert text == " ".join(to_tokens(program))
    assert "  " not in text and "\n" not in text
    assert text.startswith("DEF run m( ") and text.endswith(" m)")
    assert str(program) == text


@given(kst.programs())
def test_indented_form_shape(program: Program) -> None:
    text = to_indented(program)
    assert text.endswith("m)\n")
    lines = text.splitlines()
    assert lines[0] == "DEF run m(" and lines[-1] == "m)"
    level = 0
    for line in lines:
        stripped = line.lstrip(" ")
        indent = len(line) - len(stripped)
        assert indent % 4 == 0 and stripped == stripped.rstrip()
        if stripped in ("w)", "r)", "i)", "e)", "m)"):
            level -= 1
        assert indent == 4 * level, line
        if stripped.endswith(("w(", "r(", "i(", "e(", "m(")):
            level += 1
    assert level == 0
    # Same tokens as the line form, just laid out.
    assert text.split() == to_tokens(program)


@given(kst.statements())
def test_statements_print_as_their_tokens(statement: Stmt) -> None:
    tokens = to_tokens(statement)
    assert to_line(statement) == " ".join(tokens)
    # Wrapped in a program, the statement parses back.
    assert parse("DEF run m( " + to_line(statement) + " m)") == Program((statement,))
    assert to_indented(statement).split() == tokens


def test_conditions() -> None:
    front = Perception(PerceptionKind.FRONT_IS_CLEAR)
    assert to_tokens(front) == ["frontIsClear"]
    assert to_line(Not(front)) == "not c( frontIsClear c)"
    assert to_indented(Not(front)) == "not c( frontIsClear c)"
    loop = While(Not(front), (Action(ActionKind.TURN_LEFT),))
    assert to_indented(loop) == "WHILE c( not c( frontIsClear c) c) w(\n    turnLeft\nw)\n"
