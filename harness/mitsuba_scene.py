"""A scene file as a Mitsuba 3 scene, built with Mitsuba's own machinery, for harness.mitsuba_ref.

The scene file is read by the harness (``harness.scenefile``: tomllib, ``harness.mtl``, per-material
OBJs for Mitsuba's ``obj`` plugin), not by gridrt: Mitsuba parses the meshes and makes their
normals, its ``perspective`` sensor is the camera (``fov_axis = 'y'``: the scene format's fov is
the full vertical angle), its ``point`` emitters the lights.

Layout: shape ``shape<k>`` is ``SceneFile.shapes[k]``; a hit on it, primitive ``i``, is scene
triangle ``shapes[k].triangles[i]`` (docs/scene-format.md's order, which is also gridrt's
triangle numbering). ``ShapeTable`` holds that map as gather tables keyed by Mitsuba's shape
registry id (what ``si.shape`` and the ``aov`` integrator's ``shape_index`` carry).

``gridrt.backend`` is imported before Mitsuba: it finds the libLLVM that Mitsuba's LLVM kernels
need (the only part of gridrt the reference uses; it names a file, and tells whether CUDA is there).
"""
from __future__ import annotations

import dataclasses
import os

import numpy as np

from gridrt import backend as _backend  # noqa: F401  (sets DRJIT_LIBLLVM_PATH before drjit/mitsuba load)

import drjit as dr  # noqa: E402  (after gridrt.backend, see above)
import mitsuba as mi  # noqa: E402

from .scenefile import SceneFile, load_shapes, read_scene

MITSUBA_VARIANTS = {"llvm": "llvm_ad_rgb", "cuda": "cuda_ad_rgb"}
"""gridrt backend name -> the Mitsuba variant used for the reference."""

_OVERRIDES = ("width", "height", "max_depth", "spp", "ray_tree")


def resolve_variant(variant: str | None = None) -> str:
    """Mitsuba variant name for ``variant`` ('llvm_ad_rgb', 'cuda_ad_rgb', 'llvm', 'cuda' or None).

    None picks CUDA when a GPU is visible, else LLVM (the same rule as ``gridrt.backend``).
    """
    if variant is None:
        variant = "cuda" if _backend.has_cuda() else "llvm"
    variant = MITSUBA_VARIANTS.get(variant, variant)
    if variant not in MITSUBA_VARIANTS.values():
        raise ValueError(f"unknown Mitsuba variant {variant!r}: use one of {sorted(MITSUBA_VARIANTS.values())}")
    return variant


def activate(variant: str | None = None) -> str:
    """Activate the Mitsuba variant (a clear error when its backend is unusable); returns its name."""
    variant = resolve_variant(variant)
    _backend.resolve("cuda" if variant.startswith("cuda") else "llvm")
    if mi.variant() != variant:
        mi.set_variant(variant)
    return variant


def scene_file(source, **overrides) -> SceneFile:
    """The harness's reading of a scene: ``source`` is a scene file path, a ``SceneFile`` (returned
    as it is; overrides are then an error), or any object with ``source`` (its file) and
    ``camera.width``/``camera.height`` (the image size it was loaded at), such as a gridrt Scene:
    only its file name and image size are taken, the rest is read from the file.

    overrides: width, height, max_depth, spp, ray_tree (None keeps the file's value).
    """
    unknown = set(overrides) - set(_OVERRIDES)
    if unknown:
        raise TypeError(f"unknown scene overrides {sorted(unknown)}; allowed: {', '.join(_OVERRIDES)}")
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if isinstance(source, SceneFile):
        if overrides:
            raise TypeError(f"a SceneFile is read already; overrides {sorted(overrides)} cannot apply")
        return source
    if not isinstance(source, (str, os.PathLike)):
        path = getattr(source, "source", None)
        if not path:
            raise TypeError(f"expected a scene file path, got {type(source).__name__} without a source file")
        overrides = {"width": source.camera.width, "height": source.camera.height, **overrides}
        source = path
    return read_scene(source, **overrides)


