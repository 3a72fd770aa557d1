"""The same rays through Embree (embreex) and through Mitsuba 3's ``ray_intersect_preliminary``.

Both return ``gridrt.Hits`` (hit (R,) bool, t (R,) float32 inf on a miss, tri (R,) int32 -1 on a
miss, u, v (R,) float32 with ``p = (1-u-v) v0 + u v1 + v v2``, which is Embree's and Mitsuba's
convention too), so that ``harness.hits.hit_agreement`` compares any two of them.

Embree runs in robust mode: ``EmbreeScene(robust=True)`` sets ``RTC_SCENE_FLAG_ROBUST``, which
makes Embree use its watertight triangle test and avoid traversal shortcuts that lose accuracy.
embreex's ``run`` traces one ray at a time on one thread (it keeps the GIL), so Embree's figures
are single-threaded. Neither embreex nor Mitsuba 3 takes a ray's lower bound (embreex fixes
``tnear = 0``; Mitsuba's rays have no ``mint``), so ``tmin > 0`` is applied by moving the origin
to ``o + tmin d``, tracing up to ``tmax - tmin`` and adding ``tmin`` back; the moved origin is
rounded to float32, so boundaries at tmin are only as exact as that.

Rays with a NaN or Inf component, or a zero direction, are not handed to either library (what
they do with them is unspecified) and come back as misses.

``time_mrays`` gives ``harness.timing.time_calls`` figures in rays per second for
``python -m harness hits`` and the benchmarks: warm-up calls, then the median of timed repeats,
scene build excluded.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import gridrt  # noqa: F401  (sets DRJIT_LIBLLVM_PATH before Mitsuba loads Dr.Jit)
from gridrt import Hits


def mesh_arrays(scene_or_vf) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float32, faces (F, 3) int32), C-contiguous, from a Scene or a (V, F) pair."""
    if hasattr(scene_or_vf, "vertices") and hasattr(scene_or_vf, "faces"):
        v, f = scene_or_vf.vertices, scene_or_vf.faces
    else:
        v, f = scene_or_vf
    v = np.ascontiguousarray(np.asarray(v, np.float32).reshape(-1, 3))
    f = np.ascontiguousarray(np.asarray(f).reshape(-1, 3))
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"face indices must lie in [0, {len(v)})")
    return v, f.astype(np.int32)


@dataclass
class _Rays:
    """Rays as the libraries take them: only the traceable ones, shifted by tmin."""
    o: np.ndarray        # (K, 3) float32
    d: np.ndarray        # (K, 3) float32
    tfar: np.ndarray     # (K,) float32
    tmin: np.ndarray     # (K,) float64, added back to t
    index: np.ndarray    # (K,) rows of the input
    n: int               # R, the number of input rays


def _prepare(origins, directions, tmin, tmax) -> _Rays:
    o = np.asarray(origins)
    d = np.asarray(directions)
    if o.ndim != 2 or o.shape[1:] != (3,) or o.shape != d.shape:
        raise ValueError(f"origins {o.shape} and directions {d.shape} must both be (R, 3)")
    n = len(o)
    lo = np.broadcast_to(np.asarray(tmin, np.float64), (n,))
    hi = np.broadcast_to(np.asarray(tmax, np.float64), (n,))
    with np.errstate(invalid="ignore"):
        ok = (np.isfinite(o).all(axis=1) & np.isfinite(d).all(axis=1) & np.any(d != 0, axis=1)
              & (lo <= hi) & np.isfinite(lo) & ~np.isnan(hi))
    if ok.all() and not np.any(lo != 0):
        # The common case (every ray traceable, tmin = 0): hand the arrays over as they are.
        o32 = np.ascontiguousarray(o, np.float32)
        d32 = np.ascontiguousarray(d, np.float32)
        tfar = np.ascontiguousarray(hi, np.float32)
        return _Rays(o32, d32, tfar, np.zeros(n), np.arange(n), n)
    idx = np.nonzero(ok)[0]
    lo_k = lo[idx]
    o_k = o[idx].astype(np.float64)
    d_k = d[idx].astype(np.float64)
    shift = lo_k != 0
    o_k[shift] += lo_k[shift, None] * d_k[shift]
    with np.errstate(invalid="ignore", over="ignore"):
        tfar = (hi[idx] - lo_k).astype(np.float32)
    return _Rays(np.ascontiguousarray(o_k, np.float32), np.ascontiguousarray(d_k, np.float32),
                 np.ascontiguousarray(tfar), lo_k, idx, n)


