"""The Mitsuba reference against closed forms: camera rays, sampling, and each term of docs/whitted.md.

All scenes are built by hand (numpy geometry, gridrt.Scene), written as scene files (the reference
reads files only: tests/scenefiles.py) and rendered at small resolutions on llvm_ad_rgb, or on the
variant named by $GRIDRT_MITSUBA_VARIANT (cuda_ad_rgb on a GPU machine).
"""
from __future__ import annotations

import os

import numpy as np
import pytest

import gridrt  # noqa: F401  (before mitsuba)
from gridrt import Camera, Light, Material, Scene

from tests.scenefiles import write_scene

mr = pytest.importorskip("harness.mitsuba_ref")

VARIANT = os.environ.get("GRIDRT_MITSUBA_VARIANT", "llvm_ad_rgb")
_FOLDERS = {}


@pytest.fixture(autouse=True)
def _scene_folder(tmp_path):
    _FOLDERS["now"] = tmp_path
    _FOLDERS["count"] = 0


def as_file(scene: Scene) -> str:
    """The scene written as a scene file in the test's temporary folder."""
    _FOLDERS["count"] += 1
    return write_scene(scene, _FOLDERS["now"] / f"s{_FOLDERS['count']}")


# ---------------------------------------------------------------------------------------------
# geometry
# ---------------------------------------------------------------------------------------------
def icosphere(level: int, radius: float = 1.0):
    """Subdivided icosahedron on the sphere: vertices (V, 3) float32, faces (F, 3) int32 wound with
    outward cross products, and the outward unit normals (V, 3) float32."""
    import trimesh
    m = trimesh.creation.icosphere(subdivisions=level, radius=radius)
    v = m.vertices.astype(np.float32)
    return v, m.faces.astype(np.int32), (m.vertices / np.linalg.norm(m.vertices, axis=1, keepdims=True)).astype(np.float32)


def quad(centre, u, v):
    """Parallelogram ``centre +- u +- v``: vertices (4, 3), faces (2, 3) wound along u x v."""
    c, u, v = (np.asarray(x, np.float64) for x in (centre, u, v))
    verts = np.array([c - u - v, c + u - v, c + u + v, c - u + v], np.float32)
    return verts, np.array([[0, 1, 2], [0, 2, 3]], np.int32)


def assemble(parts, **kw) -> Scene:
    """Scene from [(vertices, faces, material index)] parts and Scene keywords."""
    verts, faces, mats, base = [], [], [], 0
    for v, f, m in parts:
        verts.append(v)
        faces.append(f + base)
        mats.append(np.full(len(f), m, np.int32))
        base += len(v)
    return Scene(vertices=np.concatenate(verts), faces=np.concatenate(faces),
                 material_ids=np.concatenate(mats), **kw)


def angle(a, b):
    a, b = a.astype(np.float64), b.astype(np.float64)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


# ---------------------------------------------------------------------------------------------
# camera
# ---------------------------------------------------------------------------------------------
CAMERAS = [
    Camera(eye=[0, 0, 0], target=[0, 0, -1], fov=45, width=16, height=12),
    Camera(eye=[1, 2, 3], target=[0.1, 0.2, -0.5], up=[0, 1, 0.2], fov=37.5, width=11, height=7),
    Camera(eye=[-4, 0.5, 2], target=[3, -1, 0], up=[0.3, 1, 0], fov=90, width=5, height=13),
    Camera(eye=[0, 5, 0], target=[0, 0, 0], up=[0, 0, -1], fov=20, width=8, height=8),  # looking down
]


def _scene_for(cam: Camera, spp: int = 1) -> Scene:
    v, f = quad(cam.target, [1, 0, 0], [0, 0, 1])
    return Scene(vertices=v, faces=f, materials=[Material()], material_ids=0, camera=cam, spp=spp)


