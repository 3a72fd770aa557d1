"""Whitted shading on the grid: local Phong with shadow rays, reflection and refraction.

The model is docs/whitted.md, exactly. ``Shader`` compiles only the effects a scene uses
(``Scene.features()``): an opaque scene's kernel has no refraction code and no transmittance
loop, a scene without mirrors no reflection path. ``general=True`` keeps every effect, which the
tests use to show that specialisation changes the kernel and not the image.

Two ray trees: ``trace_list`` (the paper's: one secondary ray per hit, a symbolic loop over
bounces inside one kernel; or, with ``compact`` or ``bin_rays``, a wavefront that keeps SIMD
packets full or orders each bounce's rays by origin and direction, see ``Shader._trace_wavefront``)
and ``trace_tree`` (both rays followed, as a wavefront: each level's rays are compacted with
``dr.compress`` and shaded in one pass, their radiance summed bottom-up, child into parent).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import drjit as dr
import numpy as np

from . import offset as _offset
from .scene import Scene
from .traverse import Traverser


BIN_CELLS = 512
"""Cells of the coarse grid over the scene's box whose index, times the direction's octant, bins a
bounce's rays (``RayBins``): at most this many, shaped like the box."""


@dataclass
class RayBins:
    """Keys that group rays leaving nearby points in the same direction octant: 8 * (cell of the
    origin in a coarse grid over the scene's box) + octant, and ``dead`` (the last key) for rays
    that are not traced. lo, scale: per axis, the box corner and cells per unit length (Python
    floats: kernel literals); res: the coarse grid's cells per axis."""
    lo: tuple
    scale: tuple
    res: tuple

    @staticmethod
    def of(scene: Scene, cells: int = BIN_CELLS) -> "RayBins":
        lo, hi = scene.bounds()
        ext = np.maximum(hi - lo, 1e-30 + 1e-6 * float(np.max(hi - lo)))
        side = (cells / float(np.prod(ext))) ** (1 / 3)
        res = tuple(int(r) for r in np.clip(np.floor(ext * side), 1, cells))
        return RayBins(tuple(float(x) for x in lo), tuple(float(r / e) for r, e in zip(res, ext)), res)

    @property
    def dead(self) -> int:
        return 8 * int(np.prod(self.res))

    def key(self, o, d, alive):
        """UInt32 key per lane (``dead`` where ``alive`` is False)."""
        U, I = dr.uint32_array_t(type(alive)), dr.int32_array_t(type(alive))
        cell = U(0)
        for a in (2, 1, 0):
            c = dr.clip(I(dr.floor((o[a] - self.lo[a]) * self.scale[a])), 0, self.res[a] - 1)
            cell = cell * self.res[a] + U(c)
        octant = U(d.x < 0) | (U(d.y < 0) << 1) | (U(d.z < 0) << 2)
        return dr.select(alive, 8 * cell + octant, self.dead)


def _binned(key, bins: int):
    """A permutation of the lanes that orders them by key (a counting sort: a histogram, its
    exclusive prefix sum, and each lane's rank among its key's lanes; the order within a key
    follows the thread pool's blocks)."""
    U = type(key)
    n = dr.width(key)
    counts = dr.zeros(U, bins)
    rank = dr.scatter_inc(counts, key)
    dr.eval(rank)  # with the histogram, in one kernel: the increments' results exist only there
    start = dr.prefix_sum(counts)
    order = dr.zeros(U, n)
    dr.scatter(order, dr.arange(U, n), dr.gather(U, start, key) + rank)
    return order


@dataclass
class Hit:
    p: object
    ng: object          # geometric normal, facing the incoming ray
    mag: object         # offset scale of the triangle, per component (gridrt.offset.magnitude)
    n: object           # shading normal, facing the incoming ray
    entering: object    # Bool: the ray arrived on the front side (before flipping)
    mat: object         # MaterialRecord