def _scatter(rays: _Rays, hit, t, tri, u, v) -> Hits:
    n = rays.n
    H = Hits(np.zeros(n, bool), np.full(n, np.inf, np.float32), np.full(n, -1, np.int32),
             np.zeros(n, np.float32), np.zeros(n, np.float32))
    k = rays.index[hit]
    H.hit[k] = True
    t = t[hit].astype(np.float64) + rays.tmin[hit] if np.any(rays.tmin != 0) else t[hit]
    H.t[k] = t
    H.tri[k] = tri[hit]
    H.u[k] = u[hit]
    H.v[k] = v[hit]
    return H


class EmbreeReference:
    """An Embree scene of one triangle mesh, built once, in robust mode unless told otherwise.

    scene_or_vf: a gridrt.Scene or (vertices (V, 3), faces (F, 3)).
    """

    def __init__(self, scene_or_vf, robust: bool = True):
        from embreex import mesh_construction, rtcore_scene

        self.vertices, self.faces = mesh_arrays(scene_or_vf)
        self.robust = bool(robust)
        self.scene = rtcore_scene.EmbreeScene(robust=self.robust)
        self._mesh = mesh_construction.TriangleMesh(self.scene, self.vertices, self.faces)
        # The BVH is built on the first query; do it now so that timings exclude it.
        self.scene.run(np.zeros((1, 3), np.float32), np.array([[1.0, 0.0, 0.0]], np.float32), output=1)

    def run_prepared(self, rays: _Rays) -> dict:
        """embreex's raw output for prepared rays (the part worth timing)."""
        return self.scene.run(rays.o, rays.d, dists=rays.tfar.copy(), output=1)

    def intersect(self, origins, directions, tmin=0.0, tmax=np.inf) -> Hits:
        """Closest hits of R rays: origins, directions (R, 3); tmin, tmax numbers or (R,)."""
        rays = _prepare(origins, directions, tmin, tmax)
        if len(rays.index) == 0:
            return _scatter(rays, *[np.zeros(0)] * 5)
        r = self.run_prepared(rays)
        hit = r["primID"] >= 0
        return _scatter(rays, hit, r["tfar"], r["primID"], r["u"], r["v"])


def embree_intersect(scene_or_vf, origins, directions, tmin=0.0, tmax=np.inf, robust: bool = True) -> Hits:
    """Closest hits of R rays through Embree (robust mode); see ``EmbreeReference``."""
    return EmbreeReference(scene_or_vf, robust).intersect(origins, directions, tmin, tmax)


class MitsubaReference:
    """A Mitsuba 3 scene holding one mesh built from buffers (``mi.Mesh``), for preliminary hits.

    The variant is set process-wide with ``mi.set_variant`` (llvm_ad_rgb by default).
    """

    def __init__(self, scene_or_vf, variant: str = "llvm_ad_rgb"):
        import drjit as dr
        import mitsuba as mi

        mi.set_variant(variant)
        self.mi, self.dr, self.variant = mi, dr, variant
        v, f = mesh_arrays(scene_or_vf)
        mesh = mi.Mesh("reference", len(v), len(f))
        params = mi.traverse(mesh)
        params["vertex_positions"] = mi.Float(v.reshape(-1))
        params["faces"] = mi.UInt32(f.reshape(-1).astype(np.uint32))
        params.update()
        self.scene = mi.load_dict({"type": "scene", "mesh": mesh})

    def device_rays(self, origins, directions, tmin=0.0, tmax=np.inf):
        """(R, 3) origins and directions (numpy) as a Mitsuba ``Ray3f`` evaluated on the device."""
        return self._device_rays(_prepare(origins, directions, tmin, tmax))

    def _device_rays(self, rays: _Rays):
        mi, dr = self.mi, self.dr
        ray = mi.Ray3f(mi.Point3f(*[mi.Float(np.ascontiguousarray(rays.o[:, a])) for a in range(3)]),
                       mi.Vector3f(*[mi.Float(np.ascontiguousarray(rays.d[:, a])) for a in range(3)]))
        ray.maxt = mi.Float(rays.tfar)
        dr.eval(ray)
        dr.sync_thread()
        return ray

    def trace(self, ray, coherent: bool = False):
        """Preliminary intersection of a device ray, evaluated and synchronised (worth timing)."""
        pi = self.scene.ray_intersect_preliminary(ray, coherent=coherent)
        self.dr.eval(pi.t, pi.prim_uv, pi.prim_index)
        self.dr.sync_thread()
        return pi

    def intersect(self, origins, directions, tmin=0.0, tmax=np.inf, coherent: bool = False) -> Hits:
        """Closest hits of R rays: origins, directions (R, 3); tmin, tmax numbers or (R,)."""
        rays = _prepare(origins, directions, tmin, tmax)
        if len(rays.index) == 0:
            return _scatter(rays, *[np.zeros(0)] * 5)
        pi = self.trace(self._device_rays(rays), coherent)
        t = np.asarray(pi.t, np.float32)
        uv = np.asarray(pi.prim_uv, np.float32).reshape(2, -1)
        tri = np.asarray(pi.prim_index).astype(np.int64)
        hit = np.isfinite(t)
        return _scatter(rays, hit, t, np.where(hit, tri, -1).astype(np.int32), uv[0], uv[1])