@pytest.mark.parametrize("spp", [1, 3])
@pytest.mark.parametrize("cam", range(len(CAMERAS)))
def test_sensor_rays_equal_primary_rays(cam, spp):
    """Mitsuba's perspective sensor gives gridrt's rays: same order, no flip, < 1e-5 rad apart."""
    camera = CAMERAS[cam]
    scene = _scene_for(camera, spp)
    o, d = camera.primary_rays(spp)
    mo, md, near = mr.sensor_rays(as_file(scene), spp, VARIANT)
    assert md.shape == d.shape
    assert angle(md, d).max() < 1e-5
    # origins: on the near plane, i.e. the eye plus near / cos along the ray
    _, _, f = camera.basis()
    expect = camera.eye + d * (near / (d.astype(np.float64) @ f))[:, None]
    assert np.abs(mo - expect).max() < 1e-5 * (1 + np.abs(camera.eye).max())


def test_sensor_is_not_mirrored():
    """The top-left pixel looks up and to the left of the view axis."""
    camera = CAMERAS[0]
    _, md, _ = mr.sensor_rays(as_file(_scene_for(camera)), 1, VARIANT)
    r, u, _ = camera.basis()
    assert md[0] @ r < 0 and md[0] @ u > 0
    assert md[-1] @ r > 0 and md[-1] @ u < 0


@pytest.mark.parametrize("spp", [1, 2, 3])
def test_render_samples_strata_centres(spp):
    """mi.render's own pixel loop (sampler, film, filter) samples exactly the strata centres."""
    camera = CAMERAS[1]
    img = mr.render_whitted(as_file(_scene_for(camera, spp)), VARIANT, output="direction")
    _, d = camera.primary_rays(spp)
    expect = (0.5 + 0.5 * d.astype(np.float64)).reshape(camera.height, camera.width, spp * spp, 3).mean(2)
    assert img.shape == (camera.height, camera.width, 3)
    assert np.abs(img - expect).max() < 1e-6


# ---------------------------------------------------------------------------------------------
# shading
# ---------------------------------------------------------------------------------------------
def _inside_sphere(normals: str, level: int = 6) -> Scene:
    v, f, n = icosphere(level)
    cam = Camera(eye=[0, 0, 0], target=[0.3, -0.2, -1], fov=100, width=24, height=16)
    nrm = {"none": None, "inward": -n, "outward": n}[normals]
    return Scene(vertices=v, faces=f, normals=nrm, materials=[Material(kd=[0.5, 0.5, 0.5])], material_ids=0,
                 camera=cam, lights=[Light(position=[0, 0, 0], intensity=[1, 1, 1])])


@pytest.mark.parametrize("normals", ["none", "outward"])
def test_inside_sphere_is_kd(normals):
    """Radius 1, light I = 1 at the centre: kd * cos 0 * I / 1^2 = 0.5 on every pixel.

    The faces are wound outward; seen from inside, Ng and the (outward) vertex normals are
    flipped together to face the ray.
    """
    img = mr.render_whitted(as_file(_inside_sphere(normals)), VARIANT)
    assert np.abs(img - 0.5).max() < 1e-4


def test_shading_normal_flip_follows_geometric_normal():
    """Inward vertex normals on outward-wound faces: seen from inside, Ng faces away from the ray,
    so both flip and N ends up pointing outward, away from the light: black (the flip is decided
    by Ng alone, not by N)."""
    img = mr.render_whitted(as_file(_inside_sphere("inward", level=3)), VARIANT)
    assert np.abs(img).max() == 0.0


def _mirror_scene(kr=1.0, max_depth=5, ray_tree="list") -> Scene:
    # camera looks down -z at a mirror turned 45 degrees about y; the reflection goes to -x, where a
    # wall shows its ambient colour (ka * Ia with Ia = 1, no lights: independent of geometry)
    mirror = quad([0, 0, -2], [np.sqrt(0.5) * 3, 0, np.sqrt(0.5) * 3], [0, 3, 0])
    wall = quad([-3, 0, -2], [0, 0, 10], [0, 10, 0])
    back = quad([0, 0, 5], [10, 0, 0], [0, 10, 0])
    mats = [Material("mirror", ka=0, kd=0, reflectivity=kr),
            Material("wall", ka=[0.2, 0.6, 0.9], kd=0),
            Material("back", ka=[1, 0, 0], kd=0)]
    cam = Camera(eye=[0, 0, 0], target=[0, 0, -1], fov=30, width=12, height=10)
    return assemble([(*mirror, 0), (*wall, 1), (*back, 2)], materials=mats, camera=cam,
                    ambient=[1, 1, 1], max_depth=max_depth, ray_tree=ray_tree)


