"""Two-level grid over a triangle mesh (Kalojanov, Billeter and Slusallek, EG 2011): a vectorised numpy build.

A coarse top grid (``build_grid`` at a low density, ``top`` cells per triangle) whose every
non-empty cell holds its own uniform grid, at a resolution chosen from the cell's triangle count
(``leaf`` cells per triangle, the density rule of ``gridrt.grid.resolve_resolution`` applied to
the cell): dense parts of a scene get fine cells, sparse ones few, empty space none.

Conventions (shared with its traversal, ``gridrt.twotraverse``):

* The top grid is a ``Grid``'s box and resolution (``lo``, ``hi``, ``res``, ``cell_size``), with
  its cell conventions. ``top`` (T, 2) uint32 holds one record per top cell: for a cell with
  triangles ``(offset, rx | ry << 8 | rz << 16)``, its leaf grid's first cell in the leaf cell
  list and its resolution (1-255 per axis); for an empty one ``(reach, 0)``, the chessboard
  distance of ``Grid.empty_reach`` over the top grid.
* Leaf cell ``(i, j, k)`` of top cell ``c`` is the closed cube ``c + [i, i+1] / r x ...`` in top
  grid coordinates (``(p - lo) / cell_size``): leaf grid coordinates are ``(g - c) * r``. Its
  linear index is ``offset + i + rx * (j + ry * k)``.
* The leaf cells are stored in the uniform grid's CSR form (``cell_start``, ``tri_index``), so a
  grid storage (``gridrt.layout``) holds them as it holds a uniform grid's cells.

Both levels decide overlap with the uniform build's separating axis test, the leaf level on the
leaf grid coordinates of each (top cell, triangle) reference.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from . import memory
from .grid import GridError, _offsets, _overlap, _pairs, _triangles, build_grid, plan_grid

TOP_DENSITY = 1.0 / 8.0
"""Top cells per triangle of 'auto'."""
LEAF_DENSITY = 4.0
"""Leaf cells per triangle reference of a top cell, for 'auto'."""
MAX_LEAF_RES = 255
"""Leaf cells per axis of one top cell at most (8 bits of its record)."""
REACH_GAP = 4
"""Empty leaf cells beyond a leaf grid's border counted in its cells' reach (``TwoLevelGrid.empty_reach``)."""
BYTES_PER_REF = 200
"""Host bytes per (top cell, triangle) reference while the leaf level is built: its box, leaf grid
origin and scale, candidate ranges (int64, float64)."""


class TwoLevelError(GridError):
    """A bad two-level spec, or a build over the memory budget (the message says how to fix it)."""


def top_grid_over_budget(res, cells: int, candidates: int, needed: int, max_bytes: int) -> TwoLevelError:
    """The error of a top grid (resolution res, cells, up to candidates references) that needs
    more than max_bytes to build (here and in ``gridrt.twolevel_device``)."""
    return TwoLevelError(f"two-level top grid {'x'.join(str(int(r)) for r in res)} ({cells:,} cells, up to "
                         f"{candidates:,} references) needs about {needed:,} bytes to build, more than "
                         f"max_bytes={max_bytes:,}; lower {{'top': lam}} or raise max_bytes")


def leaf_level_over_budget(cells: int, top_cells: int, candidates: int, needed: int, max_bytes: int) -> TwoLevelError:
    """The error of a leaf level (cells leaf cells in top_cells occupied top cells, up to
    candidates references) that needs more than max_bytes to build."""
    return TwoLevelError(f"two-level leaf level ({cells:,} cells in {top_cells:,} top cells, up to {candidates:,} "
                         f"references) needs about {needed:,} bytes to build, more than max_bytes={max_bytes:,}; "
                         "lower {'leaf': lam} or raise max_bytes")


@dataclass
class TwoLevelStats:
    """Summary of a built two-level grid, in the sense of ``GridStats``. ``bytes``: the top
    records, the leaf cell offsets and the references as stored."""
    resolution: tuple[int, int, int]   # the top grid's
    top_cells: int
    empty_top_fraction: float
    cells: int                          # leaf cells
    empty_fraction: float               # of the leaf cells
    references: int
    mean_per_nonempty: float            # over non-empty leaf cells
    max_per_cell: int
    max_leaf_resolution: int
    bytes: int
    build_seconds: float

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["resolution"] = list(self.resolution)
        return d


@dataclass
class TwoLevelGrid:
    """A two-level grid in flat arrays; see the module docstring for the layout."""
    lo: np.ndarray          # (3,) float64 top grid box
    hi: np.ndarray          # (3,) float64
    res: np.ndarray         # (3,) int64 top resolution
    top: np.ndarray         # (T, 2) uint32 top cell records
    leaf_res: np.ndarray    # (T, 3) int64 leaf resolution of each top cell (0 for an empty one)
    cell_start: np.ndarray  # (L + 1,) uint32 leaf cell offsets into tri_index
    tri_index: np.ndarray   # (R,) uint32
    stats: TwoLevelStats

    @property
    def cell_size(self) -> np.ndarray:
        """(3,) float64 edge lengths of a top cell."""
        return (self.hi - self.lo) / self.res

    def empty_reach(self) -> np.ndarray:
        """(L,) uint32: how many leaf cells a ray may advance from each leaf cell in one step, as
        ``Grid.empty_reach`` within each leaf grid: the leaf cells of the block of (2d-1)^3 centred
        on an empty cell of reach d are empty (the block may reach past its grid, and a ray then
        leaves its top cell within the jump). Cells with triangles have 1. Distances are not
        taken further than ``REACH_GAP`` cells past a grid's border."""
        empty = np.diff(self.cell_start) == 0
        reach = np.ones(len(empty), np.uint32)
        full = np.flatnonzero(self.leaf_res[:, 0] > 0)
        if not empty.any():
            return reach
        from scipy.ndimage import distance_transform_cdt
        r = self.leaf_res[full]
        offset = self.top[full, 0].astype(np.int64)
        # the leaf grids of one (rx, ry) stacked along z, REACH_GAP empty planes apart (a cell's
        # distance to a full cell of the next grid is then no greater than its true reach)
        group = r[:, 0] * (MAX_LEAF_RES + 1) + r[:, 1]
        for key in np.unique(group):
            sel = np.flatnonzero(group == key)
            rx, ry = int(r[sel[0], 0]), int(r[sel[0], 1])
            planes = r[sel, 2] + REACH_GAP
            grid_of = np.repeat(np.arange(len(sel)), planes)
            z = np.arange(len(grid_of)) - np.repeat(np.cumsum(planes) - planes, planes)
            real = z < r[sel, 2][grid_of]
            start = np.where(real, offset[sel][grid_of] + z * rx * ry, -1)
            idx = start[:, None] + np.arange(rx * ry)[None, :]
            idx[~real] = -1
            vol = np.where(idx >= 0, empty[np.maximum(idx, 0)], True).reshape(-1, ry, rx)
            g = REACH_GAP
            vol = np.pad(vol, ((g, 0), (g, g), (g, g)), constant_values=True)
            d = distance_transform_cdt(vol, metric="chessboard")[g:, g:-g, g:-g].reshape(idx.shape)
            reach[idx[real]] = np.maximum(d[real], 1)
        return reach