class Shader:
    """Shading of one scene over one traverser.

    scene: the Scene (lights, ambient, background, features); traverser: a ``Traverser``;
    opaque: None to bake lights and colours into the kernel as literals, else the arrays of
    ``Shader.opaque(scene, types)`` (kernel parameters, as RT(GPU) keeps them in global memory);
    compact: trace the ray list as a wavefront whose shadow and secondary rays are compacted;
    bin_rays: order each bounce's rays by origin cell and direction octant (``RayBins``), compacted
    or not (``_trace_wavefront``; either gives the same image bit for bit).
    """

    def __init__(self, scene: Scene, traverser: Traverser, opaque: dict | None = None, general: bool = False,
                 compact: bool = False, bin_rays: bool = False):
        self.traverser = traverser
        self.compact = bool(compact)
        self.bins = RayBins.of(scene) if bin_rays else None
        self.storage = traverser.storage
        self.types = traverser.types
        self.features = self.compiled_features(scene, general)
        self.max_depth = scene.max_depth
        c = opaque if opaque is not None else self.constants(scene, lambda x: self.types.Vec3(*x))
        self.lights, self.background, self.ambient = c["lights"], c["background"], c["ambient"]

    @staticmethod
    def constants(scene: Scene, make) -> dict:
        as_list = lambda a: [float(x) for x in a]
        return {"lights": [(make(as_list(lt.position)), make(as_list(lt.intensity))) for lt in scene.lights],
                "background": make(as_list(scene.background)), "ambient": make(as_list(scene.ambient))}

    @staticmethod
    def opaque(scene: Scene, types) -> dict:
        return Shader.constants(scene, lambda x: dr.opaque(types.Vec3, x))

    @staticmethod
    def compiled_features(scene: Scene, general: bool = False) -> dict[str, bool]:
        """The effects compiled into the kernel: the scene's own, or all of them."""
        f = scene.features()
        if general:
            f = {k: True for k in f}
            f["normals"] = scene.normals is not None
        return f

    # -- pieces -----------------------------------------------------------------------------------
    @staticmethod
    def offset(h: Hit, direction):
        """Origin of a ray leaving h in ``direction``: pushed to that side of the surface
        (``gridrt.offset``)."""
        return _offset.origin(h.p, h.ng, h.mag, direction)

    def surface(self, tri, u, v, d, active):
        v0, v1, v2 = self.storage.triangle(tri, active)
        p = v0 * (1.0 - u - v) + v1 * u + v2 * v
        ng = dr.normalize(dr.cross(v1 - v0, v2 - v0))
        n = ng
        if self.features["normals"]:
            n0, n1, n2 = self.storage.normals(tri, active)
            ni = n0 * (1.0 - u - v) + n1 * u + n2 * v
            length = dr.norm(ni)
            n = dr.select(length > 0, ni / length, ng)
        front = dr.dot(ng, d) < 0
        flip = dr.select(front, 1.0, -1.0)
        mat = self.storage.material(self.storage.face_material(tri, active), active)
        return Hit(p, ng * flip, _offset.magnitude(v0, v1, v2), n * flip, front, mat)

    def local(self, h: Hit, d, active):
        """Ambient + Phong of every point light, each attenuated by its shadow ray (Vec3)."""
        out = self.types.Vec3(0)
        if self.features["ambient"]:
            out += h.mat.ka * self.ambient
        for pos, intensity in self.lights:
            to_light = pos - h.p
            r2 = dr.squared_norm(to_light)
            ldir = to_light * dr.rsqrt(r2)
            ndl = dr.dot(h.n, ldir)
            lit = active & (ndl > 0)
            o = self.offset(h, ldir)
            seg = pos - o
            dist = dr.norm(seg)
            sdir = seg / dist
            shadow = self._shadow(o, sdir, dist, lit)
            colour = h.mat.kd * dr.maximum(ndl, 0.0)
            if self.features["specular"]:
                refl = 2.0 * ndl * h.n - ldir
                rv = dr.maximum(dr.dot(refl, -d), 0.0)
                # Dr.Jit 1.5's Float64 dr.power gives -inf (not 0) for results near 6e-309, which
                # (R.V)^ns meets at ns = 120: anything not positive is 0.
                power = dr.power(rv, h.mat.ns)
                spec = dr.select(h.mat.ns == 0, 1.0, dr.select(power > 0, power, 0.0))
                colour += h.mat.ks * spec
            out += dr.select(lit, colour * intensity * (shadow / r2), 0.0)
        return out

    def _shadow(self, o, sdir, dist, lit):
        """Fraction of light along each lit shadow ray (Float; 1 on unlit lanes when compacting).

        Compacting gathers the lit lanes into full packets (``dr.compress``, which keeps their
        order, so a packet's rays stay neighbours), traces them there and scatters the answers
        back; each lane computes what it would in place, so the image is the same bit for bit.
        """
        def trace(o, sdir, dist, lit):
            if self.features["transmittance"]:
                return self.traverser.transmittance(o, sdir, 0.0, dist, lit)
            return dr.select(self.traverser.occluded(o, sdir, 0.0, dist, lit), 0.0, 1.0)
        if not self.compact:
            return trace(o, sdir, dist, lit)
        dr.eval(o, sdir, dist, lit)  # one kernel for all, before compress and the gathers read them
        idx, real = _compress(lit)
        g = lambda x: dr.gather(type(x), x, idx)
        out = dr.full(self.types.Float, 1.0, dr.width(lit))
        dr.scatter(out, trace(g(o), g(sdir), g(dist), real), idx, real)
        return out

    def shadow_rays(self, h: Hit, active):
        """How many shadow rays ``local`` casts at h: one per light in front of the surface (UInt32)."""
        n = self.types.m.UInt32(0)
        for pos, _ in self.lights:
            n += self.types.m.UInt32(active & (dr.dot(h.n, pos - h.p) > 0))
        return n

    @staticmethod
    def reflect(d, n):
        return d - 2.0 * dr.dot(d, n) * n

    def refract(self, d, h: Hit):
        """Snell refraction of d at h; total internal reflection falls back to the mirror direction."""
        eta = dr.select(h.entering, dr.rcp(h.mat.ior), h.mat.ior)
        cos_i = -dr.dot(d, h.n)
        k = 1.0 - eta * eta * (1.0 - cos_i * cos_i)
        tir = k < 0
        t_dir = eta * d + (eta * cos_i - dr.sqrt(dr.maximum(k, 0.0))) * h.n
        return dr.normalize(dr.select(tir, self.reflect(d, h.n), t_dir))

    @property
    def bounces(self) -> bool:
        return self.max_depth > 0 and (self.features["reflection"] or self.features["refraction"])

    # -- the ray list (the paper's) ---------------------------------------------------------------
    def secondary(self, d, h: Hit):
        """The one secondary ray of the ray list at h: (direction, weight, mirror); weight 0: none."""
        m = self.types.m
        nd = self.types.Vec3(d)
        w = self.types.Float(0)
        mirror = m.Bool(False)
        if self.features["reflection"]:
            mirror = h.mat.kr > 0
            nd = dr.select(mirror, self.reflect(d, h.n), nd)
            w = dr.select(mirror, h.mat.kr, w)
        if self.features["refraction"]:
            glass = (w == 0) & (h.mat.opacity < 1)
            nd = dr.select(glass, self.refract(d, h), nd)
            w = dr.select(glass, 1.0 - h.mat.opacity, w)
        return nd, w, mirror

    def trace_list(self, o, d, active=True, count=False):
        """Radiance (Vec3) along primary rays o + t d (unit d), following one secondary ray per hit.

        count=True also returns the rays each lane cast, by kind (dict of UInt32), compiled in
        only then (by the one-kernel form, which casts the same rays).
        """
        if (self.compact or self.bins is not None) and not count and active is True:
            return self._trace_wavefront(o, d)
        return self._trace_in_one_kernel(o, d, active, count)

    def _next_pass(self, alive, o, d):
        """(idx, real) of the next pass: the lanes it traces, in order, and which of them are rays.

        Compacting keeps the alive lanes only (``dr.compress``, image order); binning orders the
        lanes by ``RayBins`` key, the rays that end last when not compacting. Binning makes three
        launches more per bounce (histogram, prefix sum, scatter)."""
        if self.compact:
            idx, real = _compress(alive)
        else:
            idx, real = dr.arange(dr.uint32_array_t(type(alive)), dr.width(alive)), alive
        if self.bins is not None:
            g = lambda x: dr.gather(type(x), x, idx)
            key = self.bins.key(g(o), g(d), real)
            dr.eval(key)
            order = _binned(key, self.bins.dead + 1)
            idx, real = dr.gather(type(idx), idx, order), dr.gather(type(real), real, order)
        return idx, real

    def _trace_wavefront(self, o, d):
        """``trace_list`` as a wavefront: one pass per depth.

        In one kernel a SIMD packet keeps its 16 lanes until its last ray ends, idle lanes and
        all, and runs the shadow loops with the unlit lanes masked off. Here each depth's rays are
        traced in kernels of their own: compacted, gathered into full packets (``dr.compress``),
        and so are the shadow rays (``_shadow``); binned, ordered so that a packet's rays leave
        nearby points into one octant (``_next_pass``). Contributions are added to each pixel in
        the order of the one-kernel form, so the image is the same bit for bit.
        """
        V, F, U = self.types.Vec3, self.types.Float, self.types.m.UInt32
        n = dr.width(o)
        radiance = dr.zeros(V, n)
        lane = dr.arange(U, n)
        weight = dr.full(F, 1.0, n)
        real = self.types.m.Bool(True)
        for depth in range(self.max_depth + 1 if self.bounces else 1):
            hit, th, tri, u, v = self.traverser.closest(o, d, 0.0, dr.inf, real)
            h = self.surface(tri, u, v, d, hit)
            dr.eval(hit, h)
            if not self.bounces:
                return dr.select(hit, self.local(h, d, hit), self.background)
            L = dr.select(hit, self.local(h, d, hit), self.background) * weight
            # Gather, add, scatter: a frozen frame cannot replay dr.compress after a scatter_add
            # on LLVM without tracing the frame anew (Dr.Jit 1.5 must dry-run it).
            dr.scatter(radiance, dr.gather(V, radiance, lane, real) + L, lane, real)
            if depth == self.max_depth:
                break
            nd, w, _ = self.secondary(d, h)
            alive = hit & (w > 0)
            o, d, weight = self.offset(h, nd), nd, weight * w
            dr.eval(alive, o, d, weight, radiance)
            idx, real = self._next_pass(alive, o, d)
            g = lambda x: dr.gather(type(x), x, idx)
            lane, o, d, weight = g(lane), g(o), g(d), g(weight)
        return radiance

    @dr.syntax
    def _trace_in_one_kernel(self, o, d, active=True, count=False):
        t, m = self.types, self.types.m
        V, F = t.Vec3, t.Float
        radiance = V(0)
        weight = F(1)
        depth = m.UInt32(0)
        alive = m.Bool(active)
        shadow = m.UInt32(0)
        reflection = m.UInt32(0)
        refraction = m.UInt32(0)
        if self.bounces:
            while alive:
                hit, th, tri, u, v = self.traverser.closest(o, d, 0.0, dr.inf, alive)
                radiance += dr.select(alive & ~hit, self.background * weight, 0.0)
                alive &= hit
                h = self.surface(tri, u, v, d, alive)
                radiance += dr.select(alive, self.local(h, d, alive) * weight, 0.0)
                if count:
                    shadow += self.shadow_rays(h, alive)
                nd, w, mirror = self.secondary(d, h)
                depth += 1
                alive &= (w > 0) & (depth <= self.max_depth)
                if count:
                    reflection += m.UInt32(alive & mirror)
                    refraction += m.UInt32(alive & ~mirror)
                o = self.offset(h, nd)
                d = nd
                weight *= w
        else:
            hit, th, tri, u, v = self.traverser.closest(o, d, 0.0, dr.inf, alive)
            h = self.surface(tri, u, v, d, hit)
            radiance = dr.select(hit, self.local(h, d, hit), self.background)
            if count:
                shadow = self.shadow_rays(h, hit)
        counts = {"primary": dr.full(m.UInt32, 1, dr.width(o)), "shadow": shadow,
                  "reflection": reflection, "refraction": refraction}
        return (radiance, counts) if count else radiance

    # -- the full ray tree -------------------------------------------------------------------------
    def trace_tree(self, o, d, count=None):
        """Radiance (Vec3, one per input ray) following reflection *and* refraction at every hit.

        A wavefront: level k holds every ray of depth k with its weight, traced and shaded once.
        A ray's radiance is its own contribution plus its children's, summed bottom-up by
        gathers (``_Level``): every pixel's sum has one order, so the image is the same bit for
        bit on any number of threads. (A scatter_add of each level into the pixels would add in
        the order the threads reach them: Dr.Jit 1.5's LLVM backend expands a target of up to
        1M entries into per-thread copies summed at the end, ReduceMode.Expand, and adds larger
        ones atomically.) count: optional dict accumulating rays per kind on the host.
        """
        n = dr.width(o)
        weight = dr.full(self.types.Float, 1.0, n)
        kinds = {"primary": n}
        levels = []
        for depth in range(self.max_depth + 1):
            hit, th, tri, u, v = self.traverser.closest(o, d, 0.0, dr.inf, True)
            # One traversal a level; the surface (a few gathers) is recomputed where it is read
            # rather than kept: a Hit is 26 values a ray.
            dr.eval(hit, tri, u, v)
            h = self.surface(tri, u, v, d, hit)
            level = _Level(dr.select(hit, self.local(h, d, hit), self.background) * weight)
            levels.append(level)
            shadows = self.shadow_rays(h, hit)
            children = self._tree_children() if depth < self.max_depth and self.bounces else []
            masks = [hit & has(h) for _, has, _ in children]
            dr.eval(level.own, shadows, masks)  # one kernel for the shading and which rays have children
            kinds["shadow"] = kinds.get("shadow", 0) + int(dr.sum(shadows)[0])
            parts = []
            for (kind, _, ray), mask in zip(children, masks):
                idx = dr.compress(mask)
                kinds[kind] = kinds.get(kind, 0) + dr.width(idx)
                if dr.width(idx) == 0:
                    continue
                level.link(idx, sum(dr.width(p[1]) for p in parts))
                g = lambda x: dr.gather(type(x), x, idx)
                dg = g(d)
                hg = self.surface(g(tri), g(u), g(v), dg, True)
                nd, w = ray(dg, hg)
                parts.append((self.offset(hg, nd), nd, g(weight) * w))
            if not parts:
                break
            o, d, weight = (_concat([p[i] for p in parts]) for i in range(3))
            dr.eval(o, d, weight, level.children)
        if count is not None:
            for k, c in kinds.items():
                count[k] = count.get(k, 0) + c
        radiance = None
        for level in reversed(levels):
            radiance = level.radiance(radiance)
        return radiance

    def _tree_children(self):
        """The secondary rays the ray tree follows at a hit h, by kind, in the order their
        radiance is added: (kind, has(h) -> Bool, ray(d, h) -> (direction, weight))."""
        out = []
        if self.features["reflection"]:
            out.append(("reflection", lambda h: h.mat.kr > 0, lambda d, h: (self.reflect(d, h.n), h.mat.kr)))
        if self.features["refraction"]:
            out.append(("refraction", lambda h: h.mat.opacity < 1,
                        lambda d, h: (self.refract(d, h), 1.0 - h.mat.opacity)))
        return out


