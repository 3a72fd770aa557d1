"""The scene: geometry, materials, lights, camera and render settings, as validated numpy arrays.

A ``Scene`` is plain data; nothing here touches Dr.Jit. Readers (``gridrt.sceneio``) and procedural
generators build it; ``gridrt.render`` uploads it. Conventions used everywhere in gridrt and in the
harness's Mitsuba conversion:

* Right-handed world; the camera looks from ``eye`` to ``target`` with ``up`` roughly up.
* ``fov`` is the full *vertical* field of view in degrees.
* Pixel (row i, column j), row 0 at the top, is sampled at its centre:
  ``x = (j + 0.5) / width``, ``y = (i + 0.5) / height`` in [0,1]^2.
* Opacity ``d`` is 1 for opaque surfaces; the transmittance of a surface is ``1 - d``; a material
  with ``opacity < 1`` refracts with weight ``1 - d``; ``reflectivity`` ``kr`` is the mirror weight.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np


class SceneError(ValueError):
    """Bad scene input. The message names the file and line when the input came from a file."""

    def __init__(self, message: str, path: str | None = None, line: int | None = None):
        self.path, self.line, self.reason = path, line, message
        where = ""
        if path is not None:
            where = f"{path}:{line}: " if line is not None else f"{path}: "
        super().__init__(where + message)


def _array(value, what: str, source) -> np.ndarray:
    """np.asarray, with a SceneError naming the field for input numpy cannot make an array of."""
    try:
        return np.asarray(value)
    except (TypeError, ValueError) as e:
        raise SceneError(f"{what} must be an array of numbers: {e}", source) from None


def _ids(value, nf: int, what: str, source) -> np.ndarray:
    """(F,) int32 from one id or one id per face."""
    a = _array(value, what, source)
    if not np.issubdtype(a.dtype, np.integer):
        raise SceneError(f"{what} must be integers, got dtype {a.dtype}", source)
    if a.ndim > 1 or (a.ndim == 1 and a.shape[0] not in (1, nf)):
        raise SceneError(f"{what} must be one id or one per face ({nf},), got shape {a.shape}", source)
    if a.size and (a.min() < np.iinfo(np.int32).min or a.max() > np.iinfo(np.int32).max):
        raise SceneError(f"{what} must fit 32-bit integers", source)
    return np.ascontiguousarray(np.broadcast_to(a, (nf,)), np.int32)


def _vec3(value, what: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise SceneError(f"{what} must be 3 numbers, got {value!r}") from None
    if arr.size == 1:
        arr = np.repeat(arr, 3)
    with np.errstate(over="ignore"):
        out = arr.astype(np.float32)
    if arr.shape != (3,) or not np.all(np.isfinite(out)):
        raise SceneError(f"{what} must be 3 finite single-precision numbers, got {value!r}")
    return out


def _colour(value, what: str) -> np.ndarray:
    """A linear RGB colour or intensity: 3 finite float32 numbers, none negative. One rule
    everywhere (materials, lights, background, ambient): light is never taken away."""
    out = _vec3(value, what)
    if np.any(out < 0):
        raise SceneError(f"{what} must be >= 0 (a colour), got {out.tolist()}")
    return out


@dataclass
class Material:
    """Whitted/Phong material. Colours are linear RGB (3,) float32."""
    name: str = "default"
    ka: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    kd: np.ndarray = field(default_factory=lambda: np.full(3, 0.8, np.float32))
    ks: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    ns: float = 1.0
    reflectivity: float = 0.0
    opacity: float = 1.0
    ior: float = 1.0

    def __post_init__(self):
        for key in ("ka", "kd", "ks"):
            setattr(self, key, _colour(getattr(self, key), f"material {self.name!r}: {key}"))
        for key in ("ns", "reflectivity", "opacity", "ior"):
            v = getattr(self, key)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise SceneError(f"material {self.name!r}: {key} must be a number, got {v!r}") from None
            if not np.isfinite(v):
                raise SceneError(f"material {self.name!r}: {key} must be finite, got {v!r}")
            setattr(self, key, v)
        if not 0.0 <= self.opacity <= 1.0:
            raise SceneError(f"material {self.name!r}: opacity must lie in [0, 1], got {self.opacity}")
        if not 0.0 <= self.reflectivity <= 1.0:
            raise SceneError(f"material {self.name!r}: reflectivity must lie in [0, 1], got {self.reflectivity}")
        if self.ior <= 0.0:
            raise SceneError(f"material {self.name!r}: index of refraction must be positive, got {self.ior}")
        if self.ns < 0.0:
            raise SceneError(f"material {self.name!r}: Phong exponent ns must be >= 0, got {self.ns}")

    @property
    def reflects(self) -> bool:
        return self.reflectivity > 0.0

    @property
    def refracts(self) -> bool:
        return self.opacity < 1.0


@dataclass
class Light:
    """Point light: position (3,), RGB intensity (3,) with 1/r^2 falloff."""
    position: np.ndarray
    intensity: np.ndarray

    def __post_init__(self):
        self.position = _vec3(self.position, "light position")
        self.intensity = _colour(self.intensity, "light intensity")


@dataclass
class Camera:
    """Pinhole camera: eye, target, up (3,); full vertical fov in degrees; image size in pixels."""
    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray = field(default_factory=lambda: np.array([0, 1, 0], np.float32))
    fov: float = 45.0
    width: int = 640
    height: int = 480

    def __post_init__(self):
        self.eye = _vec3(self.eye, "camera eye")
        self.target = _vec3(self.target, "camera target")
        self.up = _vec3(self.up, "camera up")
        for key in ("width", "height"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
                raise SceneError(f"camera {key} must be a positive integer, got {v!r}")
            setattr(self, key, int(v))
        try:
            self.fov = float(self.fov)
        except (TypeError, ValueError):
            raise SceneError(f"camera fov must be a number of degrees, got {self.fov!r}") from None
        if not 0.0 < self.fov < 180.0:
            raise SceneError(f"camera fov must lie in (0, 180) degrees, got {self.fov}")
        forward = self.target.astype(np.float64) - self.eye
        if np.linalg.norm(forward) <= 1e-12 * max(1.0, np.abs(self.eye).max()):
            raise SceneError("camera eye equals target: the view direction is undefined")
        up = self.up.astype(np.float64)
        if np.linalg.norm(up) == 0 or np.linalg.norm(np.cross(forward / np.linalg.norm(forward),
                                                             up / np.linalg.norm(up))) < 1e-6:
            raise SceneError("camera up is zero or parallel to the view direction")

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Orthonormal (right, up, forward) float64 (3,) vectors of the view."""
        f = self.target.astype(np.float64) - self.eye
        f /= np.linalg.norm(f)
        r = np.cross(f, self.up.astype(np.float64))
        r /= np.linalg.norm(r)
        u = np.cross(r, f)
        return r, u, f

    def primary_rays(self, spp: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Origins and unit directions (H*W*spp^2, 3) float32, row-major, samples innermost.

        With ``spp = n`` each pixel is split into n x n strata sampled at their centres.
        """
        r, u, f = self.basis()
        th = np.tan(np.radians(self.fov) / 2.0)
        aspect = self.width / self.height
        n = int(spp)
        sub = (np.arange(n) + 0.5) / n
        ys = (np.arange(self.height)[:, None] + sub[None, :]).reshape(-1) / self.height
        xs = (np.arange(self.width)[:, None] + sub[None, :]).reshape(-1) / self.width
        # order: row, column, sub-row, sub-column
        Y = ys.reshape(self.height, 1, n, 1)
        X = xs.reshape(1, self.width, 1, n)
        Y, X = np.broadcast_arrays(Y, X)
        sx = (2.0 * X - 1.0) * th * aspect
        sy = (1.0 - 2.0 * Y) * th
        d = f + sx[..., None] * r + sy[..., None] * u
        d = d.reshape(-1, 3)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = np.broadcast_to(self.eye.astype(np.float64), d.shape)
        return np.ascontiguousarray(o, np.float32), d.astype(np.float32)


GridSpec = object
"""'auto' | int n | (nx, ny, nz) | {'density': lambda}; see ``gridrt.grid.resolve_resolution``."""


@dataclass
class Scene:
    """A triangle scene.

    vertices (V,3) float32; faces (F,3) int32 into vertices; normals (V,3) float32 or None
    (per-vertex shading normals); material_ids (F,) int32 into ``materials``; object_ids (F,) int32
    (OBJ ``o``/``g`` groups or separate files); ``object_names`` one per object id.
    """
    vertices: np.ndarray
    faces: np.ndarray
    materials: list[Material]
    material_ids: np.ndarray
    camera: Camera
    lights: list[Light] = field(default_factory=list)
    normals: np.ndarray | None = None
    object_ids: np.ndarray | None = None
    object_names: list[str] = field(default_factory=list)
    background: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    ambient: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    max_depth: int = 5
    grid: GridSpec = "auto"
    spp: int = 1
    ray_tree: str = "list"
    name: str = "scene"
    source: str | None = None
    degenerate_faces: int = 0

    def __post_init__(self):
        v = _array(self.vertices, "vertices", self.source)
        f = _array(self.faces, "faces", self.source)
        if v.ndim != 2 or v.shape[1] != 3:
            raise SceneError(f"vertices must have shape (V, 3), got {v.shape}", self.source)
        if f.ndim != 2 or f.shape[1] != 3:
            raise SceneError(f"faces must have shape (F, 3), got {f.shape}", self.source)
        if f.shape[0] == 0:
            raise SceneError("the scene has no triangles", self.source)
        if not np.issubdtype(f.dtype, np.integer):
            raise SceneError(f"faces must be integers, got dtype {f.dtype}", self.source)
        if not (np.issubdtype(v.dtype, np.floating) or np.issubdtype(v.dtype, np.integer)):
            raise SceneError(f"vertices must be real numbers, got dtype {v.dtype}", self.source)
        self.vertices = np.ascontiguousarray(v, np.float32)
        if not np.all(np.isfinite(self.vertices)):
            bad = int(np.argwhere(~np.isfinite(self.vertices).all(axis=1))[0, 0])
            raise SceneError(f"vertex {bad} is not finite: {v[bad].tolist()}", self.source)
        if f.min() < 0 or f.max() >= len(v):
            raise SceneError(f"face indices must lie in [0, {len(v)}), got range [{f.min()}, {f.max()}]", self.source)
        self.faces = np.ascontiguousarray(f, np.int32)
        nf = len(self.faces)
        if not self.materials:
            raise SceneError("the scene has no materials", self.source)
        # A wrong object here would otherwise fail much later, deep inside the renderer.
        for what, items, kind in (("materials", self.materials, Material), ("lights", self.lights, Light)):
            if isinstance(items, (str, bytes)) or not all(isinstance(x, kind) for x in items):
                raise SceneError(f"{what} must be a list of gridrt.{kind.__name__}, got {items!r}", self.source)
        if not isinstance(self.camera, Camera):
            raise SceneError(f"camera must be a gridrt.Camera, got {self.camera!r}", self.source)
        self.material_ids = _ids(self.material_ids, nf, "material_ids", self.source)
        if self.material_ids.min() < 0 or self.material_ids.max() >= len(self.materials):
            raise SceneError("material_ids must index materials", self.source)
        if self.object_ids is None:
            self.object_ids = np.zeros(nf, np.int32)
        self.object_ids = _ids(self.object_ids, nf, "object_ids", self.source)
        if not self.object_names:
            self.object_names = [f"object{i}" for i in range(int(self.object_ids.max()) + 1)]
        if self.normals is not None:
            n = _array(self.normals, "normals", self.source)
            if not (np.issubdtype(n.dtype, np.floating) or np.issubdtype(n.dtype, np.integer)):
                raise SceneError(f"normals must be real numbers, got dtype {n.dtype}", self.source)
            n = n.astype(np.float32)
            if n.shape != self.vertices.shape:
                raise SceneError(f"normals must have the shape of vertices {self.vertices.shape}, got {n.shape}", self.source)
            if not np.all(np.isfinite(n)):
                raise SceneError("vertex normals must be finite", self.source)
            self.normals = np.ascontiguousarray(n)
        for key in ("background", "ambient"):
            try:
                setattr(self, key, _colour(getattr(self, key), key))
            except SceneError as e:
                raise SceneError(e.reason, self.source) from None
        if isinstance(self.max_depth, bool) or not isinstance(self.max_depth, (int, np.integer)) or self.max_depth < 0:
            raise SceneError(f"max_depth must be an integer >= 0, got {self.max_depth!r}", self.source)
        self.max_depth = int(self.max_depth)
        if isinstance(self.spp, bool) or not isinstance(self.spp, (int, np.integer)) or self.spp < 1:
            raise SceneError(f"spp (samples per pixel axis) must be an integer >= 1, got {self.spp!r}", self.source)
        if self.ray_tree not in ("list", "tree"):
            raise SceneError(f"ray_tree must be 'list' or 'tree', got {self.ray_tree!r}", self.source)
        if self.ray_tree == "list":
            both = [m.name for m in self.used_materials() if m.reflects and m.refracts]
            if both:
                raise SceneError(f"material {both[0]!r} both reflects and refracts, which the paper's ray list "
                                 "cannot follow; use ray_tree = 'tree'", self.source)
        from .grid import resolve_resolution  # validates the spec early
        try:
            resolve_resolution(self.grid, np.zeros(3), np.ones(3), nf)
        except ValueError as e:
            raise SceneError(str(e), self.source) from None
        area2 = np.linalg.norm(np.cross(self.vertices[self.faces[:, 1]] - self.vertices[self.faces[:, 0]],
                                        self.vertices[self.faces[:, 2]] - self.vertices[self.faces[:, 0]]), axis=1)
        self.degenerate_faces = int(np.count_nonzero(area2 == 0))

    # -- summaries -------------------------------------------------------------------------------
    @property
    def num_triangles(self) -> int:
        return int(len(self.faces))

    @property
    def num_objects(self) -> int:
        return int(len(np.unique(self.object_ids)))

    @property
    def num_lights(self) -> int:
        return len(self.lights)

    def used_materials(self) -> list[Material]:
        return [self.materials[i] for i in np.unique(self.material_ids)]

    def features(self) -> dict[str, bool]:
        """Which effects the scene uses; the renderer compiles only these into its kernel.

        shadows: any light; specular: any ks > 0; reflection: any kr > 0 (and max_depth > 0);
        refraction: any opacity < 1 (and max_depth > 0); transmittance: shadow rays must pass
        through transparent occluders (any opacity < 1); ambient: ambient term non-zero;
        normals: interpolated vertex normals.
        """
        used = self.used_materials()
        ambient = bool(np.any(self.ambient > 0)) and any(np.any(m.ka > 0) for m in used)
        return {
            "shadows": bool(self.lights),
            "specular": bool(self.lights) and any(np.any(m.ks > 0) for m in used),
            "reflection": self.max_depth > 0 and any(m.reflects for m in used),
            "refraction": self.max_depth > 0 and any(m.refracts for m in used),
            "transmittance": bool(self.lights) and any(m.refracts for m in used),
            "ambient": ambient,
            "normals": self.normals is not None,
        }

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) float64 (3,) bounding box of the vertices used by faces."""
        used = self.vertices[np.unique(self.faces)]
        return used.min(axis=0).astype(np.float64), used.max(axis=0).astype(np.float64)

    def replace(self, **changes) -> "Scene":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)
