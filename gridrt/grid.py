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


def _round_cells(x: np.ndarray) -> np.ndarray:
    return np.maximum(1, np.floor(x + 0.5)).astype(np.int64)


def resolve_resolution(spec, lo, hi, num_triangles) -> tuple[int, int, int]:
    """Cells per axis ``(nx, ny, nz)`` for a grid spec over the box ``[lo, hi]``.

    spec: ``'auto'`` | int n (n x n x n, the paper's sizes) | (nx, ny, nz) | ``{'density': lam}``.
    lo, hi: (3,) bounds of the (padded) grid box. ``'auto'`` is Thrane and Simonsen's rule:
    ``3 * cbrt(N)`` cells (rounded, at least 1) along the shortest axis, cubic cells, the other
    axes ``ceil(extent / cell)``; axes thinner than 1/1000 of the longest are not candidates for
    "shortest" (they get one cell). ``{'density': lam}``: ``extent * (lam * N / volume)^(1/3)``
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
        return tuple(int(r) for r in _round_cells(ext * per_length))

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


def _check_mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """vertices (V,3) float64 and faces (F,3) int64, validated."""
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
    v = np.asarray(v, dtype=np.float64)
    f = np.asarray(f, dtype=np.int64)
    if f.min() < 0 or f.max() >= len(v):
        raise GridError(f"face indices must lie in [0, {len(v)}), got range [{f.min()}, {f.max()}]")
    if not np.all(np.isfinite(v[f.reshape(-1)])):
        raise GridError("triangle vertices must be finite")
    return v, f


def grid_bounds(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) float64 (3,): the box of the vertices used by ``faces`` (V,3)/(F,3), padded.

    Every axis is padded by the same margin (relative to the longest extent and to the coordinate
    magnitude), so no triangle lies on the box surface and a flat axis gets a positive extent.
    """
    v, f = _check_mesh(vertices, faces)
    used = v[f.reshape(-1)]
    lo, hi = used.min(axis=0), used.max(axis=0)
    pad = _PAD_REL * float((hi - lo).max()) + _PAD_ABS * float(np.abs(used).max())
    if pad == 0.0:  # every vertex at the origin
        pad = _PAD_REL
    return lo - pad, hi + pad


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


# -- build ------------------------------------------------------------------------------------------

_PAIR_CHUNK = 1 << 17
"""Candidate (cell, triangle) pairs tested at once; bounds the temporaries of the overlap test."""
_CELL_CHUNK = 1 << 22
"""Cells counted at once when writing the CSR offsets."""
_BYTES_PER_PAIR = 20   # kept pair while assembling: uint64 key twice (list + concatenation), uint32 index
_BYTES_PER_TRI = 300   # per-triangle arrays: grid coordinates, boxes, ranges
_WORK_BYTES_PER_PAIR = 40 * 8  # live float64/int64 temporaries of one chunk, per pair


