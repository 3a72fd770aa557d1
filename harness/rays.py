"""Deterministic ray sets for hit tests and benchmarks: numpy float32 (R, 3) origins and directions.

Every generator takes a seed and returns the same rays for the same arguments on every machine
(numpy's PCG64 stream, float64 arithmetic, one rounding to float32 at the end).
"""
from __future__ import annotations

import dataclasses

import numpy as np


def _box(scene_bounds) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) float64 (3,) from a (lo, hi) pair, a Scene (its ``bounds()``) or (vertices, faces)."""
    if hasattr(scene_bounds, "bounds"):
        lo, hi = scene_bounds.bounds()
    elif hasattr(scene_bounds, "vertices"):
        used = np.asarray(scene_bounds.vertices)[np.unique(scene_bounds.faces)]
        lo, hi = used.min(axis=0), used.max(axis=0)
    else:
        a, b = scene_bounds
        a, b = np.asarray(a), np.asarray(b)
        if a.shape == (3,) and b.shape == (3,):
            lo, hi = a, b
        else:  # (vertices, faces)
            used = np.asarray(a, np.float64).reshape(-1, 3)[np.unique(np.asarray(b))]
            lo, hi = used.min(axis=0), used.max(axis=0)
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    if lo.shape != (3,) or hi.shape != (3,) or np.any(hi < lo) or not np.all(np.isfinite([lo, hi])):
        raise ValueError(f"scene bounds must be two finite (3,) corners lo <= hi, got {lo} and {hi}")
    return lo, hi


def random_rays(scene_bounds, n: int, seed: int = 0, *, outside: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """n rays around a box: origins (n, 3) and non-unit directions (n, 3), float32.

    scene_bounds: (lo, hi) corners, a Scene or a (vertices, faces) pair. The mix (shuffled):

    * origins: 40% uniform inside the box, 5% exactly on one of its faces, 55% outside it, in the
      box grown by ``outside`` times its extent (at least one coordinate beyond the box);
    * directions: 35% uniform on the sphere; 25% aimed at a uniform point inside the box (so rays
      from outside hit something); 20% with one exact zero component and 10% with two (the ray is
      then axis-parallel), each zero +0.0 or -0.0 at random; 10% with one component tiny
      (about 1e-30 of the others), whose reciprocal overflows float32;
    * lengths: 10^U(-2, 2), so t is never in units of a unit direction by accident.
    """
    n = int(n)
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    lo, hi = _box(scene_bounds)
    rng = np.random.default_rng(seed)
    ext = np.maximum(hi - lo, 1e-6 * max(1.0, float(np.abs([lo, hi]).max())))
    centre = 0.5 * (lo + hi)

    # Origins.
    kind = rng.choice(3, size=n, p=[0.40, 0.05, 0.55])
    o = lo + rng.random((n, 3)) * ext
    face = kind == 1
    axis = rng.integers(0, 3, n)
    side = rng.integers(0, 2, n)
    o[face, axis[face]] = np.where(side[face] == 0, lo[axis[face]], hi[axis[face]])
    out = kind == 2
    big = centre + (rng.random((n, 3)) - 0.5) * ext * (1.0 + 2.0 * outside)
    # Push one coordinate beyond the box so that the point is outside for sure.
    push = lo[axis] - (0.01 + outside * rng.random(n)) * ext[axis]
    push = np.where(side == 0, push, hi[axis] + (0.01 + outside * rng.random(n)) * ext[axis])
    big[np.arange(n), axis] = push
    o[out] = big[out]

    # Directions.
    dkind = rng.choice(5, size=n, p=[0.35, 0.25, 0.20, 0.10, 0.10])
    d = rng.standard_normal((n, 3))
    target = lo + rng.random((n, 3)) * ext
    aimed = dkind == 1
    d[aimed] = target[aimed] - o[aimed]
    zero_sign = np.where(rng.integers(0, 2, (n, 3)) == 0, 0.0, -0.0)
    one = dkind == 2
    za = rng.integers(0, 3, n)
    d[one, za[one]] = zero_sign[one, za[one]]
    two = dkind == 3
    keep = rng.integers(0, 3, n)
    for a in range(3):
        sel = two & (keep != a)
        d[sel, a] = zero_sign[sel, a]
    tiny = dkind == 4
    d[tiny, za[tiny]] = np.sign(d[tiny, za[tiny]]) * 1e-30 * np.linalg.norm(d[tiny], axis=1)
    # Guard against an all-zero direction (a standard normal is never exactly 0, but be sure).
    d[np.linalg.norm(d, axis=1) == 0] = [1.0, 0.0, 0.0]
    # Dividing by a positive length keeps the sign of every zero.
    length = 10.0 ** rng.uniform(-2.0, 2.0, (n, 1))
    d = d / np.linalg.norm(d, axis=1, keepdims=True) * length
    return np.ascontiguousarray(o, np.float32), np.ascontiguousarray(d, np.float32)


def axis_rays(scene_bounds, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """n axis-parallel rays (n, 3) float32: direction ±e_k (other components +0.0 or -0.0), unit
    or not, from origins inside the box or just outside one of its faces."""
    lo, hi = _box(scene_bounds)
    rng = np.random.default_rng(seed)
    ext = np.maximum(hi - lo, 1e-6)
    n = int(n)
    axis = rng.integers(0, 3, n)
    sign = np.where(rng.integers(0, 2, n) == 0, 1.0, -1.0)
    o = lo + rng.random((n, 3)) * ext
    start_out = rng.random(n) < 0.5
    # Origins outside start behind the face the ray enters through.
    before = np.where(sign > 0, lo[axis] - 0.25 * ext[axis], hi[axis] + 0.25 * ext[axis])
    o[np.arange(n)[start_out], axis[start_out]] = before[start_out]
    d = np.where(rng.integers(0, 2, (n, 3)) == 0, 0.0, -0.0)
    d[np.arange(n), axis] = sign * 10.0 ** rng.uniform(-1.0, 1.0, n)
    return np.ascontiguousarray(o, np.float32), np.ascontiguousarray(d, np.float32)


def primary_rays(camera, spp: int = 1, width: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A camera's primary rays (H*W*spp^2, 3) float32: ``Camera.primary_rays`` (row-major).

    camera: a ``gridrt.Camera`` or a Scene (its camera). ``width`` resizes the image, keeping the
    camera's aspect ratio (height rounded, at least 1).
    """
    cam = getattr(camera, "camera", camera)
    if width is not None:
        width = int(width)
        if width <= 0:
            raise ValueError(f"width must be positive, got {width}")
        height = max(1, int(round(width * cam.height / cam.width)))
        cam = dataclasses.replace(cam, width=width, height=height)
    return cam.primary_rays(spp)


