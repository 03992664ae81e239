"""The package's layers point one way and its modules import no cycle (walked with ``ast``).

cli -> stages (and the policy runtime, ``lfdpipe.policy``) -> tasks/families -> config,
sim, io, signal, models, segment, report -> the base (errors, sections, schemas,
executor, progress). The config loader knows no task: its caller
(``lfdpipe.tasks.load_config``) gives it the task's config class. A module may import
its own layer or a lower one. Every import counts - at the top of a module or inside a
function - and importing ``a.b.c`` imports the packages ``a`` and ``a.b`` first.
"""

from __future__ import annotations

import ast
import collections
from pathlib import Path

from tests.conftest import ROOT

PACKAGE = ROOT / "lfdpipe"
_LAYER = {"cli": 5, "__main__": 5, "testing": 5, "stages": 4, "policy": 4, "tasks": 3}
_LAYER |= dict.fromkeys(("config", "sim", "io", "signal", "models", "segment", "report"), 2)


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports() -> dict[str, set[str]]:
    """Return module -> the lfdpipe modules it imports (the most specific existing one)."""
    paths = {_module(p): p for p in PACKAGE.rglob("*.py")}

    def existing(name: str) -> str:
        while name and name not in paths:
            name = name.rpartition(".")[0]
        return name

    out: dict[str, set[str]] = collections.defaultdict(set)
    for mod, path in paths.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, base] if base else up)
                names = [base, *(f"{base}.{a.name}" for a in node.names)]
            for name in names:
                if name.startswith("lfdpipe") and (target := existing(name)) and target != mod:
                    out[mod].add(target)
    return out


def _layer(mod: str) -> int:
    parts = mod.split(".")
    return _LAYER.get(parts[1], 1) if len(parts) > 1 else 1


def _with_packages(edges: dict[str, set[str]]) -> dict[str, set[str]]:
    """Add the packages an import runs first (``a.b.c`` runs ``a/b/__init__``)."""
    out = {m: set(ts) for m, ts in edges.items()}
    for mod, targets in edges.items():
        for t in targets:
            while t.count(".") > 1:
                t = t.rpartition(".")[0]
                if not mod.startswith(t + "."):
                    out[mod].add(t)
    return out


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Return the strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while (w := stack.pop()) != v:
                on.discard(w)
                comp.append(w)
            on.discard(v)
            if comp:
                found.append(sorted([v, *comp]))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def test_no_module_imports_a_higher_layer() -> None:
    edges = _imports()
    upward = {(m, t) for m, ts in edges.items() for t in ts if _layer(t) > _layer(m)}
    assert upward == set()


def test_no_import_cycle() -> None:
    assert _cycles(_with_packages(_imports())) == []


def test_the_walk_sees_imports_inside_functions_and_package_inits() -> None:
    # the walk itself: a known upward edge that sits inside a function is found
    edges = _imports()
    assert "lfdpipe.tasks.registry" in edges["lfdpipe.tasks"]  # the registry's package init
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []
