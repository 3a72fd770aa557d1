"""The kd-tree of ``gridrt.kdtree``, built on the device with Dr.Jit (CUDA or LLVM).

The result is exactly ``gridrt.kdtree.build_kdtree``'s: the same nodes, leaf offsets and
references. Like the numpy build it works one level at a time, every node of the level at once;
the host loops over the levels and reads back a few sizes per level. Per level, on the device:

1. each reference's box clipped to its node (gathers), and the node's reference count
   (``dr.scatter_add`` over node ids);
2. per axis, the binned SAH: each clipped box's first and last bin of its node, two histograms of
   ``BINS`` bins per node (``dr.scatter_add`` over ``node * BINS + bin``), and one prefix sum over
   all of them, whose differences within a node's row are the counts left and right of each wall;
   then per node a loop over its ``BINS - 1`` walls keeps the first cheapest, with the numpy
   build's cost expression (same operations in the same order, products unfused, as
   ``gridrt.grid_device`` does);
3. the node's verdict (inner or leaf) and its record; ranks of the inner nodes and ids of the
   leaves holding triangles are prefix sums, so children and leaves are numbered as numpy does;
4. the references of the leaves are kept (``dr.compress``), those of inner nodes sent below
   and/or above the plane (two compressions, in order), and the children's boxes cut.

Every decision is integer counting or a float64 expression evaluated per node or per
reference, none a floating-point sum over references, so the order in which the device visits the
references changes nothing. At the end the leaf references are placed by leaf as
``gridrt.grid_device`` places cell references (counts, prefix sum, stable radix sort: within a
node the references stay in ascending triangle order at every level), and the records of leaves
and of their parents get the leaf ranges and empty-child bits.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import grid_device as _gd
from .grid_device import RADIX_BITS, _Ops
from .kdtree import BINS, LEAF, KdStats, KdTree, KdTreeError, level_over_budget, resolve_params

import drjit as dr  # noqa: E402  (after gridrt.backend, via grid_device)

__all__ = ["DeviceKdArrays", "build_kdtree_device_arrays", "build_kdtree_device"]

_DEV_BYTES_PER_REF = 120
"""Device bytes per reference of a level: ids, clipped box (float64), bins, masks, the compressed
indices and the next level's ids."""
_DEV_BYTES_PER_NODE = 16 * BINS + 96
"""Per node of a level: two histograms and their prefix sums (uint32) of one axis, box, count,
verdict, record."""
_DEV_BYTES_PER_TRIANGLE = 48
"""The triangles' boxes (float64), kept through the levels."""


@dataclass
class DeviceKdArrays:
    """A kd-tree on the device: ``node0``, ``node1`` UInt32 (N,) the two words of each node,
    ``cell_start`` UInt32 (L + 1,) and ``tri_index`` UInt32 (R,) the leaf CSR arrays; on the host
    ``lo``/``hi`` (3,) float64 the root box, ``depth`` the levels below the root (as
    ``KdTree.depth``, at least 1; ``levels`` the levels that split) and ``empty_leaves``."""
    backend: str
    lo: np.ndarray
    hi: np.ndarray
    node0: object
    node1: object
    cell_start: object
    tri_index: object
    depth: int
    levels: int


@dataclass
class _Level:
    """The nodes of one level (n,) and their references (R,) on the device."""
    node_lo: list      # three Float64 (n,)
    node_hi: list
    ref_tri: object    # UInt32 (R,)
    ref_node: object   # UInt32 (R,)


