"""gridrt.intersect against the float64 brute force, for each intersector.

About 105k rays over three meshes: a soup of large triangles, a soup of small ones with the
special cases of ``harness.rays.random_soup`` (triangles spanning the box, triangles in axis
planes, slivers, zero-area ones, quads split in two), and a closed torus. The rays start inside
and outside the grid, include axis-parallel ones and directions with +0.0 / -0.0 / tiny
components, aim from inside the torus at its edges and vertices, and carry NaN and Inf
components. The brute force runs once per mesh (mode 'all', which also gives the closest hit);
gridrt runs once per mesh, mode and intersector, so its kernels compile once and see many rays
per call. Two small tests at the end put triangles where a grid is most fragile: in the planes of
the grid's box, hit from far away, and on the walls between cells.

Rays the brute force calls ambiguous are left out of the exact comparisons: a second triangle
within 1e-6 (relative) of the closest hit, or within the hit's float32 accuracy if that is wider;
a triangle grazed within 1e-4 / cos θ in barycentric terms (about what float32 rounding moves a
barycentric coordinate by for these rays). Distances must agree to 1e-5 relative, or to 20
float32 epsilons times the hit's condition number if that is larger, plus a millionth of the
scene size (for hits next to the origin). The condition number L^2 / (|n| cos θ) (L the longest
edge, n the unnormalised normal, θ the angle of incidence) is how float32 rounding errors in t
grow for slivers and grazing rays.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

import gridrt
from gridrt.intersectors import NAMES as INTERSECTORS
from gridrt.structures import NAMES as STRUCTURES
from harness.bruteforce import ReferenceHits, intersect_bruteforce
from harness.rays import axis_rays, edge_rays, nonfinite_rays, random_rays, random_soup

intersect = gridrt.intersect

EDGE_EPS = 1e-4      # barycentric band treated as ambiguous for float32 engines
TIE_REL = 1e-6
T_REL = 1e-5
MAX_HITS = 16
EPS32 = float(np.finfo(np.float32).eps)


@pytest.fixture(params=STRUCTURES)
def structure(request):
    """Every test taking it runs for every acceleration structure: the hits must not depend on it."""
    return request.param


@dataclass
class Case:
    name: str
    V: np.ndarray          # (V, 3) float32
    F: np.ndarray          # (F, 3) int32
    o: np.ndarray          # (R, 3) float32
    d: np.ndarray          # (R, 3) float32
    ref: ReferenceHits     # mode 'all' with room for every hit
    kappa: np.ndarray      # (R, MAX_HITS) condition number of each reference hit (1 where none)
    t_floor: np.ndarray    # (R,) absolute t slack: a millionth of the scene size, in t units
    on_edges: np.ndarray   # (R,) rays aimed exactly at edges or vertices (ambiguous by design)

    @property
    def unambiguous(self) -> np.ndarray:
        """(R,) rays whose closest hit float32 can resolve: no grazed triangle up to the hit, and
        no other triangle within the hit's t accuracy (which widens for ill-conditioned hits)."""
        ref = self.ref
        t1 = np.where(ref.hit, ref.t_first, 0.0)
        tie = ref.hit & (ref.t2 - t1 <= np.maximum(TIE_REL, 10 * EPS32 * self.kappa[:, 0]) * t1)
        return ~(ref.ambiguous(TIE_REL) | tie)


def _torus():
    trimesh = pytest.importorskip("trimesh")
    m = trimesh.creation.torus(major_radius=1.0, minor_radius=0.35, major_sections=48, minor_sections=24)
    return np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.int32)


def _inside_torus(n, seed):
    """(n, 3) points inside the torus's solid: on its core circle, jittered within the tube."""
    rng = np.random.default_rng(seed)
    phi = rng.uniform(0, 2 * np.pi, n)
    return np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], axis=1) + 0.1 * (rng.random((n, 3)) - 0.5)


def _inside_torus_rays(n, seed):
    """Rays from inside the torus in random directions: every one must hit."""
    rng = np.random.default_rng(seed + 1)
    return _inside_torus(n, seed).astype(np.float32), rng.standard_normal((n, 3)).astype(np.float32)


