"""``gridrt.intersect`` and ``HitQuery``: hit queries over the uniform grid.

Rays come in as numpy, Dr.Jit or any ``__dlpack__`` / ``__cuda_array_interface__`` array (torch,
CuPy, JAX ...) and the hits go back as the same framework's arrays on the same device
(``gridrt.arrays``). A ``HitQuery`` freezes its kernel (``dr.freeze``): a call with the same ray
count, mode and options as an earlier one replays it without tracing Python.
"""
from __future__ import annotations

import gc
from dataclasses import dataclass

import drjit as dr
import numpy as np

from . import arrays
from . import backend as _backend
from . import intersectors as isect
from . import memory
from .assembly import TriangleSoup, assemble
from .memory import MemoryBudgetError
from .scene import Scene

MODES = ("first", "any", "all")

@dataclass
class Hits:
    """Result of ``intersect``, in the rays' framework and device (numpy for numpy rays).

    For mode 'first' every array is (R,): the closest hit. For 'any' only ``hit`` is meaningful
    (occlusion; t is inf, tri -1, u = v = 0). For 'all' t/tri/u/v are (R, max_hits), ordered by
    t, padded with inf / -1 / 0, and ``count`` (R,) is the number of crossings per ray (it may
    exceed max_hits; the closest max_hits are kept). hit: bool; tri, count: int32; t, u, v: the
    query's precision (float64 for fp64, else float32). ``normal`` (unit geometric normal,
    ``(v1 - v0) x (v2 - v0)`` normalised) and ``point`` (the hit point on the triangle, from its
    barycentrics) are (R, 3), or (R, max_hits, 3) for 'all', zero where there is no hit; None
    unless asked for.
    """
    hit: object
    t: object
    tri: object
    u: object
    v: object
    count: object | None = None
    normal: object | None = None
    point: object | None = None


_MAX_LANES = 2**32 - 1
"""Dr.Jit arrays hold fewer than 2^32 entries."""


class QueryMemoryError(MemoryError, MemoryBudgetError):
    """A query would need more memory than its budget."""


def query_bytes(rays: int, mode: str, max_hits: int, precision: str, normals=False, points=False,
                host_copy=True) -> int:
    """Bytes a query of ``rays`` rays allocates for its results: device buffers (hit, t, tri, u,
    v, count; normals and points as asked), and as much again on the host when the results are
    copied back (numpy rays)."""
    f = 8 if precision == "fp64" else 4
    per_slot = 3 * f + 4 + (3 * f if normals else 0) + (3 * f if points else 0)   # t u v tri (+ vectors)
    slots = max_hits if mode == "all" else 1
    per_ray = slots * per_slot + 4 + 1 + 6 * f    # count, hit, the rays themselves
    return rays * per_ray * (2 if host_copy else 1)


def _geometry(scene_or_vf):
    if isinstance(scene_or_vf, Scene):
        return scene_or_vf.vertices, scene_or_vf.faces, scene_or_vf
    try:
        v, f = scene_or_vf
    except (TypeError, ValueError):
        raise ValueError("intersect() needs a gridrt.Scene or a (vertices, faces) pair") from None
    v = _host_array(v, "vertices")
    f = _host_array(f, "faces")
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise ValueError(f"vertices must be (V, 3) and faces (F, 3) with F > 0, got {v.shape} and {f.shape}")
    if not (np.issubdtype(v.dtype, np.floating) or np.issubdtype(v.dtype, np.integer)):
        raise ValueError(f"vertices must be numbers, got dtype {v.dtype}")
    if not np.issubdtype(f.dtype, np.integer) or f.min() < 0 or f.max() >= len(v):
        raise ValueError("faces must be integer indices into vertices")
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices must be finite")
    # Geometry is stored in single precision (half or double only as the variant says): a
    # coordinate beyond float32's range would silently become inf.
    if np.abs(v).max(initial=0) > np.finfo(np.float32).max:
        raise ValueError(f"vertex coordinates must lie within float32 range (|x| <= 3.4e38), "
                         f"got up to {float(np.abs(v).max()):.3g}")
    return v, f, None


