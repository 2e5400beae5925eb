"""The package's shape: no import cycle between modules of ``uwfuse`` (function-level imports
included), ``io`` independent of ``estimate``, nothing imports ``research/`` or
``benchmarks/``, and no module grows past its size limit."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "uwfuse"


def modules() -> dict[str, Path]:
    """Dotted module name → file, for every module of ``uwfuse`` (a package by its name)."""
    out = {}
    for p in sorted(PKG.rglob("*.py")):
        parts = list(p.relative_to(PKG.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def imported_names(path: Path, name: str) -> set[str]:
    """Every module name ``path`` (module ``name``) imports, anywhere in it: ``import a.b`` →
    a.b; ``from a import b`` → a, and a.b as well where that is a module (its absolute name)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.add(module)
            out |= {f"{module}.{a.name}" for a in node.names}
    return out


def import_graph() -> dict[str, set[str]]:
    """Module → the modules of ``uwfuse`` it imports."""
    mods = modules()
    return {m: imported_names(p, m) & set(mods) - {m} for m, p in mods.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_cycle_finder_sees_a_function_level_cycle() -> None:
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(g) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_import_of_a_package_counts_as_an_edge_to_it(tmp_path: Path) -> None:
    p = tmp_path / "m.py"
    p.write_text("def f():\n    from uwfuse.fuse import noise\n    from . import x\n")
    got = imported_names(p, "uwfuse.fuse.m")
    assert {"uwfuse.fuse", "uwfuse.fuse.noise", "uwfuse.fuse.x"} <= got


def test_no_import_cycle_between_modules() -> None:
    graph = import_graph()
    assert len(graph) > 50 and graph["uwfuse.fuse"]  # the graph is really built
    assert cycles(graph) == []


def test_io_does_not_import_estimate() -> None:
    graph = import_graph()
    bad = {
        m: sorted(d for d in deps if d.startswith("uwfuse.estimate"))
        for m, deps in graph.items()
        if m.startswith("uwfuse.io")
    }
    assert {m: d for m, d in bad.items() if d} == {}


def test_nothing_imports_research_or_benchmarks() -> None:
    bad = {
        m: sorted(
            n
            for n in imported_names(p, m)
            if n.split(".")[0] in ("research", "benchmarks", "tests")
        )
        for m, p in modules().items()
    }
    assert {m: d for m, d in bad.items() if d} == {}


@pytest.mark.parametrize(("pattern", "limit"), [("**/*.py", 500), ("estimate/pipeline.py", 150)])
def test_module_sizes(pattern: str, limit: int) -> None:
    sizes = {
        str(p.relative_to(PKG)): len(p.read_text(encoding="utf-8").splitlines())
        for p in PKG.glob(pattern)
    }
    assert sizes, pattern
    assert {f: n for f, n in sizes.items() if n > limit} == {}
