"""The two-level grid's build (``gridrt.twolevel``): where its leaf cells put each triangle, the
reach of empty leaf cells, leaf resolutions from the triangle counts, stats, errors and budget.
Its hits and images against the uniform grid's: tests/test_acceleration.py."""
from __future__ import annotations

import numpy as np
import pytest

from gridrt.twolevel import MAX_LEAF_RES, TwoLevelError, build_twolevel
from harness.rays import random_soup


def _points_on(V, F, seed=0):
    """Points inside every triangle and at each triangle's first vertex: (2F, 3) float64, and
    the triangle of each."""
    rng = np.random.default_rng(seed)
    uv = rng.random((len(F), 2))
    uv = np.where(uv.sum(axis=1, keepdims=True) > 1, 1 - uv, uv)
    c = V.astype(np.float64)[F]
    p = c[:, 0] + uv[:, :1] * (c[:, 1] - c[:, 0]) + uv[:, 1:] * (c[:, 2] - c[:, 0])
    return np.concatenate([p, c[:, 0]]), np.concatenate([np.arange(len(F))] * 2)


def test_twolevel_leaf_cells_hold_every_triangle_at_each_of_its_points():
    """A point located as the traversal locates it (top cell by floor, then its leaf cell in the
    top cell's grid) lies in a leaf cell that lists the triangles through it; and each empty leaf
    cell's reach is a block of empty leaf cells of its grid."""
    V, F = random_soup(800, seed=21, size=0.1)
    tl = build_twolevel(V, F, {"top": 0.05, "leaf": 3.0})
    p, tri = _points_on(V, F)
    g = (p - tl.lo) / tl.cell_size
    c3 = np.clip(np.floor(g), 0, tl.res - 1).astype(np.int64)
    c = c3[:, 0] + tl.res[0] * (c3[:, 1] + tl.res[1] * c3[:, 2])
    r = tl.leaf_res[c]
    assert np.all(r >= 1) and np.all(tl.top[c, 1] != 0)
    w0, w1 = tl.window[c, 0].astype(np.float64), tl.window[c, 1].astype(np.float64)
    lc = np.clip(np.floor((g - c3 - w0) * (r / (w1 - w0))), 0, r - 1).astype(np.int64)
    base = tl.top[c, 0].astype(np.int64)
    leaf = base + lc[:, 0] + r[:, 0] * (lc[:, 1] + r[:, 1] * lc[:, 2])

    def held(cell, t):
        return t in tl.tri_index[tl.cell_start[cell]:tl.cell_start[cell + 1]]
    for i in range(len(p)):
        # in the top cell's spanning list, or else in its window and in the leaf cell there
        if tl.spanning[c[i]] and held(base[i] - 1, tri[i]):
            continue
        assert np.all((g[i] - c3[i] >= w0[i]) & (g[i] - c3[i] <= w1[i])), f"point {i} outside its window"
        assert held(leaf[i], tri[i]), f"point {i} lost"
    # denser top cells get finer leaf grids; empty ones none
    per_cell = np.array([len(np.unique(tl.tri_index[tl.cell_start[o]:tl.cell_start[o + int(np.prod(rr))]]))
                         for o, rr in zip(tl.top[:, 0].astype(np.int64), tl.leaf_res) if rr[0]])
    res = tl.leaf_res[tl.leaf_res[:, 0] > 0].prod(axis=1)
    assert np.corrcoef(per_cell, res)[0, 1] > 0.8 and res.max() <= MAX_LEAF_RES ** 3
    assert np.all((tl.leaf_res[:, 0] == 0) == np.all(tl.top[:, 1:] == 0, axis=1))
    # the records hold the resolutions (10 bits an axis) and the windows' float32 bits
    assert np.array_equal(tl.top[:, 1:2] >> np.array([0, 10, 20], np.uint32) & 1023, tl.leaf_res)
    assert np.array_equal(tl.top[:, 1] >> 30 & 1, tl.spanning)
    assert np.array_equal(tl.top[:, 2:].view(np.float32).reshape(-1, 2, 3), tl.window)
    s = tl.stats
    assert s.references == len(tl.tri_index) >= len(F) and s.cells == len(tl.cell_start) - 1
    assert s.bytes == tl.top.nbytes + tl.cell_start.nbytes + tl.tri_index.nbytes
    assert s.top_cells == int(np.prod(tl.res)) and s.empty_top_fraction == np.mean(tl.leaf_res[:, 0] == 0)
    reach = tl.empty_reach()
    empty = np.diff(tl.cell_start) == 0
    assert np.all(reach[~empty] == 1) and reach[empty].max() > 1
    for o, rr in zip(tl.top[:, 0].astype(np.int64), tl.leaf_res):
        if not rr[0]:
            continue
        n = int(np.prod(rr))
        e, d = empty[o:o + n].reshape(rr[::-1]), reach[o:o + n].reshape(rr[::-1])
        for z, y, x in zip(*np.nonzero(e)):
            k = int(d[z, y, x]) - 1
            assert e[max(z - k, 0):z + k + 1, max(y - k, 0):y + k + 1, max(x - k, 0):x + k + 1].all()