def _best_planes(ops: _Ops, lv: _Level, cmin, cmax, count, n: int, slack: float, p):
    """Each node's cheapest plane: (axis UInt32 (n,), position Float64 (n,), cost Float64 (n,),
    inf where none), as ``gridrt.kdtree._best_planes``."""
    m = ops.m
    F64, U32 = m.Float64, m.UInt32
    mul = ops.mul
    B = ops.u32(BINS)
    row = dr.arange(U32, n) * B
    ext = [lv.node_hi[a] - lv.node_lo[a] for a in range(3)]
    width = [e / ops.f64(BINS) for e in ext]
    area = (mul(ext[0], ext[1]) + mul(ext[1], ext[2])) + mul(ext[2], ext[0])
    best, axis, where = dr.full(F64, np.inf, n), dr.zeros(U32, n), dr.zeros(F64, n)
    tc, ic, bonus_empty = ops.f64(p.traversal_cost), ops.f64(p.intersect_cost), ops.f64(1.0 - p.empty_bonus)
    base = lv.ref_node * B
    for a in range(3):
        w = width[a]
        lo_r, w_r = dr.gather(F64, lv.node_lo[a], lv.ref_node), dr.gather(F64, w, lv.ref_node)
        hist = []
        for edge, sign in ((cmin[a], -1.0), (cmax[a], 1.0)):
            b = dr.floor((edge + ops.f64(sign * slack) - lo_r) / w_r)
            b = dr.clip(dr.select(dr.isnan(b), 0.0, b), 0.0, float(BINS - 1))   # np.nan_to_num, clip
            h = dr.zeros(U32, n * BINS)
            dr.scatter_add(h, U32(1), base + U32(b))
            hist.append(dr.prefix_sum(h))        # exclusive: a row's walls are differences in it
        starts, ends = hist
        dr.eval(starts, ends)
        s0, e0 = dr.gather(U32, starts, row), dr.gather(U32, ends, row)
        eb, ec = ext[(a + 1) % 3], ext[(a + 2) % 3]
        face, rim = mul(eb, ec), eb + ec

        def body(j, c_best, k_best, w=w, s0=s0, e0=e0, face=face, rim=rim, starts=starts, ends=ends):
            left = dr.gather(U32, starts, row + j) - s0              # boxes starting below wall j
            right = count - (dr.gather(U32, ends, row + j) - e0)     # boxes ending above it
            jf = F64(j)
            x_left, x_right = mul(w, jf), mul(w, ops.f64(BINS) - jf)
            bonus = dr.select((left == 0) | (right == 0), bonus_empty, 1.0)
            cost = tc + mul(mul(ic, bonus), mul(face + mul(x_left, rim), F64(left))
                            + mul(face + mul(x_right, rim), F64(right))) / area
            take = cost < c_best
            return j + 1, dr.select(take, cost, c_best), dr.select(take, j - 1, k_best)

        _, c, k = dr.while_loop((dr.full(U32, 1, n), dr.full(F64, np.inf, n), dr.zeros(U32, n)),
                                lambda j, c_best, k_best: j < B, body, label="kd-tree planes")
        c = dr.select(w > 0.0, c, np.inf)
        better = c < best
        best = dr.select(better, c, best)
        axis = dr.select(better, a, axis)
        where = dr.select(better, lv.node_lo[a] + mul(w, F64(k + 1)), where)
        dr.eval(best, axis, where)
    return axis, where, best


def _pick(axis, values):
    """values[axis] per element: three arrays, one axis index each."""
    return dr.select(axis == 0, values[0], dr.select(axis == 1, values[1], values[2]))


def _counts(ops: _Ops, *masks) -> list[int]:
    """Trues of each Bool mask, in one readback."""
    U32 = ops.m.UInt32
    packed = dr.zeros(U32, len(masks))
    for i, mask in enumerate(masks):
        dr.scatter(packed, dr.count(mask), i)
    return [int(x) for x in packed.numpy()]


