"""kd-tree traversal with a stack in Dr.Jit local memory: closest hit, any hit, transmittance, all hits.

Why a stack and not Popov et al.'s ropes: in Dr.Jit every lane runs the same loop, so what counts
is the state a lane carries and how uniform an iteration is. A stack (``dr.alloc_local``, one slot
per tree level: a per-lane array on the CPU, local memory on CUDA) keeps the classic interval
traversal, which visits exactly the leaves whose [t_near, t_far] the ray crosses, back to back, with
the same split distance closing one interval and opening the next: no t gap for rounding to open.
Ropes would save the pushes and pops but make each leaf's exit a point location (descend from the
rope's node to the leaf holding the exit point), where a point rounded across a split plane lands in
a neighbour leaf; they also cost six links and a box per leaf. The stack is touched only where a
ray meets a split it must cross both sides of.

Like the grid's walk (``gridrt.dda``), one fused loop: each iteration first makes a node step if the
lane is not inside a leaf with triangles left (descend one level, enter a leaf, or pop the next
subtree), then hands up to ``per_iteration`` of the leaf's references to the query's visitor
(``gridrt.visitors``: the grid's closest, occluded, transmittance and collect), so lanes whose
leaves hold different numbers of triangles stay busy together. Hits are accepted over the caller's
whole [tmin, tmax]; the closest hit stops once its best t (the visitor's horizon) lies before the
current leaf's far end. Transmittance and all hits count a crossing in the one leaf that holds its
point (``KdTraverser.owns``), as the grid counts it in the one cell that does.
"""
from __future__ import annotations

from dataclasses import dataclass

import drjit as dr

from . import intersectors as isect
from .kdtree import LEAF, KdTree
from .dda import Work
from .traverse import TESTS_PER_ITERATION
from .visitors import Closest, Collect, Occluded, Transmittance


NODE_STEPS = {"llvm": 2, "cuda": 2}
"""Levels a lane may descend in one loop iteration (each one is masked to lanes still above a leaf)."""


SPLIT_SLACK = 2.0**-21
"""Relative width (four float32 roundings) within which a split distance counts as on the
interval's end, and (of the tree's extent) within which a ray parallel to a split plane lies in it:
both children are then visited."""


@dataclass
class KdConstants:
    """Root box (double precision: the box test is done in double, as the grid's set-up) and the
    stack depth (a Python int: it sizes the local arrays)."""
    lo: object
    hi: object
    depth: int

    @staticmethod
    def values(tree: KdTree) -> dict:
        return {"lo": [float(x) for x in tree.lo], "hi": [float(x) for x in tree.hi]}

    @staticmethod
    def opaque(tree: KdTree, types) -> dict:
        V64 = dr.float64_array_t(types.Vec3)
        return {k: dr.opaque(V64, v) for k, v in KdConstants.values(tree).items()}

    @staticmethod
    def of(tree: KdTree, types, opaque: dict | None = None) -> "KdConstants":
        if opaque is not None:
            return KdConstants(opaque["lo"], opaque["hi"], tree.depth)
        v, V = KdConstants.values(tree), dr.float64_array_t(types.Vec3)
        return KdConstants(V(*v["lo"]), V(*v["hi"]), tree.depth)


class KdNodes:
    """The tree's nodes on the device: ``nodes`` (2N,) UInt32, the words of ``KdTree.nodes``. A
    PyTree, so a frozen frame takes it as an input; the leaves are the storage's cells."""
    DRJIT_STRUCT = {"nodes": object}

    def __init__(self, nodes=None):
        self.nodes = nodes

    @staticmethod
    def of(tree: KdTree, types) -> "KdNodes":
        from .layout import _aligned
        return KdNodes(types.m.UInt32(_aligned(tree.nodes, "uint32")))

    @property
    def bytes(self) -> int:
        return 4 * dr.width(self.nodes)


class _State:
    """Per-lane traversal state (see ``KdTraverser._start``): which lanes walk on, the node and
    its [tn, tf], the leaf's reference range [k, end), whether the lane is in a leaf, the stack
    pointer. A DRJIT_STRUCT: Dr.Jit traverses it in C++ (a dataclass's fields in Python)."""
    DRJIT_STRUCT = {"search": object, "node": object, "tn": object, "tf": object, "k": object, "end": object,
                    "at_leaf": object, "sp": object}

    def __init__(self, search=None, node=None, tn=None, tf=None, k=None, end=None, at_leaf=None, sp=None):
        self.search, self.node, self.tn, self.tf = search, node, tn, tf
        self.k, self.end, self.at_leaf, self.sp = k, end, at_leaf, sp


