"""The one traversal mechanism: generic children/replace over dataclass fields, and a visitor base.

Everything that walks programs (printers, metrics, compilers, mutation operators) goes through
`children`, `replace`, `iter_nodes` or `Visitor`. All of them are iterative, so a program nested
1,000 levels deep is walked without touching Python's recursion limit.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any, Generic, TypeVar

from karel_lang.ast import Node, init_fields
from karel_lang.errors import KarelValueError

__all__ = ["Transformer", "Visitor", "children", "iter_nodes", "replace"]

R = TypeVar("R")
N = TypeVar("N", bound=Node)


def children(node: Node) -> tuple[Node, ...]:
    """The child nodes of `node`, in field order, with tuple fields flattened."""
    out: list[Node] = []
    for name in node.child_fields:
        value = getattr(node, name)
        if isinstance(value, tuple):
            out.extend(value)
        else:
            out.append(value)
    return tuple(out)


def replace(node: N, **changes: Any) -> N:
    """A copy of `node` with some fields replaced (validated like any new node).

    Calls the constructor directly with the field names cached per class: mutation operators
    rebuild a root-to-site path of nodes for every neighbour, and `dataclasses.replace`
    re-derives the field list on each call (several times slower).
    """
    cls = type(node)
    names = init_fields(cls)
    unknown = [name for name in changes if name not in names]
    if unknown:
        raise KarelValueError(
            f"{cls.__name__} has no field {', '.join(map(repr, sorted(unknown)))}; "
            f"its fields are {', '.join(names)}"
        )
    return cls(*[changes[name] if name in changes else getattr(node, name) for name in names])


def iter_nodes(node: Node) -> Iterator[Node]:
    """All nodes of the tree rooted at `node`, in pre-order (a node before its children)."""
    stack = [node]
    while stack:
        current = stack.pop()
        yield current
        stack.extend(reversed(children(current)))


class Visitor(Generic[R]):
    """Bottom-up visitor with `visit_<NodeClass>` dispatch and a `generic_visit` fallback.

    A handler receives the node and then, one argument per child field in declaration order,
    the results already computed for that field's children: a single result for a node field,
    a tuple of results for a tuple field. For example::

        class CountActions(Visitor[int]):
            def visit_Action(self, node):
                return 1

            def generic_visit(self, node, *fields):
                return sum(sum(f) if isinstance(f, tuple) else f for f in fields)

    The walk is iterative (an explicit stack), so deep programs never hit the recursion limit.
    """

    def visit(self, node: Node) -> R:
        # The walk keeps one explicit stack. A node is pushed once with `layout` None; when it
        # has children it is pushed again with its layout (the size of each child field: -1 for
        # a single node, n for a tuple of n) above its children, so that by the time it is popped
        # the second time its children's results sit on top of `results`. Leaves are handled on
        # the spot. Handlers are looked up once per node class and walk.
        handlers: dict[type[Node], Callable[..., R]] = {}
        results: list[R] = []
        stack: list[tuple[Node, list[int] | None]] = [(node, None)]
        pop, push, emit = stack.pop, stack.append, results.append
        while stack:
            current, layout = pop()
            cls = type(current)
            handler = handlers.get(cls)
            if handler is None:
                handler = getattr(self, "visit_" + cls.__name__, self.generic_visit)
                handlers[cls] = handler
            if layout is None:
                names = cls.child_fields
                if not names:
                    emit(handler(current))
                    continue
                layout = []
                kids: list[Node] = []
                for name in names:
                    value = getattr(current, name)
                    if isinstance(value, tuple):
                        layout.append(len(value))
                        kids.extend(value)
                    else:
                        layout.append(-1)
                        kids.append(value)
                push((current, layout))
                stack.extend((kid, None) for kid in reversed(kids))
                continue
            emit(handler(current, *_pop_fields(layout, results)))
        return results[0]

    def generic_visit(self, node: Node, *fields: Any) -> R:
        raise NotImplementedError(
            f"{type(self).__name__} has no visit_{type(node).__name__} and no generic_visit"
        )


def _pop_fields(layout: list[int], results: list[Any]) -> list[Any]:
    """Pop one node's child results off `results`, grouped by field as `layout` says."""
    total = 0
    for size in layout:
        total += 1 if size < 0 else size
    start = len(results) - total
    flat = results[start:]
    del results[start:]
    fields: list[Any] = []
    position = 0
    for size in layout:
        if size < 0:
            fields.append(flat[position])
            position += 1
        else:
            fields.append(tuple(flat[position : position + size]))
            position += size
    return fields


class Transformer(Visitor[Node]):
    """A visitor that rebuilds the tree; override `visit_<NodeClass>` to change some nodes.

    The default rebuilds each node from its (possibly transformed) children, reusing the node
    itself when nothing below it changed.
    """

    def generic_visit(self, node: Node, *fields: Any) -> Node:
        changes = {
            name: value
            for name, value in zip(node.child_fields, fields, strict=True)
            if not _same(value, getattr(node, name))
        }
        return replace(node, **changes) if changes else node


def _same(new: Any, old: Any) -> bool:
    """Identity, element-wise for tuples (value equality would recurse through the tree)."""
    if isinstance(old, tuple):
        return len(new) == len(old) and all(a is b for a, b in zip(new, old, strict=True))
    return new is old
