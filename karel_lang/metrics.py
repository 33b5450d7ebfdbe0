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

All of them are computed in one iterative pass (`measure`, an explicit-stack walk specialised to
the node kinds), so programs nested thousands of levels deep are fine.
"""

from __future__ import annotations

from typing import NamedTuple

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


# Tokens and nodes that each node kind adds around its children: `WHILE c( c) w( w)`,
# `REPEAT R=n r( r)` (the count is a node of its own in the reference, a `ConstInt`),
# `IF c( c) i( i)`, `IFELSE c( c) i( i) ELSE e( e)`, `DEF run m( m)` (the program node counts
# no node); `not c( c)` adds 3 tokens and 1 node to its perception.
_EXTRA = {
    While: (5, 1),
    Repeat: (4, 2),
    If: (5, 1),
    IfElse: (8, 1),
    Program: (4, 0),
}

# Actions and perceptions alike: one token, one node, no nesting, a "sequence" of 1.
_LEAF = ProgramMetrics(1, 1, 0, 1)
_NOT = ProgramMetrics(4, 2, 0, 1)


def _statements(node: Node) -> tuple:
    """The statements of a node's bodies, in order (both IFELSE branches)."""
    if type(node) is IfElse:
        return node.then_body + node.else_body
    return node.body  # type: ignore[attr-defined]


def _longest_body(node: Node) -> int:
    if type(node) is IfElse:
        return max(len(node.then_body), len(node.else_body))
    return len(node.body)  # type: ignore[attr-defined]


def _own_counts(node: Node) -> tuple[int, int]:
    """Tokens and nodes of a node itself plus its condition (its bodies come separately)."""
    tokens, nodes = _EXTRA[type(node)]
    cond = getattr(node, "cond", None)
    if cond is not None:
        if type(cond) is Not:
            tokens += 4
            nodes += 2
        else:
            tokens += 1
            nodes += 1
    return tokens, nodes


def _measure_tree(root: Node) -> ProgramMetrics:
    """The metrics of a program or a compound statement, in one explicit-stack pass.

    Specialised to the node kinds (this runs for every fresh subtree a program search draws,
    where the generic `Visitor` costs several times more): the current node's running totals
    live in local variables, and descending into a compound child saves them on the stack.
    Every metric is a sum or a maximum over the children, so children are folded into their
    parent as they complete. Conditions, `not` and actions never need a stack frame.
    """
    saved: list[tuple[Node, tuple, int, int, int, int, int]] = []
    node = root
    children = _statements(node)
    index = 0
    tokens, nodes = _own_counts(node)
    nesting = 0  # deepest child
    longest = _longest_body(node)
    while True:
        if index < len(children):
            child = children[index]
            index += 1
            if type(child) is Action:
                tokens += 1
                nodes += 1
                continue
            saved.append((node, children, index, tokens, nodes, nesting, longest))
            node = child
            children = _statements(node)
            index = 0
            tokens, nodes = _own_counts(node)
            nesting = 0
            longest = _longest_body(node)
            continue
        # Every control structure and the program node nest one level; the body is counted.
        depth = nesting + 1
        if not saved:
            return ProgramMetrics(tokens, nodes, depth, longest)
        child_tokens, child_nodes, child_longest = tokens, nodes, longest
        node, children, index, tokens, nodes, nesting, longest = saved.pop()
        tokens += child_tokens
        nodes += child_nodes
        if depth > nesting:
            nesting = depth
        if child_longest > longest:
            longest = child_longest


def measure(node: Node) -> ProgramMetrics:
    """All four metrics of `node` in one pass; cheaper than calling the functions one by one.

    For example `measure(parse("DEF run m( WHILE c( frontIsClear c) w( move turnLeft w) m)"))`
    is `ProgramMetrics(tokens=12, nodes=4, depth=2, longest_sequence=2)`.
    """
    cls = type(node)
    if cls is Action or cls is Perception:
        return _LEAF
    if cls is Not:
        return _NOT
    if cls in _EXTRA:
        return _measure_tree(node)
    if cls is ComposedProgram:
        parts = [_measure_tree(program) for program in node.programs]  # type: ignore[attr-defined]
        return ProgramMetrics(
            sum(p.tokens for p in parts),
            sum(p.nodes for p in parts),
            max(p.depth for p in parts),
            max(p.longest_sequence for p in parts),
        )
    if isinstance(node, Node):
        raise TypeError(f"measure() has no rule for {cls.__name__}")
    raise KarelValueError(f"metrics take an AST node, got {cls.__name__}; parse program text first")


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
