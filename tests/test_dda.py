"""The one DDA (gridrt.dda) and its visitor contract: both loop shapes visit the same references,
each cell the ray crosses once, the cells Dr.Jit's own DDA enumerates."""
import drjit as dr
import numpy as np
import pytest

import gridrt
from gridrt.visitors import Closest, Visitor
from harness.rays import random_rays, random_soup


class CountRefs(Visitor):
    """Counts the references handed to it (every cell, no horizon, never stops)."""
    fused = True

    def start(self):
        return Tally(self.types.m.UInt32(0))

    def visit(self, state, k, where, active):
        return Tally(state.total + 1), None

    def result(self, state):
        return state.total


class Tally:
    DRJIT_STRUCT = {"total": object}

    def __init__(self, total=None):
        self.total = total


def _case(skip):
    V, F = random_soup(120, seed=7, size=0.25)
    q = gridrt.HitQuery((V, F), "moller", grid=(9, 7, 8), backend="llvm", skip_empty=skip)
    o, d = random_rays((V, F), 1500, seed=8)
    O, D = q.device_rays(o, d)
    return q, O, D


def _walk(q, kind, O, D, per_iteration):
    tr = q.traverser
    visitor = kind(tr.storage, tr.isect, O, D, 0.0, dr.inf, tr.dda.owns)
    entry = tr.dda.enter(O, D, 0.0, dr.inf, True)
    state, _ = tr.dda.walk(entry, visitor, visitor.start(), per_iteration)
    return visitor.result(state)


@pytest.mark.parametrize("skip", [False, True])
def test_fused_and_per_cell_walks_agree(skip):
    q, O, D = _case(skip)
    counts = [_walk(q, CountRefs, O, D, n).numpy() for n in (None, 1, 2, 3)]
    assert counts[0].sum() > 5 * len(counts[0])           # the rays cross filled cells
    for c in counts[1:]:
        assert np.array_equal(c, counts[0])
    hits = [_walk(q, Closest, O, D, n) for n in (None, 1, 2)]
    assert hits[0].valid.numpy().mean() > 0.15
    for h in hits[1:]:
        for a, b in zip(h, hits[0]):
            assert np.array_equal(a.numpy(), b.numpy())
    for a, b in zip(q.traverser.closest(O, D), hits[0]):  # the traverser's own walk
        assert np.array_equal(a.numpy(), b.numpy())


def test_walk_visits_the_cells_drjit_dda_enumerates():
    """Every reference of every cell the ray crosses, once: the count matches the sum of the cell
    sizes over the cells ``drjit.dda.dda`` visits (in double precision, from the same box)."""
    from drjit.dda import dda
    from drjit.llvm import Array3f64, Array3u, Bool, Float64, UInt32
    q, O, D = _case(True)
    g = q.grid
    sizes = UInt32(np.diff(g.cell_start).astype(np.uint32))
    nx, ny, nz = (int(r) for r in g.res)
    lo = [float(x) for x in g.lo]
    hi = [a + float(c) * int(n) for a, c, n in zip(lo, g.cell_size, g.res)]

    def add(total, index, p0, p1, active):   # index is (z, y, x)
        flat = index.z + nx * (index.y + ny * index.x)
        return total + dr.select(active, dr.gather(UInt32, sizes, flat, active), 0), Bool(True)

    expected = dda(Array3f64(O), Array3f64(D), Float64(dr.inf), Array3u(nz, ny, nx), Array3f64(*lo), Array3f64(*hi),
                   add, UInt32(0), Bool(True)).numpy()
    got = _walk(q, CountRefs, O, D, 2).numpy()
    # a ray grazing a cell's edge or corner may be placed in a neighbour by one DDA and not the other
    assert (got == expected).mean() > 0.99
    assert expected.sum() > 5 * len(expected)
