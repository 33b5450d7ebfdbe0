"""The packages' layering, read from their imports (lazy ones included).

Bottom to top: `karel_lang` (language, world, interpreter); `synth` (strategy API, evaluator,
dataset, VAE, strategies) and `rl` (tasks, evaluation, environments), where `rl` may use
`synth` but `synth` never uses `rl`; the command line `karel_cli` on top. Every `import`,
`from ... import` (at any depth: inside functions too) and `importlib.import_module("...")`
with a literal name counts as an arrow; imports under `if TYPE_CHECKING:` do not, since they
never run.

Import circles between modules are refused too, except the documented lazy ones below.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# What each package may import (besides itself and third-party code).
MAY_IMPORT = {
    "karel_lang": set(),
    "synth": {"karel_lang"},
    "rl": {"karel_lang", "synth"},
    "karel_cli": {"karel_lang", "synth", "rl"},
}

# Circles kept on purpose: the lower module imports the higher one inside a function, only to
# give its objects a `__str__` in the form the higher module prints (a node prints as its
# program text, a world as its .kworld text). Each lazy edge is commented where it is.
DOCUMENTED_LAZY_EDGES = {
    ("karel_lang.ast", "karel_lang.printer"),
    ("karel_lang.world", "karel_lang.kworld"),
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@cache
def _modules() -> dict[str, Path]:
    return {
        _module_name(path): path
        for package in MAY_IMPORT
        for path in sorted((ROOT / package).rglob("*.py"))
    }


def _is_type_checking_block(node: ast.AST) -> bool:
    if not isinstance(node, ast.If):
        return False
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imported_names(module: str, path: Path, node: ast.AST) -> list[str]:
    """The project modules one node imports (a `from P import m` names P.m when m is one)."""
    known = _modules()
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if isinstance(node, ast.ImportFrom):
        if node.level:
            base = module.split(".")
            if path.name != "__init__.py":
                base = base[:-1]
            base = base[: len(base) - (node.level - 1)]
            source = ".".join([*base, *([node.module] if node.module else [])])
        else:
            source = node.module or ""
        submodules = [f"{source}.{a.name}" for a in node.names if f"{source}.{a.name}" in known]
        return submodules or [source]
    if (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Attribute | ast.Name)
        and getattr(node.func, "attr", getattr(node.func, "id", None)) == "import_module"
        and node.args
        and isinstance(node.args[0], ast.Constant)
        and isinstance(node.args[0].value, str)
    ):
        return [node.args[0].value]
    return []


@cache
def _edges() -> dict[str, dict[str, int]]:
    """module → {imported project module: line of the first such import}."""
    known = _modules()
    edges: dict[str, dict[str, int]] = {}
    for module, path in known.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        pending: list[ast.AST] = [tree]
        while pending:
            node = pending.pop()
            if _is_type_checking_block(node):
                pending.extend(node.orelse)  # type: ignore[attr-defined]
                continue
            for name in _imported_names(module, path, node):
                # `import a.b.c` also runs a and a.b; the arrow that matters is the deepest.
                while name and name not in known:
                    name = name.rpartition(".")[0]
                if name and name != module:
                    edges.setdefault(module, {}).setdefault(name, getattr(node, "lineno", 0))
            pending.extend(ast.iter_child_nodes(node))
    return edges


def _package(module: str) -> str:
    return module.partition(".")[0]


def test_every_package_is_walked() -> None:
    for package in MAY_IMPORT:
        assert package in _modules(), f"{package}/__init__.py is missing"
    assert "karel_lang.parser" in _modules() and "karel_cli.app" in _modules()


def test_no_module_imports_a_layer_above_its_own() -> None:
    upward = [
        f"{_modules()[source].relative_to(ROOT)}:{line}: {source} imports {target}"
        for source, targets in _edges().items()
        for target, line in targets.items()
        if _package(target) != _package(source)
        and _package(target) not in MAY_IMPORT[_package(source)]
    ]
    assert not upward, "imports that go up a layer:\n" + "\n".join(sorted(upward))


def _circles() -> list[list[str]]:
    """Strongly connected groups of more than one module (Tarjan, iteratively)."""
    edges = {
        source: [t for t in targets if (source, t) not in DOCUMENTED_LAZY_EDGES]
        for source, targets in _edges().items()
    }
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[list[str]] = []
    for root in _modules():
        if root in index:
            continue
        work = [(root, iter(edges.get(root, ())))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(edges.get(child, ()))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                group = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    group.append(member)
                    if member == node:
                        break
                if len(group) > 1:
                    groups.append(sorted(group))
    return groups


def test_no_import_circles_but_the_documented_lazy_ones() -> None:
    assert _circles() == []


@pytest.mark.parametrize("edge", sorted(DOCUMENTED_LAZY_EDGES))
def test_documented_lazy_edges_exist_and_are_lazy(edge: tuple[str, str]) -> None:
    source, target = edge
    assert target in _edges().get(source, {}), f"{source} no longer imports {target}: drop it"
    tree = ast.parse(_modules()[source].read_text(encoding="utf-8"))
    for node in tree.body:  # a top-level import of it would make the circle real
        assert target not in _imported_names(source, _modules()[source], node)


def test_the_walk_sees_lazy_and_importlib_imports() -> None:
    source = "def f():\n    import rl.evaluate\n    importlib.import_module('synth.api')\n"
    tree = ast.parse(source)
    found = [
        name
        for node in ast.walk(tree)
        for name in _imported_names("karel_lang.x", ROOT / "karel_lang" / "x.py", node)
    ]
    assert found == ["rl.evaluate", "synth.api"]
