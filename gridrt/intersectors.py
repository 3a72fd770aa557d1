"""Ray/triangle routines on Dr.Jit arrays, registered by name in ``INTERSECTORS``.

Each entry is an ``Intersector(prepare, test)``: ``prepare(o, d)`` gives the per-ray state (the
ray itself, or the watertight test's shear), and ``test(ray, v0, v1, v2, tmin, tmax)`` returns
``(hit, t, u, v)``: hit mask, distance in units of the direction, and barycentrics with
``p = (1-u-v) v0 + u v1 + v v2``. Triangles are two-sided; edges and vertices count as inside; a
hit needs ``tmin <= t <= tmax``. ``get(name)`` is the one way to look a routine up: an unknown name
is an error, never a fall-back.

* ``classic``: ray/plane, then the inside-outside test on each edge: the test of the paper's
  RT(GPU) and RT(GPU-ml).
* ``moller``: Möller–Trumbore barycentric test (the paper's "ii" versions): fewer operations.
* ``watertight``: Woop, Benthin and Wald (2013): edge functions in a ray-aligned sheared frame,
  recomputed in double precision when one is exactly zero, so rays through shared edges and
  vertices never fall through. Its t comes from the triangle's plane, in double precision (see
  ``plane_t``): exact where the true distance is representable (a hit on an axis-aligned plane
  at z = 0 from z = -100 is t = 100), and otherwise the float64 value rounded once.
"""
from __future__ import annotations

from typing import Callable, NamedTuple

import drjit as dr


class WatertightRay:
    """Per-ray constants of the watertight test: axis permutation and shear."""

    def __init__(self, o, d):
        ad = dr.abs(d)
        kz = dr.select((ad.x >= ad.y) & (ad.x >= ad.z), 0, dr.select(ad.y >= ad.z, 1, 2))
        kx = dr.select(kz == 2, 0, kz + 1)
        ky = dr.select(kx == 2, 0, kx + 1)
        dz = _pick(d, kz)
        # Swapping kx and ky for a negative dz keeps the winding, so U, V, W keep their meaning.
        swap = dz < 0
        kx, ky = dr.select(swap, ky, kx), dr.select(swap, kx, ky)
        self.o, self.kx, self.ky, self.kz = o, kx, ky, kz
        V64 = dr.float64_array_t(type(o))
        self.o64, self.d64 = V64(o), V64(d)
        self.sx = _pick(d, kx) / dz
        self.sy = _pick(d, ky) / dz
        self.sz = 1.0 / dz


def _pick(v, k):
    return dr.select(k == 0, v.x, dr.select(k == 1, v.y, v.z))


class PlainRay(NamedTuple):
    o: object
    d: object


def moller(ray: PlainRay, v0, v1, v2, tmin, tmax):
    o, d = ray
    e1, e2 = v1 - v0, v2 - v0
    p = dr.cross(d, e2)
    det = dr.dot(e1, p)
    inv = dr.rcp(det)
    s = o - v0
    u = dr.dot(s, p) * inv
    q = dr.cross(s, e1)
    v = dr.dot(d, q) * inv
    t = dr.dot(e2, q) * inv
    hit = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= tmin) & (t <= tmax)
    return hit, t, u, v


def classic(ray: PlainRay, v0, v1, v2, tmin, tmax):
    o, d = ray
    e1, e2 = v1 - v0, v2 - v0
    n = dr.cross(e1, e2)
    denom = dr.dot(n, d)
    t = dr.dot(n, v0 - o) / denom
    p = o + t * d
    # Inside-outside: p lies left of every edge, seen along the normal.
    c0 = dr.dot(dr.cross(e1, p - v0), n)          # v * |n|^2
    c1 = dr.dot(dr.cross(v2 - v1, p - v1), n)     # (1-u-v) * |n|^2
    c2 = dr.dot(dr.cross(v0 - v2, p - v2), n)     # u * |n|^2
    hit = (denom != 0) & (c0 >= 0) & (c1 >= 0) & (c2 >= 0) & (t >= tmin) & (t <= tmax)
    inv_nn = dr.rcp(dr.squared_norm(n))
    return hit, t, c2 * inv_nn, c0 * inv_nn


