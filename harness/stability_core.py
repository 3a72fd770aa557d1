"""What every case of the stability suite (``harness.stability``) shares: the engines (intersector x
precision), the tables of results, the tracer that runs and times hit queries, and the comparison
with the float64 brute force.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

import gridrt
from gridrt.intersectors import NAMES as INTERSECTORS
from gridrt.layout import PRECISIONS

from .bruteforce import intersect_bruteforce
from .timing import Protocol, time_calls

ENGINES = tuple((i, p) for p in PRECISIONS for i in INTERSECTORS)
REFERENCE = "float64 brute force"
EDGE_EPS = 1e-4
"""Barycentric band (widened by 1/cos θ) in which the brute force calls a ray ambiguous."""
TIE_REL = 1e-4
"""Two hits closer than this (relative) make the closest triangle ambiguous for float32."""


def engine_label(isect: str, prec: str) -> str:
    return f"{isect} {prec}"


# -- tables ------------------------------------------------------------------------------------------

@dataclass
class CaseTable:
    """One case's results: a value per engine (row) and sub-case (column), and each engine's speed.

    cells[(row, column)] is a float, or a string saying why there is no number (the engine cannot
    hold the scene, say). ``speed[row]`` accumulates (rays, seconds) of the engine's timed calls;
    ``unit`` is 'Mrays/s' for hit queries and 'fps' for rendered frames.
    """
    key: str
    title: str
    metric: str
    columns: list = field(default_factory=list)
    cells: dict = field(default_factory=dict)
    speed: dict = field(default_factory=dict)
    unit: str = "Mrays/s"
    notes: list = field(default_factory=list)
    percent: bool = True
    nan: int = 0          # NaN or infinite pixel values seen (image cases)

    def set(self, row, column, value):
        if column not in self.columns:
            self.columns.append(column)
        self.cells[(row, column)] = value

    def get(self, isect_or_row: str, prec: str | None = None, column: str | None = None):
        row = isect_or_row if prec is None else engine_label(isect_or_row, prec)
        return self.cells[(row, column)]

    def values(self, row: str) -> list:
        """The numeric cells of a row."""
        return [self.cells[(row, c)] for c in self.columns
                if isinstance(self.cells.get((row, c)), (int, float))]

    def time(self, row, rays, seconds):
        r, s = self.speed.get(row, (0, 0.0))
        self.speed[row] = (r + rays, s + seconds)

    def rows(self) -> list[str]:
        seen = []
        for row, _ in self.cells:
            if row not in seen:
                seen.append(row)
        return seen

    def markdown(self) -> str:
        head = ["engine"] + list(self.columns) + [self.unit]
        lines = [f"### {self.title}", "", self.metric, "", "| " + " | ".join(head) + " |",
                 "|" + "---|" * len(head)]
        for row in self.rows():
            cells = [row] + [_fmt(self.cells.get((row, c), ""), self.percent) for c in self.columns]
            rays, secs = self.speed.get(row, (0, 0.0))
            if self.unit == "fps":
                cells.append(f"{rays / secs:.1f}" if secs > 0 else "—")
            else:
                cells.append(f"{rays / secs / 1e6:.2f}" if secs > 0 else "—")
            lines.append("| " + " | ".join(cells) + " |")
        for n in self.notes:
            lines += ["", n]
        return "\n".join(lines) + "\n"


def _fmt(value, percent: bool) -> str:
    if isinstance(value, str):
        return value
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if percent:
        if value == 0:
            return "0"
        return f"{100 * value:.3g}%"
    if value == 0:
        return "0"
    return f"{value:.3g}"


# -- tracing -----------------------------------------------------------------------------------------

class Tracer:
    """Runs hit queries for the cases and times them.

    backend: 'cuda' | 'llvm' | None; repeats: timed calls after the first (0: time the first,
    compilation included, which is what the tests do; the report uses 2 or more); structure: a
    name of ``gridrt.structures.NAMES``, the acceleration structure of every query and image.
    """

    def __init__(self, backend=None, repeats: int = 0, structure: str = "uniform"):
        from gridrt import backend as _b
        from gridrt import structures
        self.backend = _b.resolve(backend)
        self.repeats = int(repeats)
        self.structure = structures.get(structure)

    def query(self, V, F, isect, prec, grid="auto"):
        """A HitQuery, or a string saying why the engine cannot hold the mesh. grid: a uniform
        grid spec (other structures build with their own, ``Structure.scene_spec``)."""
        try:
            return gridrt.HitQuery((V, F), isect, grid=self.structure.scene_spec(grid), backend=self.backend,
                                   precision=prec, structure=self.structure)
        except ValueError as e:
            # fp16 storage refuses coordinates beyond its range with a ValueError.
            if prec == "fp16" and "float16" in str(e):
                return "beyond fp16 range"
            raise

    def run(self, table: CaseTable, row: str, q, o, d, **kw):
        return self.timed(table, row, len(o), lambda: q.run(o, d, **kw))

    def timed(self, table: CaseTable, row: str, rays: int, fn):
        """Run ``fn()`` (repeats + 1 times when timing) and book ``rays`` rays to ``row``."""
        if self.repeats:  # the first call warms up; the median of the repeats is booked
            timing, out = time_calls(fn, Protocol(1, self.repeats))
            dt = timing["wall_s"]["median"]
        else:  # the first call alone, compilation included
            t0 = time.perf_counter()
            out = fn()
            dt = time.perf_counter() - t0
        table.time(row, rays, dt)
        return out


# -- meshes --------------------------------------------------------------------------------------------

def _unit(rng, n):
    d = rng.standard_normal((n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _in_ball(rng, n, centre, radius):
    return np.asarray(centre, np.float64) + _unit(rng, n) * radius * rng.random((n, 1)) ** (1 / 3)


def _edges(F):
    """Unique undirected edges (E, 2) of a mesh."""
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0)


def _interior(V, F):
    """Edges (E, 2) shared by two triangles and vertices (K,) not on a boundary edge."""
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    boundary = np.unique(uniq[count == 1])
    verts = np.setdiff1d(np.unique(F), boundary)
    return uniq[count == 2], verts


def _aim(origins, targets):
    o = np.asarray(origins, np.float32)
    return o, (np.asarray(targets, np.float64) - o.astype(np.float64)).astype(np.float32)


# -- comparisons against the brute force ----------------------------------------------------------------

def _reference(V, F, o, d, **kw):
    return intersect_bruteforce(V, F, o, d, edge_eps=EDGE_EPS, **kw)


def _unambiguous(ref) -> np.ndarray:
    return ~(ref.ambiguous(TIE_REL))


def mismatch(h, ref, keep=None) -> float:
    """Fraction of rays (of ``keep``) on which gridrt and the brute force disagree.

    A disagreement is a different hit/miss verdict, or a hit on a different triangle that is not
    within TIE_REL of the reference's closest one.
    """
    keep = np.ones(len(ref.hit), bool) if keep is None else keep
    hit = np.asarray(h.hit, bool)
    wrong = hit != ref.hit
    both = hit & ref.hit
    other = both & (h.tri != ref.tri_first)
    if other.any():
        # Another triangle at (almost) the same distance is as good an answer.
        t_ref = ref.t_first
        with np.errstate(invalid="ignore"):
            close = np.abs(h.t.astype(np.float64) - t_ref) <= TIE_REL * np.abs(t_ref)
        wrong |= other & ~close
    n = int(keep.sum())
    return float(wrong[keep].sum() / n) if n else 0.0