def aimed_rays(vertices, faces, n: int, seed: int = 0, *, distance: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """n rays (n, 3) float32 from outside the mesh's box towards uniform points on random triangles.

    Origins lie on a sphere of ``distance`` box diagonals around the box centre; the direction is
    the target minus the origin (non-unit), so t is about 1 at the aimed point, unless something
    closer is in the way.
    """
    V, F, rng, n, tri = _targets(vertices, faces, n, seed)
    a, b = rng.random(n), rng.random(n)
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    p = (1 - a - b)[:, None] * V[F[tri, 0]] + a[:, None] * V[F[tri, 1]] + b[:, None] * V[F[tri, 2]]
    o = _around(V, F, n, rng, distance)
    return np.ascontiguousarray(o, np.float32), np.ascontiguousarray(p - o, np.float32)


def _targets(vertices, faces, n: int, seed: int):
    """(V float64, F int64, rng, n, tri): the mesh, the generator, and n random triangle indices."""
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64)
    rng = np.random.default_rng(seed)
    n = int(n)
    return V, F, rng, n, rng.integers(0, len(F), n)


def _around(V, F, n: int, rng, distance: float) -> np.ndarray:
    """(n, 3) points uniform on a sphere of ``distance`` box diagonals around the mesh's box centre."""
    lo, hi = _box((V, F))
    centre, diag = 0.5 * (lo + hi), float(np.linalg.norm(hi - lo)) or 1.0
    s = rng.standard_normal((n, 3))
    s /= np.linalg.norm(s, axis=1, keepdims=True)
    return centre + distance * diag * s


