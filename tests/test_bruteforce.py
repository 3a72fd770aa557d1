"""The float64 brute force (harness.bruteforce) on cases with known answers, and against Embree."""
from __future__ import annotations

import numpy as np
import pytest

from harness.bruteforce import intersect_bruteforce
from harness.rays import edge_rays, nonfinite_rays, random_rays, random_soup

# The unit right triangle in z = 0: v0 at the origin, v1 on x, v2 on y; u weighs v1, vv2.
TRI_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
TRI_F = np.array([[0, 1, 2]], np.int32)


def down(x, y, z=1.0, length=1.0):
    """A ray at (x, y, z) pointing down -z with the given direction length."""
    return np.array([[x, y, z]], np.float64), np.array([[0.0, 0.0, -length]], np.float64)


def test_known_hit_distance_and_barycentrics():
    o, d = down(0.2, 0.3, 1.0, 2.0)
    r = intersect_bruteforce(TRI_V, TRI_F, o, d)
    assert r.hit[0] and r.tri[0] == 0
    assert r.t[0] == pytest.approx(0.5, abs=1e-15)          # in units of |d| = 2
    assert r.u[0] == pytest.approx(0.2, abs=1e-7) and r.v[0] == pytest.approx(0.3, abs=1e-7)
    assert r.t.dtype == np.float64 and r.tri.dtype == np.int32


def test_two_sided_and_behind():
    o = np.array([[0.2, 0.3, -1.0], [0.2, 0.3, 1.0]])
    d = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])        # from below: hit; pointing away: miss
    r = intersect_bruteforce(TRI_V, TRI_F, o, d)
    assert r.hit.tolist() == [True, False]
    assert r.t[0] == 1.0 and np.isinf(r.t[1]) and r.tri[1] == -1


@pytest.mark.parametrize("x,y", [(0.5, 0.0), (0.0, 0.5), (0.5, 0.5), (0.25, 0.75),
                                 (0.0, 0.0), (1.0, 0.0), (0.0, 1.0)])
def test_edges_and_vertices_are_inside(x, y):
    r = intersect_bruteforce(TRI_V, TRI_F, *down(x, y))
    assert r.hit[0] and r.t[0] == 1.0
    assert r.u[0] == pytest.approx(x, abs=1e-15) and r.v[0] == pytest.approx(y, abs=1e-15)
    assert r.near_t[0] == 1.0            # on an edge: flagged as grazed


@pytest.mark.parametrize("x,y", [(-2**-20, 0.5), (0.5, -2**-20), (0.5 + 2**-20, 0.5), (1 + 2**-20, 0.0)])
def test_just_outside_misses(x, y):
    r = intersect_bruteforce(TRI_V, TRI_F, *down(x, y), edge_eps=1e-3)
    assert not r.hit[0]
    assert r.near_t[0] == 1.0            # but grazed
    assert r.ambiguous()[0]


def test_parallel_rays_miss():
    o = np.array([[-1.0, 0.2, 0.0], [-1.0, 0.2, 0.5], [0.2, 0.2, 0.0]])
    d = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, -0.0]])   # in the plane, above it
    assert not intersect_bruteforce(TRI_V, TRI_F, o, d).hit.any()


def test_degenerate_triangles_and_zero_rays_never_hit():
    V = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]], np.float32)
    F = np.array([[0, 1, 2], [0, 0, 3], [1, 1, 1]], np.int32)       # collinear, repeated vertices
    o = np.array([[0.5, 0.0, 1.0], [0.0, 0.5, 1.0], [1.0, 0.0, 1.0]])
    d = np.array([[0.0, 0.0, -1.0]] * 3)
    assert not intersect_bruteforce(V, F, o, d).hit.any()
    assert not intersect_bruteforce(TRI_V, TRI_F, np.array([[0.2, 0.2, 0.0]]), np.zeros((1, 3))).hit.any()


def test_nan_and_inf_rays_miss():
    o, d = nonfinite_rays(500, seed=1, scale=0.3)
    for mode in ("first", "any", "all"):
        r = intersect_bruteforce(TRI_V, TRI_F, o, d, mode=mode)
        assert not r.hit.any() and np.all(np.isinf(r.near_t))


