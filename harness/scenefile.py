"""The harness's own reading of a TOML scene file (docs/scene-format.md), for the references.

Written from the format's documentation, apart from ``gridrt.sceneio``, so that a defect of gridrt's
loader is not shared by the scenes the references render: the TOML is read with ``tomllib``, the
MTL libraries with ``harness.mtl``, the meshes are split per material by ``harness.meshparts`` for
Mitsuba's own loaders. It reads valid files (gridrt's loader is the one that checks them); an
unknown key is still an error, so that a format change is not silently ignored here.

Typical use::

    sf = read_scene("scenes/Alexandra.toml", width=96, height=72)
    sf.camera.fov, sf.lights[0].intensity, sf.max_depth
    for shape in sf.shapes:              # ShapeDesc: a mesh part, its material and transform
        shape.mitsuba_dict()             # for mi.load_dict; or load_shapes(sf) for the loaded shapes
"""
from __future__ import annotations

import dataclasses
import math
import os
import tomllib

import numpy as np

from .meshparts import MeshPart, split_mesh
from .mtl import DEFAULT_MATERIAL, MATERIAL_KEYS, MtlMaterial, read_mtl

__all__ = ["CameraDesc", "LightDesc", "SETTINGS_DEFAULTS", "SceneFile", "ShapeDesc", "load_shapes", "read_scene"]

SETTINGS_DEFAULTS = {"width": 640, "height": 480, "max_depth": 5, "spp": 1, "ray_tree": "list"}
"""[render] defaults of docs/scene-format.md (also the overrides ``read_scene`` takes)."""

_KEYS = {
    "": {"name", "render", "camera", "light", "object", "materials"},
    "render": {"width", "height", "max_depth", "grid", "spp", "ray_tree", "background", "ambient"},
    "camera": {"eye", "target", "up", "fov"},
    "light": {"position", "intensity"},
    "object": {"file", "name", "material", "scale", "rotate", "translate", "transform", "smooth"},
    "materials": set(MATERIAL_KEYS),
}


@dataclasses.dataclass(frozen=True)
class CameraDesc:
    """Pinhole camera: eye, target, up (3,) float64; fov: the full *vertical* field of view in
    degrees (docs/scene-format.md); width, height in pixels."""
    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fov: float
    width: int
    height: int


@dataclasses.dataclass(frozen=True)
class LightDesc:
    """Point light (1/r^2 falloff): position, intensity (3,) float64 (linear RGB)."""
    position: np.ndarray
    intensity: np.ndarray


@dataclasses.dataclass(frozen=True)
class ShapeDesc:
    """One Mitsuba shape of the scene: a mesh part with its material.

    to_world: (4, 4) float64 object-to-world matrix, or None; smooth: the object asks for smooth
    vertex normals (``load_shapes`` sets them); object: index of its ``[[object]]`` entry;
    triangles (F,) int64: the scene triangle index (docs/scene-format.md: the entries' triangles
    in turn, each file's in file order) of each face Mitsuba makes of the part.
    """
    part: MeshPart
    material: MtlMaterial
    to_world: np.ndarray | None
    smooth: bool
    object: int
    triangles: np.ndarray

    def mitsuba_dict(self, **extra) -> dict:
        """The ``mi.load_dict`` description of the shape (``extra``: bsdf, id, ...)."""
        import mitsuba as mi
        if self.to_world is not None:
            extra = {"to_world": mi.ScalarTransform4f(self.to_world.tolist()), **extra}
        d = self.part.mitsuba_dict(**extra)
        if self.smooth:
            d["face_normals"] = False  # a normal buffer for load_shapes to fill
        return d


@dataclasses.dataclass(frozen=True)
class SceneFile:
    """A scene file as the harness reads it. background, ambient: (3,) float64 linear RGB."""
    path: str
    name: str
    camera: CameraDesc
    lights: tuple[LightDesc, ...]
    shapes: tuple[ShapeDesc, ...]
    background: np.ndarray
    ambient: np.ndarray
    max_depth: int
    spp: int
    ray_tree: str
    num_triangles: int


def _check(table: dict, schema: str, where: str):
    unknown = set(table) - _KEYS[schema]
    if unknown:
        raise ValueError(f"unknown key {sorted(unknown)[0]!r} in {where}")


def _vec(value, n: int, scalar_ok: bool = False) -> np.ndarray:
    if scalar_ok and isinstance(value, (int, float)):
        return np.full(n, float(value))
    v = np.asarray(value, np.float64)
    if v.shape != (n,):
        raise ValueError(f"expected {n} numbers, got {value!r}")
    return v


def _to_world(obj: dict) -> np.ndarray | None:
    """p' = M [p, 1]: ``transform`` (row-major 4x4), else scale, then rotate (axis, degrees,
    Rodrigues), then translate."""
    if "transform" in obj:
        return np.asarray(obj["transform"], np.float64).reshape(4, 4)
    if not any(k in obj for k in ("scale", "rotate", "translate")):
        return None
    m = np.eye(4)
    if "scale" in obj:
        m[:3, :3] = np.diag(_vec(obj["scale"], 3, scalar_ok=True))
    if "rotate" in obj:
        r = _vec(obj["rotate"], 4)
        axis, angle = r[:3] / np.linalg.norm(r[:3]), math.radians(r[3])
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        m[:3, :3] = (np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)) @ m[:3, :3]
    if "translate" in obj:
        m[:3, 3] = _vec(obj["translate"], 3)
    return m