def _condition(V, F, tri, d) -> np.ndarray:
    """(K,) L^2 / (|n| cos θ) of K (triangle, direction) pairs; inf for a degenerate triangle."""
    V64 = V.astype(np.float64)
    p = V64[F[tri]]                                                   # (K, 3, 3) corners
    e = p[:, [1, 2, 0]] - p                                           # (K, 3, 3) edges
    n = np.cross(e[:, 0], -e[:, 2])
    with np.errstate(divide="ignore", invalid="ignore"):
        cos = np.abs(np.einsum("ij,ij->i", n, d)) / (np.linalg.norm(n, axis=1) * np.linalg.norm(d, axis=1))
        kappa = np.linalg.norm(e, axis=2).max(axis=1) ** 2 / (np.linalg.norm(n, axis=1) * cos)
    return np.nan_to_num(kappa, nan=np.inf)


def _make_case(name, V, F, rays, on_edges=None) -> Case:
    o = np.concatenate([r[0] for r in rays])
    d = np.concatenate([r[1] for r in rays])
    ref = intersect_bruteforce(V, F, o, d, mode="all", max_hits=64, edge_eps=EDGE_EPS)
    assert ref.total.max() <= 64, "the reference must hold every hit"
    filled = ref.tri[:, :MAX_HITS] >= 0
    ray = np.nonzero(filled)[0]
    kappa = np.ones((len(o), MAX_HITS))
    kappa[filled] = _condition(V, F, ref.tri[:, :MAX_HITS][filled], d[ray].astype(np.float64))
    diag = np.linalg.norm(V.max(axis=0).astype(np.float64) - V.min(axis=0))
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.nan_to_num(1e-6 * diag / np.linalg.norm(d.astype(np.float64), axis=1))
    on_edges = np.zeros(len(o), bool) if on_edges is None else np.concatenate(
        [np.full(len(r[0]), e) for r, e in zip(rays, on_edges)])
    return Case(name, V, F, o, d, ref, kappa, t_floor, on_edges)


@pytest.fixture(scope="module")
def cases() -> dict[str, Case]:
    out = {}
    V, F = random_soup(400, seed=11, size=0.25)
    out["large soup"] = _make_case("large soup", V, F, [random_rays((V, F), 38_000, seed=1),
                                                        nonfinite_rays(2_000, seed=2)])
    V, F = random_soup(1500, seed=12, size=0.05)
    out["small soup"] = _make_case("small soup", V, F, [random_rays((V, F), 30_000, seed=3),
                                                        axis_rays((V, F), 10_000, seed=4)])
    V, F = _torus()
    out["torus"] = _make_case("torus", V, F, [random_rays((V, F), 10_000, seed=5),
                                              edge_rays(V, F, 10_000, seed=6, origins=_inside_torus(10_000, 9)),
                                              _inside_torus_rays(5_000, seed=7)],
                              on_edges=[False, True, False])
    return out


def test_ray_sets_hold_the_special_cases(cases):
    o, d = cases["large soup"].o[:38_000], cases["large soup"].d[:38_000]
    V = cases["large soup"].V
    lo, hi = V.min(axis=0), V.max(axis=0)
    inside = np.all((o >= lo) & (o <= hi), axis=1)
    assert 0.3 < inside.mean() < 0.6
    zero = d == 0
    assert zero.any(axis=1).mean() > 0.2 and (zero.sum(axis=1) == 2).mean() > 0.05   # axis-parallel
    assert np.signbit(d[zero]).mean() > 0.3 and (~np.signbit(d[zero])).mean() > 0.3   # -0.0 and +0.0
    length = np.linalg.norm(d, axis=1)
    assert length.min() < 0.1 and length.max() > 10
    assert cases["small soup"].on_edges.sum() == 0 and cases["torus"].on_edges.sum() == 10_000


def _t_tolerance(case: Case, t: np.ndarray, kappa: np.ndarray) -> np.ndarray:
    """Allowed |dt| for reference distances t with condition numbers kappa (same shapes)."""
    floor = case.t_floor if t.ndim == 1 else case.t_floor[:, None]
    return np.maximum(T_REL, 20 * EPS32 * kappa) * np.abs(np.where(np.isfinite(t), t, 0.0)) + floor