@pytest.mark.parametrize("ray_tree", ["list", "tree"])
def test_mirror_shows_wall(ray_tree):
    img = mr.render_whitted(as_file(_mirror_scene(ray_tree=ray_tree)), VARIANT)
    assert np.abs(img - np.array([0.2, 0.6, 0.9], np.float32)).max() < 1e-6
    half = mr.render_whitted(as_file(_mirror_scene(kr=0.5, ray_tree=ray_tree)), VARIANT)
    assert np.abs(half - 0.5 * np.array([0.2, 0.6, 0.9], np.float32)).max() < 1e-6


def test_max_depth_zero_casts_no_secondary_ray():
    img = mr.render_whitted(as_file(_mirror_scene(max_depth=0)), VARIANT)
    assert np.abs(img).max() == 0.0


def _shadow_scene(occluders, shadows_height=1.0) -> tuple[Scene, dict]:
    floor = quad([0, 0, 0], [5, 0, 0], [0, 0, -5])  # wound so that Ng = +y
    parts = [(*floor, 0)]
    mats = [Material("floor", ka=0, kd=[1, 1, 1])]
    for i, (opacity, h) in enumerate(occluders):
        parts.append((*quad([0, h, 0], [0.5, 0, 0], [0, 0, 0.5]), i + 1))
        mats.append(Material(f"occ{i}", ka=0, kd=0, opacity=opacity, ior=1.3))
    light = Light(position=[0.1, 2.0, -0.2], intensity=[2, 2, 2])
    cam = Camera(eye=[0, 0.4, 3], target=[0, 0, 0], fov=40, width=48, height=32)
    scene = assemble(parts, materials=mats, camera=cam, lights=[light])
    return scene, {"light": light.position.astype(np.float64), "I": 2.0}


def _expected_floor(scene: Scene, light, I, occluders, margin=0.02):
    """Closed form on the floor y = 0: kd N.L I / r^2 times (1 - opacity) per crossed occluder.

    Returns (expected (H, W), valid (H, W)): valid excludes pixels that do not see the floor
    directly or whose shadow ray passes within ``margin`` of an occluder's edge.
    """
    cam = scene.camera
    o, d = cam.primary_rays(1)
    o, d = o.astype(np.float64), d.astype(np.float64)
    t = -o[:, 1] / d[:, 1]
    p = o + t[:, None] * d
    valid = (t > 0) & (np.abs(p[:, 0]) < 5) & (np.abs(p[:, 2]) < 5)
    to_l = light - p
    r = np.linalg.norm(to_l, axis=1)
    nl = to_l[:, 1] / r
    S = np.ones(len(p))
    for opacity, h in occluders:
        # the camera must not look through the occluder
        th = (h - o[:, 1]) / d[:, 1]
        q = o + th[:, None] * d
        valid &= ~((th > 0) & (th < t) & (np.abs(q[:, 0]) < 0.5 + margin) & (np.abs(q[:, 2]) < 0.5 + margin))
        s = h / to_l[:, 1]
        q = p + s[:, None] * to_l
        inside = (np.abs(q[:, 0]) < 0.5 - margin) & (np.abs(q[:, 2]) < 0.5 - margin)
        outside = (np.abs(q[:, 0]) > 0.5 + margin) | (np.abs(q[:, 2]) > 0.5 + margin)
        valid &= inside | outside
        S *= np.where(inside, 1 - opacity, 1.0)
    expected = nl * I / r ** 2 * S
    return expected.reshape(cam.height, cam.width), valid.reshape(cam.height, cam.width), \
        (S < 1).reshape(cam.height, cam.width)


