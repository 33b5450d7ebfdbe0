"""Hypothesis strategies for Karel ASTs, for property tests here and in user code.

Every strategy is bounded: `max_depth` bounds the nesting of control structures exactly as
`karel_lang.metrics.depth` measures it (a statement's own control structures; a program adds 1
for itself), `max_body` the length of every body, and `min_count`/`max_count` the repeat counts
(`min_count=2, max_count=5` for programs the `hprl` vocabulary can express). Shrinking goes
towards single actions and short bodies.

    from hypothesis import given
    from karel_lang import testing as kst

    @given(kst.programs(max_depth=3, min_count=2, max_count=5))
    def test_something(program): ...
"""

from __future__ import annotations

try:
    from hypothesis import strategies as st
except ImportError as missing:  # hypothesis is a development dependency
    raise ImportError(
        "karel_lang.testing needs hypothesis; install it with pip install 'karel-prl[dev]'"
    ) from missing

from karel_lang.ast import (
    MAX_REPEAT,
    MIN_REPEAT,
    Action,
    ActionKind,
    ComposedProgram,
    Cond,
    If,
    IfElse,
    Not,
    Perception,
    PerceptionKind,
    Program,
    Repeat,
    Stmt,
    While,
)
from karel_lang.errors import KarelValueError

__all__ = [
    "actions",
    "bodies",
    "composed_programs",
    "conditions",
    "perceptions",
    "programs",
    "repeat_counts",
    "statements",
]

# Bounds beyond which examples stop fitting hypothesis's data buffer (and tests get slow).
_DEPTH_LIMIT = 8
_BODY_LIMIT = 16


def _check(name: str, value: object, low: int, high: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise KarelValueError(f"{name} must be an integer in {low}..{high}, got {value!r}")
    return value


def actions() -> st.SearchStrategy[Action]:
    """One of the five actions."""
    return st.sampled_from(ActionKind).map(Action)


def perceptions() -> st.SearchStrategy[Perception]:
    """One of the five perceptions."""
    return st.sampled_from(PerceptionKind).map(Perception)


def conditions(*, allow_not: bool = True) -> st.SearchStrategy[Cond]:
    """A perception, or (if `allow_not`) `not c( perception c)`."""
    if not allow_not:
        return perceptions()
    return st.one_of(perceptions(), perceptions().map(Not))


def repeat_counts(
    min_count: int = MIN_REPEAT, max_count: int = MAX_REPEAT
) -> st.SearchStrategy[int]:
    """A repeat count in `min_count..max_count` (within the grammar's 0..19)."""
    _check("min_count", min_count, MIN_REPEAT, MAX_REPEAT)
    _check("max_count", max_count, min_count, MAX_REPEAT)
    return st.integers(min_count, max_count)


def _levels(
    max_depth: int, max_body: int, min_count: int, max_count: int
) -> list[st.SearchStrategy[Stmt]]:
    """Statement strategies by nesting bound: element k draws statements of depth ≤ k.

    Built bottom-up, one level per loop iteration; every level reuses the one below for its
    bodies, so no strategy is recursive and the depth bound is exact.
    """
    counts = repeat_counts(min_count, max_count)
    cond = conditions()
    levels: list[st.SearchStrategy[Stmt]] = [actions()]
    for _ in range(max_depth):
        body = st.lists(levels[-1], min_size=1, max_size=max_body).map(tuple)
        levels.append(
            st.one_of(
                actions(),
                st.builds(While, cond, body),
                st.builds(Repeat, counts, body),
                st.builds(If, cond, body),
                st.builds(IfElse, cond, body, body),
            )
        )
    return levels


def statements(
    *,
    max_depth: int = 3,
    max_body: int = 3,
    min_count: int = MIN_REPEAT,
    max_count: int = MAX_REPEAT,
) -> st.SearchStrategy[Stmt]:
    """A statement nesting at most `max_depth` control structures (0: an action)."""
    _check("max_depth", max_depth, 0, _DEPTH_LIMIT)
    _check("max_body", max_body, 1, _BODY_LIMIT)
    return _levels(max_depth, max_body, min_count, max_count)[max_depth]


def bodies(
    *,
    max_depth: int = 3,
    max_body: int = 3,
    min_count: int = MIN_REPEAT,
    max_count: int = MAX_REPEAT,
) -> st.SearchStrategy[tuple[Stmt, ...]]:
    """A non-empty body of at most `max_body` statements, each of depth ≤ `max_depth`."""
    inner = statements(
        max_depth=max_depth, max_body=max_body, min_count=min_count, max_count=max_count
    )
    return st.lists(inner, min_size=1, max_size=max_body).map(tuple)


def programs(
    *,
    max_depth: int = 4,
    max_body: int = 3,
    min_count: int = MIN_REPEAT,
    max_count: int = MAX_REPEAT,
) -> st.SearchStrategy[Program]:
    """A program `DEF run m( ... m)` with `metrics.depth(program) <= max_depth` (at least 1)."""
    _check("max_depth", max_depth, 1, _DEPTH_LIMIT + 1)
    body = bodies(
        max_depth=max_depth - 1, max_body=max_body, min_count=min_count, max_count=max_count
    )
    return st.builds(Program, body)


def composed_programs(
    *,
    max_programs: int = 3,
    max_depth: int = 4,
    max_body: int = 3,
    min_count: int = MIN_REPEAT,
    max_count: int = MAX_REPEAT,
) -> st.SearchStrategy[ComposedProgram]:
    """One to `max_programs` programs run in sequence (HPRL's composed form)."""
    _check("max_programs", max_programs, 1, _BODY_LIMIT)
    program = programs(
        max_depth=max_depth, max_body=max_body, min_count=min_count, max_count=max_count
    )
    return st.lists(program, min_size=1, max_size=max_programs).map(
        lambda items: ComposedProgram(tuple(items))
    )
