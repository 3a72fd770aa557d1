"""Names the code and the docs cite exist, and a class name means one class."""
from __future__ import annotations

import ast
import collections
import importlib
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ("gridrt", "harness")
CITED = re.compile(r"``((?:gridrt|harness)(?:\.[A-Za-z_]\w*)+)|(?<!`)`((?:gridrt|harness)(?:\.[A-Za-z_]\w*)+)`")


def _files(*tops, ext=(".py", ".md")):
    for top in tops:
        for folder, _, names in os.walk(os.path.join(ROOT, top)):
            yield from (os.path.join(folder, n) for n in sorted(names) if n.endswith(ext))


def resolves(dotted: str) -> bool:
    """Whether a dotted name (gridrt.x.y) is a module, or an attribute of its longest module prefix."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for p in parts[i:]:
            if not hasattr(obj, p):
                return False
            obj = getattr(obj, p)
        return True
    return False


def test_resolves_tells_a_missing_name():
    assert resolves("gridrt.intersectors.NAMES") and resolves("harness.tablespec.TableSpec")
    assert not resolves("gridrt.intersect.NAMES") and not resolves("harness.tables.table_vii")


def test_every_cited_name_exists():
    cited = collections.defaultdict(set)
    for path in [*_files(*PACKAGES, "benchmarks", "tools", "tests", "docs"), os.path.join(ROOT, "README.md")]:
        with open(path, encoding="utf-8") as f:
            for a, b in CITED.findall(f.read()):
                cited[a or b].add(os.path.relpath(path, ROOT))
    assert len(cited) > 50
    missing = {name: sorted(where) for name, where in cited.items() if not resolves(name)}
    assert not missing, missing


def test_each_class_name_is_one_class():
    where = collections.defaultdict(list)
    for path in _files(*PACKAGES, ext=(".py",)):
        with open(path) as f:
            for node in ast.parse(f.read()).body:
                if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                    where[node.name].append(os.path.relpath(path, ROOT))
    assert len(where) > 30
    assert not {n: w for n, w in where.items() if len(w) > 1}
