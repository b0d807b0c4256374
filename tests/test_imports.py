"""savo's modules import one way: no import cycles, lazy (function-level) imports included."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SAVO = Path(__file__).resolve().parent.parent / "savo"



def module_names() -> dict:
    """Dotted name -> path of every module of the savo package."""
    out = {}
    for path in SAVO.rglob("*.py"):
        parts = path.relative_to(SAVO.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def import_graph(modules: dict, lazy: bool) -> dict:
    """Module -> the savo modules it imports (at module level, or anywhere in it with ``lazy``)."""
    def resolve(name: str):
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text())
        targets = set()
        for node in (ast.walk(tree) if lazy else tree.body):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("savo"):
                targets |= {resolve(f"{node.module}.{alias.name}") for alias in node.names}
            elif isinstance(node, ast.Import):
                targets |= {resolve(alias.name) for alias in node.names if alias.name.startswith("savo")}
        graph[name] = targets - {name, None}
    return graph


def cycles(graph: dict) -> set:
    """The strongly connected components of more than one module (Tarjan), as frozensets."""
    index: dict = {}
    low: dict = {}
    stack: list = []
    found = set()

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.add(frozenset(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_cycle_and_only_cycles():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert cycles(graph) == {frozenset("abc")}
    assert cycles({"a": {"b"}, "b": set()}) == set()


def test_the_graph_sees_a_lazy_import():
    graph = import_graph(module_names(), lazy=True)
    assert "savo.synth.shade" in graph["savo.synth.render"]
    assert "savo.synth.rays" in graph["savo.synth.shade"]


@pytest.mark.parametrize("lazy", [False, True], ids=["module-level", "lazy-included"])
def test_no_import_cycles(lazy):
    found = cycles(import_graph(module_names(), lazy))
    assert found == set(), f"import cycles: {[sorted(c) for c in found]}"


@pytest.mark.parametrize("module", ["savo.synth.rays", "savo.synth.shade", "savo.synth.render", "savo.synth.world",
                                    "savo.synth.terrain", "savo.commands.demo", "savo.train.system", "savo.train.kinds"])
def test_module_imports_alone_in_a_fresh_interpreter(module):
    done = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True, text=True,
                          cwd=SAVO.parent)
    assert done.returncode == 0, done.stderr