def edge_rays(vertices, faces, n: int, seed: int = 0, *, distance: float = 2.0,
              origins=None) -> tuple[np.ndarray, np.ndarray]:
    """n rays (n, 3) float32 aimed at points on triangle edges (80%) and at vertices (20%).

    These are the rays a non-watertight intersector lets through a closed mesh. Origins as in
    ``aimed_rays``, or the given (n, 3) ``origins`` (say, points inside a closed mesh: from there
    every ray must hit, whereas a ray from outside may pass a silhouette edge on the outside).
    """
    V, F, rng, n, tri = _targets(vertices, faces, n, seed)
    k = rng.integers(0, 3, n)
    a, b = V[F[tri, k]], V[F[tri, (k + 1) % 3]]
    w = rng.random(n)[:, None]
    w[rng.random(n) < 0.2] = 0.0          # a vertex
    p = (1 - w) * a + w * b
    o = _around(V, F, n, rng, distance)
    if origins is not None:
        o = np.asarray(origins, np.float64).reshape(n, 3)
    return np.ascontiguousarray(o, np.float32), np.ascontiguousarray(p - o, np.float32)


def nonfinite_rays(n: int, seed: int = 0, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """n rays (n, 3) float32 each with at least one NaN or ±Inf in its origin or direction.

    These must all miss."""
    rng = np.random.default_rng(seed)
    n = int(n)
    o = (rng.standard_normal((n, 3)) * scale).astype(np.float32)
    d = rng.standard_normal((n, 3)).astype(np.float32)
    bad = np.array([np.nan, np.inf, -np.inf], np.float32)
    which = rng.integers(0, 2, n)             # origin or direction
    comp = rng.integers(0, 3, n)
    val = bad[rng.integers(0, 3, n)]
    rows = np.arange(n)
    o[rows[which == 0], comp[which == 0]] = val[which == 0]
    d[rows[which == 1], comp[which == 1]] = val[which == 1]
    return o, d


def random_soup(n: int, seed: int = 0, *, size: float = 0.1, lo=(0.0, 0.0, 0.0), hi=(1.0, 1.0, 1.0),
                special: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """A triangle soup to shoot the rays above at: vertices (3n', 3) float32, faces (n', 3) int32.

    n triangles with centres uniform in the box [lo, hi] and corners within about ``size`` (of the
    box's extent) of their centre. With ``special`` the soup also holds the cases a grid gets
    wrong first (about 10% more triangles): triangles spanning the whole box, triangles lying
    exactly in axis planes through the box (on cell boundaries of power-of-two grids), sliver and
    zero-area triangles, and pairs sharing an edge.
    """
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    ext = hi - lo
    n = int(n)
    c = lo + rng.random((n, 1, 3)) * ext
    tris = [c + size * ext * rng.standard_normal((n, 3, 3)) / 2.0]
    if special:
        k = max(1, n // 40)
        # Big triangles crossing the box.
        tris.append(lo + rng.random((k, 3, 3)) * ext)
        # Axis-aligned triangles in the planes x, y or z = lo + (i/4) ext.
        p = lo + rng.random((k, 3, 3)) * ext
        axis = rng.integers(0, 3, k)
        p[np.arange(k), :, axis] = (lo[axis] + ext[axis] * rng.integers(0, 5, k) / 4.0)[:, None]
        tris.append(p)
        # Slivers (one corner almost on the opposite edge) and zero-area triangles.
        a, b = lo + rng.random((k, 3)) * ext, lo + rng.random((k, 3)) * ext
        w = rng.random((k, 1))
        sliver = (1 - w) * a + w * b + 1e-4 * ext * rng.standard_normal((k, 3))
        tris.append(np.stack([a, b, sliver], axis=1))
        tris.append(np.stack([a, b, (1 - w) * a + w * b], axis=1))
        tris.append(np.stack([a, a, b], axis=1))
        # Quads split along a diagonal: the two halves share an edge.
        q0 = lo + rng.random((k, 3)) * ext
        ea, eb = size * ext * rng.standard_normal((2, k, 3))
        tris.append(np.stack([q0, q0 + ea, q0 + ea + eb], axis=1))
        tris.append(np.stack([q0, q0 + ea + eb, q0 + eb], axis=1))
    tri = np.concatenate(tris).astype(np.float32)
    return tri.reshape(-1, 3), np.arange(3 * len(tri), dtype=np.int32).reshape(-1, 3)
