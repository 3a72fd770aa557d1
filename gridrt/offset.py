"""Where a secondary ray starts: off the surface by a few units in the last place of the hit point.

After Wächter and Binder, "A Fast and Robust Method for Avoiding Self-Intersection" (Ray Tracing
Gems, 2019), as pbrt-v4 and the OptiX samples do: the origin moves along the geometric normal by
``OFFSET_ULPS`` float spacings, component by component. The spacing of component i is that of the
largest |coordinate i| among the triangle's three corners, or of the triangle's size if that is
larger (``magnitude``): the hit point ``p = b0 v0 + b1 v1 + b2 v2`` carries a rounding error of
that order (a point near 0 on a triangle from -1 to 1 is as uncertain as the corners, which
Wächter and Binder's fixed offset near the origin stands in for). Nothing is absolute, so the
offset scales with the scene and with its distance from the origin alike. The model is
docs/whitted.md (``offset(p)``).

``origin(p, ng, magnitude, direction)`` works on Dr.Jit arrays; ``origin_np`` is its numpy twin
(the ablation's acne count spawns rays as the renderer does).
"""
from __future__ import annotations

import drjit as dr
import numpy as np

OFFSET_ULPS = 64
"""Float spacings the origin moves along each component of the geometric normal."""

SPACING_BITS = 23
"""The spacings are float32's (2^-23 of the binade) in every precision: scene coordinates are
float32, and an fp64 offset 2^29 times smaller lets shadow rays from smooth-shaded facets clip the
neighbouring facet (the shadow terminator) where fp32 and the reference do not: fp64 renders the
same model more precisely, not a different one."""

MIN_MAGNITUDE = 2.0 ** -63
"""Magnitudes below this count as this (a coordinate of exactly 0 still gets a normal offset)."""

_EXPONENT_MASKS = {32: 0x7F800000, 64: 0x7FF0000000000000}


def _mask(bits: int) -> int:
    if bits not in _EXPONENT_MASKS:
        raise ValueError(f"ray offsets need fp32 or fp64 arithmetic, got {bits}-bit floats")
    return _EXPONENT_MASKS[bits]


def spacing(magnitude):
    """Float32 spacing in the binade of ``magnitude`` (Dr.Jit float array or Vec3, fp32 or fp64),
    2^(floor(log2 magnitude) - 23), computed in the array's own type."""
    mask = _mask(64 if dr.type_v(magnitude) == dr.VarType.Float64 else 32)
    I = dr.int_array_t(type(magnitude))
    bits = dr.reinterpret_array(I, dr.maximum(magnitude, MIN_MAGNITUDE)) & mask
    power = dr.reinterpret_array(type(magnitude), bits)
    return power * (2.0 ** -SPACING_BITS)


def magnitude(v0, v1, v2):
    """The scale of a triangle's hit points, per component (Vec3): the largest |coordinate| of its
    corners, and at least the triangle's size (its largest extent along any axis).

    The first bounds the rounding of ``p`` and of ``v - o`` in an intersector; the second that of
    the other components that an intersector mixes in (the watertight test shears them into each
    other), which matters where a coordinate is 0 or near it.
    """
    lo = dr.minimum(dr.minimum(v0, v1), v2)
    hi = dr.maximum(dr.maximum(v0, v1), v2)
    return dr.maximum(dr.maximum(dr.abs(lo), dr.abs(hi)), dr.max(hi - lo))


def magnitude_np(v0, v1, v2):
    """numpy ``magnitude``: corners (R, 3) each; returns (R, 3)."""
    lo, hi = np.minimum(np.minimum(v0, v1), v2), np.maximum(np.maximum(v0, v1), v2)
    return np.maximum(np.maximum(np.abs(lo), np.abs(hi)), np.max(hi - lo, axis=1, keepdims=True))


def origin(p, ng, mag, direction):
    """Origin of a ray leaving hit point p (Vec3) in ``direction``: p moved ``OFFSET_ULPS``
    spacings of ``mag`` (``magnitude`` of the triangle) along the unit geometric normal ``ng``, to
    the side ``direction`` points into."""
    side = dr.select(dr.dot(ng, direction) >= 0, OFFSET_ULPS, -OFFSET_ULPS)
    return p + ng * (spacing(mag) * side)


def origin_np(p, ng, mag, direction):
    """numpy ``origin``: p, ng, mag, direction (R, 3) float32 or float64; returns (R, 3) of p's dtype."""
    dt = np.dtype(p.dtype)
    I = np.int64 if dt.itemsize == 8 else np.int32
    m = np.maximum(np.asarray(mag, dt), dt.type(MIN_MAGNITUDE))
    step = (m.view(I) & I(_mask(dt.itemsize * 8))).view(dt) * dt.type(2.0 ** -SPACING_BITS)
    side = np.where(np.einsum("ij,ij->i", ng, direction) >= 0, OFFSET_ULPS, -OFFSET_ULPS).astype(dt)
    return p + ng * (step * side[:, None])
