"""Traversal of the two-level grid (``gridrt.twolevel``): the top grid's DDA refined into leaf DDAs.

One walk over the top grid (``gridrt.dda.GridDDA``'s entry and stepping, empty top cells skipped
by their reach), refined inside each non-empty top cell into a walk over its leaf grid, whose every
reference is handed to the query's visitor (``gridrt.visitors``) by ``gridrt.dda.CellWalk``'s loops,
the grid's own: ``TwoLevelDDA`` gives them its step (``_begin``, ``_next``, ``_where``).

The leaf walls are not set up anew from the ray: a leaf grid spans its top cell's window, a box
whose walls lie at fixed fractions of the cell's, so on each axis the window's far wall is the top
DDA's next wall less a fixed part of ``tdelta``, and the leaf DDA's next wall is that less (walls
left - 1) leaf steps (``tdelta (w1 - w0) / r``), counted back at every step. The ray enters the
leaf grid where it enters the window (a ray that misses it leaves the top cell at once, as from an
empty one) and leaves it by the top DDA's step: no triangle of a top cell lies outside its window,
and the top DDA's walls are its own, so no cell of either level is skipped or visited twice at a
top cell's border. A ray parallel to an axis keeps its place in the window on that
axis, from its origin. Empty leaf cells are skipped by their reach (``TwoLevelGrid.empty_reach``)
as the uniform grid's. A top cell's spanning list, where it has one, is the first cell its ray
visits there (window or not); its crossings belong to the top cell whatever leaf cell holds their
point.
"""
from __future__ import annotations

import drjit as dr

from .dda import CellWalk, Entry, GridConstants, GridDDA
from .traverse import Traverser
from .twolevel import TwoLevelGrid

LEAF_BITS = 10
"""Bits per axis of a top cell record's leaf resolution (``gridrt.twolevel``)."""
SPANNING_BIT = 30
"""The record's bit saying the top cell has a spanning list."""
PENDING = 1 << 31
"""The bit of a walk's leaf offset saying the ray is in its top cell's spanning list, before the
leaf grid (leaf cell offsets stay below it)."""



class TopCells:
    """The top grid's records on the device: ``top`` (8T,) UInt32, the words of
    ``TwoLevelGrid.top``. A PyTree, so a frozen frame takes it as an input; the leaf cells are the
    storage's cells."""
    DRJIT_STRUCT = {"top": object}

    def __init__(self, top=None):
        self.top = top

    @staticmethod
    def of(grid: TwoLevelGrid, types) -> "TopCells":
        from .layout import _aligned
        return TopCells(types.m.UInt32(_aligned(grid.top, "uint32")))

    @property
    def bytes(self) -> int:
        return 4 * dr.width(self.top)


class TwoLevelEntry:
    """A ray's entry (``TwoLevelDDA.enter``): the top grid's ``Entry``; per axis, the ray origin's
    place in its top cell (0-1), which fixes its leaf cell on the axes it runs parallel to, and the
    reciprocal of the top DDA's step (0 on a still axis). Per-ray constants of the walk."""
    DRJIT_STRUCT = {"top": Entry, "gfrac": object, "inv_tdelta": object}

    def __init__(self, top=None, gfrac=None, inv_tdelta=None):
        self.top, self.gfrac, self.inv_tdelta = top, gfrac, inv_tdelta


class Where:
    """The current leaf cell as the visitors' ownership test sees it: top cell (Array3i), its leaf
    grid's resolution and the leaf cell in it (Array3i each; the window is the top cell's record),
    and the walk's leaf offset (``PENDING`` set: the top cell's spanning list)."""
    DRJIT_STRUCT = {"cell": object, "lres": object, "lcell": object, "loff": object}

    def __init__(self, cell=None, lres=None, lcell=None, loff=None):
        self.cell, self.lres, self.lcell, self.loff = cell, lres, lcell, loff


class TwoLevelWalk:
    """The walk's loop state: lanes walking on, the top DDA's cell and next walls (relative to the
    entry t), the top cell's leaf resolution (0: an empty top cell, or one whose window the ray
    misses), its first leaf cell (an empty one's reach; ``PENDING`` set while in its spanning
    list), the leaf cell, the leaf step per axis with its reciprocal, and the window's far wall per
    axis (relative to the entry t)."""
    DRJIT_STRUCT = {"search": object, "cell": object, "tnext": object, "lres": object, "loff": object,
                    "lcell": object, "ldelta": object, "linv": object, "wnext": object}

    def __init__(self, search=None, cell=None, tnext=None, lres=None, loff=None, lcell=None, ldelta=None,
                 linv=None, wnext=None):
        self.search, self.cell, self.tnext, self.lres = search, cell, tnext, lres
        self.loff, self.lcell, self.ldelta, self.linv, self.wnext = loff, lcell, ldelta, linv, wnext

    def where(self) -> Where:
        return Where(self.cell, self.lres, self.lcell, self.loff)


