"""The hit queries' per-cell work, written once for every structure: closest hit, any hit,
shadow transmittance, all hits.

A traversal (the grid's ``gridrt.dda.GridDDA.walk``, the kd-tree's ``KdTraverser._walk``) walks
the cells (or leaves) a ray crosses, front to back, and hands each reference of each one to a
visitor. The contract, which every ``Visitor`` keeps and every traversal relies on:

- ``state = visitor.start()``: the query's loop state, a DRJIT_STRUCT (the traversal carries it in
  its loop state and hands it back).
- ``state, go_on = visitor.visit(state, k, where, active)``: reference k (UInt32, an index of
  ``Storage.ref``) of the current cell, for the lanes ``active``; where: the traversal's name of
  the cell (Array3i cell, kd-tree leaf node), passed to the ``owns`` function the visitor was
  built with. go_on: Bool, False for the lanes that are done (None: all go on).
- ``visitor.horizon(state)``: the distance past which the query needs no cell (Float), or None (all
  cells up to tmax). The closest hit's: its best t so far.
- ``visitor.fused``: whether the query belongs in the traversal's fused loop (several tests, then a
  step, per iteration) or tests a cell in a loop of its own.
- ``visitor.result(state)``: what the query returns.

Hits are accepted over the caller's [tmin, tmax], not a structure's clipped interval: a triangle in
a face of the grid box (or a kd-tree's) lies within rounding of its ends. Transmittance and all hits
count each ray/triangle crossing once although a triangle may sit in many cells: a crossing belongs
to the cell that holds its point (``owns``).
"""
from __future__ import annotations

import drjit as dr

INVALID = 0xFFFFFFFF
SAME_CROSSING = 1e-6
"""Crossings of a shadow ray closer than this (relative to t) to the previous one are the same."""


def hit_bounds(F, tmin, tmax):
    """The [tmin, tmax] hits are tested against, as Floats of type F (every structure's queries).
    tmax is capped at the largest finite value: a distance that overflowed to inf is no hit (else
    'any' would see a hit that 'first', which wants t below its best so far, cannot)."""
    return F(tmin), dr.minimum(F(tmax), dr.largest(F))


class TriangleHit:
    """A closest hit (``Traverser.closest``): valid Bool, t Float (inf on a miss), tri UInt32
    (INVALID on a miss), u, v Float barycentrics. Unpacks as (valid, t, tri, u, v)."""
    DRJIT_STRUCT = {"valid": object, "t": object, "tri": object, "u": object, "v": object}

    def __init__(self, valid=None, t=None, tri=None, u=None, v=None):
        self.valid, self.t, self.tri, self.u, self.v = valid, t, tri, u, v

    def __iter__(self):
        return iter((self.valid, self.t, self.tri, self.u, self.v))


class Nearest:
    """Closest-hit loop state: the best t, tri, u, v so far (tri INVALID: none yet)."""
    DRJIT_STRUCT = {"t": object, "tri": object, "u": object, "v": object}

    def __init__(self, t=None, tri=None, u=None, v=None):
        self.t, self.tri, self.u, self.v = t, tri, u, v


class Blocked:
    """Any-hit loop state."""
    DRJIT_STRUCT = {"blocked": object}

    def __init__(self, blocked=None):
        self.blocked = blocked


class Shadow:
    """Transmittance loop state: the product so far and the t of the last crossing counted."""
    DRJIT_STRUCT = {"trans": object, "last_t": object}

    def __init__(self, trans=None, last_t=None):
        self.trans, self.last_t = trans, last_t


class Tally:
    """All-hits loop state: crossings found so far, and how many of them the slots hold (carried,
    not derived as min(total, capacity): the grid's collect kernel ran 4% slower that way)."""
    DRJIT_STRUCT = {"total": object, "kept": object}

    def __init__(self, total=None, kept=None):
        self.total, self.kept = total, kept


class Visitor:
    """One query over one ray batch (the module's contract).

    storage: a ``gridrt.layout`` storage; intersector: an ``gridrt.intersectors`` Intersector;
    o, d: Vec3 rays; tmin, tmax: the hit interval; owns: the structure's ownership test,
    ``owns(where, v0, v1, v2, u, v, active) -> Bool`` (needed by the queries counting crossings).
    """
    fused = True

    def __init__(self, storage, intersector, o, d, tmin, tmax, owns=None):
        self.storage, self.isect, self.owns = storage, intersector, owns
        self.types = storage.t
        self.ray = intersector.prepare(o, d)
        self.lo_t, self.hi_t = hit_bounds(self.types.Float, tmin, tmax)

    def horizon(self, state):
        return None

    def crossing(self, k, where, active):
        """The ray against reference k: (tri, t, u, v, own), own where it hits and ``where``
        holds the crossing (``owns``)."""
        tri, (v0, v1, v2) = self.storage.reference(k, active)
        hit, th, u, v = self.isect.test(self.ray, v0, v1, v2, self.lo_t, self.hi_t)
        return tri, th, u, v, self.owns(where, v0, v1, v2, u, v, active & hit)


