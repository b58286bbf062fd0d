"""The shape the code keeps: no function longer than a screenful and a half, and modules
that import one way (no cycle, even through imports inside functions)."""

from __future__ import annotations

import ast
from pathlib import Path

import bridge_pipeline

MAX_FUNCTION_LINES = 120


def test_no_function_is_longer_than_120_lines():
    package = Path(bridge_pipeline.__file__).parent
    long = []
    for path in sorted(package.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(package)}:{node.lineno} {node.name} ({n})")
    assert long == [], "split these along their phases: " + ", ".join(long)


def _import_graph() -> dict[str, set[str]]:
    """Module -> the package's modules it imports, at any depth of the file (function-level
    imports count: they are how a cycle hides). ``from pkg import submodule`` is an edge to
    the submodule, not to the package."""
    package = Path(bridge_pipeline.__file__).parent
    modules = {}
    for path in package.rglob("*.py"):
        parts = ("bridge_pipeline", *path.relative_to(package).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    edges: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module in modules:
                subs = {f"{node.module}.{a.name}" for a in node.names} & modules.keys()
                edges[name] |= subs
                if len(subs) < len(node.names):
                    edges[name].add(node.module)
            elif isinstance(node, ast.Import):
                edges[name] |= {a.name for a in node.names} & modules.keys()
    return edges


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def test_modules_import_one_way():
    edges = _import_graph()
    assert _cycles(edges) == []
    # the code location is the top: the graph it is built from never reaches back to it
    importers = sorted(m for m, deps in edges.items() if "bridge_pipeline.definitions" in deps)
    assert importers == []


def test_the_cycle_finder_finds_a_cycle():
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(edges) == [["a", "b", "c"]]