@dataclass(frozen=True)
class TwoLevelParams:
    top: float
    leaf: float


def resolve_params(spec) -> TwoLevelParams:
    """The densities of a two-level spec: ``'auto'`` (``TOP_DENSITY``, ``LEAF_DENSITY``) or a dict
    with either of ``top`` (top cells per triangle) and ``leaf`` (leaf cells per reference of a top
    cell), finite numbers > 0. TwoLevelError (a ValueError) for anything else."""
    if isinstance(spec, str) and spec.strip().lower() == "auto":
        return TwoLevelParams(TOP_DENSITY, LEAF_DENSITY)
    if not isinstance(spec, dict):
        raise TwoLevelError(f"unknown two-level spec {spec!r}: use 'auto' or a dict of top, leaf (cells per "
                            "triangle; a grid size belongs to the uniform grid)")
    unknown = set(spec) - {"top", "leaf"}
    if unknown:
        raise TwoLevelError(f"unknown two-level spec keys {sorted(map(str, unknown))}; use top, leaf")
    out = {}
    for key, default in (("top", TOP_DENSITY), ("leaf", LEAF_DENSITY)):
        lam = spec.get(key, default)
        if isinstance(lam, (bool, np.bool_)) or not isinstance(lam, (int, float, np.integer, np.floating)) \
                or not math.isfinite(lam) or lam <= 0:
            raise TwoLevelError(f"two-level {key} density must be a finite number > 0 (cells per triangle), "
                                f"got {lam!r}")
        out[key] = float(lam)
    return TwoLevelParams(**out)


def leaf_resolutions(counts: np.ndarray, cell_size: np.ndarray, density: float) -> np.ndarray:
    """(T, 3) int64 leaf resolution of top cells holding counts (T,) references: ``density``
    cells per reference, cubic cells (``resolve_resolution``'s density rule on the cell's box),
    1 to ``MAX_LEAF_RES`` per axis where count > 0, 0 where the cell is empty."""
    per_length = np.cbrt(density * counts / float(np.prod(cell_size)))
    r = np.clip(np.floor(per_length[:, None] * cell_size[None, :] + 0.5), 1, MAX_LEAF_RES).astype(np.int64)
    return np.where(counts[:, None] > 0, r, 0)


