"""Tests of gridrt.grid: the CSR build against a plain brute-force overlap test, specs, budget, stats."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from gridrt.grid import Grid, GridError, GridStats, build_grid, grid_bounds, resolve_resolution

BUNNY = Path(__file__).resolve().parents[1] / "scenes" / "meshes" / "stanford-bunny.obj.gz"


# -- reference: every (cell, triangle) pair through a plain separating axis test ---------------------

def sat_overlap(tri: np.ndarray, cell: np.ndarray) -> np.ndarray:
    """Akenine-Moller triangle/box test, (M,) bool, for triangles (M,3,3) in grid coordinates and
    the closed unit cubes of integer cells (M,3). Touching overlaps; zero-length axes are skipped."""
    v = tri - (cell[:, None, :] + 0.5)               # vertices relative to the cube's centre
    half = np.full(3, 0.5)
    edges = [tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 1], tri[:, 0] - tri[:, 2]]
    units = [np.broadcast_to(u, (len(v), 3)) for u in np.eye(3)]
    axes = list(units)
    axes += [np.cross(u, e) for u in units for e in edges]
    axes.append(np.cross(edges[0], edges[1]))
    overlap = np.ones(len(v), dtype=bool)
    for a in axes:
        p = a[:, None, 0] * v[:, :, 0] + a[:, None, 1] * v[:, :, 1] + a[:, None, 2] * v[:, :, 2]
        r = half[0] * np.abs(a[:, 0]) + half[1] * np.abs(a[:, 1]) + half[2] * np.abs(a[:, 2])
        separated = (p.min(axis=1) > r) | (p.max(axis=1) < -r)
        overlap &= ~(separated & np.any(a != 0, axis=1))
    return overlap


def brute_force_csr(vertices, faces, lo, hi, res) -> tuple[np.ndarray, np.ndarray]:
    """(cell_start, tri_index) from the SAT over the full cell x triangle product.

    Triangles go to grid coordinates ``(p - lo) / cell_size``, where cells are unit cubes. For
    speed the three box-normal axes, which are separable per axis, are evaluated over the whole
    product first; the complete 13-axis test then runs on the pairs they do not separate.
    """
    lo, hi, res = np.asarray(lo, np.float64), np.asarray(hi, np.float64), np.asarray(res)
    tris = (np.asarray(vertices, np.float64)[np.asarray(faces)] - lo) / ((hi - lo) / res)
    cells = int(np.prod(res))
    chunk = max(1, (1 << 24) // int(res[0] * res[1]))
    cell_ids, tri_ids = [], []
    for t0 in range(0, len(tris), chunk):
        t = tris[t0:t0 + chunk]
        ok = []
        for m in range(3):  # (n_m, T): box normal m does not separate
            d = t[None, :, :, m] - (np.arange(res[m]) + 0.5)[:, None, None]
            ok.append(~((d.min(axis=2) > 0.5) | (d.max(axis=2) < -0.5)))
        j, i, tt = np.nonzero(ok[1][:, None, :] & ok[0][None, :, :])
        k, p = np.nonzero(ok[2][:, tt])
        i, j, tt = i[p], j[p], tt[p]
        keep = sat_overlap(t[tt], np.stack([i, j, k], axis=1).astype(np.float64))
        cell_ids.append((i + res[0] * (j + res[1] * k))[keep])
        tri_ids.append(tt[keep] + t0)
    cell_ids, tri_ids = np.concatenate(cell_ids), np.concatenate(tri_ids)
    order = np.lexsort((tri_ids, cell_ids))
    cell_start = np.concatenate(([0], np.cumsum(np.bincount(cell_ids, minlength=cells))))
    return cell_start.astype(np.uint32), tri_ids[order].astype(np.uint32)


def assert_matches_brute_force(vertices, faces, spec, bounds=None) -> Grid:
    g = build_grid(vertices, faces, spec, bounds=bounds)
    assert g.cell_start.dtype == np.uint32 and g.tri_index.dtype == np.uint32
    cell_start, tri_index = brute_force_csr(vertices, faces, g.lo, g.hi, g.res)
    np.testing.assert_array_equal(g.cell_start, cell_start)
    np.testing.assert_array_equal(g.tri_index, tri_index)
    return g


# -- meshes ------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def bunny():
    from gridrt.sceneio import read_obj
    mesh = read_obj(str(BUNNY))   # the project's own copy: the test must run wherever the project does
    return mesh.vertices, mesh.faces


# Dyadic box and lattice: every coordinate, cell plane and SAT product is exact in float64, so
# triangles exactly on cell planes, edges and corners are decided without rounding.
LO = np.array([-2.0, 0.0, 1.0])
CELL = np.array([1.0, 0.5, 0.25])


def dyadic_soup(rng, res, n=300) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    res = np.asarray(res)
    hi = LO + res * CELL
    step = CELL / 4

    def lattice(size):  # lattice points, some outside the box
        return LO + step * rng.integers(-4, res * 4 + 5, size=(size, 3))

    parts = []
    a = lattice(n)
    parts.append(np.stack([a, a + step * rng.integers(-12, 13, (n, 3)),
                           a + step * rng.integers(-12, 13, (n, 3))], axis=1))       # assorted
    a = lattice(n // 3)
    tiny = 2.0**-12
    parts.append(np.stack([a, a + tiny * rng.integers(-3, 4, (len(a), 3)),
                           a + tiny * rng.integers(-3, 4, (len(a), 3))], axis=1))    # tiny, often on planes
    big = np.stack([LO - CELL, hi + CELL, np.array([hi[0], LO[1], hi[2]])])
    parts.append(np.stack([big, big[[1, 2, 0]], big[[2, 0, 1]]], axis=0))            # huge
    a = lattice(n // 3)
    b, c = lattice(n // 3), lattice(n // 3)
    axis = rng.integers(0, 3, len(a))
    plane = LO + CELL * rng.integers(0, res + 1, (len(a), 3))                       # on cell planes
    rows = np.arange(len(a))
    for p in (a, b, c):
        p[rows, axis] = plane[rows, axis]
    parts.append(np.stack([a, b, c], axis=1))                                        # axis-aligned
    a = lattice(n // 3)
    d = step * rng.integers(-6, 7, (len(a), 3))
    parts.append(np.stack([a, a + d, a + 2 * d], axis=1))                           # collinear
    parts.append(np.stack([a, a, a], axis=1))                                        # points
    parts.append(np.stack([a, a, a + d], axis=1))                                    # repeated vertex
    corner = LO + CELL * rng.integers(0, res + 1, (20, 3))
    parts.append(np.stack([corner, corner, corner], axis=1))                         # points on corners
    tris = np.concatenate(parts)
    vertices = tris.reshape(-1, 3)
    faces = np.arange(len(vertices)).reshape(-1, 3)
    return vertices, faces, (LO, hi)


# -- build vs brute force ----------------------------------------------------------------------------

@pytest.mark.parametrize("res", [(1, 1, 1), (2, 2, 2), (7, 4, 5), (3, 1, 6), (8, 8, 8)])
def test_dyadic_soup_matches_brute_force(res):
    rng = np.random.default_rng(sum(res))
    v, f, bounds = dyadic_soup(rng, res)
    g = assert_matches_brute_force(v, f, res, bounds=bounds)
    assert g.stats.references > 0


def test_soup_on_planes_is_in_both_cells():
    # an axis-aligned triangle on the plane x = 1 of a 2-cell grid touches both cells
    v = np.array([[1.0, 0.2, 0.2], [1.0, 0.8, 0.2], [1.0, 0.2, 0.8]])
    g = build_grid(v, [[0, 1, 2]], (2, 1, 1), bounds=([0, 0, 0], [2, 1, 1]))
    np.testing.assert_array_equal(g.cell_start, [0, 1, 2])
    # a degenerate triangle (a point) on a corner shared by 8 cells is in all 8
    p = np.array([[1.0, 1.0, 1.0]] * 3)
    g = build_grid(p, [[0, 1, 2]], 2, bounds=([0, 0, 0], [2, 2, 2]))
    np.testing.assert_array_equal(np.diff(g.cell_start), np.ones(8))


def test_float_soup_default_bounds_matches_brute_force():
    rng = np.random.default_rng(7)
    n = 400
    centre = rng.uniform(-5, 5, (n, 1, 3))
    scale = 10.0 ** rng.uniform(-4, 0.7, (n, 1, 1))                 # tiny to huge
    tris = (centre + scale * rng.normal(size=(n, 3, 3))).astype(np.float32)
    tris[:40, :, 1] = tris[:40, :1, 1]                              # axis-aligned
    tris[40:80, 2] = 0.5 * (tris[40:80, 0] + tris[40:80, 1])        # near-collinear
    tris[80:100, 1:] = tris[80:100, :1]                             # points
    v, f = tris.reshape(-1, 3), np.arange(3 * n).reshape(-1, 3)
    for spec in [1, 2, 7, (5, 9, 3), "auto"]:
        assert_matches_brute_force(v, f, spec)


@pytest.mark.parametrize("n", [1, 2, 7, 32])
def test_bunny_matches_brute_force(bunny, n):
    v, f = bunny
    g = assert_matches_brute_force(v, f, n)
    assert g.stats.resolution == (n, n, n)
    if n == 1:
        np.testing.assert_array_equal(g.tri_index, np.arange(len(f)))


def test_small_chunks_give_the_same_grid(bunny):
    v, f = bunny
    v, f = v, f[::7]
    ref = build_grid(v, f, 20)
    g = build_grid(v, f, 20, pair_chunk=37)      # chunks split triangles' candidates
    np.testing.assert_array_equal(g.cell_start, ref.cell_start)
    np.testing.assert_array_equal(g.tri_index, ref.tri_index)


def test_float32_and_float64_vertices_agree(bunny):
    v, f = bunny
    a, b = build_grid(v, f, 16), build_grid(v.astype(np.float64), f, 16)
    np.testing.assert_array_equal(a.cell_start, b.cell_start)
    np.testing.assert_array_equal(a.tri_index, b.tri_index)


triangle_soups = arrays(np.float32, st.tuples(st.integers(1, 25), st.just(3), st.just(3)),
                        elements=st.floats(-50, 50, width=32, allow_subnormal=False))
grid_specs = st.one_of(st.integers(1, 9), st.tuples(st.integers(1, 9), st.integers(1, 9), st.integers(1, 9)))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tris=triangle_soups, spec=grid_specs)
def test_every_triangle_is_in_its_centroid_cell(tris, spec):
    v, f = tris.reshape(-1, 3), np.arange(tris.shape[0] * 3).reshape(-1, 3)
    g = build_grid(v, f, spec)
    t = (tris.astype(np.float64) - g.lo) / g.cell_size          # grid coordinates
    # the rounded mean may leave a flat triangle's box by an ulp; clip it back
    centroid = np.clip(t.mean(axis=1), t.min(axis=1), t.max(axis=1))
    ijk = np.clip(np.floor(centroid), 0, g.res - 1).astype(np.int64)
    cells = ijk[:, 0] + g.res[0] * (ijk[:, 1] + g.res[1] * ijk[:, 2])
    for tri, c in enumerate(cells):
        start, stop = g.cell_range(c)
        assert tri in g.tri_index[start:stop]


# -- CSR layout and stats ----------------------------------------------------------------------------

def test_layout_and_stats(bunny):
    v, f = bunny
    g = build_grid(v, f, (12, 9, 5))
    nx, ny, nz = 12, 9, 5
    assert g.res.dtype == np.int64 and g.res.tolist() == [nx, ny, nz]
    assert g.lo.dtype == np.float64 and g.lo.shape == (3,) and g.hi.shape == (3,)
    np.testing.assert_allclose(g.cell_size, (g.hi - g.lo) / [nx, ny, nz])
    assert g.cell_start.shape == (nx * ny * nz + 1,) and g.cell_start[0] == 0
    counts = np.diff(g.cell_start.astype(np.int64))
    assert np.all(counts >= 0)
    for c in range(nx * ny * nz):
        cell = g.tri_index[slice(*g.cell_range(c))]
        assert np.all(np.diff(cell.astype(np.int64)) > 0)       # ascending, no repeats
    s = g.stats
    assert isinstance(s, GridStats)
    assert s.cells == nx * ny * nz and s.resolution == (nx, ny, nz)
    assert s.references == len(g.tri_index) == int(g.cell_start[-1]) == counts.sum()
    assert s.empty_fraction == pytest.approx(np.mean(counts == 0))
    assert s.mean_per_nonempty == pytest.approx(counts.sum() / np.count_nonzero(counts))
    assert s.max_per_cell == counts.max()
    assert s.bytes == g.cell_start.nbytes + g.tri_index.nbytes
    assert s.build_seconds > 0
    d = s.as_dict()
    assert d["resolution"] == [nx, ny, nz] and d["references"] == s.references
    # every triangle is somewhere
    assert np.array_equal(np.unique(g.tri_index), np.arange(len(f)))


def test_stats_of_an_empty_heavy_grid():
    v = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], float)
    g = build_grid(v, [[0, 1, 2]], 4, bounds=([0, 0, 0], [1, 1, 1]))
    assert g.stats.references == 1 and g.stats.max_per_cell == 1
    assert g.stats.empty_fraction == pytest.approx(63 / 64)
    assert g.stats.mean_per_nonempty == 1.0
    assert g.tri_index.tolist() == [0] and g.cell_range(0) == (0, 1)


# -- memory budget -----------------------------------------------------------------------------------

def test_budget_refused_on_cell_count():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 1]], float)
    with pytest.raises(GridError) as e:
        build_grid(v, [[0, 1, 2]], 500, max_bytes=10**8)
    msg = str(e.value)
    assert "500x500x500" in msg and "max_bytes=100,000,000" in msg and "bytes" in msg
    assert isinstance(e.value, ValueError)


def test_budget_refused_on_candidate_count():
    # few cells, but one triangle whose box covers all of them
    v = np.array([[0, 0, 0], [1, 1, 0], [0, 1, 1]], float)
    build_grid(v, [[0, 1, 2]], 20, max_bytes=10**7)               # fits
    with pytest.raises(GridError, match=r"200x200x200 .*8,000,000 cell/triangle references"):
        build_grid(v, [[0, 1, 2]], 200, max_bytes=10**8)


def test_too_many_cells_for_uint32():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 1]], float)
    with pytest.raises(GridError, match="uint32"):
        build_grid(v, [[0, 1, 2]], 2000, max_bytes=2**62)


# -- resolve_resolution ------------------------------------------------------------------------------

def test_resolution_auto():
    assert resolve_resolution("auto", np.zeros(3), np.ones(3), 1000) == (30, 30, 30)
    # 60 x 30 x 120 by the rule is 216 cells per triangle: capped, keeping the cells cubic
    nx, ny, nz = resolve_resolution("auto", [0, 0, 0], [2, 1, 4], 1000)
    assert abs(nx / ny - 2) < 0.1 and abs(nz / ny - 4) < 0.25 and nx * ny * nz <= 32 * 1000
    assert resolve_resolution("auto", [0, 0, 0], [1.05, 1, 1], 1000) == (32, 30, 30)
    assert resolve_resolution("Auto", [0, 0, 0], [1, 1, 1], 1) == (3, 3, 3)
    assert resolve_resolution("auto", [0, 0, 0], [1, 1, 1], 0) == (1, 1, 1)
    n = round(3 * 100000 ** (1 / 3))
    assert resolve_resolution("auto", [0, 0, 0], [1, 1, 1], 100000) == (n, n, n)
    # a flat axis gets one cell instead of setting the cell size
    nx, ny, nz = resolve_resolution("auto", [0, 0, 0], [1, 1e-6, 2], 1000)
    assert ny == 1 and abs(nz - 2 * nx) <= 1


def test_resolution_density():
    assert resolve_resolution({"density": 8}, [0, 0, 0], [1, 1, 1], 1000) == (20, 20, 20)
    assert resolve_resolution({"density": 1.0}, [0, 0, 0], [2, 1, 4], 1000) == (10, 5, 20)
    assert resolve_resolution({"density": 1e-9}, [0, 0, 0], [1, 1, 1], 10) == (1, 1, 1)
    assert resolve_resolution({"density": np.float32(8)}, [0, 0, 0], [1, 1, 1], 1000) == (20, 20, 20)


def test_resolution_explicit():
    assert resolve_resolution(92, [0, 0, 0], [1, 1, 1], 5) == (92, 92, 92)
    assert resolve_resolution(np.int64(3), [0, 0, 0], [1, 1, 1], 5) == (3, 3, 3)
    assert resolve_resolution((3, 4, 5), [0, 0, 0], [1, 1, 1], 5) == (3, 4, 5)
    assert resolve_resolution([1, 2, 3], [0, 0, 0], [1, 1, 1], 5) == (1, 2, 3)
    assert resolve_resolution(np.array([6, 7, 8]), [0, 0, 0], [1, 1, 1], 5) == (6, 7, 8)
    out = resolve_resolution((np.int32(2), 3, 4), [0, 0, 0], [1, 1, 1], 5)
    assert out == (2, 3, 4) and all(type(x) is int for x in out)


@pytest.mark.parametrize("spec", [
    0, -1, 2.5, 3.0, True, False, None, float("nan"), float("inf"),
    (1, 2), (1, 2, 3, 4), (), (1, 0, 2), (1, -2, 3), (1, 2.0, 3), (True, 1, 1), (1, 2, float("nan")),
    np.array([[1, 2, 3]]), "grid", "", "32",
    {"density": 0}, {"density": -1}, {"density": float("nan")}, {"density": float("inf")},
    {"density": True}, {"density": "3"}, {"density": None}, {"dens": 3}, {}, {"density": 1, "x": 2},
])
def test_bad_specs_raise(spec):
    with pytest.raises(GridError):
        resolve_resolution(spec, [0, 0, 0], [1, 1, 1], 10)


def test_bad_box_for_auto_and_density():
    for spec in ("auto", {"density": 1}):
        with pytest.raises(GridError, match="positive extent"):
            resolve_resolution(spec, [0, 0, 0], [1, 0, 1], 10)
        with pytest.raises(GridError):
            resolve_resolution(spec, [0, 0, float("nan")], [1, 1, 1], 10)
    with pytest.raises(GridError):
        resolve_resolution(4, [0, 0, 0], [1, 1, 1], -1)


# -- grid_bounds and input checks --------------------------------------------------------------------

def test_grid_bounds_pads_every_axis():
    v = np.array([[0, 0, 5], [1, 0, 5], [0, 2, 5], [100, 100, 100]], np.float32)   # last unused
    lo, hi = grid_bounds(v, [[0, 1, 2]])
    assert lo.dtype == np.float64 and lo.shape == hi.shape == (3,)
    assert np.all(lo < [0, 0, 5]) and np.all(hi > [1, 2, 5])
    assert np.all(hi - lo > 0) and np.all(hi < [1.01, 2.01, 5.01]) and np.all(lo > [-0.01, -0.01, 4.99])
    # the padding survives float32 far from the origin
    far = v[:3] + np.float32(1e6)
    lo, hi = grid_bounds(far, [[0, 1, 2]])
    assert np.all(np.float32(lo) < far.min(axis=0)) and np.all(np.float32(hi) > far.max(axis=0))
    # a single point still gets a box
    lo, hi = grid_bounds(np.zeros((3, 3)), [[0, 1, 2]])
    assert np.all(hi > lo)


@pytest.mark.parametrize("vertices, faces", [
    (np.zeros((3, 3)), np.zeros((0, 3), int)),
    (np.zeros((3, 3)), [[0, 1, 3]]),
    (np.zeros((3, 3)), [[0, 1, -1]]),
    (np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0]]), [[0, 1, 2]]),
    (np.zeros((3, 2)), [[0, 1, 2]]),
    (np.zeros((3, 3)), [[0.0, 1.0, 2.0]]),
])
def test_bad_meshes_raise(vertices, faces):
    with pytest.raises(GridError):
        build_grid(vertices, faces, 2)


def test_flat_mesh_builds_at_auto():
    # a flat quad: the padded zero-extent axis must not make 'auto' explode
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], np.float32)
    g = build_grid(v, [[0, 1, 2], [0, 2, 3]], "auto")
    assert g.res[1] == 1 and g.res[0] == g.res[2] == math.floor(3 * 2 ** (1 / 3) + 0.5)
    assert np.array_equal(np.unique(g.tri_index), [0, 1])


def test_triangles_outside_an_explicit_box_are_not_stored():
    v = np.array([[5, 5, 5], [6, 5, 5], [5, 6, 5], [0.2, 0.2, 0.2], [3, 0.2, 0.2], [0.2, 0.3, 0.2]])
    g = build_grid(v, [[0, 1, 2]], 3, bounds=([0, 0, 0], [1, 1, 1]))
    assert g.stats.references == 0 and np.all(g.cell_start == 0) and g.stats.empty_fraction == 1.0
    g = assert_matches_brute_force(v, [[0, 1, 2], [3, 4, 5]], 2, bounds=([0, 0, 0], [1, 1, 1]))
    assert g.tri_index.tolist() == [1, 1] and g.cell_range(0) == (0, 1) and g.cell_range(1) == (1, 2)


def test_resolution_auto_is_capped_on_flat_scenes():
    from gridrt.grid import AUTO_MAX_CELLS_PER_TRIANGLE
    res = resolve_resolution("auto", [0, 0, 0], [100, 0.5, 100], 10000)
    assert np.prod(res) <= AUTO_MAX_CELLS_PER_TRIANGLE * 10000 * 1.1
    assert res[0] == res[2] and res[0] > 10 * res[1]