class TwoLevelDDA(CellWalk):
    """The walk over a two-level grid's leaf cells, with ``GridDDA``'s contract (``enter``, ``walk``,
    ``owns``). constants: the top grid's GridConstants; storage: a ``gridrt.layout`` storage over
    the leaf cells; top: ``TopCells``; skip_empty: skip empty top cells and empty leaf cells by their
    reach."""

    def __init__(self, constants: GridConstants, storage, top: TopCells, skip_empty: bool):
        self.grid = GridDDA(constants, storage, skip_empty)
        self.constants, self.storage, self.top, self.skip_empty = constants, storage, top, bool(skip_empty)
        self.types = storage.t

    # -- entry and stepping --------------------------------------------------------------------
    def enter(self, o, d, tmin, tmax, active) -> TwoLevelEntry:
        """``GridDDA.enter`` into the top grid, with the ray's per-axis constants of the leaf walk."""
        entry = self.grid.enter(o, d, tmin, tmax, active)
        F = self.types.Float
        F64 = dr.float64_array_t(F)
        c = self.constants
        g = [(F64(o[a]) - F64(c.lo[a])) * F64(c.inv_cell[a]) for a in range(3)]
        gfrac = self.types.Vec3(*[F(g[a] - F64(entry.cell[a])) for a in range(3)])
        return TwoLevelEntry(entry, gfrac, dr.select(entry.step != 0, dr.rcp(entry.tdelta), 0))

    def _begin(self, entry: TwoLevelEntry):
        """The walk and the (k, end) of its first leaf cell: the top cell of entry, entered at 0."""
        m, V = self.types.m, self.types.Vec3
        top = entry.top
        z = m.Array3i(0)
        w = TwoLevelWalk(top.search, top.cell, top.tnext, z, m.UInt32(0), z, V(dr.inf), V(0), V(dr.inf))
        return self._enter(w, entry, self.types.Float(0), top.search)

    def _record(self, cell, active):
        """(offset or reach, resolution Array3i, w0 Vec3, w1 Vec3, spanning list Bool) of top cell
        ``cell``'s record."""
        m, V = self.types.m, self.types.Vec3
        i = self.grid.cell_index(cell) * 2
        a = dr.gather(m.Array4u, self.top.top, i, active)
        b = dr.gather(m.Array4u, self.top.top, i + 1, active)
        mask = (1 << LEAF_BITS) - 1
        r = m.Array3i(m.Int32(a.y & mask), m.Int32((a.y >> LEAF_BITS) & mask), m.Int32((a.y >> 2 * LEAF_BITS) & mask))
        F32 = dr.float32_array_t(m.UInt32)
        f = [dr.reinterpret_array(F32, x) for x in (a.z, a.w, b.x, b.y, b.z, b.w)]
        return a.x, r, V(*f[:3]), V(*f[3:]), (a.y & (1 << SPANNING_BIT)) != 0

    def _enter(self, w: TwoLevelWalk, entry: TwoLevelEntry, t_in, entering):
        """(w, k, end): the walk having entered top cell ``w.cell`` at t_in (relative to the entry t)
        for the lanes ``entering`` (at its spanning list, if any, else at the leaf cell where it
        enters the window), and the range of that first cell; (0, 0) where there is none."""
        m, V = self.types.m, self.types.Vec3
        word, r, w0, w1, spanning = self._record(w.cell, entering)
        rf = V(r)
        step, tdelta = entry.top.step, entry.top.tdelta
        moving = step != 0
        span = w1 - w0
        ldelta = dr.select(moving, tdelta * span / rf, dr.inf)
        linv = rf * entry.inv_tdelta / span
        # the window's far and near walls on each moving axis, relative to the entry t
        wnext = dr.select(moving, w.tnext - dr.select(step > 0, 1 - w1, w0) * tdelta, dr.inf)
        wnear = dr.select(moving, wnext - span * tdelta, -dr.inf)
        t0 = dr.maximum(t_in, dr.max(wnear))
        hits = t0 <= dr.min(wnext)
        # leaf walls left on each axis from t0, the window's far wall included
        left = dr.clip(m.Array3i(dr.ceil((wnext - t0) * linv)), 1, r)
        along = dr.select(step > 0, r - left, left - 1)
        across = dr.clip(m.Array3i(dr.floor((entry.gfrac - w0) * rf / span)), 0, r - 1)
        full = entering & (r.x != 0) & hits
        listed = entering & spanning
        # a missed window: leave the cell as an empty one, after its spanning list
        loff = dr.select(full, word, dr.select(r.x != 0, 1, word)) | dr.select(listed, m.UInt32(PENDING), 0)
        w = TwoLevelWalk(w.search, w.cell, w.tnext, dr.select(entering, dr.select(full, r, 0), w.lres),
                         dr.select(entering, loff, w.loff), dr.select(full, dr.select(moving, along, across), w.lcell),
                         dr.select(full, ldelta, w.ldelta), dr.select(full, linv, w.linv),
                         dr.select(full, wnext, w.wnext))
        fetch = full | listed
        k, end = self.storage.cell(dr.select(listed, word - 1, self._leaf_index(w)), fetch)
        return w, dr.select(fetch, k, 0), dr.select(fetch, end, 0)

    def _leaf_index(self, w: TwoLevelWalk):
        c, r = w.lcell, w.lres
        return w.loff + self.types.m.UInt32(c.x + r.x * (c.y + r.y * c.z))

    def _fetch(self, w: TwoLevelWalk, active):
        """(k, end) of the current leaf cell for the lanes ``active``, (0, 0) elsewhere."""
        k, end = self.storage.cell(self._leaf_index(w), active)
        return dr.select(active, k, 0), dr.select(active, end, 0)

    @dr.syntax
    def _move(self, entry: TwoLevelEntry, w: TwoLevelWalk, k, end):
        """One step of the walking lanes (done with the leaf cell, or spanning list, whose record
        was (k, end), or in an empty top cell): (t_exit, inside, w, k, end); t_exit absolute, inside
        False once the top cell is outside the grid.

        In a leaf grid the ray leaves its leaf cell, or with skipping on the empty block of an empty
        leaf cell's reach (as ``GridDDA.advance``, the walls of each axis counted back from the
        window's far wall); from a spanning list it goes on to the leaf cell where it enters the
        window. Where a step takes it out of the leaf grid (its window), or
        the top cell is empty or its window missed, the top DDA steps instead (over an empty top
        cell's block with skipping on) and the ray enters the new top cell: behind a branch, which
        a SIMD packet or a warp skips unless one of its lanes leaves its top cell.
        """
        m, V, F = self.types.m, self.types.Vec3, self.types.Float
        step = entry.top.step
        active = w.search
        in_leaf = w.lres.x != 0
        pending = w.loff >= PENDING
        moving = step != 0
        left = dr.select(step > 0, w.lres - w.lcell, w.lcell + 1)
        ltn = dr.select(moving, dr.fma(-V(left - 1), w.ldelta, w.wnext), dr.inf)
        if dr.hint(self.skip_empty, mode="scalar"):
            reach = dr.select(in_leaf & (end == 0), m.Int32(k), 1)
            extra = F(reach - 1)
            far = dr.select(moving, dr.fma(w.ldelta, extra, ltn), dr.inf)
        else:
            far = ltn
        mx = (far.x <= far.y) & (far.x <= far.z)
        my = ~mx & (far.y <= far.z)
        axis = m.Array3b(mx, my, ~mx & ~my)
        t_exit = dr.minimum(dr.minimum(far.x, far.y), far.z)
        if dr.hint(self.skip_empty, mode="scalar"):
            # walls of the other axes crossed before t_exit
            before = dr.clip(dr.ceil((t_exit - ltn) * w.linv), 0, extra)
            n = dr.select(axis, reach, dr.select(moving, m.Array3i(before), 0))
        else:
            n = dr.select(axis, 1, 0)
        lcell = w.lcell + n * step
        # done with the spanning list: into the leaf grid at the cell found on entry, if any
        to_leaf = active & pending & in_leaf
        leaf_step = active & ~pending & in_leaf & ~dr.any((lcell < 0) | (lcell >= w.lres))
        top_step = active & ~leaf_step & ~to_leaf
        w = TwoLevelWalk(w.search, w.cell, w.tnext, w.lres, dr.select(to_leaf, w.loff & (PENDING - 1), w.loff),
                         dr.select(leaf_step, lcell, w.lcell), w.ldelta, w.linv, w.wnext)
        t_exit = dr.select(to_leaf, -dr.inf, t_exit)
        inside = m.Bool(True)
        k_top, end_top = m.UInt32(0), m.UInt32(0)
        if dr.hint(top_step, exclude=[self, entry]):
            t_exit, inside, w, k_top, end_top = self._top(entry, w, in_leaf, top_step, t_exit)
        k, end = self._fetch(w, leaf_step | to_leaf)
        return entry.top.tbase + t_exit, inside, w, dr.select(top_step, k_top, k), dr.select(top_step, end_top, end)

    def _top(self, entry: TwoLevelEntry, w: TwoLevelWalk, in_leaf, top_step, t_leaf):
        """The top step of the lanes ``top_step`` and their entry into the new top cell:
        (t_exit relative to the entry t, inside, w, k, end); other lanes keep t_leaf and w."""
        m, F = self.types.m, self.types.Float
        top_reach = dr.select(in_leaf, 1, m.Int32(w.loff & (PENDING - 1))) if self.skip_empty else None
        # the top DDA's distances relative to the entry t, as the leaf walls are
        e = entry.top
        relative = Entry(e.search, e.t_end, e.cell, e.tnext, e.tdelta, e.step, F(0))
        t_exit, cell, tnext, inside = self.grid.advance(relative, w.cell, w.tnext, top_reach)
        w = TwoLevelWalk(w.search, dr.select(top_step, cell, w.cell), dr.select(top_step, tnext, w.tnext), w.lres,
                         w.loff, w.lcell, w.ldelta, w.linv, w.wnext)
        w, k, end = self._enter(w, entry, t_exit, top_step & inside)
        return dr.select(top_step, t_exit, t_leaf), ~top_step | inside, w, k, end

    def _next(self, entry: TwoLevelEntry, w: TwoLevelWalk, visitor, state, k, end):
        """(w, k, end): ``w`` stepped on, the lanes that left the grid, passed t_end or the visitor's
        horizon stopped, and the new leaf cell's record."""
        t_exit, inside, w, k, end = self._move(entry, w, k, end)
        horizon = visitor.horizon(state)
        w.search &= (t_exit <= entry.top.t_end) & inside
        if horizon is not None:
            w.search &= horizon > t_exit
        return w, k, end

    # -- ownership ------------------------------------------------------------------------------
    @dr.syntax
    def owns(self, where: Where, v0, v1, v2, u, v, active):
        """Where (within ``active``) the leaf cell ``where`` holds the crossing at barycentrics (u,
        v): the point, rebuilt from the triangle in double precision, located in the top grid and
        then in its top cell's leaf grid (over the window of the cell's record) with the build's
        arithmetic (``GridDDA.owns``)."""
        own = active
        if own:
            m, c = self.types.m, self.constants
            F64 = dr.float64_array_t(self.types.Float)
            _, _, w0, w1, _ = self._record(where.cell, active)
            uu, vv = F64(u), F64(v)
            wt = 1.0 - uu - vv
            for a in range(3):
                p = F64(v0[a]) * wt + F64(v1[a]) * uu + F64(v2[a]) * vv
                g = (p - F64(c.lo[a])) * F64(c.inv_cell[a])
                top = dr.clip(m.Int32(dr.floor(g)), 0, c.res[a] - 1)
                r, lo = where.lres[a], F64(w0[a])
                leaf = dr.clip(m.Int32(dr.floor((g - F64(top) - lo) * (F64(r) / (F64(w1[a]) - lo)))), 0, r - 1)
                own &= (top == where.cell[a]) & ((leaf == where.lcell[a]) | (where.loff >= PENDING))
        return own

    # -- the walk's hooks (``gridrt.dda.CellWalk``) -------------------------------------------
    @staticmethod
    def _where(w: TwoLevelWalk) -> Where:
        return w.where()


class TwoLevelTraverser(Traverser):
    """Hit queries over one device two-level grid: ``Traverser``'s four, walked by ``TwoLevelDDA``.

    storage: a ``gridrt.layout`` storage built over the grid (its leaf cells as cells); top: its
    ``TopCells``; constants: the top grid's ``GridConstants``; intersector, skip_empty,
    per_iteration: as ``Traverser``.
    """

    def __init__(self, storage, top: TopCells, constants: GridConstants, intersector: str,
                 skip_empty: bool | None = None, per_iteration: int | None = None):
        super().__init__(storage, constants, intersector, skip_empty, per_iteration)
        self.dda = TwoLevelDDA(constants, storage, top, self.skip_empty)