def _check_closest(case: Case, h, what: str):
    ref, keep = case.ref, case.unambiguous
    assert h.hit.shape == (len(case.o),) and h.t.dtype == np.float32 and h.tri.dtype == np.int32
    bad = np.nonzero(keep & (h.hit != ref.hit))[0]
    assert bad.size == 0, (f"{what}: hit/miss differs from the brute force on {bad.size} of {keep.sum()} "
                           f"unambiguous rays, e.g. ray {bad[0]}: o={case.o[bad[0]].tolist()} "
                           f"d={case.d[bad[0]].tolist()} gridrt hit={h.hit[bad[0]]} t={h.t[bad[0]]} "
                           f"reference hit={ref.hit[bad[0]]} t={ref.t_first[bad[0]]}")
    both = keep & ref.hit
    bad = np.nonzero(both & (h.tri != ref.tri_first))[0]
    assert bad.size == 0, (f"{what}: closest triangle differs on {bad.size} rays, e.g. ray {bad[0]}: "
                           f"o={case.o[bad[0]].tolist()} d={case.d[bad[0]].tolist()} gridrt tri={h.tri[bad[0]]} "
                           f"t={h.t[bad[0]]}, reference tri={ref.tri_first[bad[0]]} t={ref.t_first[bad[0]]}")
    with np.errstate(invalid="ignore"):                 # inf - inf on rays both miss
        err = np.abs(h.t.astype(np.float64) - ref.t_first)
    bad = np.nonzero(both & ~(err <= _t_tolerance(case, ref.t_first, case.kappa[:, 0])))[0]
    assert bad.size == 0, (f"{what}: t off on {bad.size} rays, e.g. ray {bad[0]}: gridrt {h.t[bad[0]]}, "
                           f"reference {ref.t_first[bad[0]]}")
    # Misses report inf / -1.
    miss = ~h.hit
    assert np.all(np.isinf(h.t[miss])) and np.all(h.tri[miss] == -1), f"{what}: misses must be t=inf, tri=-1"


@pytest.mark.parametrize("intersector", INTERSECTORS)
def test_closest_hits_match_bruteforce(cases, intersector, structure):
    total = 0
    for case in cases.values():
        h = intersect((case.V, case.F), case.o, case.d, mode="first", intersector=intersector,
                  structure=structure)
        _check_closest(case, h, f"{intersector} on {case.name}")
        # Barycentrics of the hit point, to float32 accuracy scaled by the hit's conditioning.
        keep = case.unambiguous & case.ref.hit
        tol = np.maximum(1e-4, 100 * EPS32 * case.kappa[:, 0])
        du = np.abs(h.u.astype(np.float64) - case.ref.u[:, 0])
        dv = np.abs(h.v.astype(np.float64) - case.ref.v[:, 0])
        assert np.all((du <= tol)[keep]) and np.all((dv <= tol)[keep]), \
            f"{intersector} on {case.name}: barycentrics off by up to {max(du[keep].max(), dv[keep].max()):.2e}"
        # The rays left out must stay a small minority, or the test proves little.
        assert case.unambiguous[~case.on_edges].mean() > 0.97, f"{case.name}: too many ambiguous rays"
        total += len(case.o)
    assert total >= 100_000


@pytest.mark.parametrize("intersector", INTERSECTORS)
def test_closed_mesh_has_no_holes(cases, intersector, structure):
    """Every ray from inside the torus hits it; the watertight test holds even for rays aimed
    exactly at its edges and vertices, which Möller-Trumbore and the classic test let through at
    a rate set by float32 rounding (a few percent of such rays)."""
    case = cases["torus"]
    inside = slice(10_000, None)
    h = intersect((case.V, case.F), case.o[inside], case.d[inside], intersector=intersector,
                  structure=structure)
    assert case.ref.hit[inside].all(), "the reference itself leaks: it must be watertight"
    on_edges = case.on_edges[inside]
    unamb = case.unambiguous[inside]
    holes = np.count_nonzero(~h.hit & ~on_edges & unamb)
    assert holes == 0, f"{intersector}: {holes} of {np.count_nonzero(~on_edges)} rays from inside the torus miss it"
    leaks = np.count_nonzero(~h.hit & on_edges)
    if intersector == "watertight":
        assert leaks == 0, f"watertight: {leaks} of {on_edges.sum()} rays at edges and vertices fall through"
    else:
        assert leaks <= 0.25 * on_edges.sum(), f"{intersector}: {leaks} of {on_edges.sum()} edge rays fall through"


@pytest.mark.parametrize("intersector", INTERSECTORS)
def test_any_hit_agrees_with_hit_or_miss(cases, intersector, structure):
    for case in cases.values():
        h = intersect((case.V, case.F), case.o, case.d, mode="any", intersector=intersector, structure=structure)
        keep = case.unambiguous
        bad = np.nonzero(keep & (h.hit != case.ref.hit))[0]
        assert bad.size == 0, (f"{intersector} on {case.name}: mode 'any' differs from the brute force on "
                               f"{bad.size} rays, e.g. ray {bad[0]}: o={case.o[bad[0]].tolist()} "
                               f"d={case.d[bad[0]].tolist()} any={h.hit[bad[0]]}")