def test_twolevel_specs_and_budget_are_clear_errors():
    V, F = random_soup(2000, seed=9, size=0.05)
    with pytest.raises(TwoLevelError, match="unknown two-level spec 80"):
        build_twolevel(V, F, 80)
    with pytest.raises(TwoLevelError, match=r"unknown two-level spec keys \['density'\]; use top, leaf"):
        build_twolevel(V, F, {"density": 2})
    for bad in (0, -1.0, float("nan"), True, "2"):
        with pytest.raises(TwoLevelError, match="two-level leaf density must be a finite number > 0"):
            build_twolevel(V, F, {"leaf": bad})
    with pytest.raises(TwoLevelError, match=r"two-level top grid 5x5x5 .* more than max_bytes=100,000; lower "
                                            r"\{'top': lam\} or raise max_bytes"):
        build_twolevel(V, F, max_bytes=100_000)
    with pytest.raises(TwoLevelError, match=r"two-level leaf level .* more than max_bytes=50,000,000; lower "
                                            r"\{'leaf': lam\} or raise max_bytes"):
        build_twolevel(V, F, {"leaf": 200.0}, max_bytes=50_000_000)
    assert build_twolevel(V, F, {"leaf": 1.0}, max_bytes=50_000_000).stats.cells > 0


def test_twolevel_windows_and_spanning_lists():
    """A small dense object on a large floor: its top cell's window is the object's box, not the
    cell, its leaf grid puts a handful of triangles in a cell, and the floor's two triangles are
    that cell's spanning list; top cells holding only the floor keep it in their leaf grids."""
    from . import analytic
    v, f = analytic.icosphere(3)
    v = v + [18.0, 0.0, 18.0]   # inside one top cell (54 x 1 x 54 of 37 units at top 1/8)
    half = 1e3
    floor = np.array([[-half, -1.0, -half], [half, -1.0, -half], [half, -1.0, half], [-half, -1.0, half]])
    V = np.concatenate([v, floor])
    F = np.concatenate([f, len(v) + np.array([[0, 1, 2], [0, 2, 3]])])
    tl = build_twolevel(V, F, {"top": 1 / 8})
    g = (V[:len(v)] - tl.lo) / tl.cell_size
    c3 = np.unique(np.floor(g).astype(np.int64), axis=0)
    assert len(c3) == 1, "the sphere lies in one top cell"
    c = c3[0, 0] + tl.res[0] * (c3[0, 1] + tl.res[1] * c3[0, 2])
    assert tl.spanning[c] and tl.spanning.sum() == 1
    o = int(tl.top[c, 0])
    assert sorted(tl.tri_index[tl.cell_start[o - 1]:tl.cell_start[o]]) == [len(f), len(f) + 1]
    box = (g - c3[0]).min(axis=0), (g - c3[0]).max(axis=0)
    assert np.all(tl.window[c, 0] <= box[0]) and np.all(tl.window[c, 1] >= box[1])
    assert np.all(tl.window[c, 1] - tl.window[c, 0] < (box[1] - box[0]) + 3e-4)
    n = int(np.prod(tl.leaf_res[c]))
    per_cell = np.diff(tl.cell_start[o:o + n + 1])
    assert per_cell.max() < 0.02 * len(f) and not np.isin(tl.tri_index[tl.cell_start[o]:tl.cell_start[o + n]],
                                                        [len(f), len(f) + 1]).any()