class _Materials:
    """Names into materials: the MTL files of the face's mesh first, then [materials] (whose table
    of the same name overrides the MTL material's keys); faces without usemtl get [materials.default]
    or DEFAULT_MATERIAL."""

    def __init__(self, tables: dict[str, dict]):
        for name, t in tables.items():
            _check(t, "materials", f"[materials.{name}]")
        self.tables = tables

    def get(self, name: str | None, lib: dict[str, MtlMaterial], where: str) -> MtlMaterial:
        if name is None:
            return MtlMaterial().replace(**self.tables.get("default", {}))
        if name in lib:
            return lib[name].replace(**self.tables.get(name, {}))
        if name in self.tables:
            return MtlMaterial(name=name).replace(**self.tables[name])
        raise ValueError(f"{where}: unknown material {name!r}")


def read_scene(path: str | os.PathLike, width: int | None = None, height: int | None = None,
               max_depth: int | None = None, spp: int | None = None, ray_tree: str | None = None) -> SceneFile:
    """Read a scene file; the overrides replace the file's [render] values (None keeps them)."""
    path = os.path.abspath(os.fspath(path))
    folder = os.path.dirname(path)
    with open(path, "rb") as fh:
        doc = tomllib.load(fh)
    _check(doc, "", "the top level")
    render, camera = doc.get("render", {}), doc["camera"]
    _check(render, "render", "[render]")
    _check(camera, "camera", "[camera]")
    given = {"width": width, "height": height, "max_depth": max_depth, "spp": spp, "ray_tree": ray_tree}
    settings = {k: given[k] if given[k] is not None else render.get(k, d) for k, d in SETTINGS_DEFAULTS.items()}
    cam = CameraDesc(eye=_vec(camera["eye"], 3), target=_vec(camera["target"], 3),
                     up=_vec(camera.get("up", [0.0, 1.0, 0.0]), 3), fov=float(camera.get("fov", 45.0)),
                     width=int(settings["width"]), height=int(settings["height"]))
    lights = []
    for i, t in enumerate(doc.get("light", [])):
        _check(t, "light", f"[[light]] {i + 1}")
        lights.append(LightDesc(position=_vec(t["position"], 3), intensity=_vec(t["intensity"], 3, scalar_ok=True)))

    materials = _Materials(doc.get("materials", {}))
    libraries: dict[str, dict[str, MtlMaterial]] = {}
    shapes, base = [], 0
    for i, obj in enumerate(doc["object"]):
        _check(obj, "object", f"[[object]] {i + 1}")
        mesh = split_mesh(os.path.join(folder, obj["file"]))
        lib: dict[str, MtlMaterial] = {}
        for mp in mesh.mtllibs:  # a later library wins
            if mp not in libraries:
                libraries[mp] = read_mtl(mp)
            lib.update(libraries[mp])
        xf = _to_world(obj)
        for part in mesh.parts:
            name = obj.get("material", part.material)  # an object's material replaces its usemtl names
            shapes.append(ShapeDesc(part=part, material=materials.get(name, lib, mesh.source), to_world=xf,
                                    smooth=bool(obj.get("smooth", False)), object=i, triangles=base + part.triangles))
        base += mesh.num_triangles
    return SceneFile(path=path, name=str(doc.get("name", os.path.splitext(os.path.basename(path))[0])),
                     camera=cam, lights=tuple(lights), shapes=tuple(shapes),
                     background=_vec(render.get("background", 0.0), 3, scalar_ok=True),
                     ambient=_vec(render.get("ambient", 0.0), 3, scalar_ok=True),
                     max_depth=int(settings["max_depth"]), spp=int(settings["spp"]),
                     ray_tree=str(settings["ray_tree"]), num_triangles=base)


def load_shapes(scene: SceneFile, **extra) -> list:
    """The scene's shapes loaded by Mitsuba (the active variant), in ``scene.shapes`` order.

    ``extra`` goes into every shape's description (e.g. ``bsdf``). Objects with ``smooth = true``
    get the normals docs/scene-format.md defines: the sum of the adjacent faces' cross products at
    each position (vertices at one position share it, across the object's parts), normalised.
    """
    import mitsuba as mi
    loaded = [mi.load_dict(s.mitsuba_dict(**extra)) for s in scene.shapes]
    for obj in sorted({s.object for s in scene.shapes if s.smooth}):
        members = [k for k, s in enumerate(scene.shapes) if s.object == obj]
        params = [mi.traverse(loaded[k]) for k in members]
        pos = [np.array(p["vertex_positions"], np.float64).reshape(-1, 3) for p in params]
        faces = [np.array(p["faces"], np.int64).reshape(-1, 3) for p in params]
        keys, inverse = np.unique(np.concatenate(pos), axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        acc = np.zeros_like(keys)
        start = 0
        for v, f in zip(pos, faces):
            c = v[f]
            np.add.at(acc, inverse[start + f], np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])[:, None, :])
            start += len(v)
        acc /= np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-300)
        start = 0
        for p, v in zip(params, pos):
            p["vertex_normals"] = mi.Float(acc[inverse[start:start + len(v)]].astype(np.float32).reshape(-1))
            p.update()
            start += len(v)
    return loaded
