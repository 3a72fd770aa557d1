"""``gridrt.intersect``: hit queries over the uniform grid, numpy in, numpy out."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import backend as _backend
from . import intersectors as isect
from .scene import Scene

MODES = ("first", "any", "all")


@dataclass
class Hits:
    """Result of ``intersect``. For mode 'first' every array is (R,): the closest hit. For 'any'
    only ``hit`` is meaningful (occlusion; t is inf, tri -1, u = v = 0). For 'all' t/tri/u/v are
    (R, max_hits), ordered by t, padded with inf / -1 / 0, and ``count`` (R,) is the number of
    crossings per ray (it may exceed max_hits; the closest max_hits are kept)."""
    hit: np.ndarray
    t: np.ndarray
    tri: np.ndarray
    u: np.ndarray
    v: np.ndarray
    count: np.ndarray | None = None


_MAX_LANES = 2**32 - 1
"""Dr.Jit arrays hold fewer than 2^32 entries."""


def _array(value, name):
    try:
        return np.asarray(value)
    except (TypeError, ValueError) as e:  # ragged nested lists, say
        raise ValueError(f"{name} must be an (R, 3) array of numbers: {e}") from None


def _number(value, name) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    return float(value)


def _max_hits(value, rays: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"max_hits must be an integer >= 1, got {value!r}")
    if value < 1:
        raise ValueError(f"max_hits must be >= 1, got {value}")
    if rays * int(value) > _MAX_LANES:
        raise ValueError(f"max_hits={value} for {rays:,} rays needs {rays * int(value):,} hit slots, more than "
                         f"the {_MAX_LANES:,} a Dr.Jit array holds; trace fewer rays per call or lower max_hits")
    return int(value)


def _as_rays(origins, directions):
    o = _array(origins, "origins")
    d = _array(directions, "directions")
    for name, a in (("origins", o), ("directions", d)):
        if a.ndim != 2 or a.shape[1] != 3:
            raise ValueError(f"{name} must have shape (R, 3), got {a.shape}")
        if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
            raise ValueError(f"{name} must be numbers, got dtype {a.dtype}")
    if o.shape != d.shape:
        raise ValueError(f"origins {o.shape} and directions {d.shape} must have the same shape")
    if len(o) > _MAX_LANES:
        raise ValueError(f"{len(o):,} rays are more than the {_MAX_LANES:,} one call can trace; split them")
    return o, d


def _geometry(scene_or_vf):
    if isinstance(scene_or_vf, Scene):
        return scene_or_vf.vertices, scene_or_vf.faces, scene_or_vf
    try:
        v, f = scene_or_vf
    except (TypeError, ValueError):
        raise ValueError("intersect() needs a gridrt.Scene or a (vertices, faces) pair") from None
    v = _array(v, "vertices")
    f = _array(f, "faces")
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


class HitQuery:
    """A grid and device data built once for repeated ``run`` calls on the same geometry."""

    def __init__(self, scene_or_vf, intersector=isect.DEFAULT, grid="auto", backend=None, precision="fp32",
                 storage="gather", skip_empty=None):
        from .grid import build_grid
        from .layout import STORAGES, Types
        from .scene import Material
        from .traverse import GridConstants, Traverser

        v, f, scene = _geometry(scene_or_vf)
        isect.get(intersector)
        if not isinstance(storage, str) or storage not in STORAGES:
            raise ValueError(f"unknown storage {storage!r}; choose one of {', '.join(STORAGES)}")
        self.backend = _backend.resolve(backend)
        self.types = Types.of(_backend.array_module(self.backend), precision)
        self.precision = precision
        self.grid = build_grid(v, f, grid)
        if scene is None:
            # Storage wants materials; a plain triangle soup is opaque.
            from .scene import Camera
            scene = Scene(np.asarray(v, np.float32), np.asarray(f, np.int32), [Material()], 0,
                          Camera([0, 0, 1], [0, 0, 0]), grid=1)
        self.storage = STORAGES[storage](scene, self.grid, self.types)
        self.traverser = Traverser(self.storage, GridConstants.of(self.grid, self.types, GridConstants.opaque(self.grid, self.types)), intersector,
                                   skip_empty)

    def device_rays(self, origins, directions):
        """(R, 3) numpy origins and directions as evaluated device Vec3s of this query's precision,
        ready for repeated ``traverser`` calls (a benchmark times the query alone)."""
        import drjit as dr
        O, D = self._upload(*_as_rays(origins, directions))
        dr.eval(O, D)
        return O, D

    def _upload(self, o, d):
        t = self.types
        npf = np.float64 if self.precision == "fp64" else np.float32
        with np.errstate(all="ignore"):  # coordinates beyond the precision's range become inf
            return tuple(t.Vec3(*[t.Float(np.ascontiguousarray(x[:, a], npf)) for a in range(3)]) for x in (o, d))

    def run(self, origins, directions, tmin=0.0, tmax=np.inf, mode="first", max_hits=16) -> Hits:
        import drjit as dr
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; choose one of {', '.join(MODES)}")
        o, d = _as_rays(origins, directions)
        tmin = _number(tmin, "tmin")
        tmax = _number(tmax, "tmax")
        n = len(o)
        if mode == "all":
            max_hits = _max_hits(max_hits, n)
        if n == 0:
            shape = (0, max_hits) if mode == "all" else (0,)
            return Hits(np.zeros(0, bool), np.zeros(shape, np.float32), np.zeros(shape, np.int32),
                        np.zeros(shape, np.float32), np.zeros(shape, np.float32),
                        np.zeros(0, np.int32) if mode == "all" else None)
        O, D = self._upload(o, d)
        ok = not (np.isnan(tmin) or np.isnan(tmax))
        if mode == "first":
            hit, th, tri, u, v = self.traverser.closest(O, D, tmin, tmax, ok)
            dr.eval(hit, th, tri, u, v)
            tri = tri.numpy().astype(np.int64)
            tri[tri == 0xFFFFFFFF] = -1
            return Hits(hit.numpy(), th.numpy().astype(np.float32), tri.astype(np.int32),
                        u.numpy().astype(np.float32), v.numpy().astype(np.float32))
        if mode == "any":
            hit = self.traverser.occluded(O, D, tmin, tmax, ok).numpy()
            return Hits(hit, np.full(n, np.inf, np.float32), np.full(n, -1, np.int32),
                        np.zeros(n, np.float32), np.zeros(n, np.float32))
        return self._all(O, D, tmin, tmax, ok, n, max_hits)

    def _all(self, O, D, tmin, tmax, ok, n, max_hits):
        import drjit as dr
        t, m = self.types, self.types.m
        capacity = max_hits
        while True:
            bt = dr.full(t.Float, dr.inf, n * capacity)
            btri = dr.full(m.UInt32, 0xFFFFFFFF, n * capacity)
            bu = dr.zeros(t.Float, n * capacity)
            bv = dr.zeros(t.Float, n * capacity)
            cnt = dr.zeros(m.UInt32, n)
            self.traverser.collect(O, D, tmin, tmax, bt, btri, bu, bv, cnt, capacity, ok)
            dr.eval(bt, btri, bu, bv, cnt)
            counts = cnt.numpy()
            if counts.max(initial=0) <= capacity:
                break
            capacity = int(counts.max())  # rare: keep every crossing, then the closest max_hits
        tt = bt.numpy().reshape(n, capacity).astype(np.float32)
        tri = btri.numpy().reshape(n, capacity).astype(np.int64)
        uu = bu.numpy().reshape(n, capacity).astype(np.float32)
        vv = bv.numpy().reshape(n, capacity).astype(np.float32)
        order = np.argsort(tt, axis=1, kind="stable")[:, :max_hits]
        take = lambda a: np.take_along_axis(a, order, axis=1)
        tt, tri, uu, vv = take(tt), take(tri), take(uu), take(vv)
        tri[tri == 0xFFFFFFFF] = -1
        if capacity < max_hits:
            pad = max_hits - capacity
            tt = np.pad(tt, ((0, 0), (0, pad)), constant_values=np.inf)
            tri = np.pad(tri, ((0, 0), (0, pad)), constant_values=-1)
            uu = np.pad(uu, ((0, 0), (0, pad)))
            vv = np.pad(vv, ((0, 0), (0, pad)))
        return Hits(counts > 0, tt, tri.astype(np.int32), uu, vv, counts.astype(np.int32))


def intersect(scene_or_vf, origins, directions, tmin=0.0, tmax=np.inf, mode="first", max_hits=16,
              intersector=isect.DEFAULT, grid="auto", backend=None, precision="fp32") -> Hits:
    """Trace rays against a scene (or a (vertices (V,3), faces (F,3)) pair) through a uniform grid.

    origins, directions: (R, 3); directions need not be unit (t is in units of the direction).
    A hit needs tmin <= t <= tmax; triangles are two-sided; rays with NaN/Inf components miss.
    mode: 'first' (closest hit), 'any' (occlusion only), 'all' (every hit up to max_hits, by t).
    Build the grid once with ``HitQuery`` when tracing the same geometry repeatedly.
    """
    return HitQuery(scene_or_vf, intersector, grid, backend, precision).run(
        origins, directions, tmin, tmax, mode, max_hits)