def test_tmin_tmax_are_inclusive():
    o, d = down(0.2, 0.3, 1.0, 2.0)                           # hit at t = 0.5
    o, d = np.repeat(o, 6, axis=0), np.repeat(d, 6, axis=0)
    tmin = np.array([0.0, 0.5, 0.5 + 1e-12, 0.0, 0.0, 0.7])
    tmax = np.array([0.5, 0.5, 1.0, 0.5 - 1e-12, np.inf, 0.3])   # last: tmin > tmax
    r = intersect_bruteforce(TRI_V, TRI_F, o, d, tmin=tmin, tmax=tmax)
    assert r.hit.tolist() == [True, True, False, False, True, False]
    assert r.near_t[0] == 0.5 and r.near_t[1] == 0.5 and np.isinf(r.near_t[4])   # touching a bound
    # Scalars broadcast.
    assert intersect_bruteforce(TRI_V, TRI_F, o, d, tmin=0.6).hit.sum() == 0
    assert intersect_bruteforce(TRI_V, TRI_F, o, d, tmax=0.4).hit.sum() == 0


def stack(k):
    """k unit triangles at z = 0, 1, ..., k-1, listed in a shuffled order."""
    order = np.random.default_rng(0).permutation(k)
    V = np.concatenate([TRI_V + np.float32([0, 0, z]) for z in order])
    return V, np.arange(3 * k, dtype=np.int32).reshape(-1, 3), order


def test_all_hits_are_sorted_and_truncated():
    V, F, z_of = stack(10)
    o, d = down(0.1, 0.1, 20.0, 1.0)
    r = intersect_bruteforce(V, F, o, d, mode="all", max_hits=4)
    assert r.t.shape == (1, 4) and r.count.tolist() == [4] and r.total.tolist() == [10]
    assert r.t[0].tolist() == [11.0, 12.0, 13.0, 14.0]            # z = 9, 8, 7, 6
    assert z_of[r.tri[0]].tolist() == [9, 8, 7, 6]
    assert r.t2[0] == 12.0
    r = intersect_bruteforce(V, F, o, d, mode="all", max_hits=16)
    assert r.count.tolist() == [10] and np.all(np.isinf(r.t[0, 10:])) and np.all(r.tri[0, 10:] == -1)
    first = intersect_bruteforce(V, F, o, d, mode="first")
    assert first.t[0] == 11.0 and first.tri[0] == r.tri[0, 0]
    # With tmin/tmax the list starts and stops in the window.
    r = intersect_bruteforce(V, F, o, d, mode="all", tmin=12.5, tmax=15.0)
    assert r.t[0, :r.count[0]].tolist() == [13.0, 14.0, 15.0]


def test_any_agrees_with_first():
    V, F = random_soup(200, seed=3)
    o, d = random_rays((V, F), 3000, seed=4)
    a = intersect_bruteforce(V, F, o, d, mode="any")
    f = intersect_bruteforce(V, F, o, d, mode="first")
    assert np.array_equal(a.hit, f.hit) and 0.05 < f.hit.mean() < 0.95


def test_coincident_triangles_tie():
    V = np.concatenate([TRI_V, TRI_V])
    F = np.array([[0, 1, 2], [3, 4, 5]], np.int32)
    r = intersect_bruteforce(V, F, *down(0.2, 0.2))
    assert r.hit[0] and r.t2[0] == r.t[0] and r.tie()[0] and r.ambiguous()[0]
    assert r.tri[0] == 0                                          # the lower index wins a tie


def test_shared_edge_is_watertight():
    """Rays through the diagonal of a quad hit at least one half; the edge is computed once."""
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32) * np.float32(0.7) + np.float32(0.1)
    F = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    rng = np.random.default_rng(5)
    w = rng.random(2000)
    target = (1 - w)[:, None] * V[0].astype(np.float64) + w[:, None] * V[2].astype(np.float64)
    o = np.array([0.3, -0.4, 2.0]) + rng.standard_normal((2000, 3))
    r = intersect_bruteforce(V, F, o, target - o)
    assert r.hit.all()