@pytest.mark.parametrize("intersector", INTERSECTORS)
def test_all_hits_match_sorted_list(cases, intersector, structure):
    for case in cases.values():
        h = intersect((case.V, case.F), case.o, case.d, mode="all", max_hits=MAX_HITS, intersector=intersector,
                  structure=structure)
        ref = case.ref
        R = len(case.o)
        assert h.t.shape == (R, MAX_HITS) and h.tri.shape == (R, MAX_HITS) and h.count.shape == (R,)
        # Rays with a grazed triangle anywhere on them may gain or lose a hit: leave them out.
        keep = ~ref.ambiguous_all() & np.isfinite(case.kappa).all(axis=1)
        # count: the hits kept, or all hits found (both readings of the field are accepted).
        capped = np.minimum(ref.total, MAX_HITS)
        ok_count = (h.count == capped) | (h.count == ref.total)
        bad = np.nonzero(keep & ~ok_count)[0]
        assert bad.size == 0, (f"{intersector} on {case.name}: 'all' count differs on {bad.size} rays, e.g. "
                               f"ray {bad[0]}: gridrt {h.count[bad[0]]}, reference {ref.total[bad[0]]}")
        assert np.array_equal(h.hit, h.count > 0)
        tr, tg = ref.t[:, :MAX_HITS], h.t.astype(np.float64)
        filled = np.arange(MAX_HITS)[None, :] < capped[:, None]
        assert np.all(np.isinf(tg[keep][~filled[keep]])), "padding must be inf"
        assert np.all(h.tri[keep][~filled[keep]] == -1), "padding must be -1"
        assert np.all(np.diff(np.where(np.isinf(tg), np.finfo(np.float64).max, tg), axis=1) >= 0), "t not sorted"
        slack = _t_tolerance(case, tr, case.kappa)
        with np.errstate(invalid="ignore"):             # inf - inf in the padding
            close = np.where(filled, np.abs(tg - tr) <= slack, True)
        bad = np.nonzero(keep & ~close.all(axis=1))[0]
        assert bad.size == 0, (f"{intersector} on {case.name}: 'all' distances differ on {bad.size} rays, "
                               f"e.g. ray {bad[0]}: gridrt {tg[bad[0], :capped[bad[0]]].tolist()}, "
                               f"reference {tr[bad[0], :capped[bad[0]]].tolist()}")
        # Triangles, in order; where two hits tie in t their order is free, so compare sorted ids.
        same = np.where(filled, h.tri == ref.tri[:, :MAX_HITS], True).all(axis=1)
        for i in np.nonzero(keep & ~same)[0]:
            k = capped[i]
            ties = np.any(np.diff(tr[i, :k]) <= TIE_REL * np.abs(tr[i, 1:k]))
            last_tie = ref.total[i] > k and ref.t[i, k] - ref.t[i, k - 1] <= TIE_REL * abs(ref.t[i, k])
            assert ties or last_tie, (f"{intersector} on {case.name}: 'all' triangles differ on ray {i}: "
                                      f"gridrt {h.tri[i, :k].tolist()}, reference {ref.tri[i, :k].tolist()}")
            if not last_tie:
                assert sorted(h.tri[i, :k]) == sorted(ref.tri[i, :k])


@pytest.mark.parametrize("intersector", INTERSECTORS)
def test_nonfinite_rays_and_empty_intervals_miss(cases, intersector, structure):
    case = cases["large soup"]
    VF = (case.V, case.F)
    o, d = nonfinite_rays(3_000, seed=8, scale=0.5)
    for mode in ("first", "any", "all"):
        h = intersect(VF, o, d, mode=mode, intersector=intersector, structure=structure)
        assert not h.hit.any(), f"{intersector}, mode {mode}: a ray with a NaN or Inf component hit"
    o, d = case.o[:5_000], case.d[:5_000]
    for mode in ("first", "any", "all"):
        h = intersect(VF, o, d, tmin=2.0, tmax=1.0, mode=mode, intersector=intersector, structure=structure)
        assert not h.hit.any(), f"{intersector}, mode {mode}: tmin > tmax must miss"


