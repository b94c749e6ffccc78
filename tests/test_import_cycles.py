"""No import circle among the ``mtrr_kg`` modules.

The import graph is read from the source with :mod:`ast` (no module is imported): every ``import``
and ``from … import`` counts, at module level or inside a function (a lazy import is still a
dependency, and a circle through one is a circle as soon as that function runs), except those under
``if TYPE_CHECKING:``, which never run. A package's ``__init__`` importing its own submodules is an
edge like any other; a submodule importing its package's ``__init__`` back makes a circle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import mtrr_kg

ROOT = Path(mtrr_kg.__file__).resolve().parent


def module_names() -> dict[str, Path]:
    """Dotted module name → source file, for every module of the package."""
    out: dict[str, Path] = {}
    for path in sorted(ROOT.rglob("*.py")):
        parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    found: list[ast.Import | ast.ImportFrom] = []
    stack: list[ast.AST] = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node):
            stack.extend(node.orelse)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.append(node)
        stack.extend(ast.iter_child_nodes(node))
    return found


def _resolve(module: str, path: Path, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    base = package[: len(package) - node.level + 1]
    return ".".join([*base, *([node.module] if node.module else [])])


def import_graph() -> dict[str, set[str]]:
    """Module → the ``mtrr_kg`` modules it imports."""
    modules = module_names()
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        for node in _imports(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                source = _resolve(name, path, node)
                # ``from pkg import sub`` imports the submodule ``pkg.sub`` when there is one.
                targets = [
                    f"{source}.{a.name}" if f"{source}.{a.name}" in modules else source for a in node.names
                ]
            graph[name].update(t for t in targets if t in modules and t != name)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected group of more than one module (Tarjan), each as a sorted list."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    groups: list[list[str]] = []
    counter = 0

    def visit(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return groups


def test_the_walker_finds_a_circle_and_its_lazy_imports() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(graph) == [["a", "b", "c"]]
    tree = ast.parse(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import x\ndef f():\n    import y\n"
    )
    assert [n.names[0].name for n in _imports(tree) if isinstance(n, ast.Import)] == ["y"]


def test_the_store_modules_are_in_the_graph() -> None:
    graph = import_graph()
    assert "mtrr_kg.store.history.engine" in graph["mtrr_kg.store.history"]
    assert "mtrr_kg.store.history.journal" in graph["mtrr_kg.store.history.writes"]
    assert "mtrr_kg.store.base" in graph["mtrr_kg.store.oxigraph"]


def test_no_import_circle_among_mtrr_kg_modules() -> None:
    found = cycles(import_graph())
    if found:
        pytest.fail("import circles: " + "; ".join(" ↔ ".join(group) for group in found))


def test_no_back_end_imports_the_url_table_that_imports_it() -> None:
    # graph.py imports its back ends by name (importlib), which the walker above cannot see: so the
    # other direction is checked here, to keep graph.py -> back end the only way round.
    from mtrr_kg.store.graph import _IMPLEMENTATIONS

    graph = import_graph()
    back_ends = {module for module, _ in _IMPLEMENTATIONS.values()}
    assert back_ends == {"mtrr_kg.store.memory", "mtrr_kg.store.oxigraph", "mtrr_kg.store.remote"}
    for module in back_ends:
        seen: set[str] = set()
        todo = [module]
        while todo:  # everything the back end imports, directly or not
            for target in graph[todo.pop()] - seen:
                seen.add(target)
                todo.append(target)
        assert "mtrr_kg.store.graph" not in seen, f"{module} imports mtrr_kg.store.graph"