@dr.syntax
def watertight(ray: WatertightRay, v0, v1, v2, tmin, tmax):
    a, b, c = v0 - ray.o, v1 - ray.o, v2 - ray.o
    az, bz, cz = _pick(a, ray.kz), _pick(b, ray.kz), _pick(c, ray.kz)
    ax, ay = _pick(a, ray.kx) - ray.sx * az, _pick(a, ray.ky) - ray.sy * az
    bx, by = _pick(b, ray.kx) - ray.sx * bz, _pick(b, ray.ky) - ray.sy * bz
    cx, cy = _pick(c, ray.kx) - ray.sx * cz, _pick(c, ray.ky) - ray.sy * cz
    uu = cx * by - cy * bx
    vv = ax * cy - ay * cx
    ww = bx * ay - by * ax
    Float = type(uu)
    if dr.hint(dr.type_v(Float) != dr.VarType.Float64, mode="scalar"):
        # An exactly-zero edge function is ambiguous in single precision: redo it in double.
        F64 = dr.float64_array_t(Float)
        # A branch, not a select: a packet or a warp skips the double arithmetic unless one of
        # its lanes needs it (rare), where a select would compute it on every test.
        redo = (uu == 0) | (vv == 0) | (ww == 0)
        if redo:
            uu = Float(F64(cx) * F64(by) - F64(cy) * F64(bx))
            vv = Float(F64(ax) * F64(cy) - F64(ay) * F64(cx))
            ww = Float(F64(bx) * F64(ay) - F64(by) * F64(ax))
    outside = ((uu < 0) | (vv < 0) | (ww < 0)) & ((uu > 0) | (vv > 0) | (ww > 0))
    det = uu + vv + ww
    inv = dr.rcp(det)
    inside = ~outside & (det != 0)
    # The double-precision t only where the ray meets the triangle (a branch a SIMD packet or a
    # warp skips when none of its lanes does); inf elsewhere.
    t = Float(dr.inf)
    if inside:
        t = plane_t(ray.o64, ray.d64, v0, v1, v2, Float)
    hit = inside & (t >= tmin) & (t <= tmax)
    return hit, t, vv * inv, ww * inv


def plane_t(o64, d64, v0, v1, v2, Float):
    """t of the ray (o64, d64 in double) in the plane of (v0, v1, v2): n.(v0 - o) / n.d, in double,
    rounded once to ``Float``.

    Woop's t, the edge functions' weighted sum of the vertices' sheared depths, is not exact even
    where the answer is representable: on an axis-aligned plane its three products round apart.
    The plane's, in double, carries a relative error of a few 2^-53, far below half an ulp of
    single precision: a representable t comes out exact (any axis-aligned plane, any direction),
    and any other rounds to within one ulp of the float64 value.
    """
    V64 = type(o64)
    p0 = V64(v0)
    n = dr.cross(V64(v1) - p0, V64(v2) - p0)
    return Float(dr.dot(n, p0 - o64) / dr.dot(n, d64))


class Intersector(NamedTuple):
    prepare: Callable   # (o, d) -> per-ray state
    test: Callable      # (state, v0, v1, v2, tmin, tmax) -> (hit, t, u, v)


INTERSECTORS = {
    "classic": Intersector(PlainRay, classic),
    "moller": Intersector(PlainRay, moller),
    "watertight": Intersector(WatertightRay, watertight),
}
NAMES = tuple(INTERSECTORS)
DEFAULT = "watertight"
"""What ``gridrt.intersect`` and ``HitQuery`` use unless told: rays through shared edges and
vertices never fall through (the renderer's variants keep the paper's routines)."""


def get(name) -> Intersector:
    """The registered routine of ``name``; ValueError naming the choices for anything else."""
    try:
        return INTERSECTORS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown intersector {name!r}; choose one of {', '.join(NAMES)}") from None
