"""The two-level grid of ``gridrt.twolevel``, built on the device with Dr.Jit (CUDA or LLVM).

The result is exactly ``gridrt.twolevel.build_twolevel``'s: the same top grid, top records, leaf
resolutions and leaf CSR arrays, triangles ascending within each leaf cell. The steps, all on the
device but one small host table:

1. the top grid: ``gridrt.grid_device.build_grid_device_arrays`` at the top density;
2. per top cell: its count (``cell_start`` differences) and its leaf resolution. The resolution
   depends on the count alone, so the host evaluates ``gridrt.twolevel.leaf_resolutions`` once per
   count from 0 to the largest (read back) and the device gathers from that table: numpy's
   ``cbrt`` and rounding, not Dr.Jit's, so ``floor(x + 0.5)`` cannot come out otherwise. An
   exclusive prefix sum of the leaf cell counts gives each leaf grid's offset;
3. per top reference: its top cell (``gridrt.grid_device``'s pair owners over ``cell_start``), its
   triangle's leaf grid coordinates ``((p - lo) / cell_size - c) * r`` (same operations in the same
   order as the numpy build, the product unfused) and its candidate leaf cells, clipped to the
   leaf grid; a reference whose box rounds to outside its leaf grid keeps them untested, as in
   the numpy build;
4. the uniform build's pair expansion, overlap test and compaction (``_kept_pairs``), then its
   placement (``_place``): counts, prefix sum, stable radix sort by leaf cell. References are in
   (top cell, triangle) order and a leaf cell belongs to one top cell, so the stable sort leaves
   every leaf cell's triangles ascending;
5. the top records: an occupied cell's ``(offset, rx | ry << 8 | rz << 16)``; an empty one's
   ``(reach, 0)``, the chessboard distance to the nearest occupied top cell (``Grid.empty_reach``,
   scipy's ``distance_transform_cdt`` on the host) from three separable passes on the device:
   ``d'(x) = min over y on x's line of max(|x - y|, d(y))``, one loop over the line per cell.

Host traffic: the uniform build's (mesh bounds, candidate and kept counts) twice, the largest
top cell count and the leaf cell total; ``build_twolevel_device`` adds one transfer of the stored
arrays at the end.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import grid_device as _gd
from .grid_device import RADIX_BITS, DeviceMesh, _Candidates, _Ops
from .twolevel import (TwoLevelError, TwoLevelGrid, TwoLevelStats, leaf_level_over_budget, leaf_resolutions,
                       resolve_params, top_grid_over_budget)

import drjit as dr  # noqa: E402  (after gridrt.backend, via grid_device)

__all__ = ["DeviceTwoLevelArrays", "build_twolevel_device_arrays", "build_twolevel_device"]

_UINT32_MAX = 2**32 - 1
_DEV_BYTES_PER_TOP_CELL = 48
"""Device bytes per top cell beside the top grid's own: count, leaf resolution (3), leaf cells,
offset, the two record words, the distance passes' two arrays, rounded up."""
_FAR = 2**31
"""Distance of a cell with no occupied cell on its lines yet: more than any grid's extent."""


@dataclass
class DeviceTwoLevelArrays:
    """A two-level grid on the device: ``top0``, ``top1`` UInt32 (T,) the two words of each top
    record, ``cell_start`` UInt32 (L + 1,) and ``tri_index`` UInt32 (R,) the leaf CSR arrays;
    ``lo``/``hi`` (3,) float64 and ``res`` (nx, ny, nz) of the top grid on the host.
    ``candidates``: (leaf cell, triangle) pairs tested, ``references``: R."""
    backend: str
    lo: np.ndarray
    hi: np.ndarray
    res: tuple
    top0: object
    top1: object
    cell_start: object
    tri_index: object
    candidates: int
    references: int


