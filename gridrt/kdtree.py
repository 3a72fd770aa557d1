"""kd-tree over a triangle mesh: a breadth-first binned SAH build in numpy.

Conventions (shared with ``gridrt.kdtraverse``):

* ``nodes`` (N, 2) uint32, node 0 the root. For an inner node word 0 is
  ``axis | empty << 2 | index << 4``: axis 0-2, children nodes ``index`` (below the split) and
  ``index + 1`` (above), ``empty`` bit 0 (1) set where the child below (above) is an empty leaf,
  which the traversal then never visits; word 1 holds the split plane's float32 bits. For a leaf
  word 0 is ``3 | start << 2`` and its triangles are ``tri_index[start:word 1]``.
* Leaves are stored in the uniform grid's CSR form, so a grid storage (``gridrt.layout``) holds
  them as it holds cells: the triangles of leaf ``l`` are ``tri_index[cell_start[l]:cell_start[l
  + 1]]``, ascending. Leaf 0 is the one empty leaf every empty node points at.
* A child holds every triangle whose box, clipped to the parent's box, comes within ``slack`` of
  the child's closed half-space. With ``clip`` ("perfect splits"), a triangle whose box straddles
  the plane goes to a side only where part of the triangle lies, and keeps the box of that part;
  a leaf then keeps exactly the triangles that reach its box grown by ``slack`` (the grid's
  separating axis test). Closed children keep a triangle that touches a split plane on both sides,
  and the slack (a few float32 roundings of the coordinates) covers the rounding of the
  traversal's split distances, so a ray that reaches a leaf a little early or late still finds the
  triangles it crosses there.

The build works one tree level at a time, every node of the level at once: each reference's
box is binned into ``BINS`` slabs per axis of its node, the surface area heuristic (with a bonus
for cutting off empty space) picks each node's plane among the bin walls, and the references are
sent to the children in one pass. Nodes stop splitting where no plane beats the leaf's cost or
at ``max_depth``.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from .grid import GridError, _boxes, _overlap, _padded_box, _triangles

LEAF = 3
"""The axis field of a leaf node."""
BINS = 32
"""Candidate planes per axis and node: the walls between this many equal slabs of the node."""
TRAVERSAL_COST = 1.0
INTERSECT_COST = 2.0
"""SAH costs of one node step and one triangle test. In the fused traversal loop both take an
iteration (two triangle tests share one on the CPU); a test also reads four records to a node's one.
Measured on the Bunny and the Dragon at 1, 2, 4 and 8: 2 gave the most rays per second."""
EMPTY_BONUS = 0.5
"""A split that leaves one child empty has its triangle tests discounted by this (it cuts away
empty space), as in pbrt."""
DEEP = {"clip": True, "empty_bonus": 0.0, "intersect_cost": 1.0}
"""The spec of the faster, larger trees (docs/performance.md): perfect splits, no empty bonus (pbrt's
0.5 spends the depth limit on thin slabs of empty space around the surface, ending the Stanford
meshes' leaves at 7-10 triangles), a test weighed as one node step."""
_BYTES_PER_REF = 120      # live arrays per reference during a level: ids, clipped box, bins, masks
_MAX_DEPTH_CAP = 64


class KdTreeError(GridError):
    """A bad kd-tree spec, or a build over the memory budget (the message says how to fix it)."""


@dataclass
class KdStats:
    """Summary of a built kd-tree, in the sense of ``GridStats``. ``bytes``: nodes, leaf offsets
    and references as stored."""
    nodes: int
    leaves: int              # leaves holding triangles
    empty_leaves: int        # nodes that point at the empty leaf
    references: int
    mean_per_leaf: float     # over leaves holding triangles
    max_per_leaf: int
    depth: int
    bytes: int
    build_seconds: float

    @classmethod
    def of(cls, nodes: np.ndarray, cell_start: np.ndarray, tri_index: np.ndarray, depth: int,
           build_seconds: float) -> "KdStats":
        """The stats of a kd-tree's stored arrays (``KdTree``'s nodes, cell_start, tri_index),
        whichever build made them."""
        leaf = nodes[:, 0] & 3 == LEAF
        full = np.diff(cell_start)[1:]    # leaf 0 is the empty leaf
        return cls(
            nodes=len(nodes),
            leaves=len(cell_start) - 2,
            empty_leaves=int((leaf & (nodes[:, 1] == nodes[:, 0] >> 2)).sum()),
            references=len(tri_index),
            mean_per_leaf=float(full.mean()) if len(full) else 0.0,
            max_per_leaf=int(full.max(initial=0)),
            depth=depth,
            bytes=int(nodes.nbytes + cell_start.nbytes + tri_index.nbytes),
            build_seconds=build_seconds,
        )

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class KdTree:
    """A kd-tree in flat arrays; see the module docstring for the layout."""
    lo: np.ndarray          # (3,) float64 root box
    hi: np.ndarray          # (3,) float64
    nodes: np.ndarray       # (N, 2) uint32
    cell_start: np.ndarray  # (L + 1,) uint32 leaf offsets into tri_index
    tri_index: np.ndarray   # (R,) uint32
    depth: int              # levels below the root: the traversal's stack depth
    stats: KdStats

    def empty_reach(self) -> np.ndarray:
        """(L,) ones: a grid storage stores an empty leaf as an empty cell with nothing to skip."""
        return np.ones(len(self.cell_start) - 1, np.uint32)


@dataclass(frozen=True)
class KdParams:
    max_depth: int
    intersect_cost: float = INTERSECT_COST
    traversal_cost: float = TRAVERSAL_COST
    empty_bonus: float = EMPTY_BONUS
    clip: bool = False


def resolve_params(spec, num_triangles: int) -> KdParams:
    """The build parameters of a kd-tree spec.

    spec: ``'auto'`` (maximum depth 8 + 1.3 log2 N, as pbrt) or a dict with any of ``max_depth``
    (int, 1-64), ``intersect_cost`` (float > 0, the cost of a triangle test against a node step's
    1), ``empty_bonus`` (float in [0, 1)), ``clip`` (bool, default False: a triangle goes to every
    child its box reaches; True: perfect splits, see the module docstring). ``DEEP`` is the spec of
    the faster trees. KdTreeError (a ValueError) for anything else.
    """
    auto = min(_MAX_DEPTH_CAP, int(round(8 + 1.3 * math.log2(max(num_triangles, 1)))))
    if isinstance(spec, str) and spec.strip().lower() == "auto":
        return KdParams(auto)
    if not isinstance(spec, dict):
        raise KdTreeError(f"unknown kd-tree spec {spec!r}: use 'auto' or a dict of max_depth, intersect_cost, "
                          "empty_bonus, clip (a grid size belongs to the uniform grid)")
    unknown = set(spec) - {"max_depth", "intersect_cost", "empty_bonus", "clip"}
    if unknown:
        raise KdTreeError(f"unknown kd-tree spec keys {sorted(map(str, unknown))}; use max_depth, intersect_cost, "
                          "empty_bonus, clip")
    depth = spec.get("max_depth", auto)
    if isinstance(depth, (bool, np.bool_)) or not isinstance(depth, (int, np.integer)) \
            or not 1 <= depth <= _MAX_DEPTH_CAP:
        raise KdTreeError(f"kd-tree max_depth must be an integer in [1, {_MAX_DEPTH_CAP}], got {depth!r}")
    cost = spec.get("intersect_cost", INTERSECT_COST)
    if isinstance(cost, bool) or not isinstance(cost, (int, float)) or not math.isfinite(cost) or cost <= 0:
        raise KdTreeError(f"kd-tree intersect_cost must be a finite number > 0, got {cost!r}")
    bonus = spec.get("empty_bonus", EMPTY_BONUS)
    if isinstance(bonus, bool) or not isinstance(bonus, (int, float)) or not 0 <= bonus < 1:
        raise KdTreeError(f"kd-tree empty_bonus must be a number in [0, 1), got {bonus!r}")
    clip = spec.get("clip", False)
    if not isinstance(clip, (bool, np.bool_)):
        raise KdTreeError(f"kd-tree clip must be True or False, got {clip!r}")
    return KdParams(int(depth), float(cost), TRAVERSAL_COST, float(bonus), bool(clip))


def _area(e: np.ndarray) -> np.ndarray:
    """Half the surface area of boxes with extents e (..., 3)."""
    return e[..., 0] * e[..., 1] + e[..., 1] * e[..., 2] + e[..., 2] * e[..., 0]


def _best_planes(cmin, cmax, ref_node, lo, hi, count, slack: float, p: KdParams):
    """Each node's cheapest plane: (axis (n,), position (n,) float64, cost (n,)), cost inf where none.

    cmin, cmax (R, 3): reference boxes clipped to their node; ref_node (R,) node of each; lo, hi
    (n, 3) node boxes; count (n,) references per node. A box counts on the side of a wall that
    the build would send it to (within ``slack`` of the wall counts on both), so a plane the
    slack would make useless is never chosen for the empty space it seems to cut off.
    """
    n = len(lo)
    ext = hi - lo
    width = ext / BINS
    area = _area(ext)
    j = np.arange(1, BINS, dtype=np.float64)                 # walls between bins, (B-1,)
    best = np.full(n, np.inf)
    axis = np.zeros(n, np.int64)
    where = np.zeros(n)
    base = ref_node.astype(np.int64) * BINS
    for a in range(3):
        w = width[:, a]
        with np.errstate(divide="ignore", invalid="ignore"):
            lo_bin = np.floor((cmin[:, a] - slack - lo[ref_node, a]) / w[ref_node])
            hi_bin = np.floor((cmax[:, a] + slack - lo[ref_node, a]) / w[ref_node])
        lo_bin = np.clip(np.nan_to_num(lo_bin), 0, BINS - 1).astype(np.int64)
        hi_bin = np.clip(np.nan_to_num(hi_bin), 0, BINS - 1).astype(np.int64)
        starts = np.bincount(base + lo_bin, minlength=n * BINS).reshape(n, BINS)
        ends = np.bincount(base + hi_bin, minlength=n * BINS).reshape(n, BINS)
        left = np.cumsum(starts, axis=1)[:, :-1]             # boxes starting below wall j
        right = count[:, None] - np.cumsum(ends, axis=1)[:, :-1]   # boxes ending above it
        # boxes cut at wall j: extent x on axis a, the node's on the others b, c
        eb, ec = ext[:, (a + 1) % 3, None], ext[:, (a + 2) % 3, None]
        x_left = w[:, None] * j
        x_right = w[:, None] * (BINS - j)
        face, rim = eb * ec, eb + ec
        bonus = np.where((left == 0) | (right == 0), 1.0 - p.empty_bonus, 1.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            cost = p.traversal_cost + p.intersect_cost * bonus * ((face + x_left * rim) * left
                                                                  + (face + x_right * rim) * right) / area[:, None]
        cost[~(w > 0)] = np.inf
        k = np.argmin(cost, axis=1)
        c = cost[np.arange(n), k]
        better = c < best
        best = np.where(better, c, best)
        axis = np.where(better, a, axis)
        where = np.where(better, lo[:, a] + w * (k + 1), where)
    return axis, where, best


def _reach(t, lo, hi):
    """(M,) bool: triangles t (M,3,3) that overlap the boxes [lo, hi] (M,3), by the grid's separating
    axis test (``gridrt.grid._overlap``) in each box's unit coordinates."""
    if not len(t):
        return np.zeros(0, bool)
    zero = np.zeros(len(t), np.int64)
    return _overlap((t - lo[:, None, :]) / (hi - lo)[:, None, :], np.arange(len(t)), (zero, zero, zero))


def _half_boxes(t, axis, bound, sign):
    """Bounding boxes of the parts of triangles t (M,3,3) where sign * (x[axis] - bound) <= 0 (M,):
    (bmin, bmax) (M,3), and (M,) bool where no part is left. The part's corners are the triangle's
    corners on that side and the points where its edges cross the plane."""
    at = np.arange(len(t))
    d = sign * (t[at, :, axis] - bound[:, None])                  # (M, 3)
    inside = d <= 0
    corners = [np.where(inside[:, k, None], t[:, k], np.nan) for k in range(3)]
    for k in range(3):
        j = (k + 1) % 3
        cross = inside[:, k] != inside[:, j]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = d[:, k] / (d[:, k] - d[:, j])
        p = t[:, k] + (t[:, j] - t[:, k]) * s[:, None]
        p[at, axis] = bound
        corners.append(np.where(cross[:, None], p, np.nan))
    pts = np.stack(corners, axis=1)                                # (M, 6, 3), nan where absent
    return np.nanmin(pts, axis=1), np.nanmax(pts, axis=1), ~inside.any(axis=1)


def _clip_straddlers(tri, r_tri, r_axis, r_split, slack, below, above, box_lo, box_hi):
    """References whose box lies on both sides of their node's plane go to a child only where part
    of their triangle lies within ``slack`` of its side, and take the box of that part (clipped to
    their box so far): "perfect splits" one plane at a time. below, above (R,) bool and the
    children's reference boxes box_lo, box_hi (2, R, 3) are updated in place."""
    both = np.flatnonzero(below & above)
    if not len(both):
        return
    t = tri[r_tri[both]]
    ax, s = r_axis[both], r_split[both]
    kept = []
    for side, bound, sign in ((0, s + slack, 1.0), (1, s - slack, -1.0)):
        with np.errstate(invalid="ignore"):
            bmin, bmax, gone = _half_boxes(t, ax, bound, sign)
        lo = np.maximum(box_lo[side][both], bmin - slack)
        hi = np.minimum(box_hi[side][both], bmax + slack)
        gone |= (lo > hi).any(axis=1)
        box_lo[side][both] = np.where(gone[:, None], box_lo[side][both], lo)
        box_hi[side][both] = np.where(gone[:, None], box_hi[side][both], hi)
        kept.append(~gone)
    # rounding could clip a triangle away from both children of a node it overlaps: keep both then
    lost = ~(kept[0] | kept[1])
    below[both] = kept[0] | lost
    above[both] = kept[1] | lost


def _memory(refs: int, nodes: int) -> int:
    return _BYTES_PER_REF * refs + 8 * nodes * BINS * 6


def level_over_budget(depth: int, nodes: int, refs: int, needed: int, max_bytes: int) -> KdTreeError:
    """The error of a level (depth, nodes, triangle references) that needs more than max_bytes to
    build (here and in ``gridrt.kdtree_device``)."""
    return KdTreeError(f"kd-tree level {depth} ({nodes:,} nodes, {refs:,} triangle references) needs about "
                       f"{needed:,} bytes to build, more than max_bytes={max_bytes:,}; lower {{'max_depth': d}} "
                       "or raise max_bytes")


def build_kdtree(vertices, faces, spec="auto", *, max_bytes=2**31) -> KdTree:
    """Build the kd-tree of a triangle mesh.

    vertices (V,3) float32/64; faces (F,3) int; spec: see ``resolve_params``; max_bytes: the most
    memory the build may use, checked level by level before its arrays are made (KdTreeError names
    the depth and the bytes when over).
    """
    t_start = time.perf_counter()
    tri = _triangles(vertices, faces)
    p = resolve_params(spec, len(tri))
    bmin, bmax = _boxes(tri)
    if not p.clip:
        del tri  # perfect splits clip the triangles themselves; otherwise their boxes are all we need
    lo, hi = _padded_box(bmin, bmax)
    eps32 = float(np.finfo(np.float32).eps)
    slack = 1e-6 * float((hi - lo).max()) + 4 * eps32 * float(np.abs(np.concatenate([lo, hi])).max())

    node_lo, node_hi = lo[None, :], hi[None, :]
    ref_tri = np.arange(len(bmin), dtype=np.int64)
    ref_node = np.zeros(len(bmin), np.int64)
    ref_lo, ref_hi = bmin, bmax  # each reference's box: its triangle's, clipped where it was split
    levels = []                  # word pairs of each level's nodes, in node order
    leaf_refs = []               # (leaf id, triangle) of each leaf's references
    next_leaf = 1
    offset = 0                   # index of the level's first node
    depth = 0
    while len(node_lo):
        n = len(node_lo)
        needed = _memory(len(ref_tri), n)
        if needed > max_bytes:
            raise level_over_budget(depth, n, len(ref_tri), needed, max_bytes)
        cmin = np.maximum(ref_lo, node_lo[ref_node])
        cmax = np.minimum(ref_hi, node_hi[ref_node])
        count = np.bincount(ref_node, minlength=n)
        if depth < p.max_depth:
            axis, where, cost = _best_planes(cmin, cmax, ref_node, node_lo, node_hi, count, slack, p)
            split = where.astype(np.float32).astype(np.float64)
            at = np.arange(n)
            inner = ((cost < p.intersect_cost * count) & (count > 0)
                     & (split > node_lo[at, axis]) & (split < node_hi[at, axis]))
        else:
            axis = np.zeros(n, np.int64)
            split = np.zeros(n)
            inner = np.zeros(n, bool)
        rank = np.cumsum(inner) - 1
        # a leaf keeps the triangles that reach its box (grown by the slack), tested exactly
        in_leaf = ~inner[ref_node]
        if p.clip:
            in_leaf[in_leaf] = _reach(tri[ref_tri[in_leaf]], node_lo[ref_node[in_leaf]] - slack,
                                      node_hi[ref_node[in_leaf]] + slack)
        leaf_id = np.zeros(n, np.int64)
        full_leaf = ~inner & (np.bincount(ref_node[in_leaf], minlength=n) > 0)
        leaf_id[full_leaf] = next_leaf + np.arange(int(full_leaf.sum()))
        next_leaf += int(full_leaf.sum())
        child = offset + n + 2 * rank
        w0 = np.where(inner, axis | (child << 4), LEAF | (leaf_id << 2)).astype(np.uint64)
        if int(w0.max(initial=0)) >= 2**32:
            raise KdTreeError("kd-tree has more nodes than its 28-bit node indices (or leaves than its 30-bit "
                              "leaf indices) hold; lower max_depth")
        w1 = np.where(inner, split, 0.0).astype(np.float32).view(np.uint32)
        levels.append(np.stack([w0.astype(np.uint32), w1], axis=1))

        leaf_refs.append((leaf_id[ref_node[in_leaf]], ref_tri[in_leaf]))
        go = inner[ref_node]
        r_node, r_tri = ref_node[go], ref_tri[go]
        r_axis = axis[r_node]
        r_split = split[r_node]
        sel = np.arange(len(r_node))
        g_lo, g_hi = cmin[go], cmax[go]
        below = g_lo[sel, r_axis] <= r_split + slack
        above = g_hi[sel, r_axis] >= r_split - slack
        box_lo, box_hi = [g_lo, g_lo.copy()], [g_hi, g_hi.copy()]
        if p.clip:
            _clip_straddlers(tri, r_tri, r_axis, r_split, slack, below, above, box_lo, box_hi)
        del cmin, cmax
        ref_lo = np.concatenate([box_lo[0][below], box_lo[1][above]])
        ref_hi = np.concatenate([box_hi[0][below], box_hi[1][above]])
        del box_lo, box_hi, g_lo, g_hi
        ref_tri = np.concatenate([r_tri[below], r_tri[above]])
        ref_node = np.concatenate([2 * rank[r_node[below]], 2 * rank[r_node[above]] + 1])
        # children's boxes: the parent's, cut at the plane
        parents = np.flatnonzero(inner)
        kids_lo = np.repeat(node_lo[parents], 2, axis=0)
        kids_hi = np.repeat(node_hi[parents], 2, axis=0)
        ax = axis[parents]
        kids_hi[0::2][np.arange(len(parents)), ax] = split[parents]
        kids_lo[1::2][np.arange(len(parents)), ax] = split[parents]
        node_lo, node_hi = kids_lo, kids_hi
        offset += n
        depth += 1 if len(parents) else 0

    nodes = np.concatenate(levels)
    leaf = np.concatenate([a for a, _ in leaf_refs]).astype(np.uint64)
    tris = np.concatenate([b for _, b in leaf_refs]).astype(np.uint64)
    key = np.sort((leaf << np.uint64(32)) | tris)
    tri_index = (key & np.uint64(0xFFFFFFFF)).astype(np.uint32)
    per_leaf = np.bincount((key >> np.uint64(32)).astype(np.int64), minlength=next_leaf)
    cell_start = np.concatenate([[0], np.cumsum(per_leaf)]).astype(np.uint32)
    # leaves carry their range of tri_index themselves: no second fetch to enter one
    leaf = nodes[:, 0] & 3 == LEAF
    lid = (nodes[leaf, 0] >> 2).astype(np.int64)
    if int(cell_start[-1]) >= 2**30:
        raise KdTreeError(f"kd-tree has {int(cell_start[-1]):,} triangle references, more than its 30-bit "
                          "offsets hold; lower max_depth")
    nodes[leaf, 0] = LEAF | (cell_start[lid] << 2)
    nodes[leaf, 1] = cell_start[lid + 1]
    empty_leaf = leaf & (nodes[:, 1] == nodes[:, 0] >> 2)
    inner = ~leaf
    first = (nodes[inner, 0] >> 4).astype(np.int64)
    for side in (0, 1):
        nodes[inner, 0] |= empty_leaf[first + side].astype(np.uint32) << np.uint32(2 + side)
    stats = KdStats.of(nodes, cell_start, tri_index, depth, time.perf_counter() - t_start)
    return KdTree(lo=lo, hi=hi, nodes=nodes, cell_start=cell_start, tri_index=tri_index, depth=max(depth, 1),
                  stats=stats)