@pytest.mark.parametrize("intersector", INTERSECTORS)
def test_tmin_tmax_window(cases, intersector, structure):
    case = cases["small soup"]
    o, d = case.o[:20_000], case.d[:20_000]
    ref = intersect_bruteforce(case.V, case.F, o, d, tmin=0.05, tmax=0.6, edge_eps=EDGE_EPS)
    h = intersect((case.V, case.F), o, d, tmin=0.05, tmax=0.6, intersector=intersector, structure=structure)
    keep = ~ref.ambiguous(TIE_REL)
    assert np.array_equal(h.hit[keep], ref.hit[keep])
    both = keep & ref.hit
    assert np.array_equal(h.tri[both], ref.tri[both])
    assert np.all((h.t[h.hit] >= 0.05) & (h.t[h.hit] <= 0.6))


@pytest.mark.parametrize("grid", [1, "auto", (3, 5, 7)], ids=["1", "auto", "3x5x7"])
@pytest.mark.parametrize("intersector", INTERSECTORS)
def test_grid_resolution_does_not_change_hits(cases, intersector, grid):
    case = cases["small soup"]
    h = intersect((case.V, case.F), case.o, case.d, mode="first", intersector=intersector, grid=grid)
    _check_closest(case, h, f"{intersector} on {case.name}, grid {grid}")


def _face_targets(n, seed, distances):
    """Rays from ``distances`` away at points well inside the faces of the unit cube [0, 1]^3
    (and so of the unit triangle in z = 0 when all targets are put on the bottom face)."""
    rng = np.random.default_rng(seed)
    axis, side = rng.integers(0, 3, n), rng.integers(0, 2, n)
    target = 0.1 + 0.8 * rng.random((n, 3))
    target[np.arange(n), axis] = side
    away = rng.standard_normal((n, 3))
    away[np.arange(n), axis] = np.abs(away[np.arange(n), axis]) * np.where(side == 1, 1, -1)
    away /= np.linalg.norm(away, axis=1, keepdims=True)
    src = target + rng.choice(distances, n)[:, None] * away
    return src.astype(np.float32), (target - src).astype(np.float32), target


@pytest.mark.parametrize("intersector", INTERSECTORS)
def test_hits_on_the_grid_box_faces_from_afar(intersector, structure):
    """Triangles lying in a face plane of the grid's box are hit from any distance.

    Every mesh touches its bounding box, and a cube's faces (or a floor) lie in it: a ray meets
    such a triangle exactly where it enters or leaves the box, so the hit must not be clipped by
    the box's entry and exit distances rounded differently from the intersector's t. Targets lie
    at least 0.1 inside their faces; float32 rounding moves these rays by under 1e-4 at these
    distances, so every ray hits.
    """
    tri_v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    tri_f = np.array([[0, 1, 2]], np.int32)
    cube_v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], np.float32)
    cube_f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                       [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], np.int32)
    o, d, target = _face_targets(6000, seed=41, distances=[3.0, 30.0, 100.0, 300.0, 1000.0])
    # The triangle: the rays at the bottom face whose target lies inside it (x + y <= 0.8).
    bottom = (target[:, 2] == 0) & (target[:, 0] + target[:, 1] <= 0.8)
    for name, (V, F), sel in (("unit triangle", (tri_v, tri_f), bottom), ("unit cube", (cube_v, cube_f), slice(None))):
        ref = intersect_bruteforce(V, F, o[sel], d[sel])
        assert ref.hit.all()
        h = intersect((V, F), o[sel], d[sel], intersector=intersector, structure=structure)
        miss = np.nonzero(~h.hit)[0]
        assert miss.size == 0, (f"{intersector} on the {name}: {miss.size} of {len(h.hit)} rays from afar miss a "
                                f"face of the grid's box, e.g. o={o[sel][miss[0]].tolist()} d={d[sel][miss[0]].tolist()} "
                                f"(reference t={ref.t[miss[0]]:.7f})")


