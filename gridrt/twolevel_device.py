"""The two-level grid of ``gridrt.twolevel``, built on the device with Dr.Jit (CUDA or LLVM).

The result is exactly ``gridrt.twolevel.build_twolevel``'s: the same top grid, top records, leaf
resolutions, windows, spanning lists and leaf CSR arrays, triangles ascending within each leaf
cell. The steps, all on the device but the per-top-cell plan:

1. the top grid: ``gridrt.grid_device.build_grid_device_arrays`` at the top density;
2. per top reference: its top cell (``gridrt.grid_device``'s pair owners over ``cell_start``), its
   triangle's corners in the cell's coordinates ``(p - lo) / cell_size - c`` (the numpy build's
   operations in its order), their box clipped to the cell and whether it spans the cell
   (``gridrt.twolevel.reference_boxes``);
3. per top cell: its count (``cell_start`` differences), its spanning references and the boxes of
   all its references and of the others (``gridrt.twolevel.cell_boxes``: min and max scatters of
   the boxes' bits, which order as the values for floats in [0, 1]), read back; the host's
   ``gridrt.twolevel.leaf_plan`` makes each cell's spanning list, window and resolution from them
   (numpy's rounding, not Dr.Jit's, so ``floor(x + 0.5)`` cannot come out otherwise), and the
   device gets them back. An exclusive prefix sum of the cells' leaf cell counts (a spanning list
   one more) gives each leaf grid's offset;
4. per top reference not in a spanning list: its leaf grid coordinates ``(g - w0) * scale`` (the
   product unfused, as numpy rounds it) and its candidate leaf cells, clipped to the leaf grid; a
   reference whose box rounds to outside its leaf grid keeps them untested, as in the numpy
   build; one in a spanning list is a single candidate, its cell's list (``offset - 1``);
5. the uniform build's pair expansion, overlap test and compaction (``_kept_pairs``), then its
   placement (``_place``): counts, prefix sum, stable radix sort by leaf cell. References are in
   (top cell, triangle) order and a leaf cell belongs to one top cell, so the stable sort leaves
   every leaf cell's triangles ascending;
6. the top records (8 words): an occupied cell's ``(offset, rx | ry << 10 | rz << 20 | s << 30,
   window)``; an empty one's ``(reach, 0, ...)``, the chessboard distance to the nearest occupied
   top cell (``Grid.empty_reach``,
   scipy's ``distance_transform_cdt`` on the host) from three separable passes on the device:
   ``d'(x) = min over y on x's line of max(|x - y|, d(y))``, one loop over the line per cell.

Host traffic: the uniform build's (mesh bounds, candidate and kept counts) twice, the per-top-cell
counts and boxes and their plan (about 120 bytes a top cell, a top cell per 16 triangles) and the
leaf cell total; ``build_twolevel_device`` adds one transfer of the stored arrays at the end.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import grid_device as _gd
from .grid_device import RADIX_BITS, DeviceMesh, _Candidates, _Ops
from .twolevel import (SPAN_EXTENT, LeafPlan, TwoLevelGrid, TwoLevelStats, check_index_range,
                       leaf_level_over_budget, leaf_plan, leaf_scale, resolve_params, top_grid_over_budget)

import drjit as dr  # noqa: E402  (after gridrt.backend, via grid_device)

__all__ = ["DeviceTwoLevelArrays", "build_twolevel_device_arrays", "build_twolevel_device"]

_DEV_BYTES_PER_TOP_CELL = 160
"""Device bytes per top cell beside the top grid's own: count, spanning count, the two boxes' bits
(12 x 8), leaf resolution (3), window corner and scale (6 x 8), leaf cells, offset, the eight
record words, the distance passes' two arrays, rounded up."""
_FAR = 2**31
"""Distance of a cell with no occupied cell on its lines yet: more than any grid's extent."""


@dataclass
class DeviceTwoLevelArrays:
    """A two-level grid on the device: ``top`` UInt32 (8T,) the top records, ``cell_start`` UInt32
    (L + 1,) and ``tri_index`` UInt32 (R,) the leaf CSR arrays; ``lo``/``hi`` (3,) float64,
    ``res`` (nx, ny, nz) of the top grid and ``plan`` (each top cell's window, spanning list and
    leaf resolution, ``gridrt.twolevel.LeafPlan``) on the host. ``candidates``: (leaf cell,
    triangle) pairs tested, ``references``: R."""
    backend: str
    lo: np.ndarray
    hi: np.ndarray
    res: tuple
    plan: LeafPlan
    top: object
    cell_start: object
    tri_index: object
    candidates: int
    references: int