def test_closed_mesh_from_inside_always_hits():
    trimesh = pytest.importorskip("trimesh")
    m = trimesh.creation.icosphere(subdivisions=2)
    V, F = np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.int32)
    o, d = edge_rays(V, F, 4000, seed=6, origins=np.zeros((4000, 3)) + 0.01)
    r = intersect_bruteforce(V, F, o, d)
    assert r.hit.all()
    # The soup of the same triangles (vertices not shared) is merged back and stays watertight.
    Vs = V[F].reshape(-1, 3)
    Fs = np.arange(len(Vs), dtype=np.int32).reshape(-1, 3)
    assert intersect_bruteforce(Vs, Fs, o, d).hit.all()


def test_chunking_does_not_change_results():
    V, F = random_soup(150, seed=7)
    o, d = random_rays((V, F), 1500, seed=8)
    a = intersect_bruteforce(V, F, o, d, mode="all")
    b = intersect_bruteforce(V, F, o, d, mode="all", ray_chunk=7, tri_chunk=3)
    for f in ("hit", "t", "tri", "u", "v", "t2", "near_t", "count", "total"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


def test_direction_length_scales_t():
    V, F = random_soup(100, seed=9)
    o, d = random_rays((V, F), 2000, seed=10)
    a = intersect_bruteforce(V, F, o, d)
    b = intersect_bruteforce(V, F, o, 4.0 * d.astype(np.float64))
    assert np.array_equal(a.tri, b.tri)
    np.testing.assert_allclose(b.t[a.hit] * 4.0, a.t[a.hit], rtol=1e-12)


def test_input_errors():
    with pytest.raises(ValueError, match="mode"):
        intersect_bruteforce(TRI_V, TRI_F, *down(0.2, 0.2), mode="closest")
    with pytest.raises(ValueError, match="face indices"):
        intersect_bruteforce(TRI_V, TRI_F + 5, *down(0.2, 0.2))
    with pytest.raises(ValueError, match="origins"):
        intersect_bruteforce(TRI_V, TRI_F, np.zeros((2, 3)), np.zeros((3, 3)))


# --- against Embree ----------------------------------------------------------------------------

@pytest.mark.parametrize("seed,size", [(21, 0.2), (22, 0.05)])
def test_agrees_with_embree_on_random_soups(seed, size):
    pytest.importorskip("embreex")
    from harness.embree_ref import embree_intersect

    V, F = random_soup(800, seed=seed, size=size)
    o, d = random_rays((V, F), 20_000, seed=seed + 100)
    r = intersect_bruteforce(V, F, o, d, edge_eps=1e-4)
    e = embree_intersect((V, F), o, d)
    keep = ~r.ambiguous()
    assert keep.mean() > 0.97
    assert np.array_equal(e.hit[keep], r.hit[keep])
    both = keep & r.hit
    assert both.sum() > 2000
    assert np.array_equal(e.tri[both], r.tri[both])
    rel = np.abs(e.t[both] - r.t[both]) / r.t[both]
    assert np.median(rel) < 1e-6
    # Over every ray, ambiguous ones included, the two still agree almost everywhere.
    assert np.mean(e.hit == r.hit) > 0.999


def test_agrees_with_embree_with_tmin_tmax():
    pytest.importorskip("embreex")
    from harness.embree_ref import embree_intersect

    V, F = random_soup(500, seed=31, size=0.15)
    o, d = random_rays((V, F), 10_000, seed=32)
    r = intersect_bruteforce(V, F, o, d, tmin=0.02, tmax=0.8, edge_eps=1e-4)
    e = embree_intersect((V, F), o, d, tmin=0.02, tmax=0.8)
    keep = ~r.ambiguous()
    assert np.array_equal(e.hit[keep], r.hit[keep])
    assert np.array_equal(e.tri[keep & r.hit], r.tri[keep & r.hit])