@pytest.mark.parametrize("intersector", INTERSECTORS)
def test_all_hits_keep_triangles_on_cell_walls(intersector):
    """Mode 'all' counts a triangle lying exactly on a wall between two cells once.

    Quads in the planes x = 0.25, 0.5 and 0.75, the walls of a 4 x 4 x 4 grid over [0, 1]^3 (two
    specks at the corners fix the box), crossed by rays from 1, 10 and 100 box sizes away whose
    targets lie well inside the quads: every ray has exactly three hits. The kd-tree's bin walls
    fall on the same planes, so there the quads lie on its split planes.
    """
    quads = []
    for x in (0.25, 0.5, 0.75):
        quads.append([[x, 0, 0], [x, 1, 0], [x, 1, 1], [x, 1, 1], [x, 0, 1], [x, 0, 0]])
    specks = [[0, 0, 0], [1e-3, 0, 0], [0, 1e-3, 0], [1, 1, 1], [1, 1 - 1e-3, 1], [1 - 1e-3, 1, 1]]
    V = np.array(quads + [specks], np.float32).reshape(-1, 3)
    F = np.arange(len(V), dtype=np.int32).reshape(-1, 3)
    rng = np.random.default_rng(51)
    n = 3000
    pivot = np.c_[np.full(n, 0.5), 0.35 + 0.3 * rng.random((n, 2))]     # on the middle quad
    slope = np.clip(0.05 * rng.standard_normal((n, 2)), -0.1, 0.1)
    away = np.c_[-np.ones(n), slope] * rng.choice([1.0, 10.0, 100.0], n)[:, None]
    o = (pivot + away).astype(np.float32)
    d = (-2.0 * away).astype(np.float32)                                 # through the pivot at t = 1/2
    ref = intersect_bruteforce(V, F, o, d, mode="all")
    assert np.all(ref.total == 3)
    for structure, grid in (("uniform", 4), ("uniform", 5), ("kdtree", "auto")):
        h = intersect((V, F), o, d, mode="all", grid=grid, intersector=intersector, structure=structure)
        bad = np.nonzero(np.minimum(h.count, MAX_HITS) != 3)[0]
        assert bad.size == 0, (f"{intersector}, grid {grid}: {bad.size} of {n} rays do not count the three walls, "
                               f"e.g. o={o[bad[0]].tolist()} d={d[bad[0]].tolist()}: count {h.count[bad[0]]}, "
                               f"t {h.t[bad[0], :4].tolist()}")


def test_intersector_registry_has_no_fall_through():
    """Every layer looks intersectors up in one registry; an unknown name is an error in each."""
    from gridrt import intersectors
    from gridrt.traverse import Traverser
    assert set(intersectors.INTERSECTORS) == {"classic", "moller", "watertight"}
    assert intersectors.DEFAULT == "watertight"
    for bad in ("Moller", "embree", None, ""):
        with pytest.raises(ValueError, match="unknown intersector"):
            intersectors.get(bad)
    V, F = random_soup(8, seed=1, size=0.5)
    q = gridrt.HitQuery((V, F), backend="llvm")
    assert q.traverser.name == "watertight"  # the default
    with pytest.raises(ValueError, match="unknown intersector 'bogus'"):
        Traverser(q.storage, q.traverser.constants, "bogus")


def test_watertight_is_the_query_default():
    """The staircase of the issue: rays exactly through the boundary edge x = 1 of an open mesh.
    Möller-Trumbore lets some through; the default must hit every one."""
    steps = 20
    quads = []
    for i in range(steps):
        z0, z1 = i / steps, (i + 1) / steps
        y = i / steps
        quads.append([(0, y, z0), (1, y, z0), (1, y, z1), (0, y, z1)])          # riser
        quads.append([(0, y, z1), (1, y, z1), (1, y + 1 / steps, z1), (0, y + 1 / steps, z1)])  # tread
    V = np.asarray([p for q in quads for p in q], np.float32)
    F = np.asarray([[4 * k, 4 * k + 1, 4 * k + 2] for k in range(len(quads))] +
                   [[4 * k, 4 * k + 2, 4 * k + 3] for k in range(len(quads))], np.int32)
    n = 127
    y, z = np.meshgrid(np.linspace(0.0005, 0.9995, n), np.linspace(0.0005, 0.9995, n))
    # rays in the plane x = 1, from below the stairs up through them: they meet the mesh only on
    # its boundary edges x = 1
    target = np.stack([np.ones(n * n), y.ravel(), z.ravel()], axis=1)
    o = np.tile(np.float32([1.0, 1.5, -0.5]), (n * n, 1))
    d = (target - o).astype(np.float32)
    ref = intersect_bruteforce(V, F, o, d)
    assert ref.hit.mean() > 0.5
    moller = intersect((V, F), o, d, intersector="moller", backend="llvm")
    default = intersect((V, F), o, d, backend="llvm")
    assert np.count_nonzero(ref.hit & ~moller.hit) > 0  # the case is one Möller-Trumbore fails
    assert np.array_equal(default.hit, ref.hit), f"{np.count_nonzero(ref.hit & ~default.hit)} rays slip through"
