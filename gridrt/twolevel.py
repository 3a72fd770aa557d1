"""Two-level grid over a triangle mesh (Kalojanov, Billeter and Slusallek, EG 2011): a vectorised numpy build.

A coarse top grid (``build_grid`` at a low density, ``top`` cells per triangle) whose every
non-empty cell holds its own uniform grid over its window, the bounding box of its triangles
clipped to the cell, at a resolution chosen from the cell's triangle count (``leaf`` cells per
reference over the window's volume, cells about cubic): dense parts of a scene get fine cells,
sparse ones few, empty space none, and a small dense object in a large top cell (a teapot in a
stadium) a fine grid of its own size, not a cell's worth of coarse ones. A few triangles spanning
a cell (a floor under that object) would stretch its window over the whole cell: where leaving
them out shrinks the window ``SPANNING_GAIN`` times or more, they are the cell's spanning list
instead, tested once by each ray that enters the cell.

Conventions (shared with its traversal, ``gridrt.twotraverse``):

* The top grid is a ``Grid``'s box and resolution (``lo``, ``hi``, ``res``, ``cell_size``), with
  its cell conventions. ``top`` (T, 8) uint32 holds one record per top cell: for a cell with
  triangles ``(offset, rx | ry << 10 | rz << 20 | s << 30, w0x, w0y, w0z, w1x, w1y, w1z)``, its
  leaf grid's first cell in the leaf cell list, its resolution (1-1023 per axis), whether it has a
  spanning list (s, 1 bit: the leaf cell list's entry ``offset - 1``), and its window
  ``[w0, w1]`` in the cell's own coordinates (``g - c``, 0-1; the bits of float32 values); for an
  empty one ``(reach, 0, ..., 0)``, the chessboard distance of ``Grid.empty_reach`` over the top
  grid.
* Leaf cell ``(i, j, k)`` of top cell ``c`` is the closed box ``c + w0 + [i, i+1] (w1 - w0) / r
  x ...`` in top grid coordinates (``(p - lo) / cell_size``): leaf grid coordinates are
  ``(g - c - w0) * (r / (w1 - w0))``, in float64 from the float32 window (the traversal's
  ownership test uses the same arithmetic). Its linear index is ``offset + i + rx * (j + ry * k)``.
  The rest of the top cell holds no triangle of it but those of its spanning list.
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

TOP_DENSITY = 1.0 / 16.0
"""Top cells per triangle of 'auto'."""
LEAF_DENSITY = 4.0
"""Leaf cells per triangle reference of a top cell, for 'auto'."""
MAX_LEAF_RES = 1023
"""Leaf cells per axis of one top cell at most (10 bits of its record)."""
WINDOW_MARGIN = 1e-4
"""Margin of a window around its triangles, in top cells: more than the single-precision
rounding of the traversal's window walls (relative to the top grid), so a ray's window entry and
exit cannot cut off a triangle lying in the window's face."""
SPAN_EXTENT = 0.5
"""A reference spans its top cell where its triangle's box, clipped to the cell, covers this much
of the cell on two axes or more (a sheet across it)."""
MAX_SPANNING = 4
"""Spanning references of a top cell at most in its spanning list (each ray entering the cell tests
them all)."""
SPANNING_GAIN = 8.0
"""How many times smaller the window must get, leaving the spanning references out, for them to
be a spanning list."""
MIN_WINDOW = 1e-3
"""Least extent of a window on an axis, in top cells (a flat window, an axis-aligned quad, still
has one cell of this thickness)."""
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


def check_index_range(leaf_cells: int, candidates: int) -> None:
    """Raise TwoLevelError where a leaf level's cells or candidate references would not fit the
    stored indices (here and in ``gridrt.twolevel_device``): leaf cell offsets stay below bit 31,
    which the traversal's walk uses as its ``PENDING`` flag; a reference index is 32 bits."""
    if leaf_cells > 2**31 - 2 or candidates > 2**32 - 1:
        raise TwoLevelError(f"two-level grid has {leaf_cells:,} leaf cells and up to {candidates:,} references, "
                            "more than uint32 indices allow; lower {'leaf': lam}")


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

    @classmethod
    def of(cls, res, top: np.ndarray, leaf_res: np.ndarray, cell_start: np.ndarray, tri_index: np.ndarray,
           build_seconds: float) -> "TwoLevelStats":
        """The stats of a two-level grid's stored arrays (``TwoLevelGrid``'s top (T, 8), leaf_res,
        cell_start, tri_index; res the top resolution), whichever build made them."""
        per_cell = np.diff(cell_start)
        nonempty, refs, cells = int(np.count_nonzero(per_cell)), len(tri_index), len(per_cell)
        return cls(
            resolution=tuple(int(r) for r in res),
            top_cells=len(top),
            empty_top_fraction=float(1.0 - (top[:, 1] != 0).mean()),   # an occupied cell's resolution is >= 1
            cells=cells,
            empty_fraction=1.0 - nonempty / cells,
            references=refs,
            mean_per_nonempty=refs / nonempty if nonempty else 0.0,
            max_per_cell=int(per_cell.max(initial=0)),
            max_leaf_resolution=int(leaf_res.max(initial=0)),
            bytes=int(top.nbytes + cell_start.nbytes + tri_index.nbytes),
            build_seconds=build_seconds,
        )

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
    top: np.ndarray         # (T, 8) uint32 top cell records
    leaf_res: np.ndarray    # (T, 3) int64 leaf resolution of each top cell (0 for an empty one)
    window: np.ndarray      # (T, 2, 3) float32 each top cell's window w0, w1 (0 for an empty one)
    spanning: np.ndarray    # (T,) bool: the top cell has a spanning list (leaf cell list entry offset - 1)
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