def clip_planes(sf: SceneFile, bbox) -> tuple[float, float]:
    """(near, far) clip distances of the sensor, from the scene's bounding box (``mi.ScalarBoundingBox3f``).

    Mitsuba's perspective sensor starts primary rays on the near plane, ``near / cos`` from the eye
    along the ray; the near plane is kept tiny against the scene so that nothing is clipped, and
    ``render_aov`` adds the ``near / cos`` back to report distances from the eye.
    """
    lo, hi = np.array(bbox.min, np.float64), np.array(bbox.max, np.float64)
    s = float(max(np.linalg.norm(hi - lo), np.linalg.norm(sf.camera.eye - 0.5 * (lo + hi)), 1e-3))
    return 1e-6 * s, 1e3 * s


def sensor_dict(sf: SceneFile, near: float, far: float, spp: int | None = None) -> dict:
    """The ``perspective`` sensor of the scene's camera; ``spp`` samples per pixel axis (default the scene's)."""
    cam = sf.camera
    n = int(sf.spp if spp is None else spp)
    return {
        "type": "perspective",
        "fov_axis": "y",  # docs/scene-format.md: fov is the full vertical field of view
        "fov": float(cam.fov),
        "near_clip": near,
        "far_clip": far,
        "to_world": mi.ScalarTransform4f().look_at(origin=cam.eye.tolist(), target=cam.target.tolist(),
                                                   up=cam.up.tolist()),
        # Non-jittered stratified sampling puts each of the n x n samples at its stratum's centre;
        # with spp = 1 that is the pixel centre.
        "sampler": {"type": "stratified", "sample_count": n * n, "jitter": False},
        "film": {
            "type": "hdrfilm", "width": cam.width, "height": cam.height,
            "pixel_format": "rgb", "component_format": "float32",
            # A box of radius 1/2 gives each sample to the pixel it lies in, with weight 1.
            "rfilter": {"type": "box"},
        },
    }


@dataclasses.dataclass
class MitsubaScene:
    """The Mitsuba scene of a scene file: ``scene`` (``mi.Scene``), ``near``/``far`` clip distances."""
    file: SceneFile
    scene: object
    near: float
    far: float


def round_shapes(shapes, dtype) -> None:
    """Round every shape's vertex positions and normals to ``dtype`` (np.float16, say) and back to
    float32, in place: the geometry a renderer that stores them in ``dtype`` sees."""
    for shape in shapes:
        params = mi.traverse(shape)
        for key in ("vertex_positions", "vertex_normals"):
            if key in params.keys() and dr.width(params[key]):
                params[key] = mi.Float(np.array(params[key], np.float32).astype(dtype).astype(np.float32))
        params.update()


def to_mitsuba(sf: SceneFile, spp: int | None = None, stored_as=None) -> MitsubaScene:
    """The ``mi.Scene`` of a scene file (active variant): shapes ``shape<k>`` by Mitsuba's loaders,
    a ``point`` emitter per light (``intensity`` = the light's RGB; Mitsuba's point emitter falls off
    as ``I / r^2`` as docs/whitted.md's lights do), the ``perspective`` sensor. ``stored_as``: a
    float dtype the shapes' vertices and normals are rounded to (``round_shapes``), None: as read."""
    shapes = load_shapes(sf)
    if stored_as is not None:
        round_shapes(shapes, stored_as)
    bbox = mi.ScalarBoundingBox3f()
    for s in shapes:
        bbox.expand(s.bbox())
    near, far = clip_planes(sf, bbox)
    desc = {"type": "scene", "sensor": sensor_dict(sf, near, far, spp)}
    for k, shape in enumerate(shapes):
        desc[f"shape{k}"] = shape
    for i, light in enumerate(sf.lights):
        desc[f"light{i}"] = {"type": "point", "position": light.position.tolist(),
                             "intensity": {"type": "rgb", "value": light.intensity.tolist()}}
    return MitsubaScene(file=sf, scene=mi.load_dict(desc), near=near, far=far)