@pytest.mark.parametrize("occluders", [[(0.3, 1.0)], [(1.0, 1.0)], [(0.3, 1.0), (0.6, 1.4)]],
                         ids=["opacity0.3", "opaque", "two-layers"])
def test_shadow_transmittance(occluders):
    """An occluder of opacity d leaves (1 - d) of the light; stacked ones multiply."""
    scene, info = _shadow_scene(occluders)
    img = mr.render_whitted(as_file(scene), VARIANT)
    expected, valid, shadowed = _expected_floor(scene, info["light"], info["I"], occluders)
    assert valid.sum() > 0.5 * valid.size and (valid & shadowed).sum() > 30
    for c in range(3):
        err = np.abs(img[..., c] - expected)[valid]
        assert err.max() < 1e-4 * expected[valid].max()


def test_shadows_off_ignores_occluders():
    occluders = [(0.3, 1.0)]
    scene, info = _shadow_scene(occluders)
    img = mr.render_whitted(as_file(scene), VARIANT, shadows=False)
    expected, valid, shadowed = _expected_floor(scene, info["light"], info["I"], [(0.0, 1.0)])
    assert np.abs(img[..., 0] - expected)[valid].max() < 1e-4 * expected[valid].max()


def _slab_scene(ior=1.5, thickness=1.0, tilt_deg=35.0, ray_tree="list", kr=0.0):
    """A tilted glass slab between the camera and a wall whose left half is red, right half green.

    Returns the scene and its geometry (unit slab normal towards the camera, front plane point,
    thickness, wall plane z, edge x).
    """
    a = np.radians(tilt_deg)
    n = np.array([np.sin(a), 0.0, np.cos(a)])           # slab normal, towards the camera (+z)
    tangent = np.array([np.cos(a), 0.0, -np.sin(a)])
    front = np.array([0.0, 0.0, -1.0])
    back = front - thickness * n
    big = 8.0
    up = [0, big, 0]
    # a closed object's faces are wound outward: entering/leaving is read from the winding
    slab_front = quad(front, tangent * big, up)         # Ng = +n
    slab_back = quad(back, up, tangent * big)           # Ng = -n
    wall_z, edge_x = -4.0, 0.05
    left = quad([edge_x - 10, 0, wall_z], [10, 0, 0], [0, 10, 0])
    right = quad([edge_x + 10, 0, wall_z], [10, 0, 0], [0, 10, 0])
    mats = [Material("glass", ka=0, kd=0, opacity=0.0, ior=ior, reflectivity=kr),
            Material("red", ka=[1, 0, 0], kd=0), Material("green", ka=[0, 1, 0], kd=0)]
    cam = Camera(eye=[0, 0, 0], target=[0, 0, -1], fov=10, width=96, height=16)
    scene = assemble([(*slab_front, 0), (*slab_back, 0), (*left, 1), (*right, 2)], materials=mats,
                     camera=cam, ambient=[1, 1, 1], ray_tree=ray_tree)
    return scene, dict(n=n, front=front, h=thickness, wall_z=wall_z, edge_x=edge_x, ior=ior)


def _through_slab(d, g):
    """Closed form: where a camera ray d (N, 3) lands on the wall after the slab.

    The ray enters the front plane at E, bends to the angle theta_t = asin(sin theta / ior) from the
    normal, crosses the thickness h along h / cos theta_t, and leaves parallel to d.
    """
    n = g["n"]
    cos_t = -(d @ n)                                    # incidence cosine (n faces the camera)
    E = d * ((g["front"] @ n) / (d @ n))[:, None]       # entry point (camera at the origin)
    sin_t = np.sqrt(np.maximum(0.0, 1 - cos_t ** 2))
    u = d + cos_t[:, None] * n                          # tangential part of d
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
    sin_r = sin_t / g["ior"]
    cos_r = np.sqrt(1 - sin_r ** 2)
    inside = -n[None, :] * cos_r[:, None] + u * sin_r[:, None]
    X = E + inside * (g["h"] / cos_r)[:, None]
    s = (g["wall_z"] - X[:, 2]) / d[:, 2]
    return X + s[:, None] * d


