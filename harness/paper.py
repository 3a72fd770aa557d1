"""The paper's own numbers (harness/paper_numbers.toml) as Python data.

    >>> from harness import paper
    >>> paper.table("XII")[0]
    {'scene': 'Dist_I', 'grid': 50, 'cpu_fps': 1.4, 'gpu_fps': 17.2, 'acceleration': 12.29}
"""
from __future__ import annotations

import functools
import re
import tomllib
from pathlib import Path

PATH = Path(__file__).with_name("paper_numbers.toml")

_NUMERALS = ((1000, "M"), (900, "CM"), (500, "D"), (400, "CD"), (100, "C"), (90, "XC"), (50, "L"), (40, "XL"),
             (10, "X"), (9, "IX"), (5, "V"), (4, "IV"), (1, "I"))


def roman(n: int) -> str:
    """n >= 1 in Roman numerals, as the paper numbers its tables: 7 -> 'VII', 14 -> 'XIV'."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"a table number is an integer >= 1, got {n!r}")
    out = []
    for value, numeral in _NUMERALS:
        count, n = divmod(n, value)
        out.append(numeral * count)
    return "".join(out)


@functools.lru_cache(maxsize=1)
def _cached() -> dict:
    with open(PATH, "rb") as f:
        return tomllib.load(f)


def load() -> dict:
    """The whole file as a dict (a fresh copy: callers may modify it)."""
    import copy
    return copy.deepcopy(_cached())


def _key(name) -> str:
    """'VII', 'Table VII', 'table_vii' and 7 all name Table VII."""
    if isinstance(name, int):
        return roman(name)
    key = re.sub(r"^table[\s_]*", "", str(name).strip(), flags=re.IGNORECASE).upper()
    return roman(int(key)) if key.isdigit() and int(key) > 0 else key


def table(name) -> list[dict]:
    """The rows of one table, each a dict keyed by the table's column names."""
    tables = _cached()["tables"]
    key = _key(name)
    if key not in tables:
        raise KeyError(f"the paper has no table {name!r}; known: {', '.join(tables)}")
    t = tables[key]
    return [dict(zip(t["columns"], row, strict=True)) for row in t["rows"]]


def scene(name: str) -> dict:
    """A test case of Tables II-IV with the image size and best grid the paper gives for it.

    Keys: scene, objects, lights, triangles (the paper's), figure, width, height, grid, and
    shipped_triangles where this repository's scene knowingly differs (the Bunny).
    """
    data = _cached()
    for key in ("II", "III", "IV"):
        for row in table(key):
            if row["scene"] == name:
                width, height = data["resolution"].get(name, data["resolution"]["default"])
                out = dict(row, width=width, height=height, grid=data["best_grid"].get(name, "auto"))
                out["shipped_triangles"] = data.get("shipped", {}).get(name, {}).get("triangles", row["triangles"])
                return out
    raise KeyError(f"no test case {name!r} in Tables II-IV")


def scene_names() -> list[str]:
    """The paper's test cases in table order."""
    return [row["scene"] for key in ("II", "III", "IV") for row in table(key)]