def _pairs(ids, span, count):
    """Candidate pairs of the triangles ``ids``, in chunks of at most ``_PAIR_CHUNK``.

    span (F,3) int64: candidate cells per axis of each triangle; count (F,) their product.
    Yields ``(sel, reps, d)``: ``sel`` the triangles of the chunk, ``reps`` (len(sel),) how many of
    their pairs are in it, and ``d`` three (M,) int64 cell offsets from each triangle's first
    candidate cell; pairs are triangle-major, cells in ascending linear order within a triangle.
    """
    offsets = np.concatenate(([0], np.cumsum(count[ids])))
    total = int(offsets[-1])
    for p0 in range(0, total, _PAIR_CHUNK):
        p1 = min(p0 + _PAIR_CHUNK, total)
        # a chunk may start or end in the middle of a triangle's candidates
        t0 = int(np.searchsorted(offsets, p0, side="right")) - 1
        t1 = int(np.searchsorted(offsets, p1, side="left"))
        reps = np.minimum(offsets[t0 + 1:t1 + 1], p1) - np.maximum(offsets[t0:t1], p0)
        sel = ids[t0:t1]
        local = np.arange(p0, p1) - np.repeat(offsets[t0:t1], reps)
        sx, sy = np.repeat(span[sel, 0], reps), np.repeat(span[sel, 1], reps)
        di = local % sx
        local //= sx
        yield sel, reps, (di, local % sy, local // sy)


def _add(terms):
    out = terms[0]
    for t in terms[1:]:
        out = out + t
    return out


def _overlap(w, reps, d) -> np.ndarray:
    """Separating axis test of triangles against closed unit cells in grid coordinates.

    w (T,3,3) triangle vertices in grid coordinates minus the triangle's first candidate cell
    (an integer, so the subtraction is exact); reps (T,) pairs per triangle; d three (M,) cell
    offsets. Returns (M,) bool, True where no axis separates. The box normals are not tested here:
    the candidate ranges already are exactly their verdict. The axes are the 9 cross products of
    box normals and edges, then the triangle normal; a zero axis (degenerate triangle, an edge
    parallel to a box normal) projects everything to 0 and never separates.
    """
    # vertex minus cell centre, v[k][m]: rounded once from the exact value, as a point lookup is
    v = [[np.repeat(w[:, k, m], reps) - (d[m] + 0.5) for m in range(3)] for k in range(3)]
    edges = (w[:, 1] - w[:, 0], w[:, 2] - w[:, 1], w[:, 0] - w[:, 2])
    axes = []
    for m in range(3):
        p, q = (m + 1) % 3, (m + 2) % 3
        for e in edges:  # u_m x e has components -e_q on axis p and e_p on axis q
            axes.append(((-e[:, q], e[:, p]), (p, q)))
    n = np.cross(edges[0], edges[1])
    axes.append(((n[:, 0], n[:, 1], n[:, 2]), (0, 1, 2)))

    keep = np.ones(len(d[0]), dtype=bool)
    for comps, dims in axes:
        radius = np.repeat(_add([0.5 * np.abs(a) for a in comps]), reps)
        comps = [np.repeat(a, reps) for a in comps]
        proj = [_add([a * v[k][m] for a, m in zip(comps, dims)]) for k in range(3)]
        keep &= np.minimum(np.minimum(proj[0], proj[1]), proj[2]) <= radius
        keep &= np.maximum(np.maximum(proj[0], proj[1]), proj[2]) >= -radius
    return keep


def _memory_needed(cells: int, candidates: int, num_triangles: int) -> int:
    return (4 * (cells + 1) + 8 * min(cells, _CELL_CHUNK) + _BYTES_PER_PAIR * candidates
            + _WORK_BYTES_PER_PAIR * min(candidates, _PAIR_CHUNK) + _BYTES_PER_TRI * num_triangles)


def _over_budget(res, cells, candidates, needed, max_bytes) -> GridError:
    shape = "x".join(str(int(r)) for r in res)
    refs = f", up to {candidates:,} cell/triangle references" if candidates else ""
    return GridError(f"grid {shape} ({cells:,} cells{refs}) needs about {needed:,} bytes to build, "
                     f"more than max_bytes={max_bytes:,}; choose a coarser grid (a smaller n, or "
                     "{'density': lam} with a smaller lam) or raise max_bytes")


def _offsets(cell_of: np.ndarray, cells: int) -> tuple[np.ndarray, int, int]:
    """CSR offsets (cells+1,) uint32 of sorted cell ids (R,), plus non-empty cells and max count."""
    start = np.empty(cells + 1, dtype=np.uint32)
    start[0] = 0
    nonempty = most = 0
    for c0 in range(0, cells, _CELL_CHUNK):  # chunked: a cell-sized int64 count array may be huge
        c1 = min(c0 + _CELL_CHUNK, cells)
        a, b = np.searchsorted(cell_of, [c0, c1])
        counts = np.bincount(cell_of[a:b] - np.uint32(c0), minlength=c1 - c0)
        start[c0 + 1:c1 + 1] = np.cumsum(counts) + a
        nonempty += int(np.count_nonzero(counts))
        most = max(most, int(counts.max()))
    return start, nonempty, most


def build_grid(vertices, faces, spec="auto", *, max_bytes=2**31, bounds=None) -> Grid:
    """Build the uniform grid of a triangle mesh.

    vertices (V,3) float32/64; faces (F,3) int; spec: see ``resolve_resolution``; max_bytes: the
    most memory the build may use (estimated from the cell and candidate counts before the big
    arrays are allocated; GridError names the resolution and the bytes when over); bounds:
    optional (lo, hi) grid box, default ``grid_bounds(vertices, faces)``. Parts of triangles
    outside an explicit box are not stored.

    Each triangle's bounding box in grid coordinates gives its candidate cells (exactly those the
    three box-normal axes do not separate); a separating axis test in float64 (Akenine-Moller: the
    9 edge cross products and the triangle normal) keeps those it really touches. Triangles whose
    box lies in one cell skip the test.
    """
    t_start = time.perf_counter()
    v, f = _check_mesh(vertices, faces)
    if bounds is None:
        lo, hi = grid_bounds(v, f)
    else:
        lo = np.asarray(bounds[0], dtype=np.float64).reshape(-1)
        hi = np.asarray(bounds[1], dtype=np.float64).reshape(-1)
        _extent(lo, hi)
    res = np.array(resolve_resolution(spec, lo, hi, len(f)), dtype=np.int64)
    cells = int(np.prod(res))
    if cells > _UINT32_MAX - 1:
        raise GridError(f"grid {'x'.join(map(str, res))} has {cells:,} cells, more than uint32 cell "
                        "indices allow; choose a coarser grid")
    needed = _memory_needed(cells, 0, len(f))
    if needed > max_bytes:
        raise _over_budget(res, cells, 0, needed, max_bytes)

    size = (hi - lo) / res
    g = (v[f] - lo) / size                 # (F, vertex, axis) grid coordinates, as a point lookup does
    g_lo, g_hi = g.min(axis=1), g.max(axis=1)
    # closed cells: [ceil(g_lo) - 1, floor(g_hi)] are exactly the cells whose slab meets the box
    first, last = np.ceil(g_lo) - 1, np.floor(g_hi)
    inside = (last >= 0) & (first <= res - 1)
    single = np.all((first == last) & inside, axis=1)
    first = np.clip(first, 0, res - 1).astype(np.int64)
    span = np.where(inside, np.clip(last, 0, res - 1).astype(np.int64) - first + 1, 0)
    del g_lo, g_hi, last, inside
    count = span.prod(axis=1)
    candidates = int(count.sum())
    needed = _memory_needed(cells, candidates, len(f))
    if needed > max_bytes:
        raise _over_budget(res, cells, candidates, needed, max_bytes)
    if candidates > _UINT32_MAX:
        raise GridError(f"grid {'x'.join(map(str, res))} could hold up to {candidates:,} triangle "
                        "references, more than uint32 offsets allow; choose a coarser grid")

    # A triangle inside one closed cell has every vertex in it, so no axis separates: no test.
    nx, ny = int(res[0]), int(res[1])
    keys = []
    for ids, needs_test in ((np.flatnonzero(single), False), (np.flatnonzero(~single), True)):
        for sel, reps, d in _pairs(ids, span, count):
            base = first[sel]
            tri_of = np.repeat(sel.astype(np.uint64), reps)
            cell = (np.repeat(base[:, 0] + nx * (base[:, 1] + ny * base[:, 2]), reps)
                    + d[0] + nx * (d[1] + ny * d[2])).astype(np.uint64)
            if needs_test:
                ok = _overlap(g[sel] - base[:, None, :], reps, d)
                tri_of, cell = tri_of[ok], cell[ok]
            keys.append((cell << np.uint64(32)) | tri_of)
    del g, first, span, count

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