def _cell_corners(ops: _Ops, mesh: DeviceMesh, ref_tri, ref_cell, lo, size, res):
    """g[k][a] Float64 (N,): corner k, axis a of the triangle ``ref_tri`` of each top reference in
    its top cell's coordinates, ``(p - lo) / size - c`` (numpy's ``g -= c3``)."""
    m = ops.m
    nx, ny = ops.u32(res[0]), ops.u32(res[1])
    c3 = [ref_cell % nx, (ref_cell // nx) % ny, ref_cell // (nx * ny)]
    corner = [dr.gather(m.UInt32, mesh.faces[k], ref_tri) for k in range(3)]
    return [[(dr.gather(m.Float64, mesh.coords[a], corner[k]) - ops.f64(lo[a])) / ops.f64(size[a]) - m.Float64(c3[a])
             for a in range(3)] for k in range(3)]


def _reference_boxes(g):
    """(lo, hi, spans) of ``gridrt.twolevel.reference_boxes``: three Float64 each, a Bool."""
    lo = [dr.clip(dr.minimum(dr.minimum(g[0][a], g[1][a]), g[2][a]), 0.0, 1.0) for a in range(3)]
    hi = [dr.clip(dr.maximum(dr.maximum(g[0][a], g[1][a]), g[2][a]), 0.0, 1.0) for a in range(3)]
    e = [hi[a] - lo[a] for a in range(3)]
    median = dr.maximum(dr.minimum(e[0], e[1]), dr.minimum(dr.maximum(e[0], e[1]), e[2]))
    return lo, hi, median >= SPAN_EXTENT


def _cell_boxes(ops: _Ops, ref_cell, lo, hi, active, cells: int):
    """The boxes of ``gridrt.twolevel.cell_boxes`` over the references ``active``: twelve UInt64
    (T,), the bits of min lo and max hi per axis (float64 in [0, 1], -0.0 made +0.0, whose bits
    would order above every positive float's, so the bits order as the floats); a cell with none
    keeps (inf, 0), an empty box as (inf, -inf) is."""
    U64 = ops.m.UInt64
    inf = int(np.float64(np.inf).view(np.uint64))
    out = []
    for vals, op, start in ((lo, dr.ReduceOp.Min, inf), (hi, dr.ReduceOp.Max, 0)):
        for a in range(3):
            target = dr.full(U64, start, cells)
            # a select, not ``+ 0.0``: Dr.Jit folds x + 0.0 to x
            positive = dr.select(vals[a] == 0.0, 0.0, vals[a])
            dr.scatter_reduce(op, target, dr.reinterpret_array(U64, positive), ref_cell, active)
            out.append(target)
    return out


def _leaf_cells(ops: _Ops, g, ref_cell, listed, r, w0, scale) -> _Candidates:
    """Per top reference (in top cell ``ref_cell``, corners g as ``_cell_corners``): its corners in
    leaf grid coordinates less its first candidate leaf cell, and its candidate box in the leaf
    grid of resolution ``r`` over the window of corner ``w0`` and ``scale`` leaf cells per top cell
    (three UInt32, Float64, Float64 (T,) per top cell), as ``gridrt.twolevel``; a reference in a
    spanning list (``listed``) is one untested candidate at (0, 0, 0)."""
    m = ops.m
    F64, U32 = m.Float64, m.UInt32
    w = [[None] * 3 for _ in range(3)]
    first, span = [], []
    outside = m.Bool(False)
    count = U32(1)
    for a in range(3):
        r_a = dr.gather(U32, r[a], ref_cell)
        w0_a, scale_a = dr.gather(F64, w0[a], ref_cell), dr.gather(F64, scale[a], ref_cell)
        # numpy: g -= w0; g *= scale
        gl = [ops.mul(g[k][a] - w0_a, scale_a) for k in range(3)]
        top = F64(r_a) - 1.0
        lo_cell = dr.ceil(dr.minimum(dr.minimum(gl[0], gl[1]), gl[2])) - 1.0
        hi_cell = dr.floor(dr.maximum(dr.maximum(gl[0], gl[1]), gl[2]))
        outside |= (hi_cell < 0.0) | (lo_cell > top)
        f_a = dr.select(listed, 0.0, dr.clip(lo_cell, 0.0, top))
        first_a = U32(f_a)
        span_a = dr.select(listed, 1, U32(dr.clip(hi_cell, 0.0, top)) - first_a + 1)
        for k in range(3):
            w[k][a] = gl[k] - f_a
        first.append(first_a)
        span.append(span_a)
        count *= span_a
    return _Candidates(w, first, span, (count == 1) | outside | listed, count)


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

    # -- 2. per top reference: its top cell, its box in the cell, whether it spans the cell
    ref_cell = _gd._pair_owners(ops, top.cell_start, n_refs)
    g = _cell_corners(ops, mesh, top.tri_index, ref_cell, top.lo, size, res)
    box_lo, box_hi, spans = _reference_boxes(g)

    # -- 3. per top cell: count, boxes, the host's plan; offset of its cells
    cell = dr.arange(U32, n_top)
    counts = dr.gather(U32, top.cell_start, cell + 1) - dr.gather(U32, top.cell_start, cell)
    n_spans = dr.zeros(U32, n_top)
    dr.scatter_add(n_spans, U32(1), ref_cell, spans)
    whole = _cell_boxes(ops, ref_cell, box_lo, box_hi, m.Bool(True), n_top)
    inner = _cell_boxes(ops, ref_cell, box_lo, box_hi, ~spans, n_top)
    halves = [U32(x & 0xFFFFFFFF) for x in whole + inner] + [U32(x >> 32) for x in whole + inner]
    host = _gd._to_host(mesh.backend, [counts, n_spans] + halves)
    cnt, sp = host[0].astype(np.int64), host[1].astype(np.int64)
    bits = np.stack(host[2:14], axis=1).astype(np.uint64) | (np.stack(host[14:26], axis=1).astype(np.uint64) << 32)
    boxes = [bits[:, 6 * i:6 * i + 6].view(np.float64).reshape(-1, 2, 3) for i in range(2)]
    plan = leaf_plan(cnt, sp, boxes[0], boxes[1], size, p.leaf)
    scale_h = leaf_scale(plan.leaf_res, plan.window)
    r = [U32(np.ascontiguousarray(plan.leaf_res[:, a], dtype=np.uint32)) for a in range(3)]
    w0 = [m.Float64(plan.window[:, 0, a].astype(np.float64)) for a in range(3)]
    scale = [m.Float64(scale_h[:, a]) for a in range(3)]
    spanning = U32(plan.spanning.astype(np.uint32))
    n_cells = r[0] * r[1] * r[2] + spanning      # at most 1023**3 + 1
    dr.eval(n_cells)
    offset = dr.prefix_sum(n_cells) + spanning
    n_leaf = int(dr.sum(m.UInt64(n_cells))[0])
    full = counts > 0
    listed = spans & (dr.gather(U32, spanning, ref_cell) != 0)

    # -- 4. per top reference: its candidate leaf cells (its cell's spanning list, if listed)
    items = _leaf_cells(ops, g, ref_cell, listed, r, w0, scale)
    del g, box_lo, box_hi, whole, inner
    pair_offsets, candidates = _gd._count_pairs(ops, items)
    occupied = int(dr.count(full)[0])
    extra = _DEV_BYTES_PER_TOP_CELL * n_top + 4 * n_refs     # the top grid's arrays that stay
    needed = _gd._device_needed(n_leaf, n_refs, candidates, 0, 1) + extra
    if needed > max_bytes:
        raise leaf_level_over_budget(n_leaf, occupied, candidates, needed, max_bytes)
    check_index_range(n_leaf, candidates)

    # -- 5. the overlapping (leaf cell, triangle) pairs, in reference order, placed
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
        leaf_k = dr.gather(U32, offset, top_k) + f[0] + rx * (f[1] + ry * f[2]) - \
            dr.select(dr.gather(m.Bool, listed, ref_k), U32(1), U32(0))
        tri_k = dr.gather(U32, top.tri_index, ref_k)
        dr.eval(leaf_k, tri_k)
        del kept, ref_k, d, f, top_k, rx, ry, items, pair_offsets, ref_cell, listed
        cell_start, tri_index = _gd._place(ops, leaf_k, tri_k, n_leaf, bits)
    else:
        cell_start, tri_index = dr.zeros(U32, n_leaf + 1), U32()

    # -- 6. the top records: offset or reach, resolution and spanning bit, window bits
    words = dr.zeros(U32, 8 * n_top)
    dr.scatter(words, dr.select(full, offset, _chessboard_reach(ops, full, res)), 8 * cell)
    dr.scatter(words, dr.select(full, r[0] | (r[1] << 10) | (r[2] << 20) | (spanning << 30), 0), 8 * cell + 1)
    bits = U32(plan.window.reshape(-1, 6).view(np.uint32).reshape(-1))
    dr.scatter(words, bits, (dr.arange(U32, 6 * n_top) // 6) * 8 + 2 + dr.arange(U32, 6 * n_top) % 6)
    return DeviceTwoLevelArrays(backend=mesh.backend, lo=top.lo, hi=top.hi, res=res, plan=plan, top=words,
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
    top, cell_start, tri_index = _gd._to_host(g.backend, [g.top, g.cell_start, g.tri_index])
    words = top.reshape(-1, 8)
    leaf_res = g.plan.leaf_res
    stats = TwoLevelStats.of(g.res, words, leaf_res, cell_start, tri_index, time.perf_counter() - t_start)
    return TwoLevelGrid(lo=g.lo, hi=g.hi, res=np.array(g.res, dtype=np.int64), top=words, leaf_res=leaf_res,
                        window=g.plan.window, spanning=g.plan.spanning, cell_start=cell_start,
                        tri_index=tri_index, stats=stats)
