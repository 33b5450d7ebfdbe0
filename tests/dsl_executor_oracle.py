"""An independent oracle of the LEAPS / HPRL program executors, for differential tests.

Written from the rules of the references' `karel_env/dsl/dsl_parse.py` (execution) and
`dsl_parse_and_trace.py` (the same with branch recording), and of their worlds'
`state_transition` (LEAPS `karel.py`, HPRL `karel_option*.py`), not from this project's
interpreter. It shares nothing with `karel_lang` but the program text:

- the program is parsed from its tokens by the references' shift-reduce loop: shift a token,
  then apply the first matching rule of a fixed list to the top of the stack until none
  matches (so `a b c` becomes ((a b) c), and every statement is wrapped in a `stmt` node);
- each node becomes a closure `(world, n) -> (n, ok)` (conditions: `(n, ok, value)`), that
  first checks `n > limit` (not ok: the run ends) and then calls its children with the counts
  the reference passes (`n + 1` for the program, `stmt`, pair, IF, IFELSE, WHILE and REPEAT
  nodes; a pair checks again between its halves; conditions and actions add nothing);
- the world is a tiny grid with the two marker rules (LEAPS: a count leaving 0..9 is refused;
  HPRL: the acted cell is clipped to 0..cap) and a blocked move that turns 180° or raises
  `Crash` (the references' `make_error`).

`mutation` plants one deliberate bug, so each differential test can show that it would notice:
`"off_by_one"` (checks `n >= limit`), `"free_pair"` (a `stmt stmt` pair adds nothing),
`"cap_10"` (LEAPS keeps a 10th marker), `"no_clip"` (HPRL refuses instead of clipping).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Crash", "OracleProgram", "OracleRun", "OracleWorld"]

_DELTAS = ((-1, 0), (0, 1), (1, 0), (0, -1))  # N E S W
_ACTIONS = ("move", "turnLeft", "turnRight", "pickMarker", "putMarker")
_CONDITIONS = ("frontIsClear", "leftIsClear", "rightIsClear", "markersPresent", "noMarkersPresent")


class Crash(Exception):
    """A `make_error` world refused an action (the references raise RuntimeError)."""


@dataclass
class OracleWorld:
    walls: np.ndarray
    markers: np.ndarray
    row: int
    col: int
    direction: int
    rule: str  # "leaps" or "hprl"
    cap: int
    crash_on_block: bool = False
    crash_on_marker: bool = False  # LEAPS make_error only: HPRL never errs on markers
    mutation: str | None = None
    actions: list[int] = field(default_factory=list)

    def clear(self, turn: int) -> bool:
        d = (self.direction + turn) % 4
        r, c = self.row + _DELTAS[d][0], self.col + _DELTAS[d][1]
        h, w = self.walls.shape
        return 0 <= r < h and 0 <= c < w and not self.walls[r, c]

    def sense(self, name: str) -> bool:
        here = int(self.markers[self.row, self.col])
        return {
            "frontIsClear": lambda: self.clear(0),
            "leftIsClear": lambda: self.clear(3),
            "rightIsClear": lambda: self.clear(1),
            "markersPresent": lambda: here > 0,
            "noMarkersPresent": lambda: here == 0,
        }[name]()

    def act(self, name: str) -> None:
        if name == "move":
            if self.clear(0):
                self.row += _DELTAS[self.direction][0]
                self.col += _DELTAS[self.direction][1]
            elif self.crash_on_block:
                raise Crash("blocked move")
            else:
                self.direction = (self.direction + 2) % 4
        elif name == "turnLeft":
            self.direction = (self.direction + 3) % 4
        elif name == "turnRight":
            self.direction = (self.direction + 1) % 4
        else:
            count = int(self.markers[self.row, self.col])
            new = count + (1 if name == "putMarker" else -1)
            if self.rule == "hprl" and self.mutation != "no_clip":
                new = min(max(new, 0), self.cap)
            else:
                top = 10 if self.mutation == "cap_10" else self.cap
                if new < 0 or new > top:
                    if self.crash_on_marker:
                        raise Crash("marker")
                    new = count
            self.markers[self.row, self.col] = new
        self.actions.append(_ACTIONS.index(name))


Stmt = Callable[[OracleWorld, int], tuple[int, bool]]
Cond = Callable[[OracleWorld, int], tuple[int, bool, bool]]


def _parse(text: str, limit: int, mutation: str | None, record: dict | None):
    """The references' shift-reduce parse, building the closures as it reduces."""
    over = (lambda n: n >= limit) if mutation == "off_by_one" else (lambda n: n > limit)

    def wrap(inner: Stmt) -> Stmt:  # the `stmt` node
        def fn(k, n):
            if over(n):
                return n, False
            return inner(k, n + 1)

        return fn

    def pair(first: Stmt, second: Stmt) -> Stmt:
        def fn(k, n):
            if over(n):
                return n, False
            n, ok = first(k, n if mutation == "free_pair" else n + 1)
            if not ok:
                return n, ok
            if over(n):
                return n, False
            return second(k, n)

        return fn

    def note(node: object, value: bool) -> None:
        if record is not None:
            record[node][value] = True

    def if_(cond: Cond, body: Stmt, other: Stmt | None) -> Stmt:
        def fn(k, n):
            if over(n):
                return n, False
            n, ok, value = cond(k, n + 1)
            note(fn, value)  # recorded before the check of ok, as the tracer does
            if not ok:
                return n, ok
            if value:
                return body(k, n)
            if other is not None:
                return other(k, n)
            return n, True

        return fn

    def while_(cond: Cond, body: Stmt) -> Stmt:
        def fn(k, n):
            if over(n):
                return n, False
            n, ok, value = cond(k, n + 1)
            note(fn, value)
            if not ok:
                return n, ok
            while value:
                n, ok = body(k, n)
                if not ok:
                    return n, ok
                n, ok, value = cond(k, n)
                note(fn, value)
                if not ok:
                    return n, ok
            return n, True

        return fn

    def repeat(count: int, body: Stmt) -> Stmt:
        def fn(k, n):
            if over(n):
                return n, False
            n += 1
            for _ in range(count):
                n, ok = body(k, n)
                if not ok:
                    return n, ok
            return n, True

        return fn

    def perception(name: str) -> Cond:
        def fn(k, n):
            if over(n):
                return n, False, False
            return n, True, k.sense(name)

        return fn

    def negation(inner: Cond) -> Cond:
        def fn(k, n):
            if over(n):
                return n, False, False
            n, ok, value = inner(k, n)
            return n, ok, not value

        return fn

    def action(name: str) -> Stmt:
        def fn(k, n):
            if over(n):
                return n, False
            k.act(name)
            return n, True

        return fn

    # (pattern, build): the stack's top items' kinds must equal the pattern; build gets their
    # values and returns the (kind, value) that replaces them. First match wins.
    rules: list[tuple[tuple[str, ...], Callable]] = [
        (("DEF", "run", "m(", "stmt", "m)"), lambda v: ("prog", wrap_prog(v[3]))),
        (("while",), lambda v: ("stmt", wrap(v[0]))),
        (("repeat",), lambda v: ("stmt", wrap(v[0]))),
        (("pair",), lambda v: ("stmt", wrap(v[0]))),
        (("action",), lambda v: ("stmt", wrap(v[0]))),
        (("if",), lambda v: ("stmt", wrap(v[0]))),
        (("ifelse",), lambda v: ("stmt", wrap(v[0]))),
        (("stmt", "stmt"), lambda v: ("pair", pair(v[0], v[1]))),
        (("IF", "c(", "cond", "c)", "i(", "stmt", "i)"), lambda v: ("if", if_(v[2], v[5], None))),
        (
            ("IFELSE", "c(", "cond", "c)", "i(", "stmt", "i)", "ELSE", "e(", "stmt", "e)"),
            lambda v: ("ifelse", if_(v[2], v[5], v[9])),
        ),
        (
            ("WHILE", "c(", "cond", "c)", "w(", "stmt", "w)"),
            lambda v: ("while", while_(v[2], v[5])),
        ),
        (("REPEAT", "cste", "r(", "stmt", "r)"), lambda v: ("repeat", repeat(v[1], v[3]))),
        (("perception",), lambda v: ("cond", v[0])),
        (("not", "c(", "cond", "c)"), lambda v: ("cond", negation(v[2]))),
    ]

    def wrap_prog(body: Stmt) -> Stmt:
        def fn(k, n):
            if over(n):
                return n, False
            return body(k, n + 1)

        return fn

    def leaf(token: str) -> tuple[str, object]:
        if token in _ACTIONS:
            return "action", action(token)
        if token in _CONDITIONS:
            return "perception", perception(token)
        if token.startswith("R="):
            return "cste", int(token[2:])
        return token, None

    stack: list[tuple[str, object]] = []
    for token in text.split():
        stack.append(leaf(token))
        while True:
            for pattern, build in rules:
                size = len(pattern)
                if len(stack) >= size and tuple(kind for kind, _ in stack[-size:]) == pattern:
                    values = [value for _, value in stack[-size:]]
                    del stack[-size:]
                    stack.append(build(values))
                    if pattern[0] in ("IF", "IFELSE", "WHILE") and record is not None:
                        record[stack[-1][1]] = {True: False, False: False}
                    break
            else:
                break
    if len(stack) != 1 or stack[0][0] != "prog":
        raise ValueError(f"the oracle cannot parse {text!r}")
    return stack[0][1]


