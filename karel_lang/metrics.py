"""Size metrics of programs, defined as the lelis hill-climbing code measures them for its limits.

Program search (SPEC §8) accepts a neighbour only if it keeps depth ≤ 4, sequences ≤ 6 and at
most 45 tokens; the lelis sampler (SPEC §1.4) builds programs under the same depth and sequence
limits. The reference (lelis-research/prog_policies) represents a statement sequence as a
right-leaning chain of binary `Concatenate` nodes; our AST holds the same sequence as a tuple, so
each metric is restated here on tuples, with the reference's definition next to it:

- **depth** is the reference's `get_max_depth`: every control structure (WHILE, REPEAT, IF,
  IFELSE) adds 1 and so does the `DEF run` program node; sequences, conditions, `not`, actions
  and counts add nothing.
- **longest sequence** is the reference's `get_max_sequence`: the number of statements in the
  longest body (a chain of n − 1 `Concatenate` nodes holds n statements); a lone statement is a
  sequence of 1 (the reference gives every node at least 1, conditions included).
- **token count** is `len(program_text.split(" "))` on the one-line LEAPS form.
- **node count** is the reference's `get_size`: one per statement, condition, `not` and repeat
  count; the program node and the sequence (`Concatenate`) nodes count 0.

All of them are computed in one iterative pass (`measure`), so programs nested thousands of
levels deep are fine.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from karel_lang.ast import (
    Action,
    ComposedProgram,
    If,
    IfElse,
    Node,
    Not,
    Perception,
    Program,
    Repeat,
    While,
)
from karel_lang.errors import KarelValueError
from karel_lang.visitor import Visitor

__all__ = [
    "ProgramMetrics",
    "depth",
    "longest_sequence",
    "measure",
    "node_count",
    "token_count",
]


class ProgramMetrics(NamedTuple):
    """The four size metrics of one node (see the module docstring for the definitions)."""

    tokens: int
    """Tokens of the one-line form."""
    nodes: int
    """The reference's `get_size`: statements, conditions, `not`s and repeat counts."""
    depth: int
    """Nested control structures, plus 1 for a `Program` (the reference's `get_max_depth`)."""
    longest_sequence: int
    """Statements in the longest body (the reference's `get_max_sequence`); at least 1."""


# Tokens that each node kind adds around its children: `WHILE c( c) w( w)`,
# `REPEAT R=n r( r)`, `IF c( c) i( i)`, `IFELSE c( c) i( i) ELSE e( e)`, `not c( c)`,
# `DEF run m( m)`.
_WHILE_TOKENS = 5
_REPEAT_TOKENS = 4
_IF_TOKENS = 5
_IFELSE_TOKENS = 8
_NOT_TOKENS = 3
_PROGRAM_TOKENS = 4

# Actions and perceptions alike: one token, one node, no nesting, a "sequence" of 1.
_LEAF = ProgramMetrics(1, 1, 0, 1)


def _body(parts: tuple[ProgramMetrics, ...]) -> tuple[int, int, int, int]:
    """Totals of a body: tokens, nodes, deepest nesting, longest sequence (itself included)."""
    tokens = nodes = nesting = 0
    longest = len(parts)
    for part in parts:
        tokens += part.tokens
        nodes += part.nodes
        if part.depth > nesting:
            nesting = part.depth
        if part.longest_sequence > longest:
            longest = part.longest_sequence
    return tokens, nodes, nesting, longest


