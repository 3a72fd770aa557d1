"""``RayMeshIntersector``: gridrt's watertight grid queries behind trimesh's ray interface.

    mesh.ray = gridrt.trimesh.RayMeshIntersector(mesh)
    index_tri, index_ray, locations = mesh.ray.intersects_id(origins, directions, return_locations=True)

The methods, arguments, shapes and dtypes are those of ``trimesh.ray.ray_pyembree.
RayMeshIntersector``. Rays run forward from their origins (t >= 0). A ray that crosses the surface
at a shared edge or vertex, where the watertight test hits every triangle meeting there, counts
one hit there: hits of one ray closer than ``SAME_CROSSING`` (relative) whose triangles face the
ray alike (the sign of normal . direction) are one crossing, reported on the first triangle
found. Where they face it both ways (a ray touching a ridge or a silhouette) it enters and leaves
at once: two hits, so that counting crossings still tells inside from outside.
trimesh itself is imported only by ``contains_points`` (its parity test).
"""
from __future__ import annotations

import numpy as np

from . import intersectors
from .query import HitQuery
from .traverse import SAME_CROSSING


ON_EDGE = 1e-5
"""A hit this close (in barycentric terms) to an edge of its triangle may be a shared edge's or
vertex's, with triangles around it the float32 test did not report (``_one_per_crossing``)."""
NEIGHBOURS = 1e-4
"""Hits closer than this (relative to t) on triangles that share a vertex are one place (see
``_one_per_crossing``)."""


class RayMeshIntersector:
    """Ray queries on a trimesh ``Trimesh`` (anything with ``vertices``, ``faces`` and ``bounds``).

    intersector, grid, backend, precision: as for ``gridrt.HitQuery``. The grid is built on first
    use and again when the mesh changes (trimesh's hash of it).
    """

    def __init__(self, mesh, intersector=intersectors.DEFAULT, grid="auto", backend=None, precision="fp32"):
        self.mesh = mesh
        self._options = {"intersector": intersector, "grid": grid, "backend": backend, "precision": precision}
        self._query, self._built_for = None, None

    @property
    def query(self) -> HitQuery:
        key = self.mesh.__hash__()
        if self._query is None or key != self._built_for:
            self._query = HitQuery((np.asarray(self.mesh.vertices), np.asarray(self.mesh.faces)), **self._options)
            self._built_for = key
        return self._query

    @staticmethod
    def _rays(ray_origins, ray_directions):
        o = np.asarray(ray_origins, dtype=np.float64)
        d = np.asarray(ray_directions, dtype=np.float64)
        if o.shape != d.shape:
            raise ValueError(f"ray_origins {o.shape} and ray_directions {d.shape} must have the same shape")
        for name, a in (("ray_origins", o), ("ray_directions", d)):
            if a.ndim != 2 or a.shape[1] != 3:
                raise ValueError(f"{name} must have shape (n, 3), got {a.shape}")
        return o, d

    def intersects_first(self, ray_origins, ray_directions, **kwargs) -> np.ndarray:
        """(n,) int64: the first triangle each ray hits, -1 where it hits none."""
        o, d = self._rays(ray_origins, ray_directions)
        return self.query.run(o, d).tri.astype(np.int64)

    def intersects_any(self, ray_origins, ray_directions, **kwargs) -> np.ndarray:
        """(n,) bool: whether each ray hits the mesh."""
        o, d = self._rays(ray_origins, ray_directions)
        return self.query.run(o, d, mode="any").hit

    def intersects_id(self, ray_origins, ray_directions, multiple_hits=True, max_hits=100, return_locations=False,
                      **kwargs):
        """index_tri (m,) int64, index_ray (m,) int64 [, locations (m, 3) float64]: the hits, ray
        by ray in order along each ray; with multiple_hits, up to max_hits crossings a ray, else
        its first hit only."""
        o, d = self._rays(ray_origins, ray_directions)
        if isinstance(max_hits, (bool, np.bool_)) or not isinstance(max_hits, (int, np.integer)) or max_hits < 1:
            raise ValueError(f"max_hits must be an integer >= 1, got {max_hits!r}")
        if not multiple_hits:
            h = self.query.run(o, d, points=return_locations)
            rays = np.flatnonzero(h.hit)
            out = (h.tri[rays].astype(np.int64), rays.astype(np.int64))
            return out + (h.point[rays].astype(np.float64),) if return_locations else out
        tri, t, point = self._crossings(o, d, int(max_hits), return_locations)
        keep = tri >= 0
        rays = np.nonzero(keep)[0].astype(np.int64)
        out = (tri[keep].astype(np.int64), rays)
        return out + (point[keep].astype(np.float64),) if return_locations else out

    def intersects_location(self, ray_origins, ray_directions, **kwargs):
        """locations (m, 3) float64, index_ray (m,) int64, index_tri (m,) int64."""
        index_tri, index_ray, locations = self.intersects_id(ray_origins, ray_directions, return_locations=True,
                                                             **kwargs)
        return locations, index_ray, index_tri

    def contains_points(self, points) -> np.ndarray:
        """(n,) bool: whether each point lies inside the (closed) mesh, by trimesh's parity test
        on this intersector's crossings."""
        from trimesh.ray.ray_util import contains_points
        return contains_points(self, points)

    def _crossings(self, o, d, max_hits, locations):
        """(n, max_hits) triangle ids (-1 padded), t and (n, max_hits, 3) points (or None) of
        each ray's closest max_hits crossings, one per crossing."""
        q = self.query
        V, F = np.asarray(self.mesh.vertices), np.asarray(self.mesh.faces)
        fans = _fans(F, len(V))
        # A crossing at an edge or vertex takes a slot per triangle meeting there: ask for room to
        # spare, and again with more for the rays that filled it before max_hits crossings.
        room = 2 * max_hits + 4
        tri = np.full((len(o), max_hits), -1, np.int32)
        t = np.full((len(o), max_hits), np.inf)
        point = np.zeros((len(o), max_hits, 3)) if locations else None
        todo = np.arange(len(o))
        while len(todo):
            h = q.run(o[todo], d[todo], mode="all", max_hits=room, points=locations)
            times = _one_per_crossing(V, F, o[todo], d[todo], h.tri, h.t, h.u, h.v, fans)
            end = np.cumsum(times, axis=1)
            for twice in (0, 1):        # an entry standing for two crossings fills two slots
                rank = end - times + twice
                rows, cols = np.nonzero((times > twice) & (rank < max_hits))
                tri[todo[rows], rank[rows, cols]] = h.tri[rows, cols]
                t[todo[rows], rank[rows, cols]] = h.t[rows, cols]
                if locations:
                    point[todo[rows], rank[rows, cols]] = h.point[rows, cols]
            short = (h.count > room) & (end[:, -1] < max_hits)
            todo, room = todo[short], 2 * room
        return tri, t, point


