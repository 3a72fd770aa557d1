"""Small scenes with closed-form answers, built directly as gridrt.Scene objects."""
from __future__ import annotations

import numpy as np

from gridrt import Camera, Light, Material, Scene
from harness.shapes import box, combine, icosphere, quad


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