class _Measure(Visitor[ProgramMetrics]):
    """Computes `ProgramMetrics` bottom-up for every node kind."""

    def visit_Action(self, node: Action) -> ProgramMetrics:
        return _LEAF

    def visit_Perception(self, node: Perception) -> ProgramMetrics:
        return _LEAF

    def visit_Not(self, node: Not, perception: ProgramMetrics) -> ProgramMetrics:
        return ProgramMetrics(_NOT_TOKENS + perception.tokens, 1 + perception.nodes, 0, 1)

    def _guarded(
        self,
        extra_tokens: int,
        cond: ProgramMetrics,
        bodies: tuple[tuple[ProgramMetrics, ...], ...],
    ) -> ProgramMetrics:
        tokens, nodes, nesting, longest = extra_tokens + cond.tokens, 1 + cond.nodes, 0, 1
        for body in bodies:
            b_tokens, b_nodes, b_nesting, b_longest = _body(body)
            tokens += b_tokens
            nodes += b_nodes
            nesting = max(nesting, b_nesting)
            longest = max(longest, b_longest)
        return ProgramMetrics(tokens, nodes, 1 + nesting, longest)

    def visit_While(
        self, node: While, cond: ProgramMetrics, body: tuple[ProgramMetrics, ...]
    ) -> ProgramMetrics:
        return self._guarded(_WHILE_TOKENS, cond, (body,))

    def visit_If(
        self, node: If, cond: ProgramMetrics, body: tuple[ProgramMetrics, ...]
    ) -> ProgramMetrics:
        return self._guarded(_IF_TOKENS, cond, (body,))

    def visit_IfElse(
        self,
        node: IfElse,
        cond: ProgramMetrics,
        then_body: tuple[ProgramMetrics, ...],
        else_body: tuple[ProgramMetrics, ...],
    ) -> ProgramMetrics:
        return self._guarded(_IFELSE_TOKENS, cond, (then_body, else_body))

    def visit_Repeat(self, node: Repeat, body: tuple[ProgramMetrics, ...]) -> ProgramMetrics:
        tokens, nodes, nesting, longest = _body(body)
        # The count is a node of its own in the reference (a `ConstInt`), hence 2 + ...
        return ProgramMetrics(_REPEAT_TOKENS + tokens, 2 + nodes, 1 + nesting, longest)

    def visit_Program(self, node: Program, body: tuple[ProgramMetrics, ...]) -> ProgramMetrics:
        tokens, nodes, nesting, longest = _body(body)
        return ProgramMetrics(_PROGRAM_TOKENS + tokens, nodes, 1 + nesting, longest)

    def visit_ComposedProgram(
        self, node: ComposedProgram, programs: tuple[ProgramMetrics, ...]
    ) -> ProgramMetrics:
        return ProgramMetrics(
            sum(p.tokens for p in programs),
            sum(p.nodes for p in programs),
            max(p.depth for p in programs),
            max(p.longest_sequence for p in programs),
        )

    def generic_visit(self, node: Node, *fields: Any) -> ProgramMetrics:
        raise TypeError(f"measure() has no rule for {type(node).__name__}")


def measure(node: Node) -> ProgramMetrics:
    """All four metrics of `node` in one pass; cheaper than calling the functions one by one.

    For example `measure(parse("DEF run m( WHILE c( frontIsClear c) w( move turnLeft w) m)"))`
    is `ProgramMetrics(tokens=12, nodes=4, depth=2, longest_sequence=2)`.
    """
    if not isinstance(node, Node):
        raise KarelValueError(
            f"metrics take an AST node, got {type(node).__name__}; parse program text first"
        )
    return _Measure().visit(node)


def token_count(node: Node) -> int:
    """Tokens in the one-line form of `node`; lelis allows 45 for a program.

    `DEF run m( REPEAT R=3 r( move r) m)` has 9 tokens; `not c( frontIsClear c)` has 4.
    For a `ComposedProgram` it is the sum over its programs.
    """
    return measure(node).tokens


def node_count(node: Node) -> int:
    """The reference's `get_size`: statements, conditions, `not`s and repeat counts.

    The program node and sequences do not count, so `DEF run m( move m)` has 1 node and
    `DEF run m( REPEAT R=3 r( move turnLeft r) m)` has 4 (REPEAT, its count, two actions);
    `IF c( not c( leftIsClear c) c) i( move i)` has 4 (IF, not, leftIsClear, move).
    """
    return measure(node).nodes


def depth(node: Node) -> int:
    """Nested control structures, plus 1 for the program node (the reference's `get_max_depth`).

    `DEF run m( move turnLeft m)` has depth 1; `DEF run m( WHILE c( frontIsClear c) w( move w)
    m)` has depth 2; an IF inside that WHILE makes 3. Sequences do not deepen: `DEF run m(
    WHILE ... w) REPEAT ... r) m)` has depth 2. A statement on its own counts only its control
    structures (`move` has depth 0, `WHILE c( frontIsClear c) w( move w)` depth 1); a
    `ComposedProgram` has the depth of its deepest program. lelis programs keep depth ≤ 4.
    """
    return measure(node).depth


def longest_sequence(node: Node) -> int:
    """Statements in the longest body (the reference's `get_max_sequence`); lelis allows 6.

    `DEF run m( move WHILE c( frontIsClear c) w( move turnLeft putMarker w) m)` has 3 (the
    WHILE body; the program body holds 2). A lone statement such as `move` is a sequence of 1,
    and so, as in the reference, is a condition. Every body counts on its own: the two IFELSE
    branches are two bodies, and nested bodies never add up.
    """
    return measure(node).longest_sequence
