"""The LALR(1) loop: lark's table for karel.lark (`karel_lang.lalr.tables`) run over word
codes, emitting reduction events (their format is in `karel_lang.lalr`'s docstring).

`compiled_drive()` is the loop compiled by numba (cached on disk); numba is imported there, on
first use, so that importing the language package stays light.
`karel_lang.interpreter.from_tokens` calls it from its compiled code generator.
"""

from __future__ import annotations

from functools import cache

import numpy as np

__all__ = ["EMIT", "EMIT_CHILDREN", "EMIT_COUNT", "INLINE", "PASS", "compiled_drive"]

# How a reduction of a rule treats its children's values (column 2 of the rule table).
INLINE = 0  # a `_` helper: its children's values become its parent's, no event
PASS = 1  # a `?rule` with one child: the child's value passes through, no event
EMIT = 2  # an event without argument; the result is one value
EMIT_CHILDREN = 3  # an event whose argument is the number of values reduced into it
EMIT_COUNT = 4  # an event whose argument is the repeat count of the word at first + column 3


@cache
def compiled_drive():
    """`drive` compiled by numba (nopython, cached on disk)."""
    import numba

    return numba.njit(cache=True)(drive)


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
