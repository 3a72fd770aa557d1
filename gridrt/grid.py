"""Uniform grid over a triangle mesh: resolution choice, grid box, and a vectorised CSR build.

Conventions (shared with the traversal):

* The grid box is ``[lo, hi]`` with resolution ``res = (nx, ny, nz)`` and
  ``cell_size = (hi - lo) / res``. Grid coordinates of a point are ``g = (p - lo) / cell_size``
  (float64), and the point lies in cell ``clip(floor(g), 0, res - 1)`` per axis.
* Cell ``(i, j, k)`` has linear index ``c = i + nx * (j + ny * k)``. In grid coordinates it is the
  *closed* unit cube ``[i, i+1] x [j, j+1] x [k, k+1]``: a triangle that only touches a cell face,
  edge or corner belongs to that cell too, so a ray never misses a triangle lying on a cell
  boundary, whichever of the two cells it is in when it gets there. Overlap is decided on the
  triangle's grid coordinates, computed as above, so a vertex always belongs to the cell its
  floor lookup names.
* ``cell_start`` (nx*ny*nz + 1,) uint32 and ``tri_index`` (R,) uint32 are CSR arrays: the
  triangles of cell ``c`` are ``tri_index[cell_start[c]:cell_start[c + 1]]``, ascending.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from . import memory


class GridError(ValueError):
    """A bad grid spec or mesh, or a grid over the memory budget (the message says how to fix it)."""


# -- resolution -------------------------------------------------------------------------------------

_FLAT = 1e-3
"""'auto' sizes cells from the shortest axis that is at least this fraction of the longest one:
a flat scene (a single quad, say) would otherwise get cells as thin as its padding."""

_UINT32_MAX = 2**32 - 1


def _positive_int(value, what: str) -> int:
    # bool is an int subclass, but True is no grid size
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise GridError(f"{what} must be a positive integer, got {value!r}")
    if value <= 0:
        raise GridError(f"{what} must be a positive integer, got {value!r}")
    return int(value)


def _extent(lo, hi) -> np.ndarray:
    lo = np.asarray(lo, dtype=np.float64).reshape(-1)
    hi = np.asarray(hi, dtype=np.float64).reshape(-1)
    if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise GridError(f"grid box bounds must be two sets of 3 finite numbers, got {lo!r}, {hi!r}")
    ext = hi - lo
    if not np.all(ext > 0):
        raise GridError(f"grid box must have a positive extent on every axis, got lo={lo.tolist()}, "
                        f"hi={hi.tolist()}")
    return ext


AUTO_MAX_CELLS_PER_TRIANGLE = 32
"""Cap of 'auto': a cube asks for 27 cells per triangle, the Dragon 95, a flat heightfield thousands."""


def _round_cells(x: np.ndarray) -> np.ndarray:
    return np.maximum(1, np.floor(x + 0.5)).astype(np.int64)


def resolve_resolution(spec, lo, hi, num_triangles) -> tuple[int, int, int]:
    """Cells per axis ``(nx, ny, nz)`` for a grid spec over the box ``[lo, hi]``.

    spec: ``'auto'`` | int n (n x n x n, the paper's sizes) | (nx, ny, nz) | ``{'density': lam}``.
    lo, hi: (3,) bounds of the (padded) grid box. ``'auto'`` is Thrane and Simonsen's rule:
    ``3 * cbrt(N)`` cells (rounded, at least 1) along the shortest axis, cubic cells, the other
    axes ``ceil(extent / cell)``; axes thinner than 1/1000 of the longest are not candidates for
    "shortest" (they get one cell); where that asks for more than ``AUTO_MAX_CELLS_PER_TRIANGLE``
    cells per triangle (flat and elongated scenes) every axis is scaled down alike to that many. ``{'density': lam}``: ``extent * (lam * N / volume)^(1/3)``
    cells per axis, rounded, at least 1, i.e. about ``lam`` cells per triangle.

    Raises GridError (a ValueError) for a non-positive, non-integer or bool size, a tuple of the
    wrong length, an unknown string or dict key, a non-finite or non-positive density.
    """
    if isinstance(num_triangles, (bool, np.bool_)) or not isinstance(num_triangles, (int, np.integer)) \
            or num_triangles < 0:
        raise GridError(f"num_triangles must be an integer >= 0, got {num_triangles!r}")
    n_tri = int(num_triangles)

    if isinstance(spec, str):
        if spec.strip().lower() != "auto":
            raise GridError(f"unknown grid spec {spec!r}: use 'auto', an integer n, [nx, ny, nz] "
                            "or {'density': lam}")
        ext = _extent(lo, hi)
        n = int(_round_cells(np.array(3.0 * np.cbrt(n_tri))))
        usable = ext >= _FLAT * ext.max()
        axis = int(np.argmin(np.where(usable, ext, np.inf)))
        # the tolerance keeps an axis exactly as long as the shortest at n cells despite rounding
        res = np.maximum(1, np.ceil(ext * n / ext[axis] - 1e-9)).astype(np.int64)
        res[axis] = n
        cap = max(AUTO_MAX_CELLS_PER_TRIANGLE * n_tri, 1)
        if np.prod(res.astype(np.float64)) > cap:
            # Flat or elongated scenes: the rule would spend most cells on empty space.
            scale = (cap / np.prod(res.astype(np.float64))) ** (1.0 / 3.0)
            res = np.maximum(1, np.floor(res * scale)).astype(np.int64)
        return tuple(int(r) for r in res)

    if isinstance(spec, dict):
        if set(spec) != {"density"}:
            raise GridError(f"a dict grid spec must be {{'density': lam}}, got keys {sorted(map(str, spec))}")
        lam = spec["density"]
        if isinstance(lam, (bool, np.bool_)) or not isinstance(lam, (int, float, np.integer, np.floating)) \
                or not math.isfinite(lam) or lam <= 0:
            raise GridError(f"grid density must be a finite number > 0 (cells per triangle), got {lam!r}")
        ext = _extent(lo, hi)
        per_length = (float(lam) * n_tri / float(np.prod(ext))) ** (1.0 / 3.0)
        cells = ext * per_length
        if not np.all(np.isfinite(cells)) or cells.max() > 2**31:
            raise GridError(f"grid density {lam!r} asks for {cells.tolist()} cells per axis: far too many")
        return tuple(int(r) for r in _round_cells(cells))

    if isinstance(spec, (bool, np.bool_)):
        raise GridError(f"grid size must be a positive integer, got {spec!r}")
    if isinstance(spec, (int, np.integer)):
        n = _positive_int(spec, "grid size")
        return (n, n, n)

    if isinstance(spec, (tuple, list, np.ndarray)):
        items = list(np.asarray(spec, dtype=object).reshape(-1)) if isinstance(spec, np.ndarray) else list(spec)
        if len(items) != 3 or (isinstance(spec, np.ndarray) and spec.ndim != 1):
            raise GridError(f"grid resolution must be 3 positive integers [nx, ny, nz], got {spec!r}")
        return tuple(_positive_int(v, "grid resolution entry") for v in items)

    raise GridError(f"unknown grid spec {spec!r}: use 'auto', an integer n, [nx, ny, nz] or {{'density': lam}}")


# -- mesh and box -----------------------------------------------------------------------------------

_PAD_REL = 1e-5
"""Padding of the grid box, as a fraction of the longest extent of the mesh."""
_PAD_ABS = 1e-6
"""Extra padding as a fraction of the largest coordinate: float32 traversal arithmetic far from
the origin must still see the mesh strictly inside the box."""


def check_mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Validated (V,3) float64 vertices and (F,3) int64 faces; GridError naming what is wrong.

    Only the vertices that faces use must be finite.
    """
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or not np.issubdtype(v.dtype, np.number):
        raise GridError(f"vertices must be a (V, 3) array of numbers, got shape {v.shape} dtype {v.dtype}")
    if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        raise GridError(f"faces must be a (F, 3) integer array, got shape {f.shape} dtype {f.dtype}")
    if len(f) == 0:
        raise GridError("cannot build a grid over no triangles")
    if len(f) > _UINT32_MAX:
        raise GridError(f"{len(f)} triangles do not fit the grid's uint32 triangle indices")
    if f.min() < 0 or f.max() >= len(v):
        raise GridError(f"face indices must lie in [0, {len(v)}), got range [{f.min()}, {f.max()}]")
    v = np.asarray(v, dtype=np.float64)
    bad = ~np.all(np.isfinite(v), axis=1)
    if bad.any() and bad[f].any():
        raise GridError("triangle vertices must be finite")
    return v, np.asarray(f, dtype=np.int64)


def _triangles(vertices, faces) -> np.ndarray:
    """(F, vertex, axis) float64 corners of the triangles of vertices (V,3), faces (F,3), validated."""
    v, f = check_mesh(vertices, faces)
    return v[f]


def _boxes(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F,3) min and max corners of the triangles (F,3,3)."""
    return (np.minimum(np.minimum(tri[:, 0], tri[:, 1]), tri[:, 2]),
            np.maximum(np.maximum(tri[:, 0], tri[:, 1]), tri[:, 2]))


def _padded_box(tmin: np.ndarray, tmax: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = tmin.min(axis=0), tmax.max(axis=0)
    pad = _PAD_REL * float((hi - lo).max()) + _PAD_ABS * float(max(np.abs(lo).max(), np.abs(hi).max()))
    if pad == 0.0:  # every vertex at the origin
        pad = _PAD_REL
    return lo - pad, hi + pad


def grid_bounds(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) float64 (3,): the box of the vertices used by ``faces`` (V,3)/(F,3), padded.

    Every axis is padded by the same margin (relative to the longest extent and to the coordinate
    magnitude), so no triangle lies on the box surface and a flat axis gets a positive extent.
    """
    return _padded_box(*_boxes(_triangles(vertices, faces)))


# -- the grid ---------------------------------------------------------------------------------------

@dataclass
class GridStats:
    """Summary of a built grid. ``bytes`` is the size of ``cell_start`` plus ``tri_index``."""
    cells: int
    empty_fraction: float
    references: int
    mean_per_nonempty: float
    max_per_cell: int
    bytes: int
    build_seconds: float
    resolution: tuple[int, int, int]

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["resolution"] = list(self.resolution)
        return d


@dataclass
class Grid:
    """A uniform grid in CSR form; see the module docstring for the cell conventions."""
    lo: np.ndarray          # (3,) float64
    hi: np.ndarray          # (3,) float64
    res: np.ndarray         # (3,) int64 (nx, ny, nz)
    cell_start: np.ndarray  # (nx*ny*nz + 1,) uint32
    tri_index: np.ndarray   # (R,) uint32
    stats: GridStats

    @property
    def cell_size(self) -> np.ndarray:
        """(3,) float64 edge lengths of a cell."""
        return (self.hi - self.lo) / self.res

    def cell_range(self, c: int) -> tuple[int, int]:
        """``(start, stop)`` of cell ``c``'s triangles in ``tri_index``."""
        return int(self.cell_start[c]), int(self.cell_start[c + 1])

    def empty_reach(self) -> np.ndarray:
        """(nx*ny*nz,) uint32: how many cells a ray may advance from each cell in one step.

        For an empty cell it is the chessboard distance d to the nearest cell holding a triangle:
        the (2d-1)^3 block of cells centred on it is empty, so a ray inside the cell can jump to
        where it leaves that block (``GridDDA.advance`` does). Cells with triangles, and the cells of a
        grid without any, have 1.
        """
        nx, ny, nz = (int(r) for r in self.res)
        empty = (np.diff(self.cell_start) == 0).reshape(nz, ny, nx)
        if empty.all():
            return np.ones(empty.size, np.uint32)
        from scipy.ndimage import distance_transform_cdt
        d = distance_transform_cdt(empty, metric="chessboard")
        return np.maximum(d, 1).astype(np.uint32).reshape(-1)


# -- build ------------------------------------------------------------------------------------------

def _pairs(ids, span, count, chunk):
    """Candidate pairs of the triangles ``ids``, in chunks of at most ``chunk``.

    span (F,3) int64: candidate cells per axis of each triangle; count (F,) their product.
    Yields ``(sel, at, d)``: ``sel`` the triangles of the chunk, ``at`` (M,) each pair's position
    in ``sel``, and ``d`` three (M,) int64 cell offsets from the triangle's first candidate cell;
    pairs are triangle-major, cells in ascending linear order within a triangle.
    """
    offsets = np.concatenate(([0], np.cumsum(count[ids])))
    total = int(offsets[-1])
    for p0 in range(0, total, chunk):
        p1 = min(p0 + chunk, total)
        # a chunk may start or end in the middle of a triangle's candidates
        t0 = int(np.searchsorted(offsets, p0, side="right")) - 1
        t1 = int(np.searchsorted(offsets, p1, side="left"))
        reps = np.minimum(offsets[t0 + 1:t1 + 1], p1) - np.maximum(offsets[t0:t1], p0)
        sel = ids[t0:t1]
        at = np.repeat(np.arange(t1 - t0), reps)
        local = np.arange(p0, p1) - offsets[t0:t1][at]
        sx, sy = span[sel, 0][at], span[sel, 1][at]
        di = local % sx
        local //= sx
        yield sel, at, (di, local % sy, local // sy)


def _overlap(w, at, d) -> np.ndarray:
    """Separating axis test of triangles against closed unit cells in grid coordinates.

    w (T,3,3) triangle vertices in grid coordinates minus the triangle's first candidate cell
    (an integer, so the subtraction is exact); at (M,) each pair's triangle; d three (M,) int64
    cell offsets. Returns (M,) bool, True where no axis separates. The box normals are not tested
    here: the candidate ranges already are exactly their verdict. The other axes are the triangle
    normal (the most selective, so it goes first and the rest see only its survivors), then the 9
    cross products of box normals and edges. A zero axis (a degenerate triangle, an edge parallel
    to a box normal) projects everything to 0 and never separates.
    """
    # vertex minus cell centre, v[k, m]: rounded once from the exact value, as in a point lookup
    v = np.take(np.ascontiguousarray(w.reshape(-1, 9).T), at, axis=1).reshape(3, 3, -1)
    v -= np.stack(d) + 0.5
    edges = (w[:, 1] - w[:, 0], w[:, 2] - w[:, 1], w[:, 0] - w[:, 2])

    def separated(comps, dims, at, v):
        """(M,) bool: axis with per-triangle components comps (len(dims), T) separates."""
        radius = 0.5 * np.abs(comps[0])
        for a in comps[1:]:
            radius = radius + 0.5 * np.abs(a)
        a = np.take(comps, at, axis=1)
        r = np.take(radius, at)
        proj = a[0] * v[:, dims[0]]
        for a_m, m in zip(a[1:], dims[1:]):
            proj += a_m * v[:, m]
        return (proj.min(axis=0) > r) | (proj.max(axis=0) < -r)

    n = np.cross(edges[0], edges[1])
    keep = ~separated(np.ascontiguousarray(n.T), (0, 1, 2), at, v)
    alive = np.flatnonzero(keep)
    at, v = at[alive], np.take(v, alive, axis=2)
    ok = np.ones(len(alive), dtype=bool)
    for m in range(3):
        p, q = (m + 1) % 3, (m + 2) % 3
        for e in edges:  # u_m x e has components -e_q on axis p and e_p on axis q
            ok &= ~separated(np.stack([-e[:, q], e[:, p]]), (p, q), at, v)
    keep[alive] = ok
    return keep


def _over_budget(res, cells, candidates, needed, max_bytes) -> GridError:
    shape = "x".join(str(int(r)) for r in res)
    refs = f", up to {candidates:,} cell/triangle references" if candidates else ""
    return GridError(f"grid {shape} ({cells:,} cells{refs}) needs about {needed:,} bytes to build, "
                     f"more than max_bytes={max_bytes:,}; choose a coarser grid (a smaller n, or "
                     "{'density': lam} with a smaller lam) or raise max_bytes")


def _offsets(cell_of: np.ndarray, cells: int) -> tuple[np.ndarray, int, int]:
    """CSR offsets (cells+1,) uint32 of sorted cell ids (R,), plus non-empty cells and max count."""
    refs = len(cell_of)
    if refs == 0:
        return np.zeros(cells + 1, np.uint32), 0, 0
    run = np.flatnonzero(cell_of[1:] != cell_of[:-1]) + 1       # where each non-empty cell starts
    counts = np.diff(np.concatenate(([0], run, [refs])))
    start = np.zeros(cells + 1, dtype=np.uint32)
    start[cell_of[np.concatenate(([0], run))].astype(np.int64) + 1] = counts
    np.cumsum(start, out=start)     # in place: no cell-sized temporary
    return start, len(counts), int(counts.max())


@dataclass
class GridPlan:
    """What a grid build knows before its big arrays: the box, the resolution, and each triangle's
    candidate cells (those its bounding box overlaps; they bound the references from above)."""
    tri: np.ndarray      # (F, 3, 3) float64 triangle corners
    lo: np.ndarray       # (3,) float64
    hi: np.ndarray       # (3,) float64
    res: np.ndarray      # (3,) int64
    first: np.ndarray    # (F, 3) int64 first candidate cell per axis
    span: np.ndarray     # (F, 3) int64 candidate cells per axis (0: outside an explicit box)
    count: np.ndarray    # (F,) int64 candidate cells
    single: np.ndarray   # (F,) bool: the triangle's box lies in one cell

    @property
    def cells(self) -> int:
        return int(np.prod(self.res))

    @property
    def candidates(self) -> int:
        return int(self.count.sum())

    @property
    def num_triangles(self) -> int:
        return len(self.tri)


def plan_grid(vertices, faces, spec="auto", bounds=None) -> GridPlan:
    """The plan of ``build_grid`` (same arguments): O(F), no cell-sized array. GridError on a bad
    mesh or spec, or a grid past uint32 cell indices."""
    tri = _triangles(vertices, faces)
    tmin, tmax = _boxes(tri)
    if bounds is None:
        lo, hi = _padded_box(tmin, tmax)
    else:
        lo = np.asarray(bounds[0], dtype=np.float64).reshape(-1)
        hi = np.asarray(bounds[1], dtype=np.float64).reshape(-1)
        _extent(lo, hi)
    res = np.array(resolve_resolution(spec, lo, hi, len(tri)), dtype=np.int64)
    cells = int(np.prod(res))
    if cells > _UINT32_MAX - 1:
        raise GridError(f"grid {'x'.join(map(str, res))} has {cells:,} cells, more than uint32 cell "
                        "indices allow; choose a coarser grid")
    size = (hi - lo) / res
    # grid coordinates, as a point lookup computes them; monotone, so the box maps to the box
    g_lo, g_hi = (tmin - lo) / size, (tmax - lo) / size
    # closed cells: [ceil(g_lo) - 1, floor(g_hi)] are exactly the cells whose slab meets the box
    first, last = np.ceil(g_lo) - 1, np.floor(g_hi)
    inside = (last >= 0) & (first <= res - 1)
    single = np.all((first == last) & inside, axis=1)
    first = np.clip(first, 0, res - 1).astype(np.int64)
    span = np.where(inside, np.clip(last, 0, res - 1).astype(np.int64) - first + 1, 0)
    return GridPlan(tri, lo, hi, res, first, span, span.prod(axis=1), single)


def build_grid(vertices, faces, spec="auto", *, max_bytes=None, bounds=None,
               pair_chunk: int = memory.PAIR_CHUNK) -> Grid:
    """Build the uniform grid of a triangle mesh.

    vertices (V,3) float32/64; faces (F,3) int; spec: see ``resolve_resolution``; max_bytes: the
    most memory the build may use (default: the host's ``gridrt.memory.budget``; estimated from
    the cell and candidate counts before the big arrays are allocated; GridError names the
    resolution and the bytes when over); bounds: optional (lo, hi) grid box, default
    ``grid_bounds(vertices, faces)``. Parts of triangles outside an explicit box are not stored.
    pair_chunk: candidate (cell, triangle) pairs tested at once, which bounds the temporaries of the
    overlap test (the memory estimate assumes ``gridrt.memory.PAIR_CHUNK``); the grid is the same.

    Each triangle's bounding box in grid coordinates gives its candidate cells (exactly those the
    three box-normal axes do not separate); a separating axis test in float64 (Akenine-Moller: the
    9 edge cross products and the triangle normal) keeps those it really touches. Triangles whose
    box lies in one cell skip the test.
    """
    t_start = time.perf_counter()
    if max_bytes is None:
        max_bytes = memory.budget("llvm").host
    plan = plan_grid(vertices, faces, spec, bounds)
    tri, lo, hi, res, first, span, count, single = (plan.tri, plan.lo, plan.hi, plan.res, plan.first, plan.span,
                                                    plan.count, plan.single)
    cells, candidates = plan.cells, plan.candidates
    size = (hi - lo) / res
    needed = memory.grid_build_bytes(cells, candidates, len(tri))
    if needed > max_bytes:
        raise _over_budget(res, cells, candidates, needed, max_bytes)
    if candidates > _UINT32_MAX:
        raise GridError(f"grid {'x'.join(map(str, res))} could hold up to {candidates:,} triangle "
                        "references, more than uint32 offsets allow; choose a coarser grid")

    # A triangle inside one closed cell has every vertex in it, so no axis separates: no test.
    nx, ny = int(res[0]), int(res[1])
    keys = []
    for ids, needs_test in ((np.flatnonzero(single), False), (np.flatnonzero(~single), True)):
        for sel, at, d in _pairs(ids, span, count, _positive_int(pair_chunk, "pair_chunk")):
            base = first[sel]
            tri_of = sel.astype(np.uint64)[at]
            cell = ((base[:, 0] + nx * (base[:, 1] + ny * base[:, 2]))[at]
                    + d[0] + nx * (d[1] + ny * d[2])).astype(np.uint64)
            if needs_test:
                ok = _overlap((tri[sel] - lo) / size - base[:, None, :], at, d)
                tri_of, cell = tri_of[ok], cell[ok]
            keys.append((cell << np.uint64(32)) | tri_of)
    del tri, first, span, count, plan

    # sorting (cell << 32 | triangle) orders by cell, then by triangle within a cell
    key = np.concatenate(keys) if keys else np.zeros(0, np.uint64)
    del keys
    key.sort()
    words = key.view(np.uint32).reshape(-1, 2)
    low = 0 if sys.byteorder == "little" else 1
    tri_index = np.ascontiguousarray(words[:, low])
    cell_of = np.ascontiguousarray(words[:, 1 - low])
    del key, words
    cell_start, nonempty, most = _offsets(cell_of, cells)
    del cell_of

    refs = len(tri_index)
    stats = GridStats(
        cells=cells,
        empty_fraction=1.0 - nonempty / cells,
        references=refs,
        mean_per_nonempty=refs / nonempty if nonempty else 0.0,
        max_per_cell=most,
        bytes=int(cell_start.nbytes + tri_index.nbytes),
        build_seconds=time.perf_counter() - t_start,
        resolution=tuple(int(r) for r in res),
    )
    return Grid(lo=lo, hi=hi, res=res, cell_start=cell_start, tri_index=tri_index, stats=stats)