def _host_array(value, name):
    """Geometry is built on the host: any array (device ones too) as numpy."""
    if dr.is_array_v(value):
        return value.numpy()
    if not isinstance(value, np.ndarray) and hasattr(value, "__dlpack__"):
        try:
            return np.from_dlpack(value)
        except (RuntimeError, TypeError, BufferError):
            return np.asarray(value.cpu() if hasattr(value, "cpu") else value)
    try:
        return np.asarray(value)
    except (TypeError, ValueError) as e:  # ragged nested lists, say
        raise ValueError(f"{name} must be an array of numbers: {e}") from None


def _max_hits(value, rays: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"max_hits must be an integer >= 1, got {value!r}")
    if value < 1:
        raise ValueError(f"max_hits must be >= 1, got {value}")
    if rays * int(value) > _MAX_LANES:
        raise ValueError(f"max_hits={value} for {rays:,} rays needs {rays * int(value):,} hit slots, more than "
                         f"the {_MAX_LANES:,} a Dr.Jit array holds; trace fewer rays per call or lower max_hits")
    return int(value)


def _flag(value, name) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


class HitQuery:
    """A grid and device data built once for repeated ``run`` calls on the same geometry.

    scene_or_vf: a Scene or (vertices (V, 3), faces (F, 3)); intersector: a name of
    ``gridrt.intersectors.NAMES`` (default ``watertight``); grid: a grid spec; backend: 'llvm' |
    'cuda' | None; precision: 'fp16' | 'fp32' | 'fp64'; storage: a name of
    ``gridrt.layout.STORAGES``; skip_empty: see ``Traverser``; freeze: replay a recorded kernel
    on calls with the same ray count, mode and options (False: trace every call); structure: a
    name of ``gridrt.structures.NAMES`` (``grid`` is then its spec; 'auto' fits every one);
    grid_build: where the structure is built, one of ``gridrt.assembly.GRID_BUILDS`` (the same
    structure either way); tests_per_iteration: triangle tests per traversal loop iteration (None: the
    backend's ``gridrt.traverse.TESTS_PER_ITERATION``). Grid, storage and traverser come from
    ``gridrt.assembly.assemble``, as a ``Renderer``'s do.
    """

    def __init__(self, scene_or_vf, intersector=isect.DEFAULT, grid="auto", backend=None, precision="fp32",
                 storage="gather", skip_empty=None, freeze=True, structure="uniform", *, grid_build="host",
                 tests_per_iteration=None):
        v, f, scene = _geometry(scene_or_vf)
        self.backend = _backend.resolve(backend)
        self.m = _backend.array_module(self.backend)
        self.precision = precision
        self.intersector = intersector
        # A bare soup is stored as float32 but its grid built from the caller's coordinates.
        self.assembly = asm = assemble(scene if scene is not None else TriangleSoup(v, f), self.backend, precision,
                                       storage, intersector, structure, grid, skip_empty=skip_empty,
                                       tests_per_iteration=tests_per_iteration, grid_build=grid_build,
                                       grid_vertices=v)
        self.traverser = asm.traverser()
        self.frozen = asm.freezes(freeze)
        self._kernel = dr.freeze(self._trace, limit=16, warn_after=10**6) if self.frozen else self._trace
        self._recorded = set()

    # The assembly's parts, by the names callers know them.
    types = property(lambda self: self.assembly.types, doc="``gridrt.layout.Types`` of the query")
    grid = property(lambda self: self.assembly.built, doc="the built structure (a ``gridrt.grid.Grid``, ...)")
    storage = property(lambda self: self.assembly.storage, doc="the device storage (``gridrt.layout``)")
    accel = property(lambda self: self.assembly.accel, doc="the structure's own device arrays, or None")
    structure = property(lambda self: self.assembly.structure, doc="the ``gridrt.structures.Structure``")
    skip_empty = property(lambda self: self.assembly.skip_empty)

    # -- rays in ---------------------------------------------------------------------------------
    def device_rays(self, origins, directions):
        """(R, 3) origins and directions (numpy or device arrays) as evaluated device Vec3s of this
        query's precision, ready for repeated ``traverser`` calls (a benchmark times the query alone)."""
        o, d, _ = self._rays(origins, directions)
        O, D = self._vec3(o), self._vec3(d)
        dr.eval(O, D)
        return O, D

    def _rays(self, origins, directions):
        o, src = arrays.incoming(origins, "origins", self.m, (None, 3))
        d, dsrc = arrays.incoming(directions, "directions", self.m, (None, 3))
        if src != dsrc:
            raise ValueError(f"origins ({src.framework}, {src.device}) and directions ({dsrc.framework}, "
                             f"{dsrc.device}) must come from the same framework and device")
        n, nd = _rows(o), _rows(d)
        if n != nd:
            raise ValueError(f"origins {_shape(o)} and directions {_shape(d)} must have the same shape")
        if n > _MAX_LANES:
            raise ValueError(f"{n:,} rays are more than the {_MAX_LANES:,} one call can trace; split them")
        if src is arrays.NUMPY:
            o, d = self._upload(o), self._upload(d)
        return o, d, src

    def _upload(self, a):
        """(R, 3) or (R,) numpy as a Vec3 or Float of the query's precision, one contiguous column
        per component (read with packet loads, not gathers). The columns are 64-byte aligned: LLVM
        maps numpy memory as it is, and a frozen kernel recorded on aligned columns would be
        recorded again for unaligned ones."""
        from .layout import _aligned
        t = self.types
        npf = np.float64 if self.precision == "fp64" else np.float32
        with np.errstate(all="ignore"):  # coordinates beyond the precision's range become inf
            if a.ndim == 1:
                return t.Float(_aligned(a, npf))
            return t.Vec3(*[t.Float(_aligned(a[:, k], npf)) for k in range(3)])

    def _bound(self, value, name, n, src):
        """tmin / tmax: a number, or an (R,) array from the rays' framework and device."""
        if isinstance(value, (bool, np.bool_)) or value is None or isinstance(value, str):
            raise ValueError(f"{name} must be a number or an (R,) array, got {value!r}")
        if isinstance(value, (int, float, np.integer, np.floating)):
            return dr.opaque(self.types.Float, float(value))
        if isinstance(value, (list, tuple)) or (isinstance(value, np.ndarray) and value.ndim == 0):
            value = np.asarray(value)
            if value.ndim == 0:
                return dr.opaque(self.types.Float, float(value))
        a, asrc = arrays.incoming(value, name, self.m, (n,))
        if asrc is arrays.NUMPY:
            return self._upload(a)
        if asrc.device != src.device:
            raise ValueError(f"{name} is on {asrc.device}, the rays on {src.device}")
        return self.types.Float(a.array if dr.is_tensor_v(a) else a)

    def _vec3(self, a):
        """An (R, 3) tensor or Dr.Jit 3-vector as this query's Vec3 (the gathers fuse into the kernel)."""
        V, F = self.types.Vec3, self.types.Float
        if not dr.is_tensor_v(a):
            return V(*(F(a[k]) for k in range(3)))
        flat = a.array
        i = dr.arange(self.m.UInt32, dr.width(flat) // 3)
        return V(*(F(dr.gather(type(flat), flat, 3 * i + k)) for k in range(3)))

    # -- the query -------------------------------------------------------------------------------
    def run(self, origins, directions, tmin=0.0, tmax=np.inf, mode="first", max_hits=16, normals=False,
            points=False, max_bytes=None) -> Hits:
        """Trace R rays; see ``intersect``. Returns ``Hits`` in the rays' framework and device."""
        if not isinstance(mode, str) or mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; choose one of {', '.join(MODES)}")
        normals, points = _flag(normals, "normals"), _flag(points, "points")
        if mode == "any" and (normals or points):
            raise ValueError("normals and points need mode 'first' or 'all': mode 'any' finds no particular hit")
        o, d, src = self._rays(origins, directions)
        n = _rows(o)
        lo = self._bound(tmin, "tmin", n, src)
        hi = self._bound(tmax, "tmax", n, src)
        max_hits = _max_hits(max_hits, n) if mode == "all" else 1
        need = query_bytes(n, mode, max_hits, self.precision, normals, points, host_copy=src is arrays.NUMPY)
        if max_bytes is None:
            limit = memory.budget(self.backend)
            budget = limit.device if self.backend == "cuda" and limit.device is not None else limit.host
            source = limit.source
        else:
            budget, source = int(max_bytes), "max_bytes"
        if need > budget:
            raise QueryMemoryError(
                f"mode {mode!r} with max_hits={max_hits:,} for {n:,} rays needs about {need / 2**20:,.0f} MiB, "
                f"more than the budget of {budget / 2**20:,.0f} MiB ({source}); "
                "trace fewer rays per call, lower max_hits or pass a larger max_bytes")
        if n == 0:
            out = self._empty(mode, max_hits, normals, points)
        else:
            inputs = {"o": o, "d": d, "tmin": lo, "tmax": hi, "storage": self.storage,
                      "grid": self.assembly.opaque, "accel": self.accel,
                      "n": n, "mode": mode, "max_hits": max_hits, "normals": normals, "points": points}
            out = self._call(inputs)
        return Hits(**{k: arrays.outgoing(v, src) if v is not None else None for k, v in out.items()})

    def _call(self, inputs):
        # As in Renderer: no garbage collection while a frozen function records (freeing another
        # object's device data would enqueue work the recording cannot hold).
        key = tuple(inputs[k] for k in ("n", "mode", "max_hits", "normals", "points"))
        enabled = gc.isenabled()
        if key not in self._recorded:
            gc.collect()
        gc.disable()
        try:
            out = self._kernel(inputs)
            dr.eval(out)
        finally:
            if enabled:
                gc.enable()
        self._recorded.add(key)
        return out

    def _trace(self, inputs) -> dict:
        """The whole query as one function of its inputs (what ``dr.freeze`` records): the rays, the
        bounds, the storage (a Dr.Jit PyTree) and the grid's device constants, and as Python values
        the ray count, mode and options (a change of which records anew)."""
        from .traverse import INVALID
        t, m = self.types, self.m
        F, I = t.Float, m.Int32
        storage = inputs["storage"]
        tr = self.assembly.traverser(storage, inputs["accel"], inputs["grid"])
        O, D = self._vec3(inputs["o"]), self._vec3(inputs["d"])
        tmin, tmax = inputs["tmin"], inputs["tmax"]
        ok = ~(dr.isnan(tmin) | dr.isnan(tmax))
        n, mode, k = inputs["n"], inputs["mode"], inputs["max_hits"]
        out = {}
        if mode == "any":
            out["hit"] = tr.occluded(O, D, tmin, tmax, ok)
            out.update(t=dr.full(F, dr.inf, n), tri=dr.full(I, -1, n), u=dr.zeros(F, n), v=dr.zeros(F, n))
            return out
        if mode == "first":
            hit, th, tri, u, v = tr.closest(O, D, tmin, tmax, ok)
            out.update(hit=hit, t=th, tri=dr.select(hit, I(tri), -1), u=u, v=v)
        else:
            th = dr.full(F, dr.inf, n * k)
            tri = dr.full(m.UInt32, INVALID, n * k)
            u, v = dr.zeros(F, n * k), dr.zeros(F, n * k)
            count = dr.zeros(m.UInt32, n)
            tr.collect(O, D, tmin, tmax, th, tri, u, v, count, k, ok)
            out.update(hit=count > 0, t=self._tensor(th, (n, k)), tri=self._tensor(dr.select(tri != INVALID, I(tri), -1),
                                                                                   (n, k)),
                       u=self._tensor(u, (n, k)), v=self._tensor(v, (n, k)), count=I(count))
            hit = tri != INVALID
        shape = (n, 3) if mode == "first" else (n, k, 3)
        if inputs["normals"] or inputs["points"]:
            safe = dr.select(hit, tri, 0)
            v0, v1, v2 = storage.triangle(safe, hit)
            if inputs["normals"]:
                nrm = dr.normalize(dr.cross(v1 - v0, v2 - v0))
                out["normal"] = self._interleave(dr.select(hit, nrm, 0), shape)
            if inputs["points"]:
                # From the barycentrics, in double: the point lies on the triangle to the precision
                # of its coordinates (o + t d would carry t's rounding times the ray's length).
                V64 = dr.float64_array_t(t.Vec3)
                U64 = dr.float64_array_t(F)
                uu, vv = U64(u), U64(v)
                p = V64(v0) * (1.0 - uu - vv) + V64(v1) * uu + V64(v2) * vv
                out["point"] = self._interleave(dr.select(hit, t.Vec3(p), 0), shape)
        return out

    def _tensor(self, flat, shape):
        return dr.tensor_t(type(flat))(flat, shape=shape)

    def _interleave(self, vec, shape):
        """A Vec3 of N lanes as an (..., 3) tensor of N rows."""
        F = self.types.Float
        count = dr.width(vec)
        flat = dr.zeros(F, 3 * count)
        i = dr.arange(self.m.UInt32, count)
        for c in range(3):
            dr.scatter(flat, vec[c], 3 * i + c)
        return dr.tensor_t(F)(flat, shape=shape)

    def _empty(self, mode, max_hits, normals, points) -> dict:
        t, m = self.types, self.m
        shape = (0, max_hits) if mode == "all" else (0,)
        TF, TI = dr.tensor_t(t.Float), m.TensorXi
        zf = lambda s: TF(dr.zeros(t.Float, 0), shape=s)
        out = {"hit": m.Bool(), "t": zf(shape), "tri": TI(dr.zeros(m.Int32, 0), shape=shape), "u": zf(shape),
               "v": zf(shape)}
        if mode != "all":
            out.update(t=t.Float(), tri=m.Int32(), u=t.Float(), v=t.Float())
        else:
            out["count"] = m.Int32()
        vshape = (0, 3) if mode != "all" else (0, max_hits, 3)
        out["normal"] = zf(vshape) if normals else None
        out["point"] = zf(vshape) if points else None
        return out


def _rows(a) -> int:
    """Rays in an (R, 3) numpy array or tensor, or in a Dr.Jit 3-vector."""
    return a.shape[0] if isinstance(a, np.ndarray) or dr.is_tensor_v(a) else dr.width(a)


def _shape(a):
    return tuple(a.shape) if isinstance(a, np.ndarray) or dr.is_tensor_v(a) else (dr.width(a), 3)


def intersect(scene_or_vf, origins, directions, tmin=0.0, tmax=np.inf, mode="first", max_hits=16,
              intersector=isect.DEFAULT, grid="auto", backend=None, precision="fp32", normals=False,
              points=False, max_bytes=None, structure="uniform") -> Hits:
    """Trace rays against a scene (or a (vertices (V,3), faces (F,3)) pair) through an acceleration
    structure: the uniform grid (``grid``: its spec), or another of ``gridrt.structures.NAMES``.

    origins, directions: (R, 3) arrays (numpy, Dr.Jit, or any ``__dlpack__`` /
    ``__cuda_array_interface__`` array on the backend's device); the hits come back in the same
    framework on the same device (see ``Hits``). Directions need not be unit (t is in units of the
    direction). tmin, tmax: numbers or (R,) arrays; a hit needs tmin <= t <= tmax. Triangles are
    two-sided; rays with NaN/Inf components, or starting absurdly far from the geometry
    (``gridrt.traverse.FAR_CELLS``), miss.
    mode: 'first' (closest hit), 'any' (occlusion only), 'all' (every hit up to max_hits, by t).
    normals, points: also return the geometric normal and the hit point. max_bytes: the memory
    budget of the results (default ``gridrt.memory.budget``); a larger need is a ``QueryMemoryError``.
    Build the grid once with ``HitQuery`` when tracing the same geometry repeatedly.
    """
    return HitQuery(scene_or_vf, intersector, grid, backend, precision, structure=structure).run(
        origins, directions, tmin, tmax, mode, max_hits, normals, points, max_bytes)