@dataclasses.dataclass
class ShapeTable:
    """Map from a Mitsuba hit (shape registry id, primitive index) to the scene's shapes and triangles.

    registry_slot (R,) uint32: registry id -> slot k (``SceneFile.shapes[k]``), R = max id + 1
    slot_base (S,) uint32: slot -> offset of the shape's first face in ``triangle_ids``
    triangle_ids (F,) uint32: ``slot_base[slot] + prim_index`` -> scene triangle index
    """
    registry_slot: np.ndarray
    slot_base: np.ndarray
    triangle_ids: np.ndarray

    @classmethod
    def build(cls, ms: MitsubaScene) -> "ShapeTable":
        shapes = ms.file.shapes
        regs = np.zeros(len(shapes), np.int64)
        for shape in ms.scene.shapes():
            name = shape.id()
            if not name.startswith("shape"):
                raise ValueError(f"shape {name!r} was not made by to_mitsuba")
            k = int(name[5:])
            if shape.primitive_count() != len(shapes[k].triangles):
                raise ValueError(f"shape {name!r} has {shape.primitive_count()} faces, its part "
                                 f"{len(shapes[k].triangles)}")
            regs[k] = int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(shape))[0])
        registry_slot = np.zeros(int(regs.max()) + 1, np.uint32)
        registry_slot[regs] = np.arange(len(regs), dtype=np.uint32)
        sizes = np.array([len(s.triangles) for s in shapes], np.int64)
        return cls(registry_slot, np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.uint32),
                   np.concatenate([s.triangles for s in shapes]).astype(np.uint32))

    def triangles(self, shape_registry_id: np.ndarray, prim_index: np.ndarray, hit: np.ndarray) -> np.ndarray:
        """Scene triangle ids (int32, -1 where ``hit`` is False) of numpy hit records."""
        reg = np.where(hit, shape_registry_id, 0).astype(np.int64)
        slot = self.registry_slot[np.clip(reg, 0, len(self.registry_slot) - 1)]
        flat = self.slot_base[slot].astype(np.int64) + np.where(hit, prim_index, 0).astype(np.int64)
        tri = self.triangle_ids[np.clip(flat, 0, len(self.triangle_ids) - 1)].astype(np.int32)
        return np.where(hit, tri, -1).astype(np.int32)


def camera_rays(ms: MitsubaScene, spp: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The sensor's rays at the strata centres, row by row, each pixel's n x n samples row by row:
    origins (on the near plane, ``clip_planes``) and unit directions (H*W*spp^2, 3) float32 from
    ``sensor.sample_ray``."""
    cam = ms.file.camera
    n = int(spp)
    sub = (np.arange(n) + 0.5) / n
    ys = (np.arange(cam.height)[:, None, None, None] + sub[None, None, :, None]) / cam.height
    xs = (np.arange(cam.width)[None, :, None, None] + sub[None, None, None, :]) / cam.width
    ys, xs = np.broadcast_arrays(ys, xs)
    pos = mi.Point2f(xs.reshape(-1).astype(np.float32), ys.reshape(-1).astype(np.float32))
    ray, _ = ms.scene.sensors()[0].sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
    return np.array(ray.o, np.float32).T.copy(), np.array(ray.d, np.float32).T.copy()


def sensor_rays(source, spp: int = 1, variant: str | None = None, **overrides) -> tuple[np.ndarray, np.ndarray, float]:
    """(origins, directions, near) of ``camera_rays`` for a scene (``scene_file``'s arguments)."""
    activate(variant)
    ms = to_mitsuba(scene_file(source, **overrides), spp=spp)
    return (*camera_rays(ms, spp), ms.near)
