"""harness.scenefile reads a scene file as gridrt.sceneio does, without gridrt's loader.

Every scene of scenes/ (settings, camera, lights, materials per triangle) and one scene that uses
the rest of the format (several objects, transforms, smooth normals, an object's material,
[materials] overriding an MTL material, faces without usemtl, [render] defaults): the shapes
Mitsuba loads must be gridrt's triangles, with its normals and materials.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

import gridrt  # noqa: F401  (before mitsuba)
from gridrt.sceneio import load_scene
from harness.scenefile import load_shapes, read_scene
from harness.scenes import SCENES

mi = pytest.importorskip("mitsuba")
from tests.mitsuba_files import PATHS, mesh_cache  # noqa: E402,F401  (mesh_cache: autouse)


def _materials_per_triangle(sf):
    """(N, 13) float32: ka, kd, ks, ns, reflectivity, opacity, ior of each scene triangle."""
    out = np.zeros((sf.num_triangles, 13), np.float32)
    for s in sf.shapes:
        m = s.material.as_arrays()
        out[s.triangles] = np.concatenate([m["ka"], m["kd"], m["ks"], [m["ns"], m["reflectivity"], m["opacity"],
                                                                        m["ior"]]])
    return out


def _gridrt_materials(scene):
    table = np.array([np.concatenate([m.ka, m.kd, m.ks, [m.ns, m.reflectivity, m.opacity, m.ior]])
                      for m in scene.materials], np.float32)
    return table[scene.material_ids]


def _compare(sf, scene, corner_tol=0.0, normal_tol=2e-7):
    assert sf.num_triangles == scene.num_triangles
    assert np.array_equal(_materials_per_triangle(sf), _gridrt_materials(scene))
    for shape, loaded in zip(sf.shapes, load_shapes(sf)):
        p = mi.traverse(loaded)
        f = np.array(p["faces"]).reshape(-1, 3)
        corners = np.array(p["vertex_positions"]).reshape(-1, 3)[f]
        want = scene.vertices[scene.faces[shape.triangles]]
        assert np.abs(corners - want).max() <= corner_tol * max(1.0, np.abs(want).max())
        if scene.normals is not None and (shape.part.has_normals or shape.smooth):
            n = np.array(p["vertex_normals"]).reshape(-1, 3)[f]
            assert np.abs(n - scene.normals[scene.faces[shape.triangles]]).max() < normal_tol


@pytest.mark.parametrize("path", PATHS, ids=lambda p: os.path.basename(p)[:-5])
def test_every_scene_reads_as_gridrt_reads_it(path):
    sf, scene = read_scene(path), load_scene(path)
    cam, gcam = sf.camera, scene.camera
    assert (cam.width, cam.height, cam.fov) == (gcam.width, gcam.height, gcam.fov)
    for a in ("eye", "target", "up"):
        assert np.allclose(getattr(cam, a), getattr(gcam, a), rtol=1e-7)
    assert (sf.max_depth, sf.spp, sf.ray_tree, sf.name) == (scene.max_depth, scene.spp, scene.ray_tree, scene.name)
    assert np.allclose(sf.background, scene.background) and np.allclose(sf.ambient, scene.ambient)
    assert len(sf.lights) == len(scene.lights)
    for a, b in zip(sf.lights, scene.lights):
        assert np.allclose(a.position, b.position) and np.allclose(a.intensity, b.intensity)
    _compare(sf, scene)


def test_the_rest_of_the_format(tmp_path):
    (tmp_path / "plain.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n")
    pri, alexandra = os.path.join(SCENES, "Pri_I", "Pri_I.obj"), os.path.join(SCENES, "Alexandra", "Alexandra.obj")
    (tmp_path / "s.toml").write_text(f"""
[camera]
eye = [0.0, 3.0, 12.0]
target = [0.0, 1.0, 0.0]

[[object]]
file = "{pri}"
scale = [1.5, 0.5, 2.0]
rotate = [0.2, 1.0, 0.1, 30.0]
translate = [1.0, -2.0, 0.5]

[[object]]
file = "{alexandra}"
transform = [[0.5, 0.1, 0.0, 1.0], [0.0, 0.4, 0.2, 0.0], [0.1, 0.0, 0.6, -3.0], [0.0, 0.0, 0.0, 1.0]]
smooth = true

[[object]]
file = "{pri}"
material = "gold"

[[object]]
file = "plain.obj"

[materials.gold]
kd = [0.9, 0.7, 0.2]
ns = 12.0

[materials.floor]
ks = 0.3
reflectivity = 0.5
""")
    sf, scene = read_scene(tmp_path / "s.toml"), load_scene(tmp_path / "s.toml")
    assert (sf.camera.width, sf.camera.height, sf.camera.fov, sf.max_depth, sf.spp, sf.ray_tree) == \
        (640, 480, 45.0, 5, 1, "list")
    assert np.array_equal(sf.camera.up, [0, 1, 0]) and not sf.ambient.any() and not sf.background.any()
    assert {s.material.name for s in sf.shapes} >= {"gold", "floor", "default", "chrome"}
    # transformed corners agree to float32 rounding (gridrt transforms in float64, Mitsuba in float32)
    _compare(sf, scene, corner_tol=4e-7, normal_tol=2e-6)
