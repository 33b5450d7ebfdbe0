"""HPRL's rewrite and filter rules for sampled programs (SPEC §4), before any execution.

The reference (`generator_option_key2door.py`) works on the program's token list:

1. **Rewrite** contradictory adjacent tokens: while some token is directly followed by its
   opposite (`turnLeft turnRight`, `turnRight turnLeft`, `pickMarker putMarker`,
   `putMarker pickMarker`), delete the first of the leftmost such pair and rescan.
2. **Drop** programs whose longest repeated contiguous token substring (two occurrences at
   different positions, overlaps allowed) is at least 9 tokens long;
3. ... programs with too many tokens (we keep fewer than 40, see `DatasetConfig.token_limit`);
4. ... programs containing `w( putMarker w)` or `w( pickMarker w)` (a WHILE whose whole body
   is one putMarker / pickMarker);
5. ... programs already kept (duplicates, by their rewritten text).

Two action tokens are adjacent exactly when they are consecutive statements of one body (the
token after an action is the next statement of the same body or that body's closing bracket),
so the rewrite is done on the AST, body by body, with the same leftmost-first order; deleting
the first of a pair always leaves the second, so no body becomes empty. The tests check it
against the token-level rule on random programs.
"""

from __future__ import annotations

import enum
import itertools
from collections.abc import Sequence
from typing import Any

from karel_lang.ast import Action, ActionKind, Node, Program, Stmt
from karel_lang.visitor import Transformer

__all__ = [
    "CONTRADICTORY_PAIRS",
    "FORBIDDEN_BODIES",
    "Rejection",
    "cancel_contradictions",
    "has_contradiction",
    "has_forbidden_body",
    "has_repeat",
    "longest_repeat",
]


class Rejection(enum.StrEnum):
    """Why a sampled program was not kept, in the order the generator checks."""

    REPETITIVE = "repetitive"
    """Its longest repeated token substring reaches `max_repeat`."""
    TOO_LONG = "too_long"
    """It has `token_limit` tokens or more."""
    FORBIDDEN = "forbidden"
    """It contains `w( putMarker w)` or `w( pickMarker w)`."""
    DUPLICATE = "duplicate"
    """The same program (after the rewrite) was already kept."""
    DEMOS = "demos"
    """Fewer than `demos` of its `max_tries` start states gave a valid demonstration."""
    UNCHANGED = "unchanged"
    """(`unchanged=program` only) none of its demonstrations changed the state."""
    NO_ACTIONS = "no_actions"
    """(`cover_branches` only) every demonstration has one state: the reference drops a
    program whose longest demonstration is shorter than `min_max_demo_length_for_program`
    (2)."""


_L, _R = ActionKind.TURN_LEFT, ActionKind.TURN_RIGHT
_PICK, _PUT = ActionKind.PICK_MARKER, ActionKind.PUT_MARKER

CONTRADICTORY_PAIRS: frozenset[tuple[str, str]] = frozenset(
    (a.value, b.value) for a, b in ((_L, _R), (_R, _L), (_PICK, _PUT), (_PUT, _PICK))
)
"""Adjacent token pairs that undo each other; the first token of such a pair is deleted."""

FORBIDDEN_BODIES: tuple[tuple[str, ...], ...] = (
    ("w(", "putMarker", "w)"),
    ("w(", "pickMarker", "w)"),
)
"""Token sequences whose presence drops a program."""

_OPPOSITE = {_L: _R, _R: _L, _PICK: _PUT, _PUT: _PICK}


def has_contradiction(tokens: Sequence[str]) -> bool:
    """Whether two adjacent tokens form a contradictory pair (the rewrite would change them)."""
    return any(pair in CONTRADICTORY_PAIRS for pair in itertools.pairwise(tokens))


def _cancel(body: tuple[Stmt, ...]) -> tuple[Stmt, ...]:
    """One body's statements after the rewrite.

    Scanning left to right with a stack of the statements kept so far: the kept prefix never
    holds a pair, so when the next statement and the top of the stack form one, that is the
    leftmost pair of the whole body; the top (the pair's first element) is deleted and the new
    top is compared again, which is the reference's rescan.
    """
    kept: list[Stmt] = []
    for statement in body:
        if isinstance(statement, Action):
            opposite = _OPPOSITE.get(statement.kind)
            while (
                opposite is not None
                and kept
                and isinstance(kept[-1], Action)
                and kept[-1].kind is opposite
            ):
                kept.pop()
        kept.append(statement)
    return tuple(kept) if len(kept) != len(body) else body


class _Canceller(Transformer):
    """Rebuilds the tree bottom-up with `_cancel` applied to every body (the tuple fields)."""

    def generic_visit(self, node: Node, *fields: Any) -> Node:
        bodies = tuple(_cancel(f) if isinstance(f, tuple) else f for f in fields)
        return super().generic_visit(node, *bodies)


def cancel_contradictions(program: Program) -> Program:
    """`program` with HPRL's rewrite applied: in every body, the first of each contradictory
    adjacent action pair deleted, leftmost first, until none is left."""
    return _Canceller().visit(program)  # type: ignore[return-value]


def has_forbidden_body(tokens: Sequence[str]) -> bool:
    """Whether `w( putMarker w)` or `w( pickMarker w)` occurs in `tokens`."""
    for start in range(len(tokens) - 2):
        if tokens[start] == "w(" and tokens[start + 2] == "w)":
            window = (tokens[start], tokens[start + 1], tokens[start + 2])
            if window in FORBIDDEN_BODIES:
                return True
    return False


def longest_repeat(tokens: Sequence[Any]) -> int:
    """The length of the longest token substring occurring at two different positions
    (overlaps allowed): the reference's `find_longest_common_seq`. Quadratic; for tests and
    statistics (the generator uses `has_repeat`)."""
    items = list(tokens)
    longest = 0
    for shift in range(1, len(items)):
        run = 0
        for a, b in zip(items, items[shift:], strict=False):
            run = run + 1 if a == b else 0
            longest = max(longest, run)
    return longest


def has_repeat(ids: bytes, length: int) -> bool:
    """Whether some substring of `length` tokens occurs twice (`longest_repeat >= length`).

    `ids` holds one byte per token (the token ids). Two occurrences of a length-`length`
    window at different positions exist exactly when the longest repeated substring is at
    least that long, so a set of windows decides it in linear time.
    """
    windows = len(ids) - length + 1
    if windows < 2:
        return False
    seen = {ids[start : start + length] for start in range(windows)}
    return len(seen) < windows