def _leaf_cells(ops: _Ops, mesh: DeviceMesh, ref_tri, ref_cell, r, lo, size, res) -> _Candidates:
    """Per top reference (triangle ``ref_tri`` in top cell ``ref_cell``, UInt32 (N,)): its corners
    in leaf grid coordinates less its first candidate leaf cell, and its candidate box in the leaf
    grid of resolution ``r`` (three UInt32 (T,) per top cell), as ``gridrt.twolevel``."""
    m = ops.m
    F64, U32 = m.Float64, m.UInt32
    nx, ny = ops.u32(res[0]), ops.u32(res[1])
    c3 = [ref_cell % nx, (ref_cell // nx) % ny, ref_cell // (nx * ny)]
    r3 = [dr.gather(U32, r[a], ref_cell) for a in range(3)]
    corner = [dr.gather(U32, mesh.faces[k], ref_tri) for k in range(3)]
    w = [[None] * 3 for _ in range(3)]
    first, span = [], []
    outside = m.Bool(False)
    count = U32(1)
    for a in range(3):
        lo_a, size_a, c_a, r_a = ops.f64(lo[a]), ops.f64(size[a]), F64(c3[a]), F64(r3[a])
        # numpy: g = (tri - lo) / size; g -= c3; g *= r3
        g = [ops.mul((dr.gather(F64, mesh.coords[a], corner[k]) - lo_a) / size_a - c_a, r_a) for k in range(3)]
        top = r_a - 1.0
        lo_cell = dr.ceil(dr.minimum(dr.minimum(g[0], g[1]), g[2])) - 1.0
        hi_cell = dr.floor(dr.maximum(dr.maximum(g[0], g[1]), g[2]))
        outside |= (hi_cell < 0.0) | (lo_cell > top)
        f_a = dr.clip(lo_cell, 0.0, top)
        first_a = U32(f_a)
        span_a = U32(dr.clip(hi_cell, 0.0, top)) - first_a + 1
        for k in range(3):
            w[k][a] = g[k] - f_a
        first.append(first_a)
        span.append(span_a)
        count *= span_a
    return _Candidates(w, first, span, (count == 1) | outside, count)


def _chessboard_reach(ops: _Ops, full, res):
    """UInt32 (T,): per top cell, the chessboard distance to the nearest cell where ``full`` (Bool
    (T,)) holds (0 there), over a grid of resolution ``res``; at least one cell must be full.

    The distance is separable: after the pass along axis a, a cell holds the distance to the
    nearest full cell that differs from it on axes up to a only."""
    U32 = ops.m.UInt32
    cells = int(np.prod(res))
    idx = dr.arange(U32, cells)
    nx, ny = ops.u32(res[0]), ops.u32(res[1])
    coord = [idx % nx, (idx // nx) % ny, idx // (nx * ny)]
    dist = dr.select(full, U32(0), ops.u32(_FAR))
    for a, stride in enumerate((1, int(res[0]), int(res[0]) * int(res[1]))):
        dr.eval(dist)
        x, n, s = coord[a], ops.u32(res[a]), ops.u32(stride)
        line = idx - x * s

        def body(y, best, dist=dist, x=x, s=s, line=line):
            gap = dr.select(x > y, x - y, y - x)
            return y + 1, dr.minimum(best, dr.maximum(gap, dr.gather(U32, dist, line + y * s)))

        _, dist = dr.while_loop((dr.zeros(U32, cells), dr.full(U32, _FAR, cells)),
                                lambda y, best, n=n: y < n, body, label="chessboard distance")
    return dist


def build_twolevel_device_arrays(vertices, faces=None, spec="auto", *, backend: str | None = None,
                                 max_bytes: int = 2**31, radix_bits: int = RADIX_BITS) -> DeviceTwoLevelArrays:
    """Build the two-level grid of ``gridrt.twolevel.build_twolevel`` on the device; its arrays
    stay there.

    vertices (V,3) float32/64 and faces (F,3) int, or a ``gridrt.grid_device.DeviceMesh`` with
    faces=None. spec: see ``gridrt.twolevel.resolve_params``. backend: 'cuda' | 'llvm' | None.
    max_bytes: the most device memory the build may use, checked for each level before its
    arrays are made (TwoLevelError names the level, its cells and the bytes, as the numpy build).
    radix_bits: the widest digit of the radix sorts; the grid is the same.
    """
    p = resolve_params(spec)
    radix_bits = _gd._grid._positive_int(radix_bits, "radix_bits")
    mesh = _gd._mesh_of(vertices, faces, backend)
    ops = _Ops(mesh.backend)
    m = ops.m
    U32 = m.UInt32

    # -- 1. the top grid
    top = _gd.build_grid_device_arrays(mesh, None, {"density": p.top}, max_bytes=max_bytes,
                                       radix_bits=radix_bits, over_budget=top_grid_over_budget)
    res, n_top, n_refs = top.res, int(np.prod(top.res)), top.references
    size = (top.hi - top.lo) / np.array(res, dtype=np.int64)

    # -- 2. per top cell: count, leaf resolution, offset of its leaf grid
    cell = dr.arange(U32, n_top)
    counts = dr.gather(U32, top.cell_start, cell + 1) - dr.gather(U32, top.cell_start, cell)
    dr.eval(counts)
    table = leaf_resolutions(np.arange(int(dr.max(counts)[0]) + 1), size, p.leaf)
    r = [dr.gather(U32, U32(np.ascontiguousarray(table[:, a], dtype=np.uint32)), counts) for a in range(3)]
    n_cells = r[0] * r[1] * r[2]        # at most 255**3
    dr.eval(r, n_cells)
    offset = dr.prefix_sum(n_cells)
    n_leaf = int(dr.sum(m.UInt64(n_cells))[0])
    full = counts > 0

    # -- 3. per top reference: its top cell and candidate leaf cells
    ref_cell = _gd._pair_owners(ops, top.cell_start, n_refs)
    items = _leaf_cells(ops, mesh, top.tri_index, ref_cell, r, top.lo, size, res)
    pair_offsets, candidates = _gd._count_pairs(ops, items)
    occupied = int(dr.count(full)[0])
    extra = _DEV_BYTES_PER_TOP_CELL * n_top + 4 * n_refs     # the top grid's arrays that stay
    needed = _gd._device_needed(n_leaf, n_refs, candidates, 0, 1) + extra
    if needed > max_bytes:
        raise leaf_level_over_budget(n_leaf, occupied, candidates, needed, max_bytes)
    if n_leaf > _UINT32_MAX - 1 or candidates > _UINT32_MAX:
        raise TwoLevelError(f"two-level grid has {n_leaf:,} leaf cells and up to {candidates:,} references, more "
                            "than uint32 indices allow; lower {'leaf': lam}")

    # -- 4. the overlapping (leaf cell, triangle) pairs, in reference order, placed
    kept, ref_k, d = _gd._kept_pairs(ops, items, pair_offsets, candidates)
    refs = dr.width(kept)
    if refs:
        bits = _gd._radix_bits(max(n_leaf - 1, 0).bit_length(), refs, n_leaf, n_refs, candidates,
                               max_bytes - extra, radix_bits)
        if bits == 0:
            needed = _gd._device_needed(n_leaf, n_refs, candidates, refs, 1) + extra
            raise leaf_level_over_budget(n_leaf, occupied, candidates, needed, max_bytes)
        top_k = dr.gather(U32, ref_cell, ref_k)
        rx, ry = dr.gather(U32, r[0], top_k), dr.gather(U32, r[1], top_k)
        f = [dr.gather(U32, items.first[a], ref_k) + d[a] for a in range(3)]
        leaf_k = dr.gather(U32, offset, top_k) + f[0] + rx * (f[1] + ry * f[2])
        tri_k = dr.gather(U32, top.tri_index, ref_k)
        dr.eval(leaf_k, tri_k)
        del kept, ref_k, d, f, top_k, rx, ry, items, pair_offsets, ref_cell
        cell_start, tri_index = _gd._place(ops, leaf_k, tri_k, n_leaf, bits)
    else:
        cell_start, tri_index = dr.zeros(U32, n_leaf + 1), U32()

    # -- 5. the top records
    top0 = dr.select(full, offset, _chessboard_reach(ops, full, res))
    top1 = dr.select(full, r[0] | (r[1] << 8) | (r[2] << 16), 0)
    return DeviceTwoLevelArrays(backend=mesh.backend, lo=top.lo, hi=top.hi, res=res, top0=top0, top1=top1,
                                cell_start=cell_start, tri_index=tri_index, candidates=candidates,
                                references=refs)


def build_twolevel_device(vertices, faces=None, spec="auto", *, backend: str | None = None,
                          max_bytes: int = 2**31, radix_bits: int = RADIX_BITS) -> TwoLevelGrid:
    """``gridrt.twolevel.build_twolevel`` on the device: the same ``TwoLevelGrid``, its arrays
    copied to numpy in one transfer. Arguments as ``build_twolevel_device_arrays``; the stats are
    computed on the host from the arrays; ``stats.build_seconds`` covers the whole call, upload
    and transfer included."""
    t_start = time.perf_counter()
    g = build_twolevel_device_arrays(vertices, faces, spec, backend=backend, max_bytes=max_bytes,
                                     radix_bits=radix_bits)
    top0, top1, cell_start, tri_index = _gd._to_host(g.backend, [g.top0, g.top1, g.cell_start, g.tri_index])
    words = np.stack([top0, top1], axis=1)
    leaf_res = np.stack([top1 & 0xFF, (top1 >> 8) & 0xFF, top1 >> 16], axis=1).astype(np.int64)
    per_cell = np.diff(cell_start)
    nonempty = int(np.count_nonzero(per_cell))
    refs, n_leaf = len(tri_index), len(per_cell)
    stats = TwoLevelStats(
        resolution=tuple(int(x) for x in g.res),
        top_cells=len(words),
        empty_top_fraction=float(1.0 - (top1 != 0).mean()),
        cells=n_leaf,
        empty_fraction=1.0 - nonempty / n_leaf,
        references=refs,
        mean_per_nonempty=refs / nonempty if nonempty else 0.0,
        max_per_cell=int(per_cell.max(initial=0)),
        max_leaf_resolution=int(leaf_res.max(initial=0)),
        bytes=int(words.nbytes + cell_start.nbytes + tri_index.nbytes),
        build_seconds=time.perf_counter() - t_start,
    )
    return TwoLevelGrid(lo=g.lo, hi=g.hi, res=np.array(g.res, dtype=np.int64), top=words, leaf_res=leaf_res,
                        cell_start=cell_start, tri_index=tri_index, stats=stats)