class KdTraverser:
    """Hit queries over one device kd-tree, the four of ``gridrt.traverse.Traverser``.

    storage: a ``gridrt.layout`` storage built over the tree (its leaves as cells); nodes: its
    ``KdNodes``; constants: KdConstants; intersector: a name of ``gridrt.intersectors.NAMES``;
    per_iteration: triangle tests per loop iteration (None: the backend's ``TESTS_PER_ITERATION``);
    node_steps: levels a lane may descend per iteration (None: the backend's ``NODE_STEPS``).
    """

    def __init__(self, storage, nodes: KdNodes, constants: KdConstants, intersector: str,
                 per_iteration: int | None = None, node_steps: int | None = None):
        self.storage, self.nodes, self.constants, self.name = storage, nodes, constants, intersector
        self.isect = isect.get(intersector)
        self.types = storage.t
        backend = dr.backend_v(self.types.Float).name.lower()
        self.per_iteration = TESTS_PER_ITERATION[backend] if per_iteration is None else int(per_iteration)
        self.node_steps = NODE_STEPS[backend] if node_steps is None else int(node_steps)

    # -- set-up and node steps -----------------------------------------------------------------
    def _box(self, o, d, tmin, tmax, active):
        """(ok, t0, t1): the ray's interval inside the root box, in double precision."""
        F64 = dr.float64_array_t(self.types.Float)
        t0, t1 = F64(tmin), F64(tmax)
        for a in range(3):
            oa, inv = F64(o[a]), dr.rcp(F64(d[a]))
            ta, tb = (F64(self.constants.lo[a]) - oa) * inv, (F64(self.constants.hi[a]) - oa) * inv
            inside = (oa >= F64(self.constants.lo[a])) & (oa <= F64(self.constants.hi[a]))
            zero = F64(d[a]) == 0
            t0 = dr.maximum(t0, dr.select(zero, dr.select(inside, -dr.inf, dr.inf), dr.minimum(ta, tb)))
            t1 = dr.minimum(t1, dr.select(zero, dr.select(inside, dr.inf, -dr.inf), dr.maximum(ta, tb)))
        finite = dr.all(dr.isfinite(o)) & dr.all(dr.isfinite(d)) & dr.any(d != 0)
        return self.types.m.Bool(active) & finite & (t0 <= t1), self.types.Float(t0), self.types.Float(t1)

    def _start(self, o, d, tmin, tmax, active):
        m = self.types.m
        ok, t0, t1 = self._box(o, d, tmin, tmax, active)
        z = m.UInt32(0)
        return _State(ok, m.UInt32(0), t0, t1, z, z, m.Bool(False), m.UInt32(0))

    def _stack(self):
        """Per-lane stack of (node, t_near, t_far) of subtrees still to visit, one slot a level."""
        n = self.constants.depth
        F = self.types.Float
        return dr.alloc_local(self.types.m.UInt32, n), dr.alloc_local(F, n), dr.alloc_local(F, n)

    def _plane_width(self):
        """Distance from a split plane within which a ray parallel to it lies in it (Float)."""
        lo, hi = self.constants.lo, self.constants.hi
        return self.types.Float(SPLIT_SLACK * dr.maximum(dr.maximum(hi.x - lo.x, hi.y - lo.y), hi.z - lo.z))

    def _step(self, st: _State, o, d, inv, stack, plane, best_t=None) -> _State:
        """The node step of an iteration, for lanes with no triangle of their leaf left.

        A lane that has finished a leaf leaves it: it stops where its best hit lies before the
        leaf's far end or no subtree is left, else it pops the next one. A lane not in a leaf then
        reads its node: a leaf gives its (start, end) range; an inner node sends the lane down one
        level to the child it meets first, pushing the other where the ray crosses both (the same
        split distance ends the near interval and starts the far one).
        """
        snode, stn, stf = stack
        go = st.search & (st.k >= st.end)
        leave = go & st.at_leaf
        search = st.search & (~leave | (st.sp > 0))
        if best_t is not None:
            search &= ~leave | (best_t > st.tf)
        pop = leave & search
        sp = dr.select(pop, st.sp - 1, st.sp)
        node = dr.select(pop, snode.read(sp, pop), st.node)
        tn = dr.select(pop, stn.read(sp, pop), st.tn)
        tf = dr.select(pop, stf.read(sp, pop), st.tf)
        if best_t is not None:
            search &= ~pop | (best_t >= tn)
        at_leaf = st.at_leaf & ~leave

        st = _State(search, node, tn, tf, st.k, st.end, at_leaf, sp)
        for _ in range(self.node_steps):
            st = self._descend(st, go & st.search & ~st.at_leaf, o, d, inv, stack, plane)
        return st

    def _descend(self, st: _State, down, o, d, inv, stack, plane) -> _State:
        """One level down for the lanes ``down``: a leaf gives its (start, end) range; an inner
        node sends the lane to the child it meets first, pushing the other where the ray crosses
        both (the same split distance ends the near interval and starts the far one)."""
        m, F = self.types.m, self.types.Float
        snode, stn, stf = stack
        node, tn, tf, sp = st.node, st.tn, st.tf, st.sp
        rec = dr.gather(m.Array2u, self.nodes.nodes, node, down)
        axis = rec.x & 3
        index = dr.select(axis == LEAF, rec.x >> 2, rec.x >> 4)
        enter = down & (axis == LEAF)
        k = dr.select(enter, index, st.k)
        end = dr.select(enter, rec.y, st.end)
        inner = down & (axis != LEAF)
        split = F(dr.reinterpret_array(m.Float, rec.y))
        oa = dr.select(axis == 0, o.x, dr.select(axis == 1, o.y, o.z))
        da = dr.select(axis == 0, d.x, dr.select(axis == 1, d.y, d.z))
        ia = dr.select(axis == 0, inv.x, dr.select(axis == 1, inv.y, inv.z))
        # The child the ray is in first: below the plane if it moves up (or lies below it).
        above_first = (da < 0) | ((da == 0) & (oa > split))
        first = index + m.UInt32(above_first)
        second = index + index + 1 - first
        empty = (rec.x >> 2) & 3        # children that are empty leaves: never visited
        first_empty = (empty & dr.select(above_first, 2, 1)) != 0
        second_empty = (empty & dr.select(above_first, 1, 2)) != 0
        # A ray parallel to the plane stays on its side, unless it lies in the plane (within
        # ``plane``): a crossing there may belong to either side (``owns``), so both are visited
        # over the whole interval. Otherwise both children are visited where the split distance
        # lies within a few roundings of the interval: an interval thinner than float resolution
        # (a ray from afar across a thin slab) must not lose its far side to rounding. The
        # interval is cut at the split distance clamped into it, so the leaves' intervals still
        # follow each other without gap or overlap.
        parallel = da == 0
        in_plane = parallel & (dr.abs(oa - split) <= plane)
        tsplit = (split - oa) * ia
        slack = SPLIT_SLACK * dr.abs(tsplit)
        crosses = ~parallel & (tsplit <= tf + slack)          # the ray reaches the second child
        near = (parallel | (tsplit >= tn - slack)) & ~first_empty
        far = (crosses | in_plane) & ~second_empty
        both = inner & near & far
        ts = dr.select(parallel, tn, dr.clip(tsplit, tn, tf))
        snode.write(second, sp, both)
        stn.write(ts, sp, both)
        stf.write(tf, sp, both)
        sp = dr.select(both, sp + 1, sp)
        node = dr.select(inner, dr.select(near, first, second), node)
        # Each child's interval ends (starts) at the split, whether the other child is visited or
        # skipped as empty: a closest hit before the end of a leaf's interval ends the search.
        tf = dr.select(inner & near & crosses, ts, tf)
        tn = dr.select(inner & ~near & far, ts, tn)
        # neither child to visit: the lane is done with this subtree, as with an empty leaf
        done = inner & ~near & ~far
        k = dr.select(done, 0, k)
        end = dr.select(done, 0, end)
        enter |= done
        return _State(st.search, node, tn, tf, k, end, st.at_leaf | enter, sp)

    # -- the walk and the queries -----------------------------------------------------------------
    def owns(self, node, v0, v1, v2, u, v, active):
        """Where (within ``active``) leaf ``node`` holds the crossing at barycentrics (u, v): its
        point, rebuilt from the triangle in double precision (not from the ray's rounded t), lies
        in this leaf (``_leaf_of``), so a triangle in several leaves is counted once."""
        F64 = dr.float64_array_t(self.types.Float)
        V64 = dr.float64_array_t(self.types.Vec3)
        uu, vv = F64(u), F64(v)
        p = V64(v0) * (1.0 - uu - vv) + V64(v1) * uu + V64(v2) * vv
        return active & (self._leaf_of(p, active) == node)

    @dr.syntax
    def _walk(self, visitor, o, d, tmin, tmax, active, work=None, label="kd"):
        """Hand every reference of every leaf the ray crosses in [tmin, tmax] to the visitor
        (``gridrt.visitors``; ``where`` is the leaf's node): (result, work). One fused loop; a
        query that counts crossings (not ``visitor.fused``) tests one reference per iteration."""
        m = self.types.m
        inv = dr.rcp(d)
        st = self._start(o, d, tmin, tmax, active)
        stack = self._stack()
        plane = self._plane_width()
        state = visitor.start()
        per_iteration = self.per_iteration if visitor.fused else 1
        while dr.hint(st.search, label=label, exclude=[self, visitor, per_iteration]):
            if work is not None:
                work.iterations += 1
                work.stepped += m.UInt32(st.search & (st.k >= st.end))
            st = self._step(st, o, d, inv, stack, plane, visitor.horizon(state))
            for _ in range(per_iteration):
                if dr.hint(st.search & (st.k < st.end), exclude=[self, visitor]):
                    state, go_on = visitor.visit(state, st.k, st.node, st.search)
                    if go_on is not None:
                        st.search &= go_on
                    st.k += 1
                    if work is not None:
                        work.tested += 1
        return visitor.result(state), work

    def _visitor(self, kind, o, d, tmin, tmax, *args):
        return kind(self.storage, self.isect, o, d, tmin, tmax, self.owns, *args)

    def closest(self, o, d, tmin=0.0, tmax=dr.inf, active=True, count=False):
        """Closest hit: a ``TriangleHit``; count=True returns (TriangleHit, Work), the work per ray:
        triangles tested, node steps and loop iterations, as ``Traverser.closest`` counts them."""
        work = Work.zeros(self.types.m) if count else None
        hit, work = self._walk(self._visitor(Closest, o, d, tmin, tmax), o, d, tmin, tmax, active, work, "kd-closest")
        return (hit, work) if count else hit

    def occluded(self, o, d, tmin=0.0, tmax=dr.inf, active=True):
        """Any hit in [tmin, tmax]: Bool."""
        return self._walk(self._visitor(Occluded, o, d, tmin, tmax), o, d, tmin, tmax, active, label="kd-occluded")[0]

    @dr.syntax
    def _leaf_of(self, p, active):
        """The leaf node holding points p (Vec3 of float64), descending by p[axis] < split as the
        build sends a triangle below a plane when its box starts below it (and above when it ends
        at or above it): the one leaf that owns a crossing at p, and one that holds its triangle."""
        m = self.types.m
        F64 = type(p.x)
        node = m.UInt32(0)
        down = m.Bool(active)
        while dr.hint(down, label="kd-leaf-of"):
            rec = dr.gather(m.Array2u, self.nodes.nodes, node, down)
            axis = rec.x & 3
            down &= axis != LEAF
            split = F64(dr.reinterpret_array(m.Float, rec.y))
            pa = dr.select(axis == 0, p.x, dr.select(axis == 1, p.y, p.z))
            node = dr.select(down, (rec.x >> 4) + m.UInt32(pa >= split), node)
        return node

    def transmittance(self, o, d, tmin=0.0, tmax=dr.inf, active=True):
        """Product of (1 - opacity) over every triangle crossed in [tmin, tmax]: Float."""
        return self._walk(self._visitor(Transmittance, o, d, tmin, tmax), o, d, tmin, tmax, active,
                          label="kd-transmittance")[0]

    def collect(self, o, d, tmin, tmax, out_t, out_tri, out_u, out_v, counts, capacity: int, active=True):
        """The ``capacity`` closest crossings in [tmin, tmax], ordered by t, in per-ray slots, as
        ``Traverser.collect``: out_* flat (R * capacity,) buffers filled with the padding, counts
        (R,) set to the number of crossings. Each is inserted at its place as it is found."""
        visitor = self._visitor(Collect, o, d, tmin, tmax, out_t, out_tri, out_u, out_v, counts, capacity)
        self._walk(visitor, o, d, tmin, tmax, active, label="kd-collect")
