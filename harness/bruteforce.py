"""Reference ray/triangle hits by brute force: every ray against every triangle, in float64.

This is the ground truth that ``gridrt.intersect`` and Embree are checked against, so it favours
being obviously right over being fast; it is still fast enough for 10^5 rays x 10^4 triangles in
seconds, because the bulk of the work is matrix products.

The inside test uses Plücker edge functions. For a ray (o, d) and a directed edge a -> b,

    E(a, b) = d . ((a - o) x (b - o)) = d . (a x b) + (b - a) . (o x d),

which is twice the signed area of the triangle (p, a, b) seen along d, p being the ray's point in
the triangle's plane. A triangle (v0, v1, v2) is hit when E(v1, v2), E(v2, v0), E(v0, v1) share a
sign; zeros count as inside, so edges and vertices are inclusive. Each undirected edge of the mesh
is evaluated once, in one canonical direction, and the opposite direction is its exact negation.
Two triangles that share an edge therefore see the same value with opposite signs, and a ray
through a shared edge hits at least one of them: the reference is watertight on any mesh whose
triangles share vertices (vertices with equal coordinates are merged first, so soups count too).

Barycentrics follow gridrt's convention, ``p = (1-u-v) v0 + u v1 + v v2``:
``u = E(v2, v0) / S``, ``v = E(v0, v1) / S`` with ``S`` the sum of the three. The distance comes
from the plane, ``t = n . (v0 - o) / n . d`` with ``n = (v1 - v0) x (v2 - v0)``, in units of the
direction's length. A ray parallel to the plane (``n . d == 0``), a degenerate triangle (``n == 0``)
and a ray with a NaN or Inf component never hit. A hit counts when ``tmin <= t <= tmax``.

Besides the hits, each ray carries two numbers that let tests tell real disagreements from ties:
``t2``, the second-smallest hit distance (a different triangle at the same t means the closest
triangle is ambiguous), and ``near_t``, the smallest t at which some triangle's hit-or-miss status
would flip under a perturbation of ``edge_eps / cos θ`` in barycentric terms (θ the angle of
incidence: a float32 intersector's barycentrics err in proportion to 1 / cos θ; in terms of the
edge functions, ``|E| < edge_eps |n| |d|``) or of ``1e-6`` relative at ``tmin``/``tmax`` (grazing
an edge, or touching a bound).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MODES = ("first", "any", "all")

# Relative width of the band around tmin/tmax inside which a hit counts as touching a bound.
_BOUND_REL = 1e-6


@dataclass
class ReferenceHits:
    """Brute-force hits of R rays; the fields of ``gridrt.Hits`` in float64, plus tie information.

    hit (R,) bool; tri (R,) int32 (-1 on a miss); t (R,) float64 (inf on a miss); u, v (R,) float64
    barycentrics (0 on a miss). With mode 'all', t/tri/u/v are (R, max_hits) sorted by t, padded
    with inf/-1/0; ``count`` (R,) int32 is the number of entries filled (at most max_hits) and
    ``total`` (R,) int32 the number of hits before truncation. In the other modes count and total
    are None. For every mode: ``t2`` (R,) float64 is the second-smallest hit t (inf with fewer than
    two hits) and ``near_t`` (R,) float64 the smallest t of a near-edge or near-bound triangle
    (inf when there is none); see the module docstring.
    """
    hit: np.ndarray
    t: np.ndarray
    tri: np.ndarray
    u: np.ndarray
    v: np.ndarray
    t2: np.ndarray
    near_t: np.ndarray
    count: np.ndarray | None = None
    total: np.ndarray | None = None
    mode: str = "first"

    @property
    def t_first(self) -> np.ndarray:
        """(R,) closest hit distance, whatever the mode."""
        return self.t[:, 0] if self.t.ndim == 2 else self.t

    @property
    def tri_first(self) -> np.ndarray:
        """(R,) closest triangle, whatever the mode."""
        return self.tri[:, 0] if self.tri.ndim == 2 else self.tri

    def tie(self, rel: float = 1e-6) -> np.ndarray:
        """(R,) bool: the two closest hits lie within ``rel`` (relative) of each other."""
        t1 = np.where(self.hit, self.t_first, 0.0)
        return self.hit & (self.t2 - t1 <= rel * np.abs(t1))

    def ambiguous(self, rel: float = 1e-6) -> np.ndarray:
        """(R,) bool: rays whose closest hit is not robustly defined.

        A tie between the two closest triangles, or a triangle grazed at an edge (or touching
        tmin/tmax) no farther than the closest hit; for a miss, any grazed triangle at all.
        """
        t1 = np.where(self.hit, self.t_first, 0.0)
        reach = np.where(self.hit, t1 + rel * np.abs(t1), np.inf)
        return self.tie(rel) | (np.isfinite(self.near_t) & (self.near_t <= reach))

    def ambiguous_all(self) -> np.ndarray:
        """(R,) bool: rays for which some triangle anywhere in [tmin, tmax] is grazed (mode 'all')."""
        return np.isfinite(self.near_t)


class _Mesh:
    """Float64 mesh data prepared once: unique edges as Plücker lines, planes, chunks."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, tri_chunk: int):
        V = np.asarray(vertices, np.float64).reshape(-1, 3) + 0.0  # + 0.0 turns -0.0 into 0.0
        F = np.asarray(faces, np.int64).reshape(-1, 3)
        if len(F) and (F.min() < 0 or F.max() >= len(V)):
            raise ValueError(f"face indices must lie in [0, {len(V)}), got [{F.min()}, {F.max()}]")
        if not np.all(np.isfinite(V)):
            raise ValueError("vertices must be finite")
        # Work relative to the centre of the box: the edge functions then cancel less.
        if len(F):
            used = V[np.unique(F)]
            self.centre = 0.5 * (used.min(axis=0) + used.max(axis=0))
            self.diagonal = float(np.linalg.norm(used.max(axis=0) - used.min(axis=0)))
        else:
            self.centre, self.diagonal = np.zeros(3), 0.0
        V = V - self.centre
        # Merge vertices with equal coordinates so that soups share edges, too.
        V, inverse = np.unique(V, axis=0, return_inverse=True)
        F = inverse.reshape(-1)[F]
        self.num_triangles = len(F)

        v0, v1, v2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        self.normal = np.cross(v1 - v0, v2 - v0)                     # (F, 3)
        self.plane_d = np.einsum("ij,ij->i", self.normal, v0)        # (F,)  n . v0
        self.normal_len = np.linalg.norm(self.normal, axis=1)          # (F,) twice the area

        # Triangle edges, in the order whose edge functions weigh v0, v1, v2 respectively:
        # E(v1, v2) ~ 1-u-v, E(v2, v0) ~ u, E(v0, v1) ~ v.
        a = np.stack([F[:, 1], F[:, 2], F[:, 0]], axis=1)            # (F, 3)
        b = np.stack([F[:, 2], F[:, 0], F[:, 1]], axis=1)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        key = lo * len(V) + hi
        ukey, edge_of = np.unique(key.reshape(-1), return_inverse=True)
        self.edge_of = edge_of.reshape(-1, 3)                        # (F, 3) unique-edge index
        self.edge_flip = a != lo                                     # (F, 3) True: use -E
        ea, eb = V[ukey // len(V)], V[ukey % len(V)]
        # Plücker line of each canonical edge ea -> eb: E = [o x d, d] . [eb - ea, ea x eb].
        self.lines = np.concatenate([eb - ea, np.cross(ea, eb)], axis=1)   # (E, 6)

        # Per triangle chunk: the unique edges it uses, and for each of its triangles' three
        # edges the row of [E; -E] to read.
        self.chunks = []
        for t0 in range(0, self.num_triangles, tri_chunk):
            t1 = min(t0 + tri_chunk, self.num_triangles)
            edges, local = np.unique(self.edge_of[t0:t1].reshape(-1), return_inverse=True)
            rows = local.reshape(-1, 3) + len(edges) * self.edge_flip[t0:t1]
            self.chunks.append((t0, t1, np.ascontiguousarray(self.lines[edges]), rows.T.copy()))
        self.max_chunk_edges = max((len(c[2]) for c in self.chunks), default=0)

    def edge_values(self, tri: np.ndarray, moment: np.ndarray, d: np.ndarray) -> np.ndarray:
        """(K, 3) edge functions of K (triangle, ray) pairs: tri (K,), moment and d (K, 3)."""
        lines = self.lines[self.edge_of[tri]]                        # (K, 3, 6)
        ray = np.concatenate([moment, d], axis=1)[:, None, :]        # (K, 1, 6)
        e = np.einsum("kjc,kjc->kj", lines, np.broadcast_to(ray, lines.shape))
        return np.where(self.edge_flip[tri], -e, e)


class _Workspace:
    """Scratch arrays reused by every (triangle chunk, ray chunk) step.

    Allocating fresh megabyte-sized temporaries on every step costs more than the arithmetic
    (the allocator hands them back to the system and page-faults them in again).
    """

    def __init__(self, tri_chunk: int, ray_chunk: int, max_edges: int):
        size = tri_chunk * ray_chunk
        self._f = np.empty((10, size))
        self._b = np.empty((5, size), bool)
        self._e = np.empty(2 * max(max_edges, 1) * ray_chunk)

    def floats(self, k, r):
        return [buf[:k * r].reshape(k, r) for buf in self._f]

    def bools(self, k, r):
        return [buf[:k * r].reshape(k, r) for buf in self._b]

    def edges(self, rows, r):
        return self._e[:rows * r].reshape(rows, r)


def _prepare_rays(origins, directions, centre):
    O = np.asarray(origins, np.float64).reshape(-1, 3)
    D = np.asarray(directions, np.float64).reshape(-1, 3)
    if O.shape != D.shape:
        raise ValueError(f"origins {O.shape} and directions {D.shape} must both be (R, 3)")
    finite = np.isfinite(O).all(axis=1) & np.isfinite(D).all(axis=1)
    # A non-finite ray becomes a zero ray, which hits nothing (n . d == 0 for every triangle).
    O = np.where(finite[:, None], O - centre, 0.0)
    D = np.where(finite[:, None], D, 0.0)
    return O, D, np.cross(O, D), finite


def _bounds(value, n, name):
    arr = np.asarray(value, np.float64)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a number or an array of shape ({n},), got {arr.shape}")
    return arr


def intersect_bruteforce(vertices, faces, origins, directions, tmin=0.0, tmax=np.inf, mode="first",
                         max_hits=16, *, edge_eps=1e-6, ray_chunk=512, tri_chunk=64) -> ReferenceHits:
    """Hits of R rays with F triangles, testing every pair in float64.

    vertices (V, 3), faces (F, 3) int; origins, directions (R, 3) (directions need not be unit:
    t is in units of their length); tmin, tmax numbers or (R,) arrays. mode 'first' gives the
    closest hit; 'any' the closest hit too (any hit is a valid answer for an occlusion query);
    'all' the up to ``max_hits`` closest hits sorted by t. ``edge_eps`` sets the barycentric band
    (widened by 1 / cos θ) that makes a triangle count as grazed in ``near_t``; 0 skips that work.
    Memory is bounded by the chunk sizes: about 16 arrays of ``ray_chunk x tri_chunk`` float64
    (the defaults keep them in cache).

    Returns a ``ReferenceHits``.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    max_hits = int(max_hits)
    if mode == "all" and max_hits < 1:
        raise ValueError(f"max_hits must be >= 1, got {max_hits}")
    mesh = _Mesh(vertices, faces, int(tri_chunk))
    O, D, M, finite = _prepare_rays(origins, directions, mesh.centre)
    n = len(O)
    lo_b, hi_b = _bounds(tmin, n, "tmin"), _bounds(tmax, n, "tmax")

    best_t = np.full(n, np.inf)
    best_tri = np.full(n, -1, np.int64)
    second_t = np.full(n, np.inf)
    near_t = np.full(n, np.inf)
    all_ray, all_tri, all_t = [], [], []
    # Width in t of the band around a bound: relative to t, but never below a millionth of the
    # scene's size (in units of the ray's direction), so that tmin = 0 has a band, too.
    dlen = np.linalg.norm(D, axis=1)
    graze = edge_eps * mesh.normal_len          # (F,) the band, before the factor |d|
    with np.errstate(divide="ignore"):
        t_scale = _BOUND_REL * mesh.diagonal / dlen
    check_lo, check_hi = bool(np.isfinite(lo_b).any()), bool(np.isfinite(hi_b).any())

    rc = max(1, min(int(ray_chunk), n))
    ws = _Workspace(int(tri_chunk), rc, mesh.max_chunk_edges)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for r0 in range(0, n, rc):
            r1 = min(r0 + rc, n)
            r = r1 - r0
            plucker = np.ascontiguousarray(np.concatenate([M[r0:r1], D[r0:r1]], axis=1).T)  # (6, r)
            Oc, Dc = np.ascontiguousarray(O[r0:r1].T), np.ascontiguousarray(D[r0:r1].T)    # (3, r)
            lo, hi = lo_b[None, r0:r1], hi_b[None, r0:r1]
            scale = t_scale[None, r0:r1]
            for t0, t1, lines, rows in mesh.chunks:
                k = t1 - t0
                f = ws.floats(k, r)          # scratch (k, r) float64 arrays, reused
                b = ws.bools(k, r)
                ne = len(lines)
                e = ws.edges(2 * ne, r)
                np.matmul(lines, plucker, out=e[:ne])
                np.negative(e[:ne], out=e[ne:])
                s0, s1, s2, mn, mx, dn, t, a1, a2, tt = f
                inside, in_range, ok, b1, b2 = b
                np.take(e, rows[0], axis=0, out=s0)
                np.take(e, rows[1], axis=0, out=s1)
                np.take(e, rows[2], axis=0, out=s2)
                np.minimum(s0, s1, out=mn)
                np.minimum(mn, s2, out=mn)
                np.maximum(s0, s1, out=mx)
                np.maximum(mx, s2, out=mx)
                np.greater_equal(mn, 0.0, out=inside)
                np.less_equal(mx, 0.0, out=b1)
                inside |= b1
                nrm = mesh.normal[t0:t1]
                np.matmul(nrm, Dc, out=dn)
                np.matmul(nrm, Oc, out=t)
                np.subtract(mesh.plane_d[t0:t1, None], t, out=t)
                np.divide(t, dn, out=t)
                np.not_equal(dn, 0.0, out=in_range)
                np.greater_equal(t, lo, out=b1)
                in_range &= b1
                np.less_equal(t, hi, out=b1)
                in_range &= b1
                np.logical_and(inside, in_range, out=ok)

                if edge_eps > 0:
                    # Grazed: some barycentric b has |b| cos θ < edge_eps, i.e. |E| < edge_eps |n| |d|
                    # (E / (|n| |d|) is b cos θ). That holds for the smallest coordinate: mn / S
                    # seen from the front, mx / S from the back; taking the smaller of |mn|, |mx|
                    # can only flag more. Dividing by S itself would be unwise: for a ray almost
                    # parallel to the plane the sum S of the three edge functions cancels badly.
                    np.multiply(graze[t0:t1, None], dlen[None, r0:r1], out=a2)
                    np.abs(mn, out=a1)
                    np.abs(mx, out=tt)
                    np.minimum(a1, tt, out=a1)
                    np.less(a1, a2, out=b1)
                    b1 &= in_range
                    if check_lo or check_hi:
                        # Touching: a hit whose t lies within the band around tmin or tmax.
                        np.abs(t, out=a2)
                        a2 *= _BOUND_REL
                        np.maximum(a2, scale, out=a2)
                        np.logical_and(inside, dn != 0.0, out=b2)   # hit if the bounds allowed
                        for bound, check in ((lo, check_lo), (hi, check_hi)):
                            if check:
                                np.subtract(t, bound, out=a1)
                                np.abs(a1, out=a1)
                                np.less_equal(a1, a2, out=in_range)
                                in_range &= b2
                                b1 |= in_range
                    if b1.any():
                        tt.fill(np.inf)
                        np.copyto(tt, t, where=b1)
                        np.minimum(near_t[r0:r1], tt.min(axis=0), out=near_t[r0:r1])

                if not ok.any():
                    continue
                tt.fill(np.inf)
                np.copyto(tt, t, where=ok)
                c1 = tt.min(axis=0)
                has = np.isfinite(c1)
                if mode == "all":
                    ti, ri = np.nonzero(ok)
                    all_ray.append(ri + r0)
                    all_tri.append(ti + t0)
                    all_t.append(t[ti, ri])
                # The first triangle reaching the chunk's minimum, and the chunk's runner-up.
                ti, ri = np.nonzero((tt == c1[None, :]) & has[None, :])
                first = np.unique(ri, return_index=True)[1]
                ti, ri = ti[first], ri[first]
                tt[ti, ri] = np.inf
                c2 = tt.min(axis=0)
                c1_tri = np.full(r, -1, np.int64)
                c1_tri[ri] = ti + t0

                b1_, b2_ = best_t[r0:r1], second_t[r0:r1]
                better = c1 < b1_
                second_t[r0:r1] = np.minimum(np.minimum(b2_, c2), np.maximum(b1_, c1))
                best_tri[r0:r1] = np.where(better, c1_tri, best_tri[r0:r1])
                best_t[r0:r1] = np.where(better, c1, b1_)

    hit = np.isfinite(best_t) & finite
    near_t[~finite] = np.inf

    if mode != "all":
        u, v = _barycentrics(mesh, best_tri, M, D, hit)
        return ReferenceHits(hit=hit, t=np.where(hit, best_t, np.inf), tri=np.where(hit, best_tri, -1).astype(np.int32),
                             u=u, v=v, t2=second_t, near_t=near_t, mode=mode)

    ray = np.concatenate(all_ray) if all_ray else np.zeros(0, np.int64)
    tri = np.concatenate(all_tri) if all_tri else np.zeros(0, np.int64)
    tv = np.concatenate(all_t) if all_t else np.zeros(0)
    order = np.lexsort((tri, tv, ray))          # by ray, then t, then triangle index
    ray, tri, tv = ray[order], tri[order], tv[order]
    starts = np.searchsorted(ray, np.arange(n))
    total = np.bincount(ray, minlength=n).astype(np.int32)
    rank = np.arange(len(ray)) - starts[ray]
    keep = rank < max_hits
    ray, tri, tv, rank = ray[keep], tri[keep], tv[keep], rank[keep]
    uu, vv = _barycentrics(mesh, tri, M[ray], D[ray], np.ones(len(ray), bool))
    T = np.full((n, max_hits), np.inf)
    TRI = np.full((n, max_hits), -1, np.int32)
    U = np.zeros((n, max_hits))
    VV = np.zeros((n, max_hits))
    T[ray, rank], TRI[ray, rank], U[ray, rank], VV[ray, rank] = tv, tri, uu, vv
    return ReferenceHits(hit=total > 0, t=T, tri=TRI, u=U, v=VV, t2=second_t, near_t=near_t,
                         count=np.minimum(total, max_hits).astype(np.int32), total=total, mode=mode)


def _barycentrics(mesh: _Mesh, tri, M, D, valid):
    """(u, v) float64 of K (triangle, ray) pairs; zeros where not ``valid``."""
    tri = np.where(valid, tri, 0)
    if mesh.num_triangles == 0 or len(tri) == 0:
        return np.zeros(len(tri)), np.zeros(len(tri))
    e = mesh.edge_values(tri, M, D)
    with np.errstate(divide="ignore", invalid="ignore"):
        S = e.sum(axis=1)
        u = np.where(valid, e[:, 1] / S, 0.0)
        v = np.where(valid, e[:, 2] / S, 0.0)
    return u, v