def mitsuba_preliminary(scene_or_vf, origins, directions, tmin=0.0, tmax=np.inf,
                        variant: str = "llvm_ad_rgb") -> Hits:
    """Closest hits of R rays through ``mi.Scene.ray_intersect_preliminary``; see ``MitsubaReference``."""
    return MitsubaReference(scene_or_vf, variant).intersect(origins, directions, tmin, tmax)


def mitsuba_available(variant: str = "llvm_ad_rgb") -> str | None:
    """None when Mitsuba and the variant can be used here, else the reason why not."""
    try:
        import mitsuba as mi
    except Exception as e:  # ImportError, or Dr.Jit failing to find its backend
        return f"mitsuba cannot be imported: {e}"
    if variant not in mi.variants():
        return f"mitsuba variant {variant!r} is not available (have {', '.join(mi.variants())})"
    return None


@dataclass
class Timing:
    """Seconds per call over ``repeats`` timed calls after warm-up; ``mrays`` at the median."""
    median_s: float
    min_s: float
    max_s: float
    repeats: int
    rays: int

    @property
    def mrays(self) -> float:
        return self.rays / self.median_s / 1e6 if self.median_s > 0 else float("inf")

    def as_dict(self) -> dict:
        return {"median_s": self.median_s, "min_s": self.min_s, "max_s": self.max_s,
                "repeats": self.repeats, "rays": self.rays, "mrays": self.mrays}


def time_mrays(fn, rays: int, warmup: int = 1, repeats: int = 5) -> Timing:
    """Time ``fn()`` (which must finish its work before returning: evaluate and synchronise Dr.Jit
    arrays inside it) ``warmup`` times untimed (at least once), then ``repeats`` times; ``rays`` is
    the number of rays one call traces."""
    from .timing import Protocol, time_calls
    wall = time_calls(fn, Protocol(int(warmup), int(repeats)))[0]["wall_s"]
    return Timing(wall["median"], wall["min"], wall["max"], max(1, int(repeats)), int(rays))


def embree_timer(ref: EmbreeReference, origins, directions, tmin=0.0, tmax=np.inf):
    """A no-argument callable: ``ref.intersect`` on the rays (numpy in, Hits out)."""
    return lambda: ref.intersect(origins, directions, tmin, tmax)


def mitsuba_timer(ref: MitsubaReference, origins, directions, tmin=0.0, tmax=np.inf, *,
                  resident: bool = False, coherent: bool = False):
    """A no-argument callable tracing the rays through Mitsuba, evaluated and synchronised.

    resident=False: ``ref.intersect`` (numpy in, Hits out, like the other engines' calls);
    resident=True: the rays are uploaded once, outside the timed call, and only the query itself
    is timed, as for rays a renderer already holds on the device.
    """
    if not resident:
        return lambda: ref.intersect(origins, directions, tmin, tmax, coherent)
    ray = ref.device_rays(origins, directions, tmin, tmax)
    return lambda: ref.trace(ray, coherent)


def gridrt_timer(query, origins, directions, tmin=0.0, tmax=np.inf, mode: str = "first"):
    """A no-argument callable: ``gridrt.HitQuery.run`` on the rays (numpy in, Hits out; the
    results come back to numpy, so the device work is finished when it returns)."""
    return lambda: query.run(origins, directions, tmin, tmax, mode)
