"""Loading `grammars/karel.lark`, the single source of truth of the DSL, and reading it.

The grammar ships inside the installed package (`karel_lang/grammars/karel.lark`, see
pyproject.toml); in a source checkout it is read from the top-level `grammars/` folder.

This module reads the grammar only (its terminals, its LALR analysis); it imports nothing else
of the package, so everything built from the grammar (the lexer, the AST builder, the parser,
the masks, the vocabularies) can import it.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path

import lark

__all__ = [
    "COUNT_TERMINAL",
    "GRAMMAR_VERSION",
    "Terminal",
    "analysis_parser",
    "count_of",
    "grammar_text",
    "terminals",
]

# The terminal that carries a repeat count (`R=n`); all other terminals are fixed strings.
COUNT_TERMINAL = "COUNT"
_COUNT_RE = re.compile(r"R=(\d+)")


@dataclass(frozen=True, slots=True)
class Terminal:
    """One terminal of the grammar: its name, and its text (None for the COUNT pattern)."""

    name: str
    text: str | None


@cache
def grammar_text() -> str:
    """The text of karel.lark, from the installed package or else from the source checkout."""
    packaged = resources.files("karel_lang").joinpath("grammars/karel.lark")
    if packaged.is_file():
        return packaged.read_text(encoding="utf-8")
    checkout = Path(__file__).resolve().parent.parent / "grammars" / "karel.lark"
    return checkout.read_text(encoding="utf-8")


@cache
def analysis_parser() -> lark.Lark:
    """The grammar's strict LALR parser with lark's defaults, for reading its terminals, rules
    and LALR table (the parser that builds ASTs is `karel_lang.parser`'s)."""
    return lark.Lark(grammar_text(), parser="lalr", strict=True, start=["program", "composed"])


@cache
def terminals() -> tuple[Terminal, ...]:
    """The grammar's terminals in declaration order (which is vocabulary order, SPEC §1.2)."""
    out = []
    for term in analysis_parser().terminals:
        pattern = term.pattern
        text = pattern.value if isinstance(pattern, lark.lexer.PatternStr) else None
        if text is None and term.name != COUNT_TERMINAL:
            raise RuntimeError(f"karel.lark: terminal {term.name} must be a plain string")
        out.append(Terminal(term.name, text))
    return tuple(out)


def count_of(word: str) -> int | None:
    """The repeat count of a token `R=n` if `word` matches the grammar's COUNT terminal."""
    pattern = next(t for t in analysis_parser().terminals if t.name == COUNT_TERMINAL).pattern
    if re.fullmatch(pattern.to_regexp(), word):
        match = _COUNT_RE.fullmatch(word)
        assert match is not None
        return int(match.group(1))
    return None


def _grammar_version() -> str:
    # Comments and blank lines do not change the language, so they do not change the version.
    lines = [line.split("//", 1)[0].strip() for line in grammar_text().splitlines()]
    body = "\n".join(line for line in lines if line)
    return hashlib.sha256(body.encode("utf-8")).hexdigest()[:12]


# Checkpoints and datasets record this, so a model trained on another grammar is refused.
GRAMMAR_VERSION = _grammar_version()
