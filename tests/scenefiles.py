"""Write a gridrt ``Scene`` built in a test as a scene file (TOML + OBJ + MTL), for the references,
which read scene files only. Floats are written so that they read back as the same float32
(the shortest repr of the float32 value)."""
from __future__ import annotations

import os

import numpy as np

from gridrt import Scene


def _f(x) -> str:
    return repr(float(np.float32(x)))


def _vec(v) -> str:
    return "[" + ", ".join(repr(float(x)) for x in np.asarray(v, np.float64)) + "]"


def write_scene(scene: Scene, folder: str | os.PathLike, name: str = "scene") -> str:
    """scene.toml, scene.obj and scene.mtl under ``folder``; returns the TOML's path.

    Faces keep their order and materials (one ``usemtl`` per run), vertices and normals their
    float32 values; material k is named ``m<k>``.
    """
    folder = os.fspath(folder)
    os.makedirs(folder, exist_ok=True)
    mtl = []
    for k, m in enumerate(scene.materials):
        mtl += [f"newmtl m{k}", "Ka " + " ".join(map(_f, m.ka)), "Kd " + " ".join(map(_f, m.kd)),
                "Ks " + " ".join(map(_f, m.ks)), f"Ns {_f(m.ns)}", f"d {_f(m.opacity)}", f"Ni {_f(m.ior)}"]
        if m.reflectivity > 0:
            mtl.append(f"Kr {_f(m.reflectivity)}")
    obj = [f"mtllib {name}.mtl"]
    obj += ["v " + " ".join(map(_f, v)) for v in scene.vertices]
    if scene.normals is not None:
        obj += ["vn " + " ".join(map(_f, n)) for n in scene.normals]
    last = None
    for f, m in zip(scene.faces + 1, scene.material_ids):
        if m != last:
            obj.append(f"usemtl m{m}")
            last = m
        obj.append("f " + " ".join(f"{i}//{i}" if scene.normals is not None else str(i) for i in f))
    cam = scene.camera
    toml = [f'name = "{name}"', "", "[render]", f"width = {cam.width}", f"height = {cam.height}",
            f"max_depth = {scene.max_depth}", f"spp = {scene.spp}", f'ray_tree = "{scene.ray_tree}"',
            f"background = {_vec(scene.background)}", f"ambient = {_vec(scene.ambient)}", "",
            "[camera]", f"eye = {_vec(cam.eye)}", f"target = {_vec(cam.target)}", f"up = {_vec(cam.up)}",
            f"fov = {float(cam.fov)!r}", ""]
    for light in scene.lights:
        toml += ["[[light]]", f"position = {_vec(light.position)}", f"intensity = {_vec(light.intensity)}", ""]
    toml += ["[[object]]", f'file = "{name}.obj"', ""]
    for ext, lines in (("mtl", mtl), ("obj", obj), ("toml", toml)):
        with open(os.path.join(folder, f"{name}.{ext}"), "w") as fh:
            fh.write("\n".join(lines) + "\n")
    return os.path.join(folder, f"{name}.toml")