def _one_per_crossing(V, F, o, d, tri, t, u, v, fans):
    """(n, k) int: how many crossings each hit stands for (0, 1 or 2), hits sorted by t per ray
    (tri -1 padded).

    Hits of a ray within SAME_CROSSING of each other, or within NEIGHBOURS on triangles sharing a
    vertex (a ray grazing a vertex meets its triangles' planes a little apart), are one place on
    the surface: a shared edge or vertex, where the triangles meeting there are hit (all of them,
    or near a vertex some: the float32 test only promises one). A place hit once within ``ON_EDGE``
    (barycentric) of an edge may be one too. How often the ray crosses the surface at such a place
    is counted in float64 over every triangle around it (``_crossed``), the ray moved sideways by a
    millionth of their size where even float64 cannot tell on which side of an edge it passes:
    one crossing through an edge or a vertex, two or none at a ridge it touches. None becomes two,
    entering and leaving (one hit twice if it was the only one), so that a ray touching the
    surface still hits it. u, v: the hits' barycentrics; fans: the faces around each vertex
    (``_fans``).
    """
    valid = tri >= 0
    corners = F[np.maximum(tri, 0)]                                     # (n, k, 3)
    touching = (corners[:, 1:, :, None] == corners[:, :-1, None, :]).any(axis=(2, 3))
    with np.errstate(invalid="ignore"):
        gap = t[:, 1:] - t[:, :-1]
        near = np.zeros(t.shape, bool)
        near[:, 1:] = valid[:, 1:] & ((gap <= SAME_CROSSING * np.abs(t[:, 1:])) |
                                      (touching & (gap <= NEIGHBOURS * np.abs(t[:, 1:]))))
    keep = (valid & ~near).astype(np.int64)
    start, faces = fans
    on_edge = np.minimum(np.minimum(u, v), 1 - u - v) <= ON_EDGE
    for r, c in zip(*np.nonzero((keep > 0) & (np.roll(near, -1, axis=1) | on_edge))):   # places to look at
        end = c + 1
        while end < t.shape[1] and near[r, end]:
            end += 1
        verts = np.unique(F[tri[r, c:end]])
        cand = np.unique(np.concatenate([faces[start[v]:start[v + 1]] for v in verts]))
        p = V[F[cand]].astype(np.float64)
        size = np.linalg.norm(p[:, 1] - p[:, 0], axis=1).max()
        lo, hi = t[r, c] * (1 - NEIGHBOURS), t[r, end - 1] * (1 + NEIGHBOURS)
        crossings = _crossed(p, o[r], d[r], lo, hi)
        if crossings is None:          # through an edge or vertex in float64 too: move it sideways
            side = np.cross(d[r], [0.5377, 0.1832, -0.8229])
            crossings = _crossed(p, o[r] + 1e-6 * size * side / np.linalg.norm(side), d[r], lo, hi) or 0
        if crossings == 0 and end - c == 1:
            keep[r, c] = 2
        else:
            keep[r, c:end] = np.arange(end - c) < (crossings or 2)
    return keep


def _crossed(p, o, d, lo, hi):
    """How many of the triangles p (m, 3, 3) the ray (o, d) crosses at t in [lo, hi], in float64
    (Möller-Trumbore); None when it passes within rounding (1e-9, barycentric) of an edge or
    vertex of one of them."""
    o, d = np.asarray(o, np.float64), np.asarray(d, np.float64)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    q = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, q)
    s = o - p[:, 0]
    r = np.cross(s, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b, t = np.einsum("ij,ij->i", s, q) / det, r @ d / det, np.einsum("ij,ij->i", e2, r) / det
        least = np.minimum(np.minimum(a, b), 1 - a - b)
    there = (t >= lo) & (t <= hi)
    if np.any(there & (np.abs(least) <= 1e-9)):       # within float64 rounding of an edge
        return None
    return int(np.count_nonzero(there & (least > 0)))


def _fans(F, vertices: int):
    """(start (V + 1,), faces): the faces around vertex i are faces[start[i]:start[i + 1]]."""
    flat = np.asarray(F).ravel()
    order = np.argsort(flat, kind="stable")
    return np.searchsorted(flat[order], np.arange(vertices + 1)), order // 3