@dataclass
class OracleRun:
    markers: np.ndarray
    row: int
    col: int
    direction: int
    actions: list[int]
    calls: int
    """The counter the executor returned (at the failing check when not ok)."""
    ok: bool
    """False when a check failed (the budget ran out)."""
    crashed: bool


class OracleProgram:
    """A program parsed once, run on many worlds; with `trace`, `record` is the tracer's
    branch record (per IF / IFELSE / WHILE node in parse order: {True: seen, False: seen}),
    accumulated over every run, failed ones included, as the reference generator's is."""

    def __init__(self, text: str, *, limit: int, mutation: str | None = None, trace=False):
        self.mutation = mutation
        self.record: dict | None = {} if trace else None
        self._program = _parse(text, limit, mutation, self.record)

    def coverage(self) -> float | None:
        """The reference's `_branch_execution_ratio`: None without branches."""
        if not self.record:
            return None
        seen = sum(int(v[True]) + int(v[False]) for v in self.record.values())
        return seen / (2 * len(self.record))

    def run(
        self,
        walls: np.ndarray,
        markers: np.ndarray,
        row: int,
        col: int,
        direction: int,
        *,
        rule: str,
        cap: int,
        crash_on_block: bool = False,
        crash_on_marker: bool = False,
    ) -> OracleRun:
        world = OracleWorld(
            walls.copy(),
            markers.astype(np.int64).copy(),
            row,
            col,
            direction,
            rule,
            cap,
            crash_on_block,
            crash_on_marker,
            self.mutation,
        )
        crashed = False
        n, ok = 0, True
        try:
            n, ok = self._program(world, 0)
        except Crash:
            crashed = True
        return OracleRun(
            world.markers, world.row, world.col, world.direction, world.actions, n, ok, crashed
        )
