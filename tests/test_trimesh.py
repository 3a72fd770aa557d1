"""gridrt.trimesh.RayMeshIntersector against trimesh's pure-numpy ``ray_triangle`` intersector, on
random rays and on rays aimed at edges and vertices, and against what must hold on closed convex
meshes (a ray from inside crosses once; from outside, zero or two times)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

import gridrt  # noqa: E402
from harness.bruteforce import intersect_bruteforce  # noqa: E402
from harness.rays import edge_rays, random_rays  # noqa: E402


def _meshes():
    sphere = trimesh.creation.icosphere(subdivisions=2)
    box = trimesh.creation.box(extents=(2.0, 1.0, 0.5))
    return {"icosphere": sphere, "box": box}


@pytest.fixture(scope="module")
def meshes():
    return {name: (mesh, gridrt.trimesh.RayMeshIntersector(mesh, backend="llvm"),
                   trimesh.ray.ray_triangle.RayMeshIntersector(mesh)) for name, mesh in _meshes().items()}


def _inside(mesh, n, seed):
    """n points well inside a convex mesh: its vertices pulled halfway to the centroid, mixed."""
    rng = np.random.default_rng(seed)
    w = rng.dirichlet(np.ones(4), n)
    corners = mesh.vertices[rng.integers(0, len(mesh.vertices), (n, 4))]
    c = mesh.centroid
    return c + 0.5 * (np.einsum("nk,nkc->nc", w, corners) - c)


def _per_ray(index_ray, n):
    return np.bincount(index_ray, minlength=n)


def test_shapes_and_dtypes_match_trimesh(meshes):
    mesh, ours, _ = meshes["icosphere"]
    o, d = random_rays((mesh.vertices, mesh.faces), 500, seed=1)
    first = ours.intersects_first(o, d)
    assert first.shape == (500,) and first.dtype == np.int64 and first.min() == -1
    anyhit = ours.intersects_any(o, d)
    assert anyhit.shape == (500,) and anyhit.dtype == bool and np.array_equal(anyhit, first >= 0)
    tri, ray = ours.intersects_id(o, d)
    assert tri.dtype == np.int64 and ray.dtype == np.int64 and tri.shape == ray.shape
    tri, ray, loc = ours.intersects_id(o, d, return_locations=True, multiple_hits=False)
    assert loc.dtype == np.float64 and loc.shape == (len(tri), 3) and np.array_equal(tri, first[ray])
    loc2, ray2, tri2 = ours.intersects_location(o, d)
    assert loc2.shape == (len(ray2), 3) and np.all(np.diff(ray2) >= 0)
    one_tri, one_ray = ours.intersects_id(o, d, max_hits=1)
    assert np.array_equal(one_ray, np.flatnonzero(first >= 0)) and np.array_equal(one_tri, first[one_ray])
    with pytest.raises(ValueError, match="ray_directions"):
        ours.intersects_first(o, d[:, :2])
    with pytest.raises(ValueError, match="max_hits"):
        ours.intersects_id(o, d, max_hits=0)


@pytest.mark.parametrize("name", ["icosphere", "box"])
def test_random_rays_agree_with_ray_triangle(meshes, name):
    """Random rays (some axis-parallel, some starting on the box's faces): the same hits. Rays
    starting on the surface (t = 0) are held to the float64 brute force instead, as ray_triangle
    misses some of them (said in a warning); rays lying in the plane of a face, which meet the
    surface only along it, are left out (where they leave it through an edge, ray_triangle counts
    one crossing, gridrt the two of a touch)."""
    mesh, ours, ref = meshes[name]
    o, d = random_rays((mesh.vertices, mesh.faces), 4000, seed=2)
    bf = intersect_bruteforce(mesh.vertices, mesh.faces, o, d)
    start = bf.hit & (bf.t_first == 0)
    assert np.array_equal(ours.intersects_any(o[start], d[start]), bf.hit[start])
    missed = np.count_nonzero(~ref.intersects_any(o[start], d[start]))
    if missed:
        warnings.warn(f"trimesh ray_triangle on the {name}: {missed} of {start.sum()} rays starting on the surface "
                      "miss it (t = 0)")
    n, p0 = mesh.face_normals, mesh.triangles[:, 0]
    in_plane = ((np.abs(np.einsum("fc,rfc->rf", n, o[:, None, :] - p0[None])) < 1e-7) &
                (np.abs(d @ n.T) < 1e-7 * np.linalg.norm(d, axis=1, keepdims=True))).any(axis=1)
    keep = ~start & ~in_plane
    assert keep.mean() > 0.9
    o, d = o[keep], d[keep].astype(np.float64)
    assert np.array_equal(ours.intersects_any(o, d), ref.intersects_any(o, d))
    mine, theirs = ours.intersects_first(o, d), ref.intersects_first(o, d)
    assert np.mean(mine == theirs) > 0.999 and np.mean(mine >= 0) > 0.2
    # every crossing alike: per ray, the same number, at the same places
    loc, ray, _ = ours.intersects_location(o, d)
    rloc, rray, _ = ref.intersects_location(o, d)
    assert np.array_equal(_per_ray(ray, len(o)), _per_ray(rray, len(o)))
    order = np.lexsort((np.einsum("ij,ij->i", rloc - o[rray], d[rray]), rray))
    assert np.allclose(loc, rloc[order], atol=1e-5)


@pytest.mark.parametrize("name", ["icosphere", "box"])
def test_edge_and_vertex_rays_from_inside_cross_once(meshes, name):
    """Aimed at points of edges and at vertices from inside a closed convex mesh, every ray
    crosses the surface exactly once: one hit, however many triangles meet there. Where trimesh's
    ray_triangle finds none or two, this says so (a warning with the counts) instead of expecting
    it."""
    mesh, ours, ref = meshes[name]
    n = 3000
    o, d = edge_rays(mesh.vertices, mesh.faces, n, seed=3, origins=_inside(mesh, n, seed=4))
    o, d = o.astype(np.float64), d.astype(np.float64)
    tri, ray = ours.intersects_id(o, d)
    counts = _per_ray(ray, n)
    assert np.all(counts == 1), f"{np.count_nonzero(counts != 1)} of {n} rays from inside do not cross once"
    assert ours.intersects_any(o, d).all() and (ours.intersects_first(o, d) >= 0).all()
    _, rray = ref.intersects_id(o, d)
    rcounts = _per_ray(rray, n)
    missed, doubled = np.count_nonzero(rcounts == 0), np.count_nonzero(rcounts > 1)
    if missed or doubled:
        warnings.warn(f"trimesh ray_triangle on the {name}: {missed} of {n} edge/vertex rays from inside miss, "
                      f"{doubled} hit more than once (gridrt: every one crosses once)")


@pytest.mark.parametrize("name", ["icosphere", "box"])
def test_edge_and_vertex_rays_from_outside_cross_zero_or_two_times(meshes, name):
    """From outside a closed convex mesh a ray enters and leaves: 0 or 2 crossings, also when it
    passes through an edge or a vertex, or just touches the silhouette there."""
    mesh, ours, ref = meshes[name]
    n = 3000
    o, d = edge_rays(mesh.vertices, mesh.faces, n, seed=5)
    o, d = o.astype(np.float64), d.astype(np.float64)
    outside = ~ours.contains_points(o)
    counts = _per_ray(ours.intersects_id(o, d)[1], n)
    assert outside.mean() > 0.9
    assert np.all(np.isin(counts[outside], (0, 2))), np.unique(counts[outside], return_counts=True)
    assert np.mean(counts[outside] == 2) > 0.8
    rcounts = _per_ray(ref.intersects_id(o, d)[1], n)
    odd = np.count_nonzero(rcounts[outside] % 2 == 1)
    if odd:
        warnings.warn(f"trimesh ray_triangle on the {name}: {odd} of {outside.sum()} edge/vertex rays from "
                      "outside cross an odd number of times (gridrt: none)")


def test_exact_edge_and_vertex_rays_on_a_box():
    """Axis-parallel rays exactly through the box's face diagonals (shared edges) and corners."""
    mesh = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    ours = gridrt.trimesh.RayMeshIntersector(mesh, backend="llvm")
    s = np.linspace(-0.75, 0.75, 7)
    through_diagonals = np.stack([np.concatenate([s, s]), np.concatenate([s, -s]), np.full(14, -5.0)], 1)
    inside_corners = np.array([[0.0, 0.0, 0.0]] * 8)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    o = np.concatenate([through_diagonals, inside_corners])
    d = np.concatenate([np.tile([0.0, 0.0, 1.0], (14, 1)), corners])
    counts = _per_ray(ours.intersects_id(o, d)[1], len(o))
    assert np.all(counts[:14] == 2) and np.all(counts[14:] == 1), counts
    loc, ray, _ = ours.intersects_location(o[14:], d[14:])
    assert np.array_equal(loc, corners[ray])           # the corners exactly


def test_contains_points_and_mesh_ray_assignment():
    mesh = trimesh.creation.icosphere(subdivisions=3)
    mesh.ray = gridrt.trimesh.RayMeshIntersector(mesh, backend="llvm")
    rng = np.random.default_rng(7)
    p = rng.uniform(-1.3, 1.3, (5000, 3))
    r = np.linalg.norm(p, axis=1)
    clear = (r < 0.98) | (r > 1.001)      # the mesh lies between its inscribed radius and 1
    inside = mesh.contains(p)              # through mesh.ray, i.e. gridrt
    assert np.array_equal(inside[clear], (r < 0.98)[clear])
    assert np.array_equal(inside, trimesh.ray.ray_triangle.RayMeshIntersector(mesh).contains_points(p))


def test_a_changed_mesh_is_rebuilt():
    mesh = trimesh.creation.box()
    ours = gridrt.trimesh.RayMeshIntersector(mesh, backend="llvm")
    o, d = np.array([[0.0, 0.0, -5.0]]), np.array([[0.0, 0.0, 1.0]])
    assert ours.intersects_location(o, d)[0][0, 2] == -0.5
    mesh.vertices = mesh.vertices * 2
    assert ours.intersects_location(o, d)[0][0, 2] == -1.0