def leaf_resolutions(counts: np.ndarray, extent: np.ndarray, density: float) -> np.ndarray:
    """(T, 3) int64 leaf resolution of windows of extents (T, 3) (world units) holding counts (T,)
    references: about ``density`` cells per reference, about cubic (an axis of the window thinner
    than a cell gets one, and the others share the count), 1 to ``MAX_LEAF_RES`` per axis where
    count > 0, 0 where the cell is empty."""
    cells = density * counts.astype(np.float64)
    thin = np.zeros(extent.shape, bool)
    per_length = np.zeros(len(counts))
    for _ in range(3):
        # cells per unit length over the axes not yet found thinner than a cell
        e = np.where(thin, 1.0, extent)
        dims = 3 - thin.sum(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            per_length = np.where(dims > 0, (cells / e.prod(axis=1)) ** (1.0 / np.maximum(dims, 1)), 0.0)
        thin |= per_length[:, None] * extent < 1
    r = np.clip(np.floor(per_length[:, None] * extent + 0.5), 1, MAX_LEAF_RES)
    return np.where(counts[:, None] > 0, r, 0).astype(np.int64)


def reference_boxes(g: np.ndarray):
    """(lo, hi, spans): each reference's triangle box clipped to its top cell, (R, 3) float64 each,
    and whether it spans the cell (``SPAN_EXTENT`` on two axes or more: the median extent, exact),
    from g (R, 3 vertices, 3 axes), its vertices in its top cell's coordinates (``g - c``)."""
    lo, hi = np.clip(g.min(axis=1), 0, 1), np.clip(g.max(axis=1), 0, 1)
    e = hi - lo
    median = np.maximum(np.minimum(e[:, 0], e[:, 1]), np.minimum(np.maximum(e[:, 0], e[:, 1]), e[:, 2]))
    return lo, hi, median >= SPAN_EXTENT


def cell_boxes(ref_cell: np.ndarray, lo: np.ndarray, hi: np.ndarray, cells: int) -> np.ndarray:
    """(T, 2, 3) float64: per top cell, the min of lo and the max of hi (R, 3) over its references
    (ref_cell (R,) ascending); (inf, -inf) for a cell with none."""
    out = np.empty((cells, 2, 3))
    out[:, 0], out[:, 1] = np.inf, -np.inf
    if len(ref_cell):
        starts = np.flatnonzero(np.r_[True, ref_cell[1:] != ref_cell[:-1]])
        out[ref_cell[starts], 0] = np.minimum.reduceat(lo, starts, axis=0)
        out[ref_cell[starts], 1] = np.maximum.reduceat(hi, starts, axis=0)
    return out


def window_of(box: np.ndarray) -> np.ndarray:
    """(T, 2, 3) float32 windows of boxes (T, 2, 3) float64 (``cell_boxes``): grown by
    ``WINDOW_MARGIN`` and to ``MIN_WINDOW``, within [0, 1], rounded outwards; 0 for an empty box."""
    empty = ~(box[:, 0] <= box[:, 1]).all(axis=1)
    box = np.where(empty[:, None, None], 0.0, box)
    lo, hi = box[:, 0] - WINDOW_MARGIN, box[:, 1] + WINDOW_MARGIN
    grow = np.maximum(MIN_WINDOW - (hi - lo), 0) / 2
    lo, hi = np.clip(lo - grow, 0, 1), np.clip(hi + grow, 0, 1)
    lo32, hi32 = lo.astype(np.float32), hi.astype(np.float32)
    lo32 = np.where(lo32 > lo, np.nextafter(lo32, np.float32(-1)), lo32)
    hi32 = np.where(hi32 < hi, np.nextafter(hi32, np.float32(2)), hi32)
    out = np.stack([np.clip(lo32, 0, 1), np.clip(hi32, 0, 1)], axis=1)
    out[empty] = 0
    return out


@dataclass
class LeafPlan:
    """Each top cell's leaf grid (``leaf_plan``): window (T, 2, 3) float32, spanning (T,) bool,
    leaf_res (T, 3) int64."""
    window: np.ndarray
    spanning: np.ndarray
    leaf_res: np.ndarray


def leaf_plan(counts, spans, whole, inner, size, density: float) -> LeafPlan:
    """The leaf grids of top cells holding counts (T,) references, spans (T,) of them spanning the
    cell, whose boxes are whole and, without the spanning ones, inner ((T, 2, 3), ``cell_boxes``):
    a spanning list where there are at most ``MAX_SPANNING`` and the window shrinks
    ``SPANNING_GAIN`` times or more without them (and something is left); the window; and its
    resolution at ``density`` cells per reference it holds. size (3,): a top cell's edges. Per
    cell only, on the host (a device build computes the boxes and calls this)."""
    w_whole, w_inner = window_of(whole), window_of(inner)

    def volume(w):
        return np.prod((w[:, 1].astype(np.float64) - w[:, 0]) * size, axis=1)
    rest = counts - spans
    spanning = (rest > 0) & (spans > 0) & (spans <= MAX_SPANNING) & \
        (volume(w_inner) * SPANNING_GAIN <= volume(w_whole))
    window = np.where(spanning[:, None, None], w_inner, w_whole)
    leaf_res = leaf_resolutions(np.where(spanning, rest, counts), (window[:, 1] - window[:, 0]) * size, density)
    return LeafPlan(window, spanning, leaf_res)


def leaf_scale(leaf_res: np.ndarray, window: np.ndarray) -> np.ndarray:
    """(T, 3) float64 leaf cells per top cell of each window, ``r / (w1 - w0)`` in float64 from
    the float32 window (the traversal's ownership test computes the same); 0 where empty."""
    span = window[:, 1].astype(np.float64) - window[:, 0].astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(leaf_res > 0, leaf_res / span, 0.0)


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

    # one (top cell, triangle) reference per row: its leaf grid coordinates are (g - c - w0) * scale
    ref_cell = np.repeat(np.arange(len(counts)), counts)
    ref_tri = top.tri_index.astype(np.int64)
    nx, ny = int(res[0]), int(res[1])
    c3 = np.stack([ref_cell % nx, (ref_cell // nx) % ny, ref_cell // (nx * ny)], axis=1)
    g = (tri[ref_tri] - lo) / size              # (R, 3 vertices, 3 axes) top grid coordinates
    del tri
    g -= c3[:, None, :]
    lo_ref, hi_ref, spans = reference_boxes(g)
    n_top = len(counts)
    leaves = leaf_plan(counts, np.bincount(ref_cell[spans], minlength=n_top),
                     cell_boxes(ref_cell, lo_ref, hi_ref, n_top),
                     cell_boxes(ref_cell[~spans], lo_ref[~spans], hi_ref[~spans], n_top), size, p.leaf)
    window, spanning, leaf_res = leaves.window, leaves.spanning, leaves.leaf_res
    listed = spans & spanning[ref_cell]
    del lo_ref, hi_ref, spans, leaves
    scale = leaf_scale(leaf_res, window)
    leaf_cells = leaf_res.prod(axis=1)
    # each top cell's cells: its spanning list (if any), then its leaf grid
    start = np.concatenate([[0], np.cumsum(leaf_cells + spanning)])
    n_leaf = int(start[-1])
    offset = start[:-1] + spanning
    span_keys = ((offset[ref_cell[listed]] - 1).astype(np.uint64) << np.uint64(32)) | \
        ref_tri[listed].astype(np.uint64)
    keep = np.flatnonzero(~listed)
    ref_cell, ref_tri, g = ref_cell[keep], ref_tri[keep], g[keep]
    r3 = leaf_res[ref_cell]
    g -= window[ref_cell, 0].astype(np.float64)[:, None, :]
    g *= scale[ref_cell][:, None, :]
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
    check_index_range(n_leaf, candidates)

    base_cell = offset[ref_cell] + first[:, 0] + r3[:, 0] * (first[:, 1] + r3[:, 1] * first[:, 2])
    keys = [span_keys]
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
    cell_start, _, _ = _offsets((key >> np.uint64(32)).astype(np.uint32), n_leaf)
    del key

    full = counts > 0
    words = np.zeros((len(counts), 8), np.uint32)
    words[:, 0] = np.where(full, offset, top.empty_reach())
    words[:, 1] = np.where(full, leaf_res[:, 0] | (leaf_res[:, 1] << 10) | (leaf_res[:, 2] << 20) |
                           (spanning.astype(np.int64) << 30), 0)
    words[:, 2:] = window.reshape(-1, 6).view(np.uint32)
    stats = TwoLevelStats.of(res, words, leaf_res, cell_start, tri_index, time.perf_counter() - t_start)
    return TwoLevelGrid(lo=lo, hi=top.hi, res=res, top=words, leaf_res=leaf_res, window=window,
                        spanning=spanning, cell_start=cell_start, tri_index=tri_index, stats=stats)
