"""The harness's modules import one another without cycles (lazy imports inside functions count:
a cycle there still ties two modules' jobs together)."""
from __future__ import annotations

import ast
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def imports(package: str) -> dict[str, set[str]]:
    """module -> the modules of the same package it imports anywhere in its file."""
    folder = os.path.join(ROOT, package)
    mods = {f[:-3] for f in os.listdir(folder) if f.endswith(".py") and f != "__init__.py"}
    out = {}
    for m in mods:
        with open(os.path.join(folder, m + ".py")) as f:
            tree = ast.parse(f.read())
        deps = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.level == 1 or (node.module or "").split(".")[0] == package):
                name = (node.module or "").removeprefix(package).strip(".")
                deps.update([name] if name else [a.name for a in node.names])
            elif isinstance(node, ast.Import):
                deps.update(a.name.split(".")[1] for a in node.names if a.name.startswith(package + "."))
        out[m] = {d.split(".")[0] for d in deps} & mods - {m}
    return out


def cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of graph, or None."""
    state, stack = {}, []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == "open":
                return stack[stack.index(d):] + [d]
            if d not in state and (found := visit(d)):
                return found
        stack.pop()
        state[m] = "done"
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_the_cycle_finder_finds_one():
    assert cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert cycle({"a": {"b"}, "b": set()}) is None


def test_the_harness_has_no_import_cycle():
    graph = imports("harness")
    assert {"tables", "paper_tables", "ablate"} <= set(graph) and "paper_tables" in graph["tables"]
    assert cycle(graph) is None, " -> ".join(cycle(graph))
