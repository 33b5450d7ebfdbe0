"""The compiled front end: program text or word codes in, reduction events out.

Two numba loops, compiled once and cached on disk:

- `split_bytes`: ASCII program bytes to word codes, cutting at the bytes `str.split()` cuts at and
  looking each word up in the byte lexicon (`karel_lang.lexer.byte_lexicon`);
- `drive`: lark's LALR table of karel.lark (`karel_lang.lalr.tables`) run over word codes,
  emitting the reduction events described in `karel_lang.lalr`.

`events_of_text` and `events_of_codes` are the entry points; both answer None whenever the
input is not a valid program (or, for text, not plain ASCII words of the grammar), and the
caller then takes the slower path that has the answer: Python's `str.split` for non-ASCII
whitespace, lark for every error. This module imports numba, so the parser imports it on
first use only.
"""

from __future__ import annotations

from functools import cache

import numba
import numpy as np

from karel_lang.lalr import EMIT, EMIT_CHILDREN, EMIT_COUNT, tables
from karel_lang.lexer import LEXICON_SLOTS, byte_lexicon, word_codes

__all__ = [
    "NOT_ASCII",
    "UNKNOWN_WORD",
    "drive",
    "events_of_codes",
    "events_of_text",
    "ids_to_codes",
    "lexicon_arrays",
    "split_bytes",
    "split_words",
]

# What `split_bytes` answers instead of a word count.
NOT_ASCII = -1
UNKNOWN_WORD = -2


@numba.njit(cache=True)
def split_bytes(data, space, slots, spelled, lengths, out):
    """Write the word codes of ASCII `data` into `out`; their number, or NOT_ASCII /
    UNKNOWN_WORD."""
    size = data.shape[0]
    count = 0
    i = 0
    while i < size:
        byte = data[i]
        if byte >= 128:
            return NOT_ASCII
        if space[byte]:
            i += 1
            continue
        start = i
        value = 0
        while i < size:
            byte = data[i]
            if byte >= 128:
                return NOT_ASCII
            if space[byte]:
                break
            value = (value * 31 + byte) & 0xFFFFFFFF
            i += 1
        length = i - start
        slot = value % LEXICON_SLOTS
        while True:
            code = slots[slot]
            if code < 0:
                return UNKNOWN_WORD
            if lengths[code] == length:
                same = True
                for k in range(length):
                    if spelled[code, k] != data[start + k]:
                        same = False
                        break
                if same:
                    break
            slot = (slot + 1) % LEXICON_SLOTS
        out[count] = code
        count += 1
    return count


@numba.njit(cache=True)
def ids_to_codes(ids, id_codes, pad):
    """The word codes of the ids before the first `pad` (`id_codes[id]` each), or an empty
    array and False when one of them is outside `id_codes`."""
    out = np.empty(ids.shape[0], np.uint8)
    count = 0
    for index in ids:
        if index == pad:
            break
        if index < 0 or index >= id_codes.shape[0]:
            return out[:0], False
        out[count] = id_codes[index]
        count += 1
    return out[:count], True


@numba.njit(cache=True)
def drive(codes, words, table, rules, start, end, end_column):
    """Parse `codes` from state `start`: (events, -1) when accepted, (empty, position) when the
    word at `position` (len(codes) for the end of input) is rejected.

    `words[code]` is a code's (terminal column, repeat count); `table` and `rules` are
    `LalrTables.table` and `LalrTables.rules`; `end` is the state whose reaching on `$END`
    (column `end_column`) accepts, as in lark's own loop.
    """
    n = codes.shape[0]
    # Every rule reads at least one word, so the stack never holds more than n + 1 entries.
    states = np.empty(n + 2, np.int64)
    values = np.empty(n + 2, np.int64)  # how many values each stack entry holds
    firsts = np.empty(n + 2, np.int64)  # the word each stack entry starts at
    # At most one emitting reduction per word and one more (the root), two slots each.
    events = np.empty(2 * n + 4, np.int64)
    top = 0
    states[0] = start
    emitted = 0
    position = 0
    column = words[codes[0], 0] if n > 0 else end_column
    while True:
        action = table[states[top], column]
        if action > 0:  # shift the word
            top += 1
            states[top] = action - 1
            values[top] = 0
            firsts[top] = position
            position += 1
            column = words[codes[position], 0] if position < n else end_column
            continue
        if action == 0:
            return events[:0], position
        rule = -action - 1
        length = rules[rule, 0]
        first = firsts[top - length + 1]
        held = 0
        for entry in range(top - length + 1, top + 1):
            held += values[entry]
        top -= length
        kind = rules[rule, 2]
        if kind >= EMIT:
            events[emitted] = rule
            emitted += 1
            if kind == EMIT_CHILDREN:
                events[emitted] = held
                emitted += 1
            elif kind == EMIT_COUNT:
                events[emitted] = words[codes[first + rules[rule, 3]], 1]
                emitted += 1
            held = 1
        target = table[states[top], rules[rule, 1]] - 1
        if column == end_column and target == end:
            return events[:emitted], -1
        top += 1
        states[top] = target
        values[top] = held
        firsts[top] = first


@numba.njit(cache=True)
def _text_events(data, space, slots, spelled, lengths, words, table, rules, start, end, column):
    """(status, events): status 0 accepted, 1 rejected, 2 not ASCII (split it in Python)."""
    codes = np.empty(data.shape[0] // 2 + 1, np.uint8)  # words are separated by a byte
    count = split_bytes(data, space, slots, spelled, lengths, codes)
    if count == NOT_ASCII:
        return 2, codes[:0].astype(np.int64)
    if count == UNKNOWN_WORD:
        return 1, codes[:0].astype(np.int64)
    events, rejected = drive(codes[:count], words, table, rules, start, end, column)
    return (1 if rejected >= 0 else 0), events


@cache
def _arguments(start: str) -> tuple:
    t = tables()
    return t.words, t.table, t.rules, t.start[start], t.end[start], t.end_column


@cache
def lexicon_arrays() -> tuple:
    """`byte_lexicon()` as `split_bytes`'s arguments: space, slots, spelled, lengths."""
    lexicon = byte_lexicon()
    return lexicon.space, lexicon.slots, lexicon.spelled, lexicon.lengths


def split_words(text: str) -> np.ndarray | None:
    """The word codes of `text` split as `str.split()` splits it; None if a word is no token."""
    try:
        return np.frombuffer(bytes(map(word_codes().code_of.__getitem__, text.split())), np.uint8)
    except KeyError:
        return None


def events_of_codes(codes: np.ndarray, start: str) -> np.ndarray | None:
    """The reduction events of uint8 word codes parsed from `start`; None if rejected."""
    events, rejected = drive(codes, *_arguments(start))
    return None if rejected >= 0 else events


def events_of_text(text: str, start: str) -> np.ndarray | None:
    """The reduction events of program text parsed from `start`; None if it is no program."""
    # Lone surrogates encode too (as non-ASCII bytes, which hand the text to str.split).
    data = text.encode("utf-8", "surrogatepass")
    status, events = _text_events(
        np.frombuffer(data, np.uint8), *lexicon_arrays(), *_arguments(start)
    )
    if status == 0:
        return events
    if status == 2:  # non-ASCII bytes: Unicode whitespace may separate words, ask str.split
        codes = split_words(text)
        return None if codes is None else events_of_codes(codes, start)
    return None