def build_twolevel(vertices, faces, spec="auto", *, max_bytes=None) -> TwoLevelGrid:
    """Build the two-level grid of a triangle mesh.

    vertices (V,3) float32/64; faces (F,3) int; spec: see ``resolve_params``; max_bytes: the most
    memory the build may use (default: the host's ``gridrt.memory.budget``), checked for each level
    before its arrays are made (TwoLevelError names the level, its cells and the bytes when over).
    """
    t_start = time.perf_counter()
    if max_bytes is None:
        max_bytes = memory.budget("llvm").host
    p = resolve_params(spec)
    tri = _triangles(vertices, faces)
    plan = plan_grid(vertices, faces, {"density": p.top})
    needed = memory.grid_build_bytes(plan.cells, plan.candidates, plan.num_triangles)
    if needed > max_bytes:
        raise top_grid_over_budget(plan.res, plan.cells, plan.candidates, needed, max_bytes)
    del plan
    top = build_grid(vertices, faces, {"density": p.top}, max_bytes=max_bytes)
    lo, res, size = top.lo, top.res, top.cell_size
    counts = np.diff(top.cell_start).astype(np.int64)
    leaf_res = leaf_resolutions(counts, size, p.leaf)
    leaf_cells = leaf_res.prod(axis=1)
    offset = np.concatenate([[0], np.cumsum(leaf_cells)])
    n_leaf = int(offset[-1])

    # one (top cell, triangle) reference per row: its leaf grid coordinates are (g - c) * r
    ref_cell = np.repeat(np.arange(len(counts)), counts)
    ref_tri = top.tri_index.astype(np.int64)
    nx, ny = int(res[0]), int(res[1])
    c3 = np.stack([ref_cell % nx, (ref_cell // nx) % ny, ref_cell // (nx * ny)], axis=1)
    r3 = leaf_res[ref_cell]
    g = (tri[ref_tri] - lo) / size              # (R, 3 vertices, 3 axes) top grid coordinates
    del tri
    g -= c3[:, None, :]
    g *= r3[:, None, :]
    gmin, gmax = g.min(axis=1), g.max(axis=1)
    first = np.clip(np.ceil(gmin) - 1, 0, r3 - 1).astype(np.int64)
    last = np.clip(np.floor(gmax), 0, r3 - 1).astype(np.int64)
    # A reference whose box rounds to outside its top cell's grid keeps the border cells it is
    # clipped to, untested: more references are never wrong, fewer could be.
    outside = np.any((np.floor(gmax) < 0) | (np.ceil(gmin) - 1 > r3 - 1), axis=1)
    span = last - first + 1
    count = span.prod(axis=1)
    candidates = int(count.sum())
    needed = memory.grid_build_bytes(n_leaf, candidates, len(ref_tri)) + BYTES_PER_REF * len(ref_tri)
    if needed > max_bytes:
        raise leaf_level_over_budget(n_leaf, int((counts > 0).sum()), candidates, needed, max_bytes)
    if n_leaf > 2**32 - 2 or candidates > 2**32 - 1:
        raise TwoLevelError(f"two-level grid has {n_leaf:,} leaf cells and up to {candidates:,} references, more "
                            "than uint32 indices allow; lower {'leaf': lam}")

    base_cell = offset[ref_cell] + first[:, 0] + r3[:, 0] * (first[:, 1] + r3[:, 1] * first[:, 2])
    keys = []
    single = (count == 1) | outside
    for ids, needs_test in ((np.flatnonzero(single), False), (np.flatnonzero(~single), True)):
        for sel, at, d in _pairs(ids, span, count, memory.PAIR_CHUNK):
            rx, ry = r3[sel, 0][at], r3[sel, 1][at]
            cell = (base_cell[sel][at] + d[0] + rx * (d[1] + ry * d[2])).astype(np.uint64)
            tri_of = ref_tri[sel].astype(np.uint64)[at]
            if needs_test:
                ok = _overlap(g[sel] - first[sel][:, None, :], at, d)
                tri_of, cell = tri_of[ok], cell[ok]
            keys.append((cell << np.uint64(32)) | tri_of)
    del g, gmin, gmax, first, last, span, count, base_cell
    key = np.concatenate(keys) if keys else np.zeros(0, np.uint64)
    del keys
    key.sort()
    tri_index = (key & np.uint64(0xFFFFFFFF)).astype(np.uint32)
    cell_start, nonempty, most = _offsets((key >> np.uint64(32)).astype(np.uint32), n_leaf)
    del key

    full = counts > 0
    words = np.zeros((len(counts), 2), np.uint32)
    words[:, 0] = np.where(full, offset[:-1], top.empty_reach())
    words[:, 1] = np.where(full, leaf_res[:, 0] | (leaf_res[:, 1] << 8) | (leaf_res[:, 2] << 16), 0)
    refs = len(tri_index)
    stats = TwoLevelStats(
        resolution=tuple(int(r) for r in res),
        top_cells=len(counts),
        empty_top_fraction=float(1.0 - full.mean()),
        cells=n_leaf,
        empty_fraction=1.0 - nonempty / n_leaf,
        references=refs,
        mean_per_nonempty=refs / nonempty if nonempty else 0.0,
        max_per_cell=most,
        max_leaf_resolution=int(leaf_res.max(initial=0)),
        bytes=int(words.nbytes + cell_start.nbytes + tri_index.nbytes),
        build_seconds=time.perf_counter() - t_start,
    )
    return TwoLevelGrid(lo=lo, hi=top.hi, res=res, top=words, leaf_res=leaf_res, cell_start=cell_start,
                        tri_index=tri_index, stats=stats)
