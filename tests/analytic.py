"""Small scenes with closed-form answers, built directly as gridrt.Scene objects."""
from __future__ import annotations

import numpy as np
import trimesh

from gridrt import Camera, Light, Material, Scene


def icosphere(level: int, radius: float = 1.0, centre=(0.0, 0.0, 0.0)):
    """Vertices (V,3) on the sphere and outward-wound faces (F,3) of a subdivided icosahedron
    (20 * 4^level faces)."""
    m = trimesh.creation.icosphere(subdivisions=level, radius=radius)
    return (m.vertices + np.asarray(centre)).astype(np.float32), m.faces.astype(np.int32)


def quad(corner, edge_a, edge_b):
    """Two triangles spanning corner + s*edge_a + t*edge_b, s,t in [0,1]: (4,3) vertices, (2,3) faces."""
    c, a, b = (np.asarray(x, np.float64) for x in (corner, edge_a, edge_b))
    v = np.array([c, c + a, c + a + b, c + b], np.float32)
    return v, np.array([[0, 1, 2], [0, 2, 3]], np.int32)


def box(lo, hi):
    """Closed axis-aligned box: (8,3) vertices, (12,3) faces."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    v = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])], np.float32)
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], np.int32)
    return v, f


def combine(parts):
    """[(vertices, faces, material id), ...] -> vertices, faces, material ids, object ids."""
    vs, fs, ms, os_ = [], [], [], []
    base = 0
    for i, (v, f, mat) in enumerate(parts):
        vs.append(v)
        fs.append(f + base)
        ms.append(np.full(len(f), mat, np.int32))
        os_.append(np.full(len(f), i, np.int32))
        base += len(v)
    return np.concatenate(vs), np.concatenate(fs), np.concatenate(ms), np.concatenate(os_)


def inside_sphere(width=48, height=36, level=6) -> Scene:
    """Camera and a unit point light at the centre of a unit sphere with kd 0.5: radiance 0.5."""
    v, f = icosphere(level)
    return Scene(v, f, [Material("inside", kd=[0.5] * 3)], 0,
                 Camera([0, 0, 0], [0, 0, -1], [0, 1, 0], fov=90, width=width, height=height),
                 lights=[Light([0, 0, 0], [1, 1, 1])], max_depth=0, grid="auto")


WALL_COLOUR = np.array([0.8, 0.3, 0.1], np.float32)


def mirror_and_wall(width=40, height=30) -> Scene:
    """A perfect mirror facing the camera; behind the camera a wall lit by ambient light only."""
    mv, mf = quad([-3.07, -2.91, 0], [6, 0, 0], [0, 6, 0])
    # Off-centre, so no pixel ray runs exactly along the shared diagonal (a watertightness test)
    wv, wf = quad([-30.37, -29.13, 10], [60, 0, 0], [0, 60, 0])
    v, f, mids, oids = combine([(mv, mf, 0), (wv, wf, 1)])
    mats = [Material("mirror", kd=[0, 0, 0], reflectivity=1.0), Material("wall", kd=[0, 0, 0], ka=WALL_COLOUR)]
    return Scene(v, f, mats, mids, Camera([0, 0, 5], [0, 0, 0], fov=30, width=width, height=height),
                 object_ids=oids, ambient=[1, 1, 1], background=[0, 0, 1], max_depth=2)


RED, GREEN = np.array([1, 0, 0], np.float32), np.array([0, 1, 0], np.float32)


def glass_slab(thickness=0.5, ior=1.5) -> Scene:
    """A glass slab y in [-T, 0] above a floor at y = -T - 1 that is red for x < 0, green for x > 0."""
    sv, sf = box([-50, -thickness, -50], [50, 0, 50])
    y = -thickness - 1.0
    lv, lf = quad([-50, y, -50], [50, 0, 0], [0, 0, 100])
    rv, rf = quad([0, y, -50], [50, 0, 0], [0, 0, 100])
    v, f, mids, oids = combine([(sv, sf, 0), (lv, lf, 1), (rv, rf, 2)])
    mats = [Material("glass", kd=[0, 0, 0], opacity=0.0, ior=ior), Material("red", kd=[0, 0, 0], ka=RED),
            Material("green", kd=[0, 0, 0], ka=GREEN)]
    return Scene(v, f, mats, mids, Camera([0, 5, 0], [0, 0, 0], [0, 0, -1], width=8, height=8),
                 object_ids=oids, ambient=[1, 1, 1], max_depth=4, grid=(8, 4, 8))


def slab_exit_x(x0: float, theta: float, thickness=0.5, ior=1.5) -> float:
    """Closed form: where a ray from (x0, 1, 0) at angle theta from -y reaches the floor y = -T - 1."""
    theta_t = np.arcsin(np.sin(theta) / ior)
    return x0 + 2.0 * np.tan(theta) + thickness * np.tan(theta_t)


def shadow_scene(opacity: float | None, width=32, height=32) -> Scene:
    """A lit floor seen from below an occluder quad of the given opacity (None: no occluder)."""
    fv, ff = quad([-5.3, 0, -4.1], [10, 0, 0], [0, 0, 10])  # diagonal off the pixel rays
    parts = [(fv, ff, 0)]
    if opacity is not None:
        ov, of = quad([-0.2, 2, -0.2], [0.4, 0, 0], [0, 0, 0.4])
        parts.append((ov, of, 1))
    v, f, mids, oids = combine(parts)
    mats = [Material("floor", kd=[0.6, 0.6, 0.6]), Material("veil", kd=[0, 0, 0], opacity=opacity or 1.0)]
    return Scene(v, f, mats, mids, Camera([0, 1.5, 0], [0, 0, 0], [0, 0, -1], fov=60, width=width, height=height),
                 lights=[Light([0, 4, 0], [16, 16, 16])], object_ids=oids, max_depth=0, grid=4)
