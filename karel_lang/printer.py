"""Printing programs: the canonical one-line form and the indented form of the paper's figures.

The one-line form is exactly what the reference parsers accept: tokens joined by single spaces.
Both forms parse back to the same AST (`parse(to_line(p)) == p`, `parse(to_indented(p)) == p`).
"""

from __future__ import annotations

from typing import Any

from karel_lang.ast import Action, ComposedProgram, Node, Not, Perception, Program, Repeat
from karel_lang.visitor import Visitor

__all__ = ["to_indented", "to_line", "to_tokens"]

_INDENT = "    "


class _TokenPrinter(Visitor[list[str]]):
    """Each node becomes its list of tokens."""

    def visit_Action(self, node: Action) -> list[str]:
        return [node.kind.value]

    def visit_Perception(self, node: Perception) -> list[str]:
        return [node.kind.value]

    def visit_Not(self, node: Not, perception: list[str]) -> list[str]:
        return ["not", "c(", *perception, "c)"]

    def visit_While(self, node: Any, cond: list[str], body: tuple[list[str], ...]) -> list[str]:
        return ["WHILE", "c(", *cond, "c)", "w(", *_join(body), "w)"]

    def visit_Repeat(self, node: Repeat, body: tuple[list[str], ...]) -> list[str]:
        return ["REPEAT", f"R={node.count}", "r(", *_join(body), "r)"]

    def visit_If(self, node: Any, cond: list[str], body: tuple[list[str], ...]) -> list[str]:
        return ["IF", "c(", *cond, "c)", "i(", *_join(body), "i)"]

    def visit_IfElse(
        self,
        node: Any,
        cond: list[str],
        then_body: tuple[list[str], ...],
        else_body: tuple[list[str], ...],
    ) -> list[str]:
        return [
            "IFELSE", "c(", *cond, "c)", "i(", *_join(then_body), "i)",
            "ELSE", "e(", *_join(else_body), "e)",
        ]  # fmt: skip

    def visit_Program(self, node: Program, body: tuple[list[str], ...]) -> list[str]:
        return ["DEF", "run", "m(", *_join(body), "m)"]

    def visit_ComposedProgram(
        self, node: ComposedProgram, programs: tuple[list[str], ...]
    ) -> list[str]:
        return _join(programs)


def _join(parts: tuple[list[str], ...]) -> list[str]:
    return [token for part in parts for token in part]


class _IndentPrinter(Visitor[list[str]]):
    """Each statement becomes its lines (unindented); bodies are indented by their parent."""

    def _cond(self, node: Any) -> str:
        return " ".join(_TokenPrinter().visit(node.cond))

    def visit_Action(self, node: Action) -> list[str]:
        return [node.kind.value]

    def visit_Perception(self, node: Perception) -> list[str]:
        return []  # conditions are printed inline by their statement

    def visit_Not(self, node: Not, perception: list[str]) -> list[str]:
        return []

    def visit_While(self, node: Any, cond: list[str], body: tuple[list[str], ...]) -> list[str]:
        return [f"WHILE c( {self._cond(node)} c) w(", *_indent(body), "w)"]

    def visit_Repeat(self, node: Repeat, body: tuple[list[str], ...]) -> list[str]:
        return [f"REPEAT R={node.count} r(", *_indent(body), "r)"]

    def visit_If(self, node: Any, cond: list[str], body: tuple[list[str], ...]) -> list[str]:
        return [f"IF c( {self._cond(node)} c) i(", *_indent(body), "i)"]

    def visit_IfElse(
        self,
        node: Any,
        cond: list[str],
        then_body: tuple[list[str], ...],
        else_body: tuple[list[str], ...],
    ) -> list[str]:
        return [
            f"IFELSE c( {self._cond(node)} c) i(",
            *_indent(then_body),
            "i)",
            "ELSE e(",
            *_indent(else_body),
            "e)",
        ]

    def visit_Program(self, node: Program, body: tuple[list[str], ...]) -> list[str]:
        return ["DEF run m(", *_indent(body), "m)"]

    def visit_ComposedProgram(
        self, node: ComposedProgram, programs: tuple[list[str], ...]
    ) -> list[str]:
        return _join(programs)


def _indent(parts: tuple[list[str], ...]) -> list[str]:
    return [_INDENT + line for part in parts for line in part]


def to_tokens(node: Node) -> list[str]:
    """The tokens of `node` (a program, statement or condition), in order."""
    return _TokenPrinter().visit(node)


def to_line(node: Node) -> str:
    """The canonical one-line form: tokens separated by single spaces."""
    return " ".join(to_tokens(node))


def to_indented(node: Node) -> str:
    """The indented human form (4 spaces per level), one statement or bracket per line."""
    if isinstance(node, (Perception, Not)):
        return to_line(node)
    return "\n".join(_IndentPrinter().visit(node)) + "\n"
