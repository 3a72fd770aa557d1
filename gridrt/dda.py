"""The 3D-DDA over a uniform grid, written once: cell entry, stepping, empty-block skips and exit.

After Amanatides & Woo, and shaped like Dr.Jit's own ``drjit.dda.dda``: one walk over the cells a
ray crosses, front to back, whose per-cell work is a callback and whose loop state is explicit.
Here the callback is a ``gridrt.visitors.Visitor`` (closest hit, any hit, transmittance, all hits),
called for each reference of each cell; the kd-tree's leaves (``gridrt.kdtraverse``) call the same
visitors.

Contract (what a query, or a traversal built on this one, may rely on):

- ``GridDDA(constants, storage, skip_empty)``: a DDA over the grid of ``constants``
  (``GridConstants``) whose cells' reference ranges come from ``storage.cell`` (``gridrt.layout``).
- ``enter(o, d, tmin, tmax, active) -> Entry``: o, d Vec3 (the compute precision), tmin, tmax
  Float or Python floats. The ray's first cell and wall distances, set up in double precision;
  ``Entry.search`` is False where it misses the grid box (or is not finite, or starts beyond
  ``FAR_CELLS``).
- ``walk(entry, visitor, state, per_iteration, work, label) -> (state, work)``: visits the cells
  front to back, each once, and in each every reference ``k`` of its range in storage order,
  calling ``state, go_on = visitor.visit(state, k, cell, active)`` (cell: Array3i, the ``where`` a
  visitor's ownership test receives). A lane stops when the ray leaves the grid, passes ``tmax``
  (``Entry.t_end``), the visitor's ``horizon(state)`` lies before the cell's exit, or ``go_on`` is
  False. ``per_iteration=n``: the fused loop, n reference visits then at most one step per
  iteration (lanes stay busy whatever their cells hold); ``None``: one inner loop per cell.
  ``work``: a ``Work`` of counters to advance, or None (not compiled in).
- Loop state: ``Walk`` (search, cell, tnext), the range (k, end) being visited, the visitor's
  state and the ``Work``; every other value is a per-ray constant of ``Entry``.
- Primitives for other walks (e.g. an outer DDA over coarse cells): ``enter``, ``advance`` (leave
  a cell, or an empty block by its reach), ``reach``, ``cell_index``, ``owns``; the two loop shapes
  of ``walk`` are ``CellWalk``'s, for any structure of cells that gives its step as three hooks.
"""
from __future__ import annotations

from dataclasses import dataclass

import drjit as dr

from .grid import Grid

FAR_CELLS = 2.0**49
"""Rays starting further than this many cells, on one axis, from the grid's box miss in every
query. Double precision (the DDA's) places such a ray's points near the grid only to within a
sixteenth of a cell or worse: its hits are rounding noise, and closest hit (any triangle of the
cells visited) and all hits (each crossing in the cell that holds its point) would disagree."""


@dataclass
class GridConstants:
    """Grid geometry as kernel values: Python floats become literals, opaque arrays parameters.

    The box corner and cell size are double precision whatever the compute precision: the DDA
    set-up subtracts the corner from ray origins in double (see ``GridDDA.enter``), and a corner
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


class Entry:
    """A ray's entry into the grid (``GridDDA.enter``): where the walk starts, and the per-ray
    constants of every step.

    search: Bool, False where the ray misses; t_end: Float, the caller's tmax (cells past it are
    not visited); cell: Array3i, the first cell; tnext: Vec3, distances from ``tbase`` to each
    axis's next wall; tdelta: Vec3, distance between walls (inf on a still axis); step: Array3i,
    -1, 0 or 1 per axis; tbase: Float, the entry distance.

    A DRJIT_STRUCT rather than a dataclass: the walk's symbolic loops traverse it on every trace,
    and Dr.Jit walks a dataclass's fields in Python (a third more tracing time for closest hits).
    """
    DRJIT_STRUCT = {"search": object, "t_end": object, "cell": object, "tnext": object, "tdelta": object,
                    "step": object, "tbase": object}

    def __init__(self, search=None, t_end=None, cell=None, tnext=None, tdelta=None, step=None, tbase=None):
        self.search, self.t_end, self.cell, self.tnext = search, t_end, cell, tnext
        self.tdelta, self.step, self.tbase = tdelta, step, tbase


class Walk:
    """The DDA's loop state: which lanes walk on (search), their cell (Array3i) and the distances
    from ``Entry.tbase`` to each axis's next wall (tnext, Vec3)."""
    DRJIT_STRUCT = {"search": object, "cell": object, "tnext": object}

    def __init__(self, search=None, cell=None, tnext=None):
        self.search, self.cell, self.tnext = search, cell, tnext