@pytest.mark.parametrize("ray_tree", ["list", "tree"])
def test_glass_slab_displaces_by_snell(ray_tree):
    scene, g = _slab_scene(ray_tree=ray_tree)
    img = mr.render_whitted(as_file(scene), VARIANT)
    _, d = scene.camera.primary_rays(1)
    d = d.astype(np.float64)
    x_snell = _through_slab(d, g)[:, 0].reshape(scene.camera.height, scene.camera.width)
    x_straight = (d[:, 0] * g["wall_z"] / d[:, 2]).reshape(x_snell.shape)
    px = np.abs(np.diff(x_snell, axis=1)).max()         # a pixel's footprint on the wall
    sure = np.abs(x_snell - g["edge_x"]) > px
    red = x_snell < g["edge_x"]
    expect = np.where(red[..., None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    assert np.abs(img - expect)[sure].max() < 1e-6
    # the displacement is several pixels, so a straight-through or wrong-ior image would fail
    assert np.count_nonzero((x_straight < g["edge_x"]) != red) >= 3 * scene.camera.height
    # and an index of refraction 1.3 instead of 1.5 moves the edge by more than a pixel per row
    wrong, _ = _slab_scene(ior=1.3, ray_tree=ray_tree)
    off_right = np.count_nonzero(np.abs(img - expect).max(-1) > 0.5)
    off_wrong = np.count_nonzero(np.abs(mr.render_whitted(as_file(wrong), VARIANT) - expect).max(-1) > 0.5)
    assert off_wrong >= off_right + scene.camera.height


def orient_outward(v, f):
    """Faces of a convex solid re-wound so that every cross product points away from its centroid."""
    c = v.mean(axis=0)
    p0, p1, p2 = (v[f[:, i]].astype(np.float64) for i in range(3))
    out = np.sum(np.cross(p1 - p0, p2 - p0) * ((p0 + p1 + p2) / 3 - c), axis=1) > 0
    return np.where(out[:, None], f, f[:, [0, 2, 1]]).astype(np.int32)


def _prism_scene(ior):
    """A 45-45-90 glass prism: a ray entering the leg facing the camera meets the hypotenuse at 45
    degrees, beyond the critical angle for ior 1.5 (41.8) but not for ior 1.3 (50.3)."""
    tri = np.array([[-1, -1], [1, -1], [1, -3]], np.float64)  # (x, z) of A, B, C
    v = np.array([[x, y, z] for y in (-1, 1) for x, z in tri], np.float32)
    f = np.array([[0, 1, 2], [3, 4, 5], [0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [2, 0, 3], [2, 3, 5]])
    prism = (v, orient_outward(v, f))
    side = quad([3, 0, -3], [0, 0, 3], [0, 3, 0])         # where the totally reflected ray goes (+x)
    back = quad([0, 0, -6], [10, 0, 0], [0, 10, 0])      # where the refracted ray goes
    mats = [Material("glass", ka=0, kd=0, opacity=0.0, ior=ior),
            Material("side", ka=[0, 0, 1], kd=0), Material("back", ka=[1, 0, 0], kd=0)]
    cam = Camera(eye=[0.3, 0, 0], target=[0.3, 0, -1], fov=10, width=8, height=8)
    return assemble([(*prism, 0), (*side, 1), (*back, 2)], materials=mats, camera=cam, ambient=[1, 1, 1])


def test_total_internal_reflection():
    assert np.abs(mr.render_whitted(as_file(_prism_scene(1.5)), VARIANT) - np.array([0, 0, 1.0])).max() < 1e-6
    assert np.abs(mr.render_whitted(as_file(_prism_scene(1.3)), VARIANT) - np.array([1.0, 0, 0])).max() < 1e-6


def test_ray_tree_follows_both_rays():
    """Tree: a pane with kr = 0.25 and opacity 0 shows 0.25 x (the reflected wall) + 1 x (the wall behind)."""
    pane = quad([0, 0, -1], [3, 0, 0], [0, 3, 0])
    front = quad([0, 0, -3], [10, 0, 0], [0, 10, 0])
    behind = quad([0, 0, 3], [10, 0, 0], [0, 10, 0])
    mats = [Material("pane", ka=0, kd=0, reflectivity=0.25, opacity=0.0, ior=1.0),
            Material("front", ka=[0, 1, 0], kd=0), Material("behind", ka=[1, 0, 0], kd=0)]
    cam = Camera(eye=[0, 0, 0], target=[0, 0, -1], fov=30, width=8, height=6)
    scene = assemble([(*pane, 0), (*front, 1), (*behind, 2)], materials=mats, camera=cam,
                     ambient=[1, 1, 1], ray_tree="tree", max_depth=3)
    img = mr.render_whitted(as_file(scene), VARIANT)
    assert np.abs(img - np.array([0.25, 1.0, 0.0])).max() < 1e-6
    # max_depth 0: only the pane's own (black) local term
    assert np.abs(mr.render_whitted(as_file(scene.replace(max_depth=0)), VARIANT)).max() == 0.0


def test_list_and_tree_agree_on_list_scene():
    scene, _ = _shadow_scene([(0.3, 1.0)])
    scene = scene.replace(camera=Camera(eye=[0, 2.5, 2], target=[0, 0, 0], fov=40, width=24, height=16))
    a = mr.render_whitted(as_file(scene), VARIANT)
    b = mr.render_whitted(as_file(scene.replace(ray_tree="tree")), VARIANT)
    assert a.max() > 0
    assert np.abs(a - b).max() < 1e-6


def test_specular_phong_term():
    """A single facing quad: ks (R.V)^ns with R the mirrored light direction, checked per pixel."""
    v, f = quad([0, 0, -2], [2, 0, 0], [0, 2, 0])
    light = np.array([0.3, 0.4, 0.0])
    mats = [Material("shiny", ka=[0.1, 0.1, 0.1], kd=[0.2, 0.3, 0.4], ks=[0.5, 0.5, 0.5], ns=8.0)]
    cam = Camera(eye=[0, 0, 0], target=[0, 0, -1], fov=60, width=16, height=12)
    scene = Scene(vertices=v, faces=f, materials=mats, material_ids=0, camera=cam, ambient=[0.5, 0.5, 0.5],
                  lights=[Light(position=light, intensity=[3, 3, 3])])
    img = mr.render_whitted(as_file(scene), VARIANT)
    _, d = cam.primary_rays(1)
    d = d.astype(np.float64)
    p = d * (-2 / d[:, 2])[:, None]
    N = np.array([0.0, 0.0, 1.0])
    to_l = light - p
    r = np.linalg.norm(to_l, axis=1)
    L = to_l / r[:, None]
    nl = L @ N
    R = 2 * nl[:, None] * N - L
    rv = np.maximum(np.sum(R * -d, axis=1), 0)
    m = mats[0]
    expect = m.ka * 0.5 + (m.kd[None] * nl[:, None] + m.ks[None] * (rv ** m.ns)[:, None]) * (3 / r ** 2)[:, None]
    assert np.abs(img.reshape(-1, 3) - expect).max() < 2e-5 * expect.max()


# ---------------------------------------------------------------------------------------------
# aov
# ---------------------------------------------------------------------------------------------
def test_aov_t_and_triangle_ids():
    """Two walls at known depths, materials interleaved so that shape order != triangle order."""
    left = quad([-1, 0, -2], [1, 0, 0], [0, 2, 0])
    right = quad([1, 0, -3], [1, 0, 0], [0, 2, 0])
    v = np.concatenate([left[0], right[0]])
    # triangles: 0, 1 left; 2, 3 right; materials 1, 0, 0, 1 (each mesh mixes left and right)
    f = np.concatenate([left[1], right[1] + 4])
    scene = Scene(vertices=v, faces=f, materials=[Material("a"), Material("b")], material_ids=[1, 0, 0, 1],
                  camera=Camera(eye=[0, 0, 0], target=[0, 0, -1], fov=60, width=20, height=10))
    aov = mr.render_aov(as_file(scene), VARIANT)
    _, d = scene.camera.primary_rays(1)
    d = d.astype(np.float64)
    t_expect = np.where(d[:, 0] < 0, -2 / d[:, 2], -3 / d[:, 2])
    p = d * t_expect[:, None]
    on_left = (d[:, 0] < 0) & (np.abs(p[:, 0] + 1) < 1) & (np.abs(p[:, 1]) < 2)
    on_right = (d[:, 0] > 0) & (np.abs(p[:, 0] - 1) < 1) & (np.abs(p[:, 1]) < 2)
    # which triangle of the quad: corners (c-u-v, c+u-v, c+u+v) then (c-u-v, c+u+v, c-u+v)
    centre_x = np.where(on_left, -1.0, 1.0)
    lu, lv = p[:, 0] - centre_x, p[:, 1] / 2
    first = lu > lv
    tri_expect = np.where(on_left, np.where(first, 0, 1), np.where(on_right, np.where(first, 2, 3), -1))
    sure = np.abs(lu - lv) > 0.05
    hit = on_left | on_right
    tri = aov["tri"].reshape(-1)
    t = aov["t"].reshape(-1)
    assert aov["tri"].dtype == np.int32 and aov["t"].dtype == np.float32
    assert np.array_equal(tri[sure], tri_expect[sure])
    assert np.all(tri[~hit] == -1)
    assert np.abs(t[hit] - t_expect[hit]).max() < 1e-5 * t_expect[hit].max()


def test_integrator_needs_bind():
    mi = mr.set_variant(VARIANT)
    scene = _scene_for(CAMERAS[0])
    integrator = mi.load_dict({"type": "whitted"})
    with pytest.raises(Exception) as info:
        mi.render(mr.to_mitsuba(mr.scene_file(as_file(scene))).scene, integrator=integrator, spp=1)
    chain, e = [], info.value
    while e is not None:  # mi.render wraps the integrator's error
        chain.append(str(e))
        e = e.__cause__
    assert any("bind" in m for m in chain)


def test_to_mitsuba_layout():
    """One shape per used material with that material's faces and Mitsuba's normals, one emitter
    per light, and a shape table that maps every hit back to its scene triangle."""
    v, f, n = icosphere(1)
    mids = np.arange(len(f)) % 3
    mids[mids == 1] = 2  # material 1 unused
    scene = Scene(vertices=v, faces=f, normals=n, material_ids=mids, camera=CAMERAS[0],
                  materials=[Material("a", kd=0.1), Material("b", kd=0.2), Material("c", kd=0.3)],
                  lights=[Light([0, 3, 0], [1, 1, 1]), Light([1, 3, 0], [2, 2, 2])])
    mr.set_variant(VARIANT)
    ms = mr.to_mitsuba(mr.scene_file(as_file(scene)))
    shapes = {s.id(): s for s in ms.scene.shapes()}
    assert sorted(shapes) == ["shape0", "shape1"]
    assert np.array_equal(np.float32([s.material.kd[0] for s in ms.file.shapes]), np.float32([0.1, 0.3]))
    assert shapes["shape0"].face_count() == np.count_nonzero(mids == 0)
    assert shapes["shape1"].face_count() == np.count_nonzero(mids == 2)
    assert all(s.has_vertex_normals() for s in shapes.values())
    assert len(ms.scene.emitters()) == 2
    table = mr.ShapeTable.build(ms)
    assert sorted(table.triangle_ids.tolist()) == list(range(len(f)))
    for k, shape in enumerate(ms.file.shapes):
        ids = table.triangle_ids[table.slot_base[k]:][:len(shape.triangles)]
        assert np.all(mids[ids] == (0, 2)[k])
        params = mr.mi.traverse(shapes[f"shape{k}"])
        corners = np.array(params["vertex_positions"]).reshape(-1, 3)[np.array(params["faces"]).reshape(-1, 3)]
        assert np.array_equal(corners, v[f[ids]])