def build_kdtree_device_arrays(vertices, faces=None, spec="auto", *, backend: str | None = None,
                               max_bytes: int = 2**31, radix_bits: int = RADIX_BITS) -> DeviceKdArrays:
    """Build the kd-tree of ``gridrt.kdtree.build_kdtree`` on the device; its arrays stay there.

    vertices (V,3) float32/64 and faces (F,3) int, or a ``gridrt.grid_device.DeviceMesh`` with
    faces=None. spec: see ``gridrt.kdtree.resolve_params``. backend: 'cuda' | 'llvm' | None.
    max_bytes: the most device memory the build may use, checked level by level before the
    level's arrays are made (KdTreeError names the level and the bytes, as the numpy build).
    radix_bits: the widest digit of the leaf sort; the tree is the same.
    """
    radix_bits = _gd._grid._positive_int(radix_bits, "radix_bits")
    mesh = _gd._mesh_of(vertices, faces, backend)
    p = resolve_params(spec, mesh.num_triangles)
    if p.clip:
        raise KdTreeError("kd-tree perfect splits ({'clip': True}) are built with numpy only; build on the host "
                          "(grid_build='host') or without clip")
    ops = _Ops(mesh.backend)
    m = ops.m
    F64, U32 = m.Float64, m.UInt32

    c = _gd._corners(ops, mesh)
    bmin = [dr.minimum(dr.minimum(c[0][a], c[1][a]), c[2][a]) for a in range(3)]
    bmax = [dr.maximum(dr.maximum(c[0][a], c[1][a]), c[2][a]) for a in range(3)]
    lo, hi = _gd._mesh_bounds(ops, c)
    dr.eval(bmin, bmax)
    del c
    eps32 = float(np.finfo(np.float32).eps)
    slack = 1e-6 * float((hi - lo).max()) + 4 * eps32 * float(np.abs(np.concatenate([lo, hi])).max())

    n, refs = 1, mesh.num_triangles
    lv = _Level([F64(x) for x in lo], [F64(x) for x in hi], dr.arange(U32, refs), dr.zeros(U32, refs))
    nodes0, nodes1, leaf_ids, leaf_tris = [], [], [], []
    next_leaf, offset, levels = 1, 0, 0
    while n:
        needed = _DEV_BYTES_PER_REF * refs + _DEV_BYTES_PER_NODE * n + _DEV_BYTES_PER_TRIANGLE * mesh.num_triangles
        if needed > max_bytes:
            raise level_over_budget(levels, n, refs, needed, max_bytes)
        cmin = [dr.maximum(dr.gather(F64, bmin[a], lv.ref_tri), dr.gather(F64, lv.node_lo[a], lv.ref_node))
                for a in range(3)]
        cmax = [dr.minimum(dr.gather(F64, bmax[a], lv.ref_tri), dr.gather(F64, lv.node_hi[a], lv.ref_node))
                for a in range(3)]
        count = dr.zeros(U32, n)
        dr.scatter_add(count, U32(1), lv.ref_node)
        dr.eval(cmin, cmax, count)
        if levels < p.max_depth:
            axis, where, cost = _best_planes(ops, lv, cmin, cmax, count, n, slack, p)
            split = F64(m.Float32(where))
            inner = ((cost < ops.mul(ops.f64(p.intersect_cost), F64(count))) & (count > 0)
                     & (split > _pick(axis, lv.node_lo)) & (split < _pick(axis, lv.node_hi)))
        else:
            axis, split, inner = dr.zeros(U32, n), dr.zeros(F64, n), dr.full(m.Bool, False, n)
        full_leaf = ~inner & (count > 0)
        dr.eval(inner, full_leaf, split, axis)
        n_inner, n_full = _counts(ops, inner, full_leaf)
        if (n_inner and offset + n + 2 * (n_inner - 1) >= 2**28) or (n_full and next_leaf + n_full - 1 >= 2**30):
            raise KdTreeError("kd-tree has more nodes than its 28-bit node indices (or leaves than its 30-bit "
                              "leaf indices) hold; lower max_depth")
        rank = dr.prefix_sum(U32(inner))
        leaf_id = dr.select(full_leaf, ops.u32(next_leaf) + dr.prefix_sum(U32(full_leaf)), 0)
        child = ops.u32(offset + n) + 2 * rank
        nodes0.append(dr.select(inner, axis | (child << 4), LEAF | (leaf_id << 2)))
        nodes1.append(dr.select(inner, dr.reinterpret_array(U32, m.Float32(split)), 0))
        dr.eval(rank, leaf_id, nodes0[-1], nodes1[-1])
        next_leaf += n_full

        # the references of the level's leaves, and those its planes send below and above
        in_leaf = dr.compress(dr.gather(m.Bool, full_leaf, lv.ref_node))
        if dr.width(in_leaf):
            leaf_ids.append(dr.gather(U32, leaf_id, dr.gather(U32, lv.ref_node, in_leaf)))
            leaf_tris.append(dr.gather(U32, lv.ref_tri, in_leaf))
            dr.eval(leaf_ids[-1], leaf_tris[-1])
        if not n_inner:
            break
        go = dr.gather(m.Bool, inner, lv.ref_node)
        r_axis = dr.gather(U32, axis, lv.ref_node)
        r_split = dr.gather(F64, split, lv.ref_node)
        below = dr.compress(go & (_pick(r_axis, cmin) <= r_split + ops.f64(slack)))
        above = dr.compress(go & (_pick(r_axis, cmax) >= r_split - ops.f64(slack)))
        del cmin, cmax, go, r_axis, r_split
        tris, kids = [], []
        for side, sent in enumerate((below, above)):
            if dr.width(sent):      # Dr.Jit arithmetic refuses empty arrays
                tris.append(dr.gather(U32, lv.ref_tri, sent))
                kids.append(2 * dr.gather(U32, rank, dr.gather(U32, lv.ref_node, sent)) + side)
        ref_tri, ref_node = _gd._concat(U32, tris), _gd._concat(U32, kids)
        # the children's boxes: the parent's, cut at its plane
        k = dr.arange(U32, 2 * n_inner)
        parent = dr.gather(U32, dr.compress(inner), k >> 1)
        p_axis, p_split = dr.gather(U32, axis, parent), dr.gather(F64, split, parent)
        odd = (k & 1) == 1
        kid_lo = [dr.select(odd & (p_axis == a), p_split, dr.gather(F64, lv.node_lo[a], parent)) for a in range(3)]
        kid_hi = [dr.select(~odd & (p_axis == a), p_split, dr.gather(F64, lv.node_hi[a], parent)) for a in range(3)]
        dr.eval(ref_tri, ref_node, kid_lo, kid_hi)
        lv = _Level(kid_lo, kid_hi, ref_tri, ref_node)
        offset += n
        n, refs = 2 * n_inner, dr.width(ref_tri)
        levels += 1

    del lv, bmin, bmax
    node0, node1 = _gd._concat(U32, nodes0), _gd._concat(U32, nodes1)
    del nodes0, nodes1
    total = sum(dr.width(x) for x in leaf_tris)
    if total >= 2**30:
        raise KdTreeError(f"kd-tree has {total:,} triangle references, more than its 30-bit offsets hold; "
                          "lower max_depth")
    if total:
        # the placement: the nodes, the leaves' offsets and the references sorted by leaf
        room = max_bytes - 8 * dr.width(node0)
        bits = _gd._radix_bits(max(next_leaf - 1, 0).bit_length(), total, next_leaf, 0, 0, room, radix_bits)
        if bits == 0:
            raise level_over_budget(levels, dr.width(node0), total, 8 * dr.width(node0) + _gd._device_needed(
                next_leaf, 0, 0, total, 1), max_bytes)
        cell_start, tri_index = _gd._place(ops, _gd._concat(U32, leaf_ids), _gd._concat(U32, leaf_tris),
                                           next_leaf, bits)
    else:
        cell_start, tri_index = dr.zeros(U32, next_leaf + 1), U32()
    # leaves carry their range of tri_index; inner nodes mark their empty children
    leaf = (node0 & 3) == LEAF
    lid = node0 >> 2
    node0 = dr.select(leaf, LEAF | (dr.gather(U32, cell_start, lid, leaf) << 2), node0)
    node1 = dr.select(leaf, dr.gather(U32, cell_start, lid + 1, leaf), node1)
    empty = leaf & (node1 == (node0 >> 2))
    dr.eval(node0, node1, empty)
    first = node0 >> 4
    for side in (0, 1):
        node0 |= dr.select(~leaf & dr.gather(m.Bool, empty, first + side, ~leaf), U32(1 << (2 + side)), 0)
    return DeviceKdArrays(backend=mesh.backend, lo=lo, hi=hi, node0=node0, node1=node1, cell_start=cell_start,
                          tri_index=tri_index, depth=max(levels, 1), levels=levels)


def build_kdtree_device(vertices, faces=None, spec="auto", *, backend: str | None = None,
                        max_bytes: int = 2**31, radix_bits: int = RADIX_BITS) -> KdTree:
    """``gridrt.kdtree.build_kdtree`` on the device: the same ``KdTree``, its arrays copied to
    numpy in one transfer. Arguments as ``build_kdtree_device_arrays``; the stats are computed on
    the host from the arrays; ``stats.build_seconds`` covers the whole call."""
    t_start = time.perf_counter()
    g = build_kdtree_device_arrays(vertices, faces, spec, backend=backend, max_bytes=max_bytes,
                                   radix_bits=radix_bits)
    node0, node1, cell_start, tri_index = _gd._to_host(g.backend, [g.node0, g.node1, g.cell_start, g.tri_index])
    nodes = np.stack([node0, node1], axis=1)
    stats = KdStats.of(nodes, cell_start, tri_index, g.levels, time.perf_counter() - t_start)
    return KdTree(lo=g.lo, hi=g.hi, nodes=nodes, cell_start=cell_start, tri_index=tri_index, depth=g.depth,
                  stats=stats)