class Work:
    """Counters of a walk (UInt32 per ray): triangle tests (visits), steps (cells left, or the
    kd-tree's node steps) and loop iterations."""
    DRJIT_STRUCT = {"tested": object, "stepped": object, "iterations": object}

    def __init__(self, tested=None, stepped=None, iterations=None):
        self.tested, self.stepped, self.iterations = tested, stepped, iterations

    @staticmethod
    def zeros(m) -> "Work":
        return Work(m.UInt32(0), m.UInt32(0), m.UInt32(0))


class CellWalk:
    """The two loop shapes of a walk over cells, written once for every cell structure (``GridDDA``,
    ``gridrt.twotraverse.TwoLevelDDA``): ``walk`` per the module's contract, in terms of three
    hooks of the structure:

    - ``_begin(entry) -> (walk, k, end)``: the walk state in the first cell and its reference range;
    - ``_next(entry, walk, visitor, state, k, end) -> (walk, k, end)``: leave the cell whose range
      was (k, end) when entered (an empty cell's (reach, 0) record included), stopping the lanes
      that left, passed t_end or the visitor's horizon, and the next cell's range;
    - ``_where(walk)``: the cell value a visitor's ownership test receives.
    """

    def walk(self, entry, visitor, state, per_iteration: int | None = None, work: Work | None = None,
             label: str = "dda"):
        """Visit every reference of every cell the ray crosses (the module's contract): returns
        (state, work)."""
        if per_iteration is None:
            return self._walk_cells(entry, visitor, state, work, label)
        return self._walk_fused(entry, visitor, state, int(per_iteration), work, label)

    def _visit(self, visitor, state, walk, k, work):
        """Reference k of the walk's cell to the visitor, which may stop lanes: (state, k + 1)."""
        state, go_on = visitor.visit(state, k, self._where(walk), walk.search)
        if go_on is not None:
            walk.search &= go_on
        if work is not None:
            work.tested += 1
        return state, k + 1

    @dr.syntax
    def _walk_fused(self, entry, visitor, state, per_iteration: int, work, label):
        """One loop whose every iteration visits the next reference (or the next
        ``per_iteration``) of the current cell, if any is left, and then steps to the next cell if
        none is: lanes of a SIMD packet or a warp stay busy although their cells hold different
        numbers of triangles (nested loops would idle them until the fullest cell of the packet is
        done), and leaving a cell costs no iteration of its own."""
        walk, k, end = self._begin(entry)
        # The loop state is the walk, the cell's range, the query's state and the work; the
        # per-ray constants (entry) and the Python objects stay out of it (fewer values to trace).
        while dr.hint(walk.search, label=label, exclude=[self, entry, visitor, per_iteration]):
            if work is not None:
                work.iterations += 1
            for _ in range(per_iteration):
                if dr.hint(walk.search & (k < end), exclude=[self, visitor]):
                    state, k = self._visit(visitor, state, walk, k, work)
            if dr.hint(walk.search & (k >= end), exclude=[self, entry, visitor]):
                walk, k, end = self._next(entry, walk, visitor, state, k, end)
                if work is not None:
                    work.stepped += 1
        return state, work

    @dr.syntax
    def _walk_cells(self, entry, visitor, state, work, label):
        """An outer loop over the cells and an inner one over each cell's references (``Work``
        counts the iterations of both)."""
        walk, k, end = self._begin(entry)
        while dr.hint(walk.search, label=label, exclude=[self, entry, visitor]):
            start = k
            while dr.hint(walk.search & (k < end), label=label + "-cell", exclude=[self, visitor]):
                state, k = self._visit(visitor, state, walk, k, work)
                if work is not None:
                    work.iterations += 1
            walk, k, end = self._next(entry, walk, visitor, state, start, end)
            if work is not None:
                work.stepped += 1
                work.iterations += 1
        return state, work


