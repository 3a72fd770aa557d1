"""The stability suite's hit-query cases (``harness.stability``): watertightness, self-intersection,
grazing rays, scale and offset sweeps, degenerate geometry, grid extremes, invalid rays.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from gridrt.offset import OFFSET_ULPS

from gridrt.grid import GridError, build_grid

from .bruteforce import intersect_bruteforce
from .rays import axis_rays, nonfinite_rays, random_rays, random_soup
from .shapes import icosphere, merge, plane
from .stability_core import (EDGE_EPS, ENGINES, REFERENCE, TIE_REL, CaseTable, Tracer, _aim, _in_ball, _interior,
                             _reference, _unambiguous, _unit, engine_label, mismatch)


# -- case: watertightness --------------------------------------------------------------------------------

def watertight_meshes():
    return {
        "sphere at 0": icosphere(3, 1.0, (0.0, 0.0, 0.0)),
        "sphere at 1.5e5": icosphere(3, 1.0, (1.5e5, 0.0, 0.0)),
        "12x12 plane at x=1e6": plane(12, 1e6),
    }


def watertight_rays(name, V, F, n, seed=0):
    """{'random' | 'edges' | 'vertices': (o, d)}: rays that must all hit the mesh."""
    rng = np.random.default_rng(seed)
    edges, verts = _interior(V, F)
    V64 = V.astype(np.float64)
    if name.startswith("sphere"):
        centre = V64.mean(axis=0)
        radius = float(np.linalg.norm(V64 - centre, axis=1).min())
        origins = [_in_ball(rng, n, centre, 0.9 * radius) for _ in range(3)]
        sets = {"random": (origins[0].astype(np.float32), _unit(rng, n).astype(np.float32))}
    else:
        # Either side of the plane, at distances from 0.05 to 5, aimed at points of its interior.
        x0 = float(V64[0, 0])
        def side(k):
            p = np.empty((k, 3))
            p[:, 0] = x0 + np.where(rng.random(k) < 0.5, -1, 1) * 10 ** rng.uniform(np.log10(0.05), np.log10(5), k)
            p[:, 1:] = rng.uniform(0.5, 11.5, (k, 2))
            return p
        origins = [side(n) for _ in range(3)]
        target = np.column_stack([np.full(n, x0), rng.uniform(0.5, 11.5, (n, 2))])
        sets = {"random": _aim(origins[0], target)}
    e = edges[rng.integers(0, len(edges), n)]
    w = rng.uniform(0.0, 1.0, (n, 1))
    sets["edges"] = _aim(origins[1], (1 - w) * V64[e[:, 0]] + w * V64[e[:, 1]])
    sets["vertices"] = _aim(origins[2], V64[verts[rng.integers(0, len(verts), n)]])
    return sets


def case_watertight(tr: Tracer, n: int = 20000, seed: int = 0, engines=ENGINES) -> list[CaseTable]:
    table = CaseTable("watertight", "Watertightness: rays that must hit",
                  "Miss rate of rays that cannot miss: from random points inside a closed sphere "
                  "(radius 1, 1280 triangles; at the origin and at x = 1.5e5) in random directions, and "
                  "from either side of a 12x12 quad plane at x = 1e6 towards its interior; 'edges' and "
                  "'vertices' aim exactly (to float32 rounding) at shared edges and vertices. "
                  "Watertight fp32 must be 0.")
    for name, (V, F) in watertight_meshes().items():
        sets = watertight_rays(name, V, F, n, seed)
        o = np.concatenate([s[0] for s in sets.values()])
        d = np.concatenate([s[1] for s in sets.values()])
        sizes = [len(s[0]) for s in sets.values()]
        cut = np.cumsum([0] + sizes)
        ref = intersect_bruteforce(V, F, o, d, edge_eps=0)
        for k, label in enumerate(sets):
            table.set(REFERENCE, f"{name}: {label}", float(np.mean(~ref.hit[cut[k]:cut[k + 1]])))
        for isect, prec in engines:
            row = engine_label(isect, prec)
            q = tr.query(V, F, isect, prec)
            if isinstance(q, str):
                for label in sets:
                    table.set(row, f"{name}: {label}", q)
                continue
            h = tr.run(table, row, q, o, d)
            for k, label in enumerate(sets):
                table.set(row, f"{name}: {label}", float(np.mean(~h.hit[cut[k]:cut[k + 1]])))
    table.notes.append("The brute force row is the float64 reference itself: it can miss a ray that passes "
                       "exactly through a vertex (its edge functions are all zero there, and their signs "
                       "come down to rounding).")
    return [table]


# -- case: self-intersection -------------------------------------------------------------------------------

SELF_SCALES = tuple(10.0 ** k for k in range(-8, 9, 2))
_SELF_OFFSET = np.array([0.31, -0.17, 0.23])  # centre / radius: every coordinate is of the order of the scale


def _self_rays(scale, n, seed):
    """Primary rays towards a sphere of radius ``scale`` centred at ``scale * _SELF_OFFSET``."""
    rng = np.random.default_rng(seed)
    centre = scale * _SELF_OFFSET
    o = centre + 4.0 * scale * _unit(rng, n)
    target = _in_ball(rng, n, centre, 0.95 * scale)
    w = _unit(rng, n)  # shadow directions, flipped into the lit hemisphere on the device
    return _aim(o, target) + (w.astype(np.float32),)


def secondary_rays(q, o, d, w, ior=1.5):
    """Hit points of primary rays (o, d) and the three rays gridrt.whitted would leave them by.

    Uses the query's own traversal and storage, ``gridrt.offset``'s origins and
    ``gridrt.whitted.Shader``'s reflection, in the query's compute precision. Returns numpy: hit (R,), origins and directions
    (3, R, 3) for reflection, refraction (entering, ``ior``) and shadow (towards ``w`` flipped into
    the hemisphere of the normal).
    """
    import drjit as dr
    from gridrt.offset import magnitude, origin as ray_origin
    from gridrt.whitted import Shader
    T = q.types
    F, V = T.Float, T.Vec3
    npf = np.float64 if q.precision == "fp64" else np.float32
    vec = lambda a: V(*[F(np.ascontiguousarray(a[:, k], npf)) for k in range(3)])
    O, D, W = vec(o), dr.normalize(vec(d)), vec(w)
    hit, th, tri, u, v = q.traverser.closest(O, D, 0.0, dr.inf, True)
    v0, v1, v2 = q.storage.triangle(tri, hit)
    p = v0 * (1.0 - u - v) + v1 * u + v2 * v
    ng = dr.normalize(dr.cross(v1 - v0, v2 - v0))
    ng = dr.select(dr.dot(ng, D) < 0, ng, -ng)             # facing the incoming ray, as Shader.surface
    refl = Shader.reflect(D, ng)
    eta = 1.0 / ior
    cos_i = -dr.dot(D, ng)
    k = 1.0 - eta * eta * (1.0 - cos_i * cos_i)
    refr = dr.normalize(eta * D + (eta * cos_i - dr.sqrt(dr.maximum(k, 0.0))) * ng)
    shadow = dr.select(dr.dot(W, ng) > 0, W, -W)
    out = []
    for nd in (refl, refr, shadow):
        no = ray_origin(p, ng, magnitude(v0, v1, v2), nd)
        dr.eval(no, nd)
        out.append((np.stack([no[i].numpy() for i in range(3)], 1), np.stack([nd[i].numpy() for i in range(3)], 1)))
    return hit.numpy(), np.stack([x[0] for x in out]), np.stack([x[1] for x in out])


def case_self_intersection(tr: Tracer, n: int = 4000, seed: int = 1, engines=ENGINES,
                           scales=SELF_SCALES) -> list[CaseTable]:
    pooled = CaseTable("self_intersection", "Self-intersection of secondary rays (pooled over scales 1e-8 .. 1e8)",
                   "Rays leave the hit points of primary rays on a sphere (radius s, 320 triangles, "
                   "coordinates of the order of s for s = 1e-8, 1e-6, ..., 1e8, so that hit-point "
                   "coordinates spread log-uniformly over 1e-8 .. 1e8) with the offset of gridrt.offset "
                   f"({OFFSET_ULPS} float spacings of the triangle's coordinates along the geometric "
                   "normal). 'self-hit': the ray hits the "
                   "sphere it left (reflection and shadow rays must miss a convex mesh; a refracted ray "
                   "must travel at least 1.4 s). 'refraction lost': the refracted ray misses the far side "
                   "altogether (the offset carried it past). Rates over primary hits.")
    by_scale = CaseTable("self_by_scale", "Self-intersection by scale",
                     "Rate of secondary rays (reflection, refraction and shadow together) that hit the "
                     "surface they left, per scale s of the sphere.")
    lost = CaseTable("lost_by_scale", "Lost refraction by scale",
                 "Rate of refracted rays that miss the far side of the sphere (the offset carried them "
                 "past it), per scale s.")
    labels = ("reflection self-hit", "refraction self-hit", "shadow self-hit", "refraction lost")
    counts = {engine_label(*e): np.zeros(5) for e in engines}   # the four counts of labels, then hits
    base_V, F = icosphere(2)
    for scale in scales:
        V = (base_V.astype(np.float64) * scale + scale * _SELF_OFFSET).astype(np.float32)
        o, d, w = _self_rays(scale, n, seed)
        col = f"{scale:.0e}"
        for isect, prec in engines:
            row = engine_label(isect, prec)
            q = tr.query(V, F, isect, prec)
            if isinstance(q, str):
                by_scale.set(row, col, q)
                lost.set(row, col, q)
                continue
            hit, so, sd = secondary_rays(q, o, d, w)
            m = int(hit.sum())
            if m == 0:
                by_scale.set(row, col, "no primary hits")
                lost.set(row, col, "no primary hits")
                continue
            h = tr.run(by_scale, row, q, so[:, hit].reshape(-1, 3), sd[:, hit].reshape(-1, 3))
            t = np.where(h.hit, h.t, np.inf).reshape(3, m)   # secondary directions are unit
            bad = np.stack([np.isfinite(t[0]), t[1] < 0.25 * scale, np.isfinite(t[2]), ~np.isfinite(t[1])])
            counts[row] += [*bad.sum(axis=1), m]
            by_scale.set(row, col, float(bad[:3].sum() / (3 * m)))
            lost.set(row, col, float(bad[3].sum() / m))
    for row, c in counts.items():
        for k, label in enumerate(labels):
            pooled.set(row, label, float(c[k] / c[4]) if c[4] else "no data")
        pooled.speed[row] = lost.speed[row] = by_scale.speed.get(row, (0, 0.0))
    pooled.notes.append("fp16 rows pool only the scales fp16 storage can hold (none above 6.5e4; below "
                        "about 1e-4 its vertices round to zero and the sphere vanishes).")
    return [pooled, by_scale, lost]


# -- case: grazing and axis-parallel rays -----------------------------------------------------------------

def grazing_mesh(seed: int = 2):
    """A soup in the unit cube (with its own special cases) plus a quad at z = 0.37 for grazing rays."""
    soup = random_soup(300, seed)
    quad = (np.array([[0.05, 0.05, 0.37], [0.95, 0.05, 0.37], [0.95, 0.95, 0.37], [0.05, 0.95, 0.37]], np.float32),
            np.array([[0, 1, 2], [0, 2, 3]], np.int32))
    return merge(soup, quad)


def grazing_rays(V, F, n: int, seed: int = 2) -> dict:
    """{name: (o, d)} float32 ray sets that stress the DDA and the edge tests."""
    rng = np.random.default_rng(seed)
    grid = build_grid(V, F, "auto")
    lo, cell, res = grid.lo, grid.cell_size, grid.res
    used = V[np.unique(F)].astype(np.float64)
    blo, bhi = used.min(axis=0), used.max(axis=0)
    sets = {"axis-parallel": axis_rays((blo, bhi), n, seed)}
    # Random directions with one or two exact zeros, each +0.0 or -0.0.
    o = blo + rng.random((n, 3)) * (bhi - blo)
    d = rng.standard_normal((n, 3))
    zeros = rng.random((n, 3)) < np.where(rng.random((n, 1)) < 0.5, 1 / 3, 2 / 3)
    zeros[zeros.all(axis=1), rng.integers(0, 3)] = False
    d[zeros] = np.where(rng.random(int(zeros.sum())) < 0.5, 0.0, -0.0)
    sets["zeros and -0.0"] = (o.astype(np.float32), d.astype(np.float32))
    # In a grid plane: one coordinate on a cell wall, the direction's component along it zero.
    axis = rng.integers(0, 3, n)
    o = blo + rng.random((n, 3)) * (bhi - blo)
    wall = rng.integers(0, res[axis] + 1)
    o[np.arange(n), axis] = lo[axis] + wall * cell[axis]
    d = rng.standard_normal((n, 3))
    d[np.arange(n), axis] = np.where(rng.random(n) < 0.5, 0.0, -0.0)
    sets["in grid planes"] = (o.astype(np.float32), d.astype(np.float32))
    # Through grid corners: from a corner along a cell diagonal, or a random direction through it.
    ijk = np.stack([rng.integers(0, r + 1, n) for r in res], axis=1)
    corner = lo + ijk * cell
    diag = np.where(rng.random((n, 3)) < 0.5, -1.0, 1.0) * cell
    rand = _unit(rng, n) * cell.max()
    d = np.where((rng.random(n) < 0.5)[:, None], diag, rand)
    sets["through cell corners"] = _aim(corner - 3.0 * d, corner)
    # Grazing the quad at z = 0.37 at 1e-7 .. 1e-1 radians, landing on it at t = 1.
    target = np.column_stack([rng.uniform(0.1, 0.9, (n, 2)), np.full(n, 0.37)])
    angle = 10.0 ** rng.uniform(-7, -1, n)
    az = rng.uniform(0, 2 * np.pi, n)
    run = rng.uniform(0.02, 0.3, n)
    side = np.where(rng.random(n) < 0.5, 1.0, -1.0)
    o = target - np.column_stack([run * np.cos(az), run * np.sin(az), -side * run * np.tan(angle)])
    sets["grazing 1e-7..1e-1 rad"] = _aim(o, target)
    return sets


def _compare_sets(tr, table, V, F, sets, grid="auto", label_prefix="", ref_kwargs=None, engines=ENGINES):
    """Mismatch rate per ray set and engine against one brute-force run over all sets."""
    o = np.concatenate([s[0] for s in sets.values()])
    d = np.concatenate([s[1] for s in sets.values()])
    cut = np.cumsum([0] + [len(s[0]) for s in sets.values()])
    ref = _reference(V, F, o, d, **(ref_kwargs or {}))
    keep = _unambiguous(ref)
    excluded = {}
    for isect, prec in engines:
        row = engine_label(isect, prec)
        q = tr.query(V, F, isect, prec, grid)
        for k, name in enumerate(sets):
            col = label_prefix + name
            if isinstance(q, str):
                table.set(row, col, q)
        if isinstance(q, str):
            continue
        h = tr.run(table, row, q, o, d)
        for k, name in enumerate(sets):
            sl = slice(cut[k], cut[k + 1])
            part = type(h)(h.hit[sl], h.t[sl], h.tri[sl], h.u[sl], h.v[sl])
            table.set(row, label_prefix + name, mismatch(part, _slice_ref(ref, sl), keep[sl]))
            excluded[label_prefix + name] = float(np.mean(~keep[sl]))
    return excluded


def _slice_ref(ref, sl):
    return dataclasses.replace(ref, hit=ref.hit[sl], t=ref.t[sl], tri=ref.tri[sl], u=ref.u[sl], v=ref.v[sl],
                               t2=ref.t2[sl], near_t=ref.near_t[sl])


def _excluded_note(excluded: dict) -> str:
    parts = ", ".join(f"{k} {100 * v:.2g}%" for k, v in excluded.items())
    return (f"Rays the brute force calls ambiguous (a triangle grazed within {EDGE_EPS:g} in barycentric "
            f"terms, or two hits within {TIE_REL:g} relative) are left out: {parts}.")


def case_grazing(tr: Tracer, n: int = 4000, seed: int = 2, engines=ENGINES) -> list[CaseTable]:
    table = CaseTable("grazing", "Grazing, axis-parallel and grid-aligned rays",
                  "Mismatch rate against the float64 brute force (different hit/miss, or a different "
                  "triangle not tied with the reference's) on a 300-triangle soup in the unit cube "
                  "(with spanning, axis-plane, sliver and zero-area triangles) plus a quad at z = 0.37.")
    V, F = grazing_mesh(seed)
    excluded = _compare_sets(tr, table, V, F, grazing_rays(V, F, n, seed), engines=engines)
    table.notes.append(_excluded_note(excluded))
    return [table]


# -- case: scale and offset sweeps ---------------------------------------------------------------------------

SCALE_SWEEP = tuple(10.0 ** k for k in range(-6, 7, 2))
OFFSET_SWEEP = (1e1, 1e3, 1e5, 1e7)
_OFFSET_DIR = np.array([1.0, -0.7, 0.4])


def case_scale(tr: Tracer, n: int = 3000, seed: int = 3, engines=ENGINES) -> list[CaseTable]:
    scale = CaseTable("scale", "Scale sweep",
                  "Mismatch rate against the float64 brute force for a 200-triangle soup scaled by s "
                  "(the cube [0, s]^3), rays from harness.rays.random_rays around it.")
    offset = CaseTable("offset", "Offset sweep",
                   "The same soup at scale 1 translated by T (1, -0.7, 0.4): mismatch rate against the "
                   "float64 brute force on the same float32 input (at T = 1e7 float32 rounds coordinates "
                   "to whole units, so the mesh itself is coarse; both engines see that mesh).")
    base_V, F = random_soup(200, seed)
    ex_s, ex_o = {}, {}
    for s in SCALE_SWEEP:
        V = (base_V.astype(np.float64) * s).astype(np.float32)
        sets = {f"{s:.0e}": random_rays((V, F), n, seed)}
        ex_s.update(_compare_sets(tr, scale, V, F, sets, engines=engines))
    for T in OFFSET_SWEEP:
        V = (base_V.astype(np.float64) + T * _OFFSET_DIR).astype(np.float32)
        sets = {f"T={T:.0e}": random_rays((V, F), n, seed)}
        ex_o.update(_compare_sets(tr, offset, V, F, sets, engines=engines))
    scale.notes.append(_excluded_note(ex_s))
    offset.notes.append(_excluded_note(ex_o))
    return [scale, offset]


# -- case: degenerate geometry -------------------------------------------------------------------------------

def collinear_triangles(k: int, seed: int = 4):
    """k triangles with three distinct, exactly collinear corners, and k with a repeated corner:
    vertices (6k, 3) float32, faces (2k, 3). Every corner is a multiple of 2^-6 below 5 in
    magnitude, exact even in half precision, so every triangle has zero area in every precision."""
    rng = np.random.default_rng(seed)
    a = rng.integers(-256, 256, (k, 3)) / 64.0                       # multiples of 2^-6 in [-4, 4)
    e = rng.integers(-16, 17, (k, 3)) / 16.0
    e[np.all(e == 0, axis=1), 0] = 1.0
    w = rng.integers(1, 4, (k, 1)) / 4.0
    col = np.stack([a, a + e, a + w * e], axis=1)
    b = a + e
    rep = np.stack([a, a, b], axis=1)
    tri = np.concatenate([col, rep]).astype(np.float32)
    t64 = tri.astype(np.float64)
    assert not np.any(np.cross(t64[:, 1] - t64[:, 0], t64[:, 2] - t64[:, 0])), "not exactly degenerate"
    assert np.array_equal(tri.astype(np.float16).astype(np.float32), tri), "not exact in half precision"
    return tri.reshape(-1, 3), np.arange(6 * k, dtype=np.int32).reshape(-1, 3)


def near_segment_rays(V, F, n: int, seed: int = 4, far: float = 1e-6):
    """Rays passing within ``far`` of degenerate triangles (20% exactly through them)."""
    rng = np.random.default_rng(seed)
    P = V.astype(np.float64)[F[rng.integers(0, len(F), n)]]
    a, b = P[:, 0], np.where((np.linalg.norm(P[:, 1] - P[:, 0], axis=1) > 0)[:, None], P[:, 1], P[:, 2])
    s = rng.uniform(-0.2, 1.2, (n, 1))
    q = a + s * (b - a)
    line = b - a
    perp = np.cross(line, rng.standard_normal((n, 3)))
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)
    dist = 10.0 ** rng.uniform(-9, np.log10(far), n)
    dist[rng.random(n) < 0.2] = 0.0
    target = q + perp * dist[:, None]
    d = _unit(rng, n)
    return _aim(target - 2.0 * d, target)


SLIVER_WIDTHS = (1e-7, 1e-6, 1e-5, 1e-4)


def sliver_mesh(per_width: int = 100, seed: int = 5):
    """Slivers in the unit cube: two long edges, the third corner w .. 10 w off the long side for
    each w of SLIVER_WIDTHS. Returns vertices, faces and the width class (w) of each triangle."""
    rng = np.random.default_rng(seed)
    k = per_width * len(SLIVER_WIDTHS)
    a, b = rng.random((k, 3)), rng.random((k, 3))
    t = rng.random((k, 1))
    width = np.repeat(SLIVER_WIDTHS, per_width)
    off = _unit(rng, k) * (width * 10.0 ** rng.random(k))[:, None]
    tri = np.stack([a, b, (1 - t) * a + t * b + off], axis=1).astype(np.float32)
    return tri.reshape(-1, 3), np.arange(3 * k, dtype=np.int32).reshape(-1, 3), width


def copies_mesh(copies: int = 1000):
    """``copies`` copies of one small triangle that fits one grid cell, and two triangles spanning
    the unit cube so that the grid is much larger than it."""
    tri = np.array([[0.51, 0.51, 0.52], [0.53, 0.51, 0.52], [0.51, 0.53, 0.52]], np.float32)
    span = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1], [0, 1, 1], [1, 1, 1], [1, 1, 0]], np.float32)
    V = np.concatenate([np.tile(tri, (copies, 1)), span])
    F = np.arange(len(V), dtype=np.int32).reshape(-1, 3)
    return V, F


def case_degenerate(tr: Tracer, n: int = 4000, seed: int = 4, engines=ENGINES) -> list[CaseTable]:
    table = CaseTable("degenerate", "Degenerate geometry",
                  "'collinear / zero-area': hit rate of rays passing within 1e-6 (20% exactly through) "
                  "of triangles with exactly collinear or repeated corners: must be 0. 'sliver w': "
                  "mismatch rate against the brute force for rays aimed at slivers (length about 0.5) whose "
                  "third corner lies w .. 10 w off the long side. '1000 copies': mismatch rate of first hits "
                  "on 1000 copies of one triangle in one cell, and the rate of rays whose all-hits count "
                  "differs from the brute force's.")
    rng = np.random.default_rng(seed)
    V, F = collinear_triangles(max(8, n // 40), seed)
    o, d = near_segment_rays(V, F, n, seed)
    ref = _reference(V, F, o, d)
    table.set(REFERENCE, "collinear / zero-area", float(ref.hit.mean()))
    sV, sF, width = sliver_mesh(100, seed + 1)
    aim = rng.integers(0, len(sF), n)
    target = np.einsum("ri,rik->rk", rng.dirichlet([1, 1, 1], n), sV.astype(np.float64)[sF[aim]])
    so, sd = _aim(target - 2.0 * _unit(rng, n), target)
    sref = _reference(sV, sF, so, sd)
    skeep = _unambiguous(sref)
    cV, cF = copies_mesh()
    ct = np.einsum("ri,ik->rk", rng.dirichlet([4, 4, 4], n), cV[:3].astype(np.float64))  # inside it
    co, cd = _aim(ct - 0.3 * _unit(rng, n), ct)
    cref = intersect_bruteforce(cV, cF, co, cd, mode="all", max_hits=4, edge_eps=EDGE_EPS)
    for w in SLIVER_WIDTHS:
        table.set(REFERENCE, f"sliver {w:.0e}", 0.0)
    for isect, prec in engines:
        row = engine_label(isect, prec)
        h = tr.run(table, row, tr.query(V, F, isect, prec), o, d)
        table.set(row, "collinear / zero-area", float(h.hit.mean()))
        h = tr.run(table, row, tr.query(sV, sF, isect, prec), so, sd)
        for w in SLIVER_WIDTHS:
            table.set(row, f"sliver {w:.0e}", mismatch(h, sref, skeep & (width[aim] == w)))
        q = tr.query(cV, cF, isect, prec)
        h = tr.run(table, row, q, co, cd)
        table.set(row, "1000 copies: first hit", mismatch(h, cref))
        h = tr.run(table, row, q, co, cd, mode="all", max_hits=4)
        table.set(row, "1000 copies: all-hits count", float(np.mean(h.count != cref.total)))
    table.notes.append(_excluded_note({"slivers": float(np.mean(~skeep))}))
    return [table]


# -- case: grid extremes ----------------------------------------------------------------------------------

def largest_grid(V, F, max_bytes: int) -> int:
    """The largest n for which an n x n x n grid of the mesh builds within ``max_bytes``."""
    lo, hi = 1, 2
    while True:
        try:
            build_grid(V, F, hi, max_bytes=max_bytes)
        except GridError:
            break
        lo, hi = hi, hi * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        try:
            build_grid(V, F, mid, max_bytes=max_bytes)
            lo = mid
        except GridError:
            hi = mid
    return lo


def grid_scenes(max_bytes: int, seed: int = 6) -> dict:
    """{label: (vertices, faces, grid spec)} for the grid extremes."""
    rng = np.random.default_rng(seed)
    soup = random_soup(200, seed)
    n_max = largest_grid(*soup, max_bytes)
    out = {"1x1x1": (*soup, 1), f"largest under {max_bytes / 2**20:g} MiB: {n_max}^3": (*soup, n_max)}
    out["flat (zero-extent axis)"] = (*plane(12, 0.0, 1.0), "auto")
    # Every triangle in one cell of a 20^3 grid (cell size 0.05 in [0, 1]^3): a cluster in
    # [0.51, 0.54]^3, and two triangles at opposite corners of the cube setting the box.
    c = 0.51 + 0.03 * rng.random((150, 3, 3))
    corners = np.array([[[0, 0, 0], [0.02, 0, 0], [0, 0.02, 0]], [[1, 1, 1], [0.98, 1, 1], [1, 0.98, 1]]])
    tri = np.concatenate([c, corners]).astype(np.float32)
    out["all in one cell (20^3)"] = (tri.reshape(-1, 3), np.arange(3 * len(tri), dtype=np.int32).reshape(-1, 3), 20)
    # One triangle in every cell: it covers the whole x-y extent of a 48 x 48 x 1 grid.
    big = (np.array([[-0.1, -0.1, 0.5], [2.3, -0.1, 0.5], [-0.1, 2.3, 0.5]], np.float32), np.array([[0, 1, 2]], np.int32))
    small = random_soup(100, seed + 1, lo=(0, 0, 0), hi=(1.05, 1.05, 1.0))
    V, F = merge(big, small)
    out["one triangle in every cell (48x48x1)"] = (V, F, (48, 48, 1))
    return out


def case_grid(tr: Tracer, n: int = 3000, seed: int = 6, max_bytes: int = 2**28, engines=ENGINES) -> list[CaseTable]:
    table = CaseTable("grid", "Grid extremes",
                  "Mismatch rate against the float64 brute force with random and aimed rays, for grids at "
                  "the extremes of resolution and occupancy.")
    excluded = {}
    for label, (V, F, spec) in grid_scenes(max_bytes, seed).items():
        rng = np.random.default_rng(seed)
        P = V.astype(np.float64)[F[rng.integers(0, len(F), n // 2)]]
        target = np.einsum("ri,rik->rk", rng.dirichlet([1, 1, 1], n // 2), P)
        aimed = _aim(target - _unit(rng, n // 2), target)
        rand = random_rays((V, F), n - n // 2, seed)
        sets = {label: (np.concatenate([aimed[0], rand[0]]), np.concatenate([aimed[1], rand[1]]))}
        excluded.update(_compare_sets(tr, table, V, F, sets, grid=spec, engines=engines))
    table.notes.append(_excluded_note(excluded))
    return [table]


# -- case: invalid rays ------------------------------------------------------------------------------------

def case_invalid(tr: Tracer, n: int = 2000, seed: int = 7, engines=ENGINES) -> list[CaseTable]:
    table = CaseTable("invalid", "Invalid rays and bounds",
                  "Hit rate of rays that must miss (and must not raise): NaN/Inf components, tmin > tmax, "
                  "NaN or infinite bounds, a zero direction. Every one must be 0.")
    V, F = icosphere(3)
    rng = np.random.default_rng(seed)
    bad_o, bad_d = nonfinite_rays(n, seed)
    good_o = (3.0 * _unit(rng, n)).astype(np.float32)
    good_d = (-good_o + 0.3 * rng.standard_normal((n, 3))).astype(np.float32)   # would hit
    cases = {
        "NaN/Inf components": (bad_o, bad_d, {}),
        "tmin > tmax": (good_o, good_d, {"tmin": 2.0, "tmax": 1.0}),
        "tmin = NaN": (good_o, good_d, {"tmin": float("nan")}),
        "tmax = NaN": (good_o, good_d, {"tmax": float("nan")}),
        "tmin = tmax = inf": (good_o, good_d, {"tmin": float("inf"), "tmax": float("inf")}),
        "tmax = -inf": (good_o, good_d, {"tmax": -float("inf")}),
        "zero direction": (good_o, np.zeros_like(good_d), {}),
    }
    for isect, prec in engines:
        row = engine_label(isect, prec)
        q = tr.query(V, F, isect, prec)
        for label, (o, d, kw) in cases.items():
            for mode in ("first", "any", "all"):
                try:
                    h = tr.run(table, row, q, o, d, mode=mode, **kw)
                    rate = float(np.mean(h.hit))
                except Exception as e:  # the point of the case: report, never stop
                    rate = f"raised {type(e).__name__}"
                prev = table.cells.get((row, label), 0.0)
                table.set(row, label, rate if isinstance(rate, str) or isinstance(prev, str) else max(prev, rate))
    table.notes.append("Each cell is the worst of modes 'first', 'any' and 'all'.")
    return [table]
