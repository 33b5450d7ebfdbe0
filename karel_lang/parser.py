"""Parsing Karel program text into the AST, with errors that point at the input.

Tokens are whitespace-separated words (the LEAPS format); layout is free, so the one-line form
and the indented form of the paper's figures both parse. The parser is lark's strict LALR parser
of `grammars/karel.lark`; the AST is built by callbacks at each reduction, so parsing is
iterative and deep nesting never hits Python's recursion limit.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from functools import cache

import lark
from lark.exceptions import UnexpectedInput, UnexpectedToken

from karel_lang.ast import (
    Action,
    ActionKind,
    ComposedProgram,
    If,
    IfElse,
    Not,
    Perception,
    PerceptionKind,
    Program,
    Repeat,
    While,
)
from karel_lang.errors import KarelSyntaxError, KarelValueError
from karel_lang.grammar import COUNT_TERMINAL, count_of, lark_parser, terminals

__all__ = ["parse", "parse_any", "parse_composed", "token_words"]

_WORD = re.compile(r"\S+")
_END = "$END"


@cache
def _text_to_terminal() -> dict[str, str]:
    return {t.text: t.name for t in terminals() if t.text is not None}


def _terminal_display(name: str) -> str:
    """How a terminal is shown in messages: its text, `R=n` for counts, `end of input`."""
    if name == _END:
        return "end of input"
    if name == COUNT_TERMINAL:
        return "R=<0..19>"
    for term in terminals():
        if term.name == name:
            return repr(term.text)
    return name


class _UnknownWord(Exception):
    def __init__(self, word: str, position: int) -> None:
        super().__init__(word)
        self.word = word
        self.position = position


def _classify(word: str) -> str | None:
    name = _text_to_terminal().get(word)
    if name is None and count_of(word) is not None:
        name = COUNT_TERMINAL
    return name


class _WhitespaceLexer(lark.lexer.Lexer):
    """Splits the text at whitespace and maps each word to its terminal by exact match."""

    def __init__(self, lexer_conf: object) -> None:
        pass

    def lex(self, data: str) -> Iterator[lark.Token]:  # type: ignore[override]
        for match in _WORD.finditer(data):
            word = match.group()
            name = _classify(word)
            if name is None:
                raise _UnknownWord(word, match.start())
            yield lark.Token(name, word, start_pos=match.start())


def _not_token(items: list[object]) -> list[object]:
    return [item for item in items if not isinstance(item, lark.Token)]


class _AstBuilder(lark.Transformer):
    """Builds AST nodes at each LALR reduction (one method per grammar rule)."""

    def program(self, items: list[object]) -> Program:
        (body,) = _not_token(items)
        return Program(body)  # type: ignore[arg-type]

    def composed(self, items: list[object]) -> ComposedProgram:
        return ComposedProgram(tuple(items))  # type: ignore[arg-type]

    def stmts(self, items: list[object]) -> tuple[object, ...]:
        return tuple(items)

    def while_stmt(self, items: list[object]) -> While:
        cond, body = _not_token(items)
        return While(cond, body)  # type: ignore[arg-type]

    def repeat_stmt(self, items: list[object]) -> Repeat:
        count = next(t for t in items if isinstance(t, lark.Token) and t.type == COUNT_TERMINAL)
        (body,) = _not_token(items)
        value = count_of(str(count))
        assert value is not None
        return Repeat(value, body)  # type: ignore[arg-type]

    def if_stmt(self, items: list[object]) -> If:
        cond, body = _not_token(items)
        return If(cond, body)  # type: ignore[arg-type]

    def ifelse_stmt(self, items: list[object]) -> IfElse:
        cond, then_body, else_body = _not_token(items)
        return IfElse(cond, then_body, else_body)  # type: ignore[arg-type]

    def negation(self, items: list[object]) -> Not:
        (perception,) = _not_token(items)
        return Not(perception)  # type: ignore[arg-type]

    def action(self, items: list[lark.Token]) -> Action:
        return Action(ActionKind(str(items[0])))

    def perception(self, items: list[lark.Token]) -> Perception:
        return Perception(PerceptionKind(str(items[0])))


def _line_col(text: str, position: int) -> tuple[int, int]:
    line = text.count("\n", 0, position) + 1
    column = position - (text.rfind("\n", 0, position) + 1) + 1
    return line, column


def _shown_word(word: str) -> str:
    """A word as messages quote it: repr, clipped to 40 characters."""
    if len(word) <= 40:
        return repr(word)
    return f"{word[:37]!r}... ({len(word)} characters)"


def _caret_context(text: str, position: int, width: int) -> str:
    """The offending line (clipped to 80 columns around the error) with a caret under it."""
    start = text.rfind("\n", 0, position) + 1
    end = text.find("\n", position)
    end = len(text) if end < 0 else end
    left = max(start, position - 40)
    # A huge offending word is clipped too, so a message never grows with the input.
    right = min(end, max(position + min(width, 40), left + 80))
    prefix = "..." if left > start else ""
    suffix = "..." if right < end else ""
    # One printable character per input character keeps the caret aligned and the terminal sane.
    shown = "".join(c if c.isprintable() else " " if c.isspace() else "?" for c in text[left:right])
    snippet = prefix + shown + suffix
    caret = " " * (len(prefix) + position - left) + "^" * max(1, min(width, right - position))
    return f"    {snippet}\n    {caret}"


def _error(
    text: str,
    position: int,
    token: str | None,
    expected: set[str],
    filename: str | None,
    note: str = "",
) -> KarelSyntaxError:
    order = {t.name: i for i, t in enumerate(terminals())}
    names = sorted(expected, key=lambda name: order.get(name, len(order)))
    shown = tuple(_terminal_display(name) for name in names)
    found = "end of input" if token is None else _shown_word(token)
    if len(shown) == 1:
        wanted = shown[0]
    elif shown:
        wanted = "one of " + ", ".join(shown)
    else:
        wanted = "nothing more"
    message = f"{note}expected {wanted}, found {found}"
    line, column = _line_col(text, position)
    width = len(token) if token else 1
    return KarelSyntaxError(
        message,
        line=line,
        column=column,
        token=token,
        expected=shown,
        context=_caret_context(text, position, width),
        filename=filename,
    )


def _expected_before(text: str, position: int, start: str) -> set[str]:
    """The terminals the parser accepts after the words that precede `position`."""
    interactive = lark_parser().parse_interactive("", start=start)
    for match in _WORD.finditer(text, 0, position):
        name = _classify(match.group())
        assert name is not None
        interactive.feed_token(lark.Token(name, match.group()))
    return set(interactive.accepts())


def _parse(text: str, start: str, filename: str | None) -> object:
    if not isinstance(text, str):
        raise KarelValueError(f"parse() takes program text (str), got {type(text).__name__}")
    try:
        return lark_parser().parse(text, start=start)
    except _UnknownWord as unknown:
        expected = _expected_before(text, unknown.position, start)
        note = f"unknown token {_shown_word(unknown.word)}; "
        raise _error(text, unknown.position, unknown.word, expected, filename, note) from None
    except UnexpectedToken as unexpected:
        token = unexpected.token
        at_end = token.type == _END
        position = len(text.rstrip()) if at_end else token.start_pos
        expected = set(unexpected.interactive_parser.accepts())
        if not expected:
            # LALR may reduce on the lookahead before it fails (`m)` then `DEF`, which only the
            # composed form accepts), ending in a state without shifts: ask afresh instead.
            expected = _expected_before(text, position, start)
        note = ""
        if start == "program" and not at_end and str(token) == "DEF":
            note = "parse() reads one program (parse_composed or parse_any read several); "
        found = None if at_end else str(token)
        raise _error(text, position, found, expected, filename, note) from None
    except UnexpectedInput as unexpected:  # any other lark input error: report, never leak
        position = getattr(unexpected, "pos_in_stream", 0) or 0
        raise _error(text, position, None, set(), filename) from None


def parse(text: str, *, filename: str | None = None) -> Program:
    """Parse one program `DEF run m( ... m)`; raises `KarelSyntaxError` on invalid text."""
    return _parse(text, "program", filename)  # type: ignore[return-value]


def parse_composed(text: str, *, filename: str | None = None) -> ComposedProgram:
    """Parse one or more programs in sequence (HPRL's composed form) as a `ComposedProgram`."""
    return _parse(text, "composed", filename)  # type: ignore[return-value]


def parse_any(text: str, *, filename: str | None = None) -> Program | ComposedProgram:
    """A `Program` when the text holds one program, a `ComposedProgram` when it holds several."""
    composed = parse_composed(text, filename=filename)
    return composed.programs[0] if len(composed.programs) == 1 else composed


def token_words(text: str) -> list[str]:
    """The whitespace-separated words of a program text."""
    return _WORD.findall(text)