class GridDDA(CellWalk):
    """The walk over one grid's cells (see the module's contract).

    constants: GridConstants; storage: a ``gridrt.layout`` storage (its ``cell`` records and kernel
    types); skip_empty: jump over blocks of empty cells by their reach (``Grid.empty_reach``,
    stored as the (reach, 0) record of an empty cell) instead of stepping through them one by one.
    """

    def __init__(self, constants: GridConstants, storage, skip_empty: bool):
        self.constants, self.storage, self.skip_empty = constants, storage, bool(skip_empty)
        self.types = storage.t

    # -- entry, stepping, skipping, exit -----------------------------------------------------
    def enter(self, o, d, tmin, tmax, active) -> Entry:
        """Entry into the grid (``Entry``).

        The walk tests hits over the caller's tmin, tmax, not clipped to the grid box (no
        triangle lies outside it), because the box's entry and exit distances, rounded to single
        precision, could reject a hit on a triangle lying in a face of the box. tbase is the
        entry distance.

        Done in double precision, relative to the grid's corner: in single precision a ray far
        from the origin (or starting far from the grid) would place its cell walls off by a good
        fraction of a cell, and the DDA would skip the cells the build put its triangles in.
        ``tnext`` is relative to ``tbase`` (the entry t) for the same reason: stepping then works
        on distances of the order of the grid, not of the ray's origin. A ray starting more than
        ``FAR_CELLS`` cells from the grid's box misses (see there).
        """
        types, consts = self.types, self.constants
        F, m = types.Float, types.m
        F64 = dr.float64_array_t(F)
        inf = dr.inf
        lo = [F64(consts.lo[a]) for a in range(3)]
        cell_size = [F64(consts.cell[a]) for a in range(3)]
        o64 = [F64(o[a]) for a in range(3)]
        d64 = [F64(d[a]) for a in range(3)]
        orel = [o64[a] - lo[a] for a in range(3)]
        inv = [dr.rcp(d64[a]) for a in range(3)]
        near, far = [], []
        remote = m.Bool(False)
        for a in range(3):
            ext = cell_size[a] * consts.res[a]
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
            n = consts.res[a]
            p = orel[a] + t0 * d64[a]
            c = m.Int32(dr.floor(p * F64(consts.inv_cell[a])))
            c = dr.clip(c, 0, n - 1)
            pos = d64[a] > 0
            neg = d64[a] < 0
            edge = F64(dr.select(pos, c + 1, c)) * cell_size[a]
            tn = dr.select(pos | neg, (edge - orel[a]) * inv[a] - t0, inf)
            cell.append(c)
            tnext.append(F(tn))
            tdelta.append(F(dr.select(pos | neg, cell_size[a] * dr.abs(inv[a]), inf)))
            step.append(dr.select(pos, 1, dr.select(neg, -1, 0)))
        V = types.Vec3
        return Entry(ok, F(tmax), m.Array3i(*cell), V(*tnext), V(*tdelta), m.Array3i(*step), F(t0))

    def cell_index(self, c):
        """The flat index (UInt32) of cell c (Array3i), x fastest."""
        nx, ny = self.constants.res[0], self.constants.res[1]
        return self.types.m.UInt32(c.x + nx * (c.y + ny * c.z))

    def cell_range(self, cell, active):
        """(k, end): the cell's references [k, end) (UInt32), or its (reach, 0) if it is empty."""
        return self.storage.cell(self.cell_index(cell), active)

    def reach(self, k, end):
        """Cells the ray may advance from a cell whose record was (k, end) when first fetched.

        An empty cell's record is (reach, 0) (``layout``); once its triangles are done, a cell
        with triangles has k == end >= 1 and a reach of 1. None when skipping is off.
        """
        return dr.select(end == 0, self.types.m.Int32(k), 1) if self.skip_empty else None

    def advance(self, entry: Entry, cell, tnext, reach=None):
        """Leave the current cell: (t_exit, cell, tnext, inside).

        With reach d > 1 (an empty cell, ``Grid.empty_reach``) the ray leaves the whole empty
        block of (2d-1)^3 cells centred on it in one step: it crosses d walls of the axis it leaves
        the block by, and on every other axis the walls that come before that. The new cell and its
        wall distances are derived from the same counts, so the state is one an ordinary DDA could
        be in. t_exit is the absolute t at which the ray leaves the cell (or the block); inside is
        False once the new cell lies outside the grid.
        """
        m = self.types.m
        tdelta, step = entry.tdelta, entry.step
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
        res = self.constants.res
        inside = ((cell.x >= 0) & (cell.x < res[0]) & (cell.y >= 0) & (cell.y < res[1]) &
                  (cell.z >= 0) & (cell.z < res[2]))
        return entry.tbase + t_leave, cell, tnext, inside

    def _leave(self, entry: Entry, walk: Walk, visitor, state, k, end):
        """Step ``walk`` out of its cell (record (k, end) when entered) and stop the lanes that
        left the grid, passed t_end or the visitor's horizon."""
        t_exit, walk.cell, walk.tnext, inside = self.advance(entry, walk.cell, walk.tnext, self.reach(k, end))
        horizon = visitor.horizon(state)
        if horizon is None:
            walk.search &= (t_exit <= entry.t_end) & inside
        else:
            walk.search &= (horizon > t_exit) & (t_exit <= entry.t_end) & inside
        return walk

    # -- ownership ------------------------------------------------------------------------------
    @dr.syntax
    def owns(self, cell, v0, v1, v2, u, v, active):
        """Where (within ``active``) ``cell`` holds the crossing at barycentrics (u, v): each
        crossing has one owner cell.

        The point is rebuilt from the triangle (not from the ray, whose t carries the rounding of
        a long ray) in double precision, and located with the floor arithmetic of the build, so a
        crossing on or near a cell wall is counted in exactly one of the cells listing it. Computed
        only for the active lanes (it is double precision).
        """
        own = active
        if own:
            consts = self.constants
            F64 = dr.float64_array_t(self.types.Float)
            uu, vv = F64(u), F64(v)
            w = 1.0 - uu - vv
            for a in range(3):
                p = F64(v0[a]) * w + F64(v1[a]) * uu + F64(v2[a]) * vv
                c = self.types.m.Int32(dr.floor((p - F64(consts.lo[a])) * F64(consts.inv_cell[a])))
                own &= dr.clip(c, 0, consts.res[a] - 1) == cell[a]
        return own

    # -- the walk's hooks (``CellWalk``) ---------------------------------------------------------
    def _begin(self, entry: Entry):
        """The walk in the entry cell and that cell's reference range (k, end)."""
        walk = Walk(entry.search, entry.cell, entry.tnext)
        return walk, *self.cell_range(walk.cell, walk.search)

    def _next(self, entry: Entry, walk: Walk, visitor, state, k, end):
        """``_leave`` the cell whose range (when entered) was (k, end), and the next cell's range."""
        walk = self._leave(entry, walk, visitor, state, k, end)
        return walk, *self.cell_range(walk.cell, walk.search)

    @staticmethod
    def _where(walk: Walk):
        return walk.cell
