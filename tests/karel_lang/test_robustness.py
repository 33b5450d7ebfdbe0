"""Bad and extreme input: only KarelError subclasses come out, nothing hangs, nothing recurses.

Deep ASTs are compared through their printed text, never with `==` or `hash` (the dataclass
methods recurse).
"""

from __future__ import annotations

import signal
from collections.abc import Iterator

import pytest
from hypothesis import given
from hypothesis import strategies as st

from karel_lang import testing as kst
from karel_lang.ast import (
    Action,
    ActionKind,
    If,
    IfElse,
    Node,
    Not,
    Perception,
    PerceptionKind,
    Program,
    Repeat,
    While,
)
from karel_lang.errors import KarelError, KarelSyntaxError, KarelValueError
from karel_lang.grammar import terminals
from karel_lang.metrics import measure
from karel_lang.parser import parse, parse_any, parse_composed
from karel_lang.printer import to_indented, to_line, to_tokens
from karel_lang.visitor import Transformer, Visitor, children, iter_nodes, replace

HANG_LIMIT_S = 60  # far above any honest run on a loaded 2-core machine


class Hang(Exception):
    pass


@pytest.fixture(autouse=True)
def no_hang() -> Iterator[None]:
    """Fail a test that runs for longer than HANG_LIMIT_S instead of hanging the suite."""

    def expire(signum: int, frame: object) -> None:
        raise Hang(f"still running after {HANG_LIMIT_S} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, HANG_LIMIT_S)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def offset_of(text: str, error: KarelSyntaxError) -> int:
    lines = text.split("\n")
    return sum(len(line) + 1 for line in lines[: error.line - 1]) + error.column - 1


def check_any_outcome(text: str) -> None:
    """Parsing either succeeds (and round-trips) or raises a KarelSyntaxError pointing at text."""
    for reader in (parse, parse_composed, parse_any):
        try:
            program = reader(text)
        except KarelSyntaxError as error:
            assert error.line >= 1 and error.column >= 1
            if error.token is not None:
                assert text.startswith(error.token, offset_of(text, error))
            assert len(str(error)) < 2000
        else:
            assert to_tokens(program) == text.split()


# --- Random input ---------------------------------------------------------------------------------


@given(st.text())
def test_random_text(text: str) -> None:
    check_any_outcome(text)


@given(st.binary())
def test_random_bytes(data: bytes) -> None:
    check_any_outcome(data.decode("utf-8", errors="surrogateescape"))
    check_any_outcome(data.decode("latin-1"))
    with pytest.raises(KarelValueError):
        parse(data)  # type: ignore[arg-type]


_WORDS = [t.text for t in terminals() if t.text is not None]
_WORDS += ["R=0", "R=5", "R=19", "R=20", "R=-1", "R=05", "m", "(", "DEF(", "Move", "\x00"]


@given(
    st.lists(
        st.tuples(st.sampled_from(_WORDS), st.sampled_from([" ", "\n", "\t", "  \r\n"])),
        max_size=60,
    ).map(lambda pairs: "".join(word + space for word, space in pairs))
)
def test_token_soup(text: str) -> None:
    check_any_outcome(text)


@given(kst.programs(max_depth=3), st.data())
def test_single_edits_of_valid_programs(program: Program, data: st.DataObject) -> None:
    words = to_tokens(program)
    position = data.draw(st.integers(0, len(words) - 1))
    edit = data.draw(st.sampled_from(["delete", "insert", "duplicate", "swap"]))
    if edit == "delete":
        del words[position]
    elif edit == "insert":
        words.insert(position, data.draw(st.sampled_from(_WORDS)))
    elif edit == "duplicate":
        words.insert(position, words[position])
    elif position + 1 < len(words):
        words[position], words[position + 1] = words[position + 1], words[position]
    check_any_outcome(" ".join(words))


@pytest.mark.parametrize(
    "text",
    [
        "DEF run m( WHILE c( frontIsClear c) w( move m)",
        "DEF run m( move w) m)",
        "DEF run m( move r) m)",
        "DEF run m( REPEAT R=2 r( move i) m)",
        "DEF run m( IF c( frontIsClear i( move i) m)",
        "DEF run m( IF c( frontIsClear c) c) i( move i) m)",
        "DEF run m( IFELSE c( frontIsClear c) i( move e) ELSE e( move e) m)",
        "DEF run m( move m) m)",
        "DEF run m( m( move m) m)",
        "m) move m( run DEF",
        "DEF run m( " * 50,
        "DEF run m( move " + "w) " * 50,
        "c( " * 1000,
        ")" * 1000,
    ],
)
def test_unbalanced_brackets(text: str) -> None:
    with pytest.raises(KarelSyntaxError):
        parse(text)
    check_any_outcome(text)


# --- Big input ----------------------------------------------------------------------------------

MEGABYTE = 1_000_000


def test_one_megabyte_program() -> None:
    # 35 characters per repetition with the spaces.
    words = ["move", "turnLeft", "putMarker", "pickMarker"] * (MEGABYTE // 35 + 1)
    text = "DEF run m( " + " ".join(words) + " m)"
    assert len(text) >= MEGABYTE
    program = parse(text)
    assert len(program.body) == len(words)
    assert to_line(program) == text
    assert to_indented(program).count("\n") == len(words) + 2
    assert measure(program).tokens == len(words) + 4


@pytest.mark.parametrize(
    "text",
    [
        "x" * MEGABYTE,
        "DEF run m( " + "move " * (MEGABYTE // 5),
        "DEF run m( move m)\n" + "\x00 " * (MEGABYTE // 2),
        "DEF run m(\n" + "    move\n" * (MEGABYTE // 9) + "movee m)",
    ],
    ids=["one-word", "unclosed", "junk-after", "bad-last-word"],
)
def test_one_megabyte_errors_stay_short(text: str) -> None:
    with pytest.raises(KarelSyntaxError) as caught:
        parse(text)
    error = caught.value
    assert len(str(error)) < 1000
    if error.token is not None:
        assert text.startswith(error.token, offset_of(text, error))


# --- Deep nesting -------------------------------------------------------------------------------

DEPTH = 1000
FRONT = Perception(PerceptionKind.FRONT_IS_CLEAR)
MOVE = Action(ActionKind.MOVE)


def deep_text(levels: int) -> str:
    """`levels` nested control structures, cycling through the four kinds."""
    opens = [
        "WHILE c( frontIsClear c) w(",
        "REPEAT R=3 r(",
        "IF c( not c( leftIsClear c) c) i(",
        "IFELSE c( markersPresent c) i( move i) ELSE e(",
    ]
    closes = ["w)", "r)", "i)", "e)"]
    head = " ".join(opens[i % 4] for i in range(levels))
    tail = " ".join(closes[i % 4] for i in reversed(range(levels)))
    return f"DEF run m( {head} turnLeft {tail} m)"


def deep_ast(levels: int) -> Program:
    """The same program as deep_text, built bottom-up without the parser."""
    body: tuple = (Action(ActionKind.TURN_LEFT),)
    for i in reversed(range(levels)):
        kind = i % 4
        if kind == 0:
            body = (While(FRONT, body),)
        elif kind == 1:
            body = (Repeat(3, body),)
        elif kind == 2:
            body = (If(Not(Perception(PerceptionKind.LEFT_IS_CLEAR)), body),)
        else:
            body = (IfElse(Perception(PerceptionKind.MARKERS_PRESENT), (MOVE,), body),)
    return Program(body)


def test_deep_parse_and_print() -> None:
    text = deep_text(DEPTH)
    program = parse(text)
    assert to_line(program) == text
    indented = to_indented(program)
    assert indented.splitlines()[-2] == "    " + "w)"
    assert to_line(parse(indented)) == text
    assert to_line(parse_composed(text + "\n" + indented)) == text + " " + text
    assert to_line(deep_ast(DEPTH)) == text


def test_deep_metrics_and_visitors() -> None:
    program = deep_ast(DEPTH)
    metrics = measure(program)
    assert metrics.depth == DEPTH + 1
    assert metrics.tokens == len(deep_text(DEPTH).split())
    assert metrics.longest_sequence == 1
    nodes = list(iter_nodes(program))
    assert len(nodes) == 1 + DEPTH + DEPTH // 4 * (1 + 2 + 2) + 1

    class Count(Visitor[int]):
        def generic_visit(self, node: Node, *fields: object) -> int:
            return 1 + sum(sum(f) if isinstance(f, tuple) else f for f in fields)  # type: ignore[misc]

    assert Count().visit(program) == len(nodes)
    assert Transformer().visit(program) is program

    class TurnRight(Transformer):
        def visit_Action(self, node: Action) -> Node:
            if node.kind is ActionKind.TURN_LEFT:
                return Action(ActionKind.TURN_RIGHT)
            return node

    turned = TurnRight().visit(program)
    assert to_line(turned) == deep_text(DEPTH).replace(" turnLeft ", " turnRight ")
    # children/replace at the bottom of the tree.
    innermost = nodes[-1]
    assert children(innermost) == ()
    parent = next(n for n in nodes if any(c is innermost for c in children(n)))
    assert isinstance(parent, IfElse) and parent.else_body[0] is innermost
    assert replace(parent, else_body=(MOVE, MOVE)).else_body == (MOVE, MOVE)
    with pytest.raises(KarelValueError, match="then_body"):
        replace(parent, body=(MOVE,))
    with pytest.raises(KarelValueError, match="empty"):
        replace(parent, else_body=())


def test_deep_errors() -> None:
    text = deep_text(DEPTH)
    with pytest.raises(KarelSyntaxError) as caught:
        parse(text[: len(text) // 2])
    assert caught.value.token is None
    broken = text.replace("turnLeft", "not c( frontIsClear c)")
    with pytest.raises(KarelSyntaxError) as caught:
        parse(broken)
    assert caught.value.token == "not"
    assert broken.startswith("not", offset_of(broken, caught.value))


def test_errors_are_karel_errors() -> None:
    for bad in (None, 3, ["DEF"]):
        with pytest.raises(KarelError):
            parse(bad)  # type: ignore[arg-type]


def test_the_reference_interpreter_runs_programs_nested_thousands_deep() -> None:
    import sys

    import numpy as np

    from karel_lang.interpreter import reference, run
    from karel_lang.semantics import Semantics
    from karel_lang.world import random_world

    depth = 3000
    text = "DEF run m( " + "REPEAT R=1 r( " * depth + "turnLeft " + "r) " * depth + "m)"
    program = parse(text)
    world = random_world(np.random.default_rng(0), 8, 8)
    limit = sys.getrecursionlimit()
    slow = reference.run(program, world, Semantics.preset("lelis"))
    assert sys.getrecursionlimit() == limit  # restored
    fast = run(program, world, Semantics.preset("lelis"))
    assert (slow.world, slow.actions, slow.reason) == (fast.world, fast.actions, fast.reason)


def test_huge_worlds_are_refused_before_the_loop_detector_allocates() -> None:
    import numpy as np

    from karel_lang.errors import KarelValueError
    from karel_lang.interpreter import run
    from karel_lang.semantics import Semantics
    from karel_lang.world import World

    world = World(np.zeros((2000, 2000), bool), np.zeros((2000, 2000), np.int16), 1, 1, 1)
    program = parse("DEF run m( WHILE c( frontIsClear c) w( move w) m)")
    semantics = Semantics.preset("lelis")
    with pytest.raises(KarelValueError, match=r"repeat detector could need 74\.5 GiB"):
        run(program, world, semantics)
    with pytest.raises(KarelValueError, match=r"a trace of .* would need"):
        run(program, world, semantics.replace(loop_detector=False, max_calls=20), trace=True)
    # Without the detector the same world runs, in memory proportional to the world.
    result = run(program, world, semantics.replace(loop_detector=False))
    assert result.actions == 1998