class Closest(Visitor):
    """The closest hit in [tmin, tmax]: a ``TriangleHit``. Any triangle of the cells visited may
    give it; the walk stops once the best hit lies before the current cell's exit, so a triangle
    found early in a cell it merely overlaps is still beaten by a closer one further along."""

    def start(self) -> Nearest:
        F, m = self.types.Float, self.types.m
        return Nearest(F(dr.inf), m.UInt32(INVALID), F(0), F(0))

    def visit(self, best: Nearest, k, where, active):
        tri, (v0, v1, v2) = self.storage.reference(k)
        hit, th, u, v = self.isect.test(self.ray, v0, v1, v2, self.lo_t, dr.minimum(self.hi_t, best.t))
        hit &= th < best.t
        return Nearest(dr.select(hit, th, best.t), dr.select(hit, tri, best.tri), dr.select(hit, u, best.u),
                       dr.select(hit, v, best.v)), None

    def horizon(self, best: Nearest):
        return best.t

    def result(self, best: Nearest) -> TriangleHit:
        found = best.tri != INVALID
        return TriangleHit(found, dr.select(found, best.t, dr.inf), best.tri, best.u, best.v)


class Occluded(Visitor):
    """Any hit in [tmin, tmax] (shadow rays of opaque scenes): Bool. A lane stops at its first."""

    def start(self) -> Blocked:
        return Blocked(self.types.m.Bool(False))

    def visit(self, state: Blocked, k, where, active):
        tri, (v0, v1, v2) = self.storage.reference(k)
        hit, th, u, v = self.isect.test(self.ray, v0, v1, v2, self.lo_t, self.hi_t)
        return Blocked(state.blocked | hit), ~hit

    def result(self, state: Blocked):
        return state.blocked


class Transmittance(Visitor):
    """Product of (1 - opacity) over every triangle crossed in [tmin, tmax]: Float. A lane stops
    once it reaches 0."""
    fused = False

    def start(self) -> Shadow:
        F = self.types.Float
        return Shadow(F(1.0), F(-dr.inf))

    @dr.syntax
    def visit(self, state: Shadow, k, where, active):
        tri, th, u, v, own = self.crossing(k, where, active)
        # A ray through a shared edge or vertex hits every triangle there at one t: that is one
        # crossing of the surface, not several.
        own &= dr.abs(th - state.last_t) > SAME_CROSSING * dr.abs(th)
        if own:
            mat = self.storage.material(self.storage.face_material(tri, own), own)
            state.trans *= 1.0 - mat.opacity
            state.last_t = self.types.Float(th)
        return state, state.trans > 0

    def result(self, state: Shadow):
        return state.trans


class Collect(Visitor):
    """The ``capacity`` closest crossings in [tmin, tmax], ordered by t, in per-ray slots.

    out_t, out_tri, out_u, out_v: flat (R * capacity,) buffers, ray r's slots at
    [r * capacity, (r + 1) * capacity), filled in advance with the padding (t inf, tri INVALID);
    counts: (R,) UInt32, set by ``result`` to the number of crossings of each ray (which may
    exceed capacity).

    Each crossing is inserted at its place as it is found, the farthest dropped once the slots are
    full. Cells come front to back, so a crossing rarely moves past more than the few found before
    it in the same cell.
    """
    fused = False

    def __init__(self, storage, intersector, o, d, tmin, tmax, owns, out_t, out_tri, out_u, out_v, counts,
                 capacity: int):
        super().__init__(storage, intersector, o, d, tmin, tmax, owns)
        m = self.types.m
        self.capacity, self.counts = int(capacity), counts
        self.lane = dr.arange(m.UInt32, dr.width(counts))
        self.base = self.lane * self.capacity
        # Buffers read back while they are written must be real memory, not literals (the padding
        # created by dr.full would be folded into the gathers).
        dr.make_opaque(out_t, out_tri, out_u, out_v)
        self.bufs = (out_t, out_tri, out_u, out_v)

    def start(self) -> Tally:
        return Tally(self.types.m.UInt32(0), self.types.m.UInt32(0))

    @dr.syntax
    def visit(self, state: Tally, k, where, active):
        tri, th, u, v, own = self.crossing(k, where, active)
        # Bound before the branch, so that the buffers are part of its state: scattered to inside a
        # symbolic if they are not, later gathers of the walk read stale slots (all hits out of order).
        capacity, base = self.capacity, self.base
        out_t, out_tri, out_u, out_v = self.bufs
        if own:
            state.total += 1
            full = state.kept == capacity
            take = ~full | (th < dr.gather(self.types.Float, out_t, base + (capacity - 1), full))
            if take:
                j = dr.select(full, capacity - 1, state.kept)
                state.kept = dr.minimum(state.kept + 1, capacity)
                j = self._make_room(j, th)
                dr.scatter(out_t, th, base + j)
                dr.scatter(out_tri, tri, base + j)
                dr.scatter(out_u, u, base + j)
                dr.scatter(out_v, v, base + j)
        return state, None

    def _make_room(self, j, th):
        """Shift the entries before free slot j whose t exceeds th one slot up; returns the slot
        that th belongs in."""
        F, bufs, base = self.types.Float, self.bufs, self.base
        out_t = bufs[0]

        def body(j, moving):
            at = base + j
            moving &= dr.gather(F, out_t, at - 1, moving) > th
            for buf in bufs:
                dr.scatter(buf, dr.gather(type(buf), buf, at - 1, moving), at, moving)
            j = dr.select(moving, j - 1, j)
            return j, moving & (j > 0)

        j, _ = dr.while_loop((j, j > 0), lambda j, moving: moving, body, labels=("j", "moving"),
                             label="collect-make-room")
        return j

    def result(self, state: Tally):
        dr.scatter(self.counts, state.total, self.lane)
