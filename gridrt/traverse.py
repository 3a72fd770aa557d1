"""3D-DDA over the uniform grid (Amanatides & Woo): closest hit, any hit, shadow transmittance.

Cells are visited front to back. The closest-hit query accepts any hit in [tmin, tmax] but stops
only once the best hit lies before the current cell's exit, so a triangle found early in a cell it
merely overlaps is still beaten by a closer one further along. The transmittance and all-hits
queries must count each ray/triangle crossing once although a triangle may sit in many cells:
a crossing belongs to the cell that contains its point (``Traverser._owns``).
"""
from __future__ import annotations

from dataclasses import dataclass

import drjit as dr

from . import intersectors as isect
from .grid import Grid

INVALID = 0xFFFFFFFF
SKIP_EMPTY_BY_BACKEND = {"llvm": True, "cuda": False}
"""Whether ``Traverser`` skips empty space by default. Measured side by side on paper scenes
(``benchmarks/bench_traversal.py``): frames 1.04-1.71x and primary rays 1.00-1.97x on the CPU; frames
0.92-1.10x and rays 0.89-0.99x on an H200, where the jump's arithmetic costs more than the cell
steps it saves (docs/performance.md)."""
TESTS_PER_ITERATION = {"llvm": 2, "cuda": 1}
"""Triangle tests one iteration of the closest-hit and any-hit loops may make before it steps.
Two on the CPU: frames 1.00-1.06x and primary rays 1.00-1.08x side by side
(``benchmarks/bench_traversal.py --knob tests``; three or four gained less); one on CUDA, the
configuration measured there."""
FAR_CELLS = 2.0**49
"""Rays starting further than this many cells, on one axis, from the grid's box miss in every
query. Double precision (the DDA's) places such a ray's points near the grid only to within a
sixteenth of a cell or worse: its hits are rounding noise, and closest hit (any triangle of the
cells visited) and all hits (each crossing in the cell that holds its point) would disagree."""
SAME_CROSSING = 1e-6
"""Crossings of a shadow ray closer than this (relative to t) to the previous one are the same."""


def hit_bounds(F, tmin, tmax):
    """The [tmin, tmax] hits are tested against, as Floats of type F (every structure's queries).
    tmax is capped at the largest finite value: a distance that overflowed to inf is no hit (else
    'any' would see a hit that 'first', which wants t below its best so far, cannot)."""
    return F(tmin), dr.minimum(F(tmax), dr.largest(F))


@dataclass
class GridConstants:
    """Grid geometry as kernel values: Python floats become literals, opaque arrays parameters.

    The box corner and cell size are double precision whatever the compute precision: the DDA
    set-up subtracts the corner from ray origins in double (see ``Traverser._setup``), and a corner
    rounded to single precision would shift the whole grid against the build's by up to half an
    ulp of the coordinates (a tenth of a cell for a small mesh at 1e5).
    """
    lo: object
    cell: object
    inv_cell: object
    res: tuple   # (nx, ny, nz) as ints (literals) or UInt32 (opaque)

    @staticmethod
    def values(grid: Grid) -> dict:
        cs = [float(x) for x in grid.cell_size]
        return {"lo": [float(x) for x in grid.lo], "cell": cs, "inv_cell": [1.0 / x for x in cs],
                "res": [int(x) for x in grid.res]}

    @staticmethod
    def opaque(grid: Grid, types) -> dict:
        """Device copies of the constants (RT(GPU)): pass them into the kernel as parameters."""
        v = GridConstants.values(grid)
        V64 = dr.float64_array_t(types.Vec3)
        out = {k: dr.opaque(V64, v[k]) for k in ("lo", "cell", "inv_cell")}
        out["res"] = tuple(dr.opaque(types.m.Int32, r) for r in v["res"])
        return out

    @staticmethod
    def of(grid: Grid, types, opaque: dict | None = None) -> "GridConstants":
        """Literal constants, or the given ``opaque()`` arrays."""
        if opaque is not None:
            return GridConstants(opaque["lo"], opaque["cell"], opaque["inv_cell"], tuple(opaque["res"]))
        v, V = GridConstants.values(grid), dr.float64_array_t(types.Vec3)
        return GridConstants(V(*v["lo"]), V(*v["cell"]), V(*v["inv_cell"]), tuple(v["res"]))