NO_CHILD = 0xFFFFFFFF
"""A ray's child of one kind where it has none (``_Level.children``)."""


@dataclass
class _Level:
    """One level of the ray tree: ``own`` (Vec3 per ray: its weighted contribution) and, per
    kind of child traced, ``children``: each ray's child in the next level (UInt32 per ray,
    ``NO_CHILD`` where it has none of that kind)."""
    own: object
    children: list = field(default_factory=list)

    def link(self, idx, offset: int):
        """The next level's rays offset, offset + 1, ... are children of this level's rays idx."""
        U = type(idx)
        child = dr.full(U, NO_CHILD, dr.width(self.own))
        dr.scatter(child, dr.arange(U, dr.width(idx)) + offset, idx)  # idx: distinct lanes
        self.children.append(child)

    def radiance(self, below):
        """Radiance of this level's rays: own plus, in kind order, each child's (``below``: the
        next level's radiance, None for the last level)."""
        out = self.own
        for child in self.children:
            out = out + dr.gather(type(out), below, child, child != NO_CHILD)
        return out


def _compress(mask):
    """(idx, real): the lanes where ``mask`` holds, in order, and lane 0 always, with ``real``
    masking the first kind. The extra lane keeps every pass non-empty: Dr.Jit cannot combine an
    empty array with a literal, and a frozen frame must replay whatever a pass holds."""
    first = dr.arange(dr.uint32_array_t(type(mask)), dr.width(mask)) == 0
    idx = dr.compress(mask | first)
    return idx, dr.gather(type(mask), mask, idx)


def _concat(arrays):
    """Concatenate Dr.Jit arrays (or Vec3 of them) along the lane axis."""
    if len(arrays) == 1:
        return arrays[0]
    first = arrays[0]
    if dr.depth_v(first) > 1:
        return type(first)(*[_concat([a[i] for a in arrays]) for i in range(len(first))])
    total = sum(dr.width(a) for a in arrays)
    out = dr.empty(type(first), total)
    offset = 0
    for a in arrays:
        w = dr.width(a)
        dr.scatter(out, a, dr.arange(dr.uint32_array_t(type(first)), w) + offset)
        offset += w
    return out
