"""Splitting program text into the grammar's terminals.

Tokens are whitespace-separated words (the LEAPS format) and each word is one terminal of
`grammars/karel.lark`, matched exactly: its fixed text, or the COUNT pattern (`R=n`). The lark
parser reads words through `WhitespaceLexer`; the fast path (`karel_lang.lalr`) reads them as
small integer *word codes*, one per word the grammar accepts, so a lexed program is a byte
string that the compiled LALR loop can take without any Python objects; `byte_lexicon` lets
that loop read ASCII program text itself.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache

import lark
import numpy as np

from karel_lang.grammar import COUNT_TERMINAL, count_of, terminals

__all__ = [
    "COMMENT",
    "LEXICON_SLOTS",
    "WORD",
    "ByteLexicon",
    "UnknownWord",
    "WhitespaceLexer",
    "WordCodes",
    "blank_comments",
    "byte_lexicon",
    "terminal_of_word",
    "word_codes",
    "word_hash",
]

WORD = re.compile(r"\S+")
"""One token: a maximal run of non-whitespace characters."""

COMMENT = re.compile(r"#[^\n]*")
"""A comment: `#` to the end of its line (as in `.kworld` files); not part of the program."""


def blank_comments(text: str) -> str:
    """`text` with every comment replaced by as many spaces, so that what remains lexes as
    the program alone and every position (line, column) stays where it was."""
    if "#" not in text:
        return text
    return COMMENT.sub(lambda match: " " * len(match.group()), text)


# The repeat counts the COUNT terminal can spell are looked up by trying every `R=n` up to this
# bound; the word-code table holds exactly the ones the grammar's pattern accepts.
_COUNT_SEARCH = 100


class UnknownWord(Exception):
    """A word that is no terminal of the grammar, at character `position` of the text."""

    def __init__(self, word: str, position: int) -> None:
        super().__init__(word)
        self.word = word
        self.position = position


@cache
def _fixed_words() -> dict[str, str]:
    return {t.text: t.name for t in terminals() if t.text is not None}


def terminal_of_word(word: str) -> str | None:
    """The name of the terminal `word` is (COUNT for `R=n`), or None if it is none."""
    name = _fixed_words().get(word)
    if name is None and count_of(word) is not None:
        name = COUNT_TERMINAL
    return name


class WhitespaceLexer(lark.lexer.Lexer):
    """Lark's lexer for the grammar: words at whitespace, each mapped to its terminal."""

    def __init__(self, lexer_conf: object) -> None:
        pass

    def lex(self, data: str) -> Iterator[lark.Token]:  # type: ignore[override]
        for match in WORD.finditer(data):
            word = match.group()
            name = terminal_of_word(word)
            if name is None:
                raise UnknownWord(word, match.start())
            yield lark.Token(name, word, start_pos=match.start())


@dataclass(frozen=True, slots=True, eq=False)
class WordCodes:
    """Every word the grammar accepts, numbered: the fast path's input alphabet.

    Code `c` stands for `words[c]`, which is terminal `terminal[c]` (its index in
    `terminals()`) with repeat count `count[c]` (-1 for words other than `R=n`).
    """

    words: tuple[str, ...]
    code_of: dict[str, int]
    """Word -> code; a word missing here is not a terminal (the fast path then gives up)."""
    terminal: tuple[int, ...]
    count: tuple[int, ...]


@cache
def word_codes() -> WordCodes:
    """The grammar's words in terminal order, COUNT expanded to the counts its pattern takes."""
    words: list[str] = []
    terminal: list[int] = []
    count: list[int] = []
    for index, term in enumerate(terminals()):
        if term.name == COUNT_TERMINAL:
            spelled = [(f"R={n}", n) for n in range(_COUNT_SEARCH) if count_of(f"R={n}") == n]
        else:
            assert term.text is not None
            spelled = [(term.text, -1)]
        for word, value in spelled:
            words.append(word)
            terminal.append(index)
            count.append(value)
    if len(words) > 255:  # codes travel as bytes
        raise RuntimeError("karel.lark: more than 255 words; widen the fast path's word codes")
    return WordCodes(
        tuple(words), {w: i for i, w in enumerate(words)}, tuple(terminal), tuple(count)
    )


# The byte lexicon: an open-addressing table of the words' byte strings, so a compiled loop can
# look a word up by hashing its bytes (`karel_lang.fastpath`). A power of two well above the
# number of words keeps probe chains short.
LEXICON_SLOTS = 256


def word_hash(data: bytes) -> int:
    """The lexicon's hash of a word's bytes (the compiled loop computes the same)."""
    value = 0
    for byte in data:
        value = (value * 31 + byte) & 0xFFFFFFFF
    return value


@dataclass(frozen=True, slots=True, eq=False)
class ByteLexicon:
    """What the compiled lexer needs: whitespace bytes, and the words by the hash of their bytes.

    Only ASCII text is lexed from bytes: a byte >= 128 makes the compiled lexer give up, and
    the text is then split by Python, whose idea of whitespace includes Unicode's.
    """

    space: np.ndarray
    """bool (128,): the ASCII bytes `str.isspace()` (and so `str.split()`) cuts at."""
    slots: np.ndarray
    """int64 (LEXICON_SLOTS,): a word code per slot, -1 for an empty slot."""
    spelled: np.ndarray
    """uint8 (codes, longest word): each code's word, zero-padded."""
    lengths: np.ndarray
    """int64 (codes,): each code's word length in bytes."""


@cache
def byte_lexicon() -> ByteLexicon:
    codes = word_codes()
    encoded = [word.encode("ascii") for word in codes.words]  # grammar words are ASCII
    spelled = np.zeros((len(encoded), max(map(len, encoded))), np.uint8)
    slots = np.full(LEXICON_SLOTS, -1, np.int64)
    for code, data in enumerate(encoded):
        spelled[code, : len(data)] = np.frombuffer(data, np.uint8)
        slot = word_hash(data) % LEXICON_SLOTS
        while slots[slot] >= 0:
            slot = (slot + 1) % LEXICON_SLOTS
        slots[slot] = code
    space = np.array([chr(byte).isspace() for byte in range(128)], np.bool_)
    lengths = np.array([len(data) for data in encoded], np.int64)
    for array in (space, slots, spelled, lengths):
        array.flags.writeable = False
    return ByteLexicon(space, slots, spelled, lengths)