class Traverser:
    """Hit queries over one device grid.

    storage: a ``gridrt.layout`` storage; gc: GridConstants; intersector: a name of
    ``gridrt.intersectors.NAMES``; skip_empty: jump over blocks of empty cells (``Grid.empty_reach``)
    instead of stepping through them one by one (the paper's plain 3D-DDA); None: the backend's
    default, ``SKIP_EMPTY_BY_BACKEND``; per_iteration: triangle tests per loop iteration (None: the
    backend's ``TESTS_PER_ITERATION``).
    """

    def __init__(self, storage, gc: GridConstants, intersector: str, skip_empty: bool | None = None,
                 per_iteration: int | None = None):
        self.s, self.gc, self.name = storage, gc, intersector
        self.isect = isect.get(intersector)
        self.t = storage.t
        backend = dr.backend_v(self.t.Float).name.lower()
        if skip_empty is None:
            skip_empty = SKIP_EMPTY_BY_BACKEND[backend]
        self.skip_empty = bool(skip_empty)
        self.per_iteration = TESTS_PER_ITERATION[backend] if per_iteration is None else int(per_iteration)

    # -- DDA set-up and stepping ---------------------------------------------------------------
    def _setup(self, o, d, tmin, tmax, active):
        """Entry into the grid: (ok, t0, t1, cell, tnext, tdelta, step, tbase).

        t0, t1 are the caller's tmin, tmax: the bounds hits are tested against. They are not
        clipped to the grid box (no triangle lies outside it), because the box's entry and exit
        distances, rounded to single precision, could reject a hit on a triangle lying in a face
        of the box. tbase is the entry distance; ok is False where the ray misses the box.

        Done in double precision, relative to the grid's corner: in single precision a ray far
        from the origin (or starting far from the grid) would place its cell walls off by a good
        fraction of a cell, and the DDA would skip the cells the build put its triangles in.
        ``tnext`` is relative to ``tbase`` (the entry t) for the same reason: stepping then works
        on distances of the order of the grid, not of the ray's origin. A ray starting more than
        ``FAR_CELLS`` cells from the grid's box misses (see there).
        """
        t, gc = self.t, self.gc
        F, m = t.Float, t.m
        F64 = dr.float64_array_t(F)
        inf = dr.inf
        lo = [F64(gc.lo[a]) for a in range(3)]
        cell_size = [F64(gc.cell[a]) for a in range(3)]
        o64 = [F64(o[a]) for a in range(3)]
        d64 = [F64(d[a]) for a in range(3)]
        orel = [o64[a] - lo[a] for a in range(3)]
        inv = [dr.rcp(d64[a]) for a in range(3)]
        near, far = [], []
        remote = m.Bool(False)
        for a in range(3):
            ext = cell_size[a] * gc.res[a]
            remote |= dr.maximum(-orel[a], orel[a] - ext) > FAR_CELLS * cell_size[a]
            ta = -orel[a] * inv[a]
            tb = (ext - orel[a]) * inv[a]
            inside = (orel[a] >= 0) & (orel[a] <= ext)
            zero = d64[a] == 0
            near.append(dr.select(zero, dr.select(inside, -inf, inf), dr.minimum(ta, tb)))
            far.append(dr.select(zero, dr.select(inside, inf, -inf), dr.maximum(ta, tb)))
        t0 = dr.maximum(dr.maximum(F64(tmin), near[0]), dr.maximum(near[1], near[2]))
        t1 = dr.minimum(dr.minimum(F64(tmax), far[0]), dr.minimum(far[1], far[2]))
        finite = dr.all(dr.isfinite(o)) & dr.all(dr.isfinite(d)) & dr.any(d != 0)
        ok = m.Bool(active) & finite & ~remote & (t0 <= t1)
        cell, tnext, tdelta, step = [], [], [], []
        for a in range(3):
            n = gc.res[a]
            p = orel[a] + t0 * d64[a]
            c = m.Int32(dr.floor(p * F64(gc.inv_cell[a])))
            c = dr.clip(c, 0, n - 1)
            pos = d64[a] > 0
            neg = d64[a] < 0
            edge = F64(dr.select(pos, c + 1, c)) * cell_size[a]
            tn = dr.select(pos | neg, (edge - orel[a]) * inv[a] - t0, inf)
            cell.append(c)
            tnext.append(F(tn))
            tdelta.append(F(dr.select(pos | neg, cell_size[a] * dr.abs(inv[a]), inf)))
            step.append(dr.select(pos, 1, dr.select(neg, -1, 0)))
        V = t.Vec3
        return (ok, F(tmin), F(tmax), m.Array3i(*cell), V(*tnext), V(*tdelta), m.Array3i(*step), F(t0))

    def _bounds(self, tmin, tmax):
        return hit_bounds(self.t.Float, tmin, tmax)

    def _cell_index(self, c):
        nx, ny = self.gc.res[0], self.gc.res[1]
        return self.t.m.UInt32(c.x + nx * (c.y + ny * c.z))

    def _reach(self, k, end):
        """Cells the ray may advance from a cell whose record was (k, end) when first fetched.

        An empty cell's record is (reach, 0) (``layout``); once its triangles are done, a cell
        with triangles has k == end >= 1 and a reach of 1. None when skipping is off.
        """
        return dr.select(end == 0, self.t.m.Int32(k), 1) if self.skip_empty else None

    def _advance(self, tbase, cell, tnext, tdelta, step, reach=None):
        """Leave the current cell: (t_exit, cell, tnext, inside).

        With reach d > 1 (an empty cell, ``Grid.empty_reach``) the ray leaves the whole empty
        block of (2d-1)^3 cells centred on it in one step: it crosses d walls of the axis it leaves
        the block by, and on every other axis the walls that come before that. The new cell and its
        wall distances are derived from the same counts, so the state is one an ordinary DDA could
        be in. t_exit is the absolute t at which the ray leaves the cell (or the block); inside is
        False once the new cell lies outside the grid.
        """
        m = self.t.m
        if reach is None:
            far = tnext
        else:
            F = type(tnext.x)
            extra = F(reach - 1)
            moving = step != 0  # a still axis has tnext = tdelta = inf
            far = dr.select(moving, dr.fma(tdelta, extra, tnext), dr.inf)
        mx = (far.x <= far.y) & (far.x <= far.z)
        my = ~mx & (far.y <= far.z)
        mz = ~mx & ~my
        mask = m.Array3b(mx, my, mz)
        t_leave = dr.minimum(dr.minimum(far.x, far.y), far.z)
        if reach is None:
            cell = cell + dr.select(mask, step, 0)
            tnext = dr.select(mask, tnext + tdelta, tnext)
        else:
            # walls of the other axes crossed before t_leave: k >= 0 with tnext + k*tdelta < t_leave
            before = dr.clip(dr.ceil((t_leave - tnext) / tdelta), 0, extra)
            n = dr.select(mask, reach, dr.select(moving, m.Array3i(before), 0))
            cell = cell + n * step
            tnext = dr.select(moving, dr.fma(tdelta, type(tnext)(n), tnext), tnext)
        res = self.gc.res
        inside = ((cell.x >= 0) & (cell.x < res[0]) & (cell.y >= 0) & (cell.y < res[1]) &
                  (cell.z >= 0) & (cell.z < res[2]))
        return tbase + t_leave, cell, tnext, inside

    # -- queries ---------------------------------------------------------------------------------
    @dr.syntax
    def closest(self, o, d, tmin=0.0, tmax=dr.inf, active=True, count=False):
        """Closest hit: (hit Bool, t Float, tri UInt32 (INVALID on miss), u, v).

        count=True appends the work per ray: triangles tested, cells stepped and loop iterations
        (UInt32 each); it is compiled in only then.

        One loop whose every iteration tests the next triangle (or the next ``per_iteration``) of
        the current cell, if any is left, and then steps to the next cell if none is: lanes of a SIMD packet or a warp stay
        busy although their cells hold different numbers of triangles (nested loops would idle
        them until the fullest cell of the packet is done), and leaving a cell costs no iteration
        of its own.
        """
        t, m = self.t, self.t.m
        F = t.Float
        ray = self.isect.prepare(o, d)
        search, t0, t1, cell, tnext, tdelta, step, tbase = self._setup(o, d, tmin, tmax, active)
        # Hits are accepted over the caller's [tmin, tmax], not the grid-clipped [t0, t1]: a
        # triangle in a face of the grid box lies within rounding of t0 or t1.
        lo_t, hi_t = self._bounds(tmin, tmax)
        best_t = F(dr.inf)
        best_tri = m.UInt32(INVALID)
        best_u = F(0)
        best_v = F(0)
        tested = m.UInt32(0)
        stepped = m.UInt32(0)
        iterations = m.UInt32(0)
        k, end = self.s.cell(self._cell_index(cell), search)
        while search:
            if count:
                iterations += 1
            for _ in range(self.per_iteration):
                if k < end:
                    tri = self.s.ref(k)
                    v0, v1, v2 = self.s.triangle(tri)
                    hit, th, u, v = self.isect.test(ray, v0, v1, v2, lo_t, dr.minimum(hi_t, best_t))
                    hit &= th < best_t
                    best_t = dr.select(hit, th, best_t)
                    best_tri = dr.select(hit, tri, best_tri)
                    best_u = dr.select(hit, u, best_u)
                    best_v = dr.select(hit, v, best_v)
                    k += 1
                    if count:
                        tested += 1
            if k >= end:
                t_exit, cell, tnext, inside = self._advance(tbase, cell, tnext, tdelta, step, self._reach(k, end))
                search &= (best_t > t_exit) & (t_exit <= t1) & inside
                k, end = self.s.cell(self._cell_index(cell), search)
                if count:
                    stepped += 1
        found = best_tri != INVALID
        out = (found, dr.select(found, best_t, dr.inf), best_tri, best_u, best_v)
        return out + (tested, stepped, iterations) if count else out

    @dr.syntax
    def occluded(self, o, d, tmin=0.0, tmax=dr.inf, active=True):
        """Any hit in [tmin, tmax] (shadow rays of opaque scenes): Bool. One loop, as ``closest``."""
        m = self.t.m
        ray = self.isect.prepare(o, d)
        search, t0, t1, cell, tnext, tdelta, step, tbase = self._setup(o, d, tmin, tmax, active)
        lo_t, hi_t = self._bounds(tmin, tmax)
        blocked = m.Bool(False)
        k, end = self.s.cell(self._cell_index(cell), search)
        while search:
            for _ in range(self.per_iteration):
                if search & (k < end):
                    tri = self.s.ref(k)
                    v0, v1, v2 = self.s.triangle(tri)
                    hit, th, u, v = self.isect.test(ray, v0, v1, v2, lo_t, hi_t)
                    blocked |= hit
                    search &= ~hit
                    k += 1
            if search & (k >= end):
                t_exit, cell, tnext, inside = self._advance(tbase, cell, tnext, tdelta, step, self._reach(k, end))
                search &= (t_exit <= t1) & inside
                k, end = self.s.cell(self._cell_index(cell), search)
        return blocked

    def _owns(self, cell, v0, v1, v2, u, v):
        """Whether ``cell`` holds the crossing at barycentrics (u, v): each crossing has one owner.

        The point is rebuilt from the triangle (not from the ray, whose t carries the rounding of
        a long ray) in double precision, and located with the floor arithmetic of the build, so a
        crossing on or near a cell wall is counted in exactly one of the cells listing it.
        """
        F64 = dr.float64_array_t(self.t.Float)
        uu, vv = F64(u), F64(v)
        w = 1.0 - uu - vv
        own = self.t.m.Bool(True)
        for a in range(3):
            p = F64(v0[a]) * w + F64(v1[a]) * uu + F64(v2[a]) * vv
            c = self.t.m.Int32(dr.floor((p - F64(self.gc.lo[a])) * F64(self.gc.inv_cell[a])))
            own &= dr.clip(c, 0, self.gc.res[a] - 1) == cell[a]
        return own

    @dr.syntax
    def _crossing(self, ray, cell, k, active, lo_t, hi_t):
        """The ray against reference k of ``cell``: (tri, t, u, v, own), own where it hits there
        and ``cell`` holds the crossing (``_owns``; tested only for hits, it is double precision)."""
        tri = self.s.ref(k, active)
        v0, v1, v2 = self.s.triangle(tri, active)
        hit, th, u, v = self.isect.test(ray, v0, v1, v2, lo_t, hi_t)
        own = active & hit
        if own:
            own &= self._owns(cell, v0, v1, v2, u, v)
        return tri, th, u, v, own

    @dr.syntax
    def transmittance(self, o, d, tmin=0.0, tmax=dr.inf, active=True):
        """Product of (1 - opacity) over every triangle crossed in [tmin, tmax]: Float."""
        t, m = self.t, self.t.m
        F = t.Float
        ray = self.isect.prepare(o, d)
        search, t0, t1, cell, tnext, tdelta, step, tbase = self._setup(o, d, tmin, tmax, active)
        lo_t, hi_t = self._bounds(tmin, tmax)
        trans = F(1.0)
        last_t = F(-dr.inf)
        while search:
            start, end = self.s.cell(self._cell_index(cell), search)
            k = m.UInt32(start)
            while search & (k < end):
                tri, th, u, v, own = self._crossing(ray, cell, k, search, lo_t, hi_t)
                # A ray through a shared edge or vertex hits every triangle there at one t: that
                # is one crossing of the surface, not several.
                own &= dr.abs(th - last_t) > SAME_CROSSING * dr.abs(th)
                if own:
                    mat = self.s.material(self.s.face_material(tri, own), own)
                    trans *= 1.0 - mat.opacity
                    last_t = F(th)
                search &= trans > 0
                k += 1
            t_exit, cell, tnext, inside = self._advance(tbase, cell, tnext, tdelta, step, self._reach(start, end))
            search &= (t_exit <= t1) & inside
        return trans

    def _make_room(self, bufs, base, j, th):
        """Shift the entries before free slot j whose t exceeds th one slot up; returns the slot
        that th belongs in. bufs: the (t, tri, u, v) buffers; base: the ray's first slot."""
        F = self.t.Float
        out_t = bufs[0]

        def body(j, moving):
            at = base + j
            moving &= dr.gather(F, out_t, at - 1, moving) > th
            for buf in bufs:
                dr.scatter(buf, dr.gather(type(buf), buf, at - 1, moving), at, moving)
            j = dr.select(moving, j - 1, j)
            return j, moving & (j > 0)

        j, _ = dr.while_loop((j, j > 0), lambda j, moving: moving, body, labels=("j", "moving"))
        return j

    @dr.syntax
    def collect(self, o, d, tmin, tmax, out_t, out_tri, out_u, out_v, counts, capacity: int, active=True):
        """The ``capacity`` closest crossings in [tmin, tmax], ordered by t, in per-ray slots.

        out_*: flat (R * capacity,) buffers, ray r's slots at [r * capacity, (r + 1) * capacity),
        filled in advance with the padding (t inf, tri INVALID); counts: (R,) UInt32, set to the
        number of crossings of each ray (which may exceed capacity).

        Each crossing is inserted at its place as it is found, the farthest dropped once the slots
        are full. Cells come front to back, so a crossing rarely moves past more than the few found
        before it in the same cell.
        """
        t, m = self.t, self.t.m
        F = t.Float
        ray = self.isect.prepare(o, d)
        search, t0, t1, cell, tnext, tdelta, step, tbase = self._setup(o, d, tmin, tmax, active)
        lo_t, hi_t = self._bounds(tmin, tmax)
        idx = dr.arange(m.UInt32, dr.width(search))
        base = idx * capacity
        # Buffers read back while they are written must be real memory, not literals (the padding
        # created by dr.full would be folded into the gathers).
        dr.make_opaque(out_t, out_tri, out_u, out_v)
        total = m.UInt32(0)
        kept = m.UInt32(0)
        while search:
            start, end = self.s.cell(self._cell_index(cell), search)
            k = m.UInt32(start)
            while search & (k < end):
                tri, th, u, v, own = self._crossing(ray, cell, k, search, lo_t, hi_t)
                if own:
                    total += 1
                    full = kept == capacity
                    take = ~full | (th < dr.gather(F, out_t, base + (capacity - 1), full))
                    if take:
                        j = dr.select(full, capacity - 1, kept)
                        kept = dr.minimum(kept + 1, capacity)
                        j = self._make_room((out_t, out_tri, out_u, out_v), base, j, th)
                        dr.scatter(out_t, th, base + j)
                        dr.scatter(out_tri, tri, base + j)
                        dr.scatter(out_u, u, base + j)
                        dr.scatter(out_v, v, base + j)
                k += 1
            t_exit, cell, tnext, inside = self._advance(tbase, cell, tnext, tdelta, step, self._reach(start, end))
            search &= (t_exit <= t1) & inside
        dr.scatter(counts, total, idx)
