"""Mitsuba 3 reference renders of a scene file: the ``whitted`` integrator and stock AOVs.

The reference shares no scene reading with gridrt: ``harness.mitsuba_scene`` builds the Mitsuba
scene from the file with the harness's own TOML/MTL readers and Mitsuba's ``obj``/``ply`` plugins.
Mitsuba does the camera model (its ``perspective`` sensor), the ray-triangle intersection (Embree
on ``llvm_ad_rgb``, OptiX on ``cuda_ad_rgb``), the hit point and normals (its
``SurfaceInteraction3f``: ``si.p``, ``si.n``, ``si.sh_frame.n``), the point emitters' ``I / r^2``
and the pixel loop and film (``mi.render`` with a non-jittered ``stratified`` sampler and a ``box``
filter, so every sample sits at the centre of its stratum). The shading model is docs/whitted.md,
written here a second time; where it departs from Mitsuba's conventions (the normals flipped to
face the ray by Ng, no 1/pi in the diffuse term) this file follows the doc (see its "The Mitsuba
reference" section, which also lists what the two sides still share).

Typical use::

    img = render_whitted("scenes/Pri_I.toml", width=96, height=72)   # (H, W, 3) float32 linear RGB
    aov = render_aov("scenes/Pri_I.toml", width=96, height=72)       # {'t': (H, W) float32, 'tri': (H, W) int32}

A scene is given as its file (with the overrides width, height, max_depth, spp, ray_tree), a
``harness.scenefile.SceneFile``, or a gridrt ``Scene``, of which only the file name and image size
are taken (``mitsuba_scene.scene_file``).
"""
from __future__ import annotations

import numpy as np

from .mitsuba_scene import (MITSUBA_VARIANTS, MitsubaScene, ShapeTable, activate, camera_rays,  # noqa: F401
                            clip_planes, resolve_variant, scene_file, sensor_rays, to_mitsuba)

import drjit as dr  # noqa: E402  (after harness.mitsuba_scene, which configures libLLVM first)
import mitsuba as mi  # noqa: E402

OFFSET_ULPS = 64
"""Secondary rays start this many float spacings off the surface (docs/whitted.md, ``offset``)."""

MAX_SHADOW_CROSSINGS = 4096
"""Guard on the number of transparent surfaces a shadow ray may cross (never reached in practice;
it only keeps a degenerate configuration from spinning forever)."""

_SCENE_KEYS = ("width", "height", "max_depth", "spp", "ray_tree")


def set_variant(variant: str | None = None):
    """Activate the Mitsuba variant and return the ``mitsuba`` module."""
    activate(variant)
    _register()
    return mi


# ---------------------------------------------------------------------------------------------
# the whitted integrator
# ---------------------------------------------------------------------------------------------
_CLASSES: dict[str, type] = {}


def _slot_read(slots: list, index):
    """``slots[index]`` for a per-lane index (0 <= index < len(slots))."""
    value = slots[0]
    for i in range(1, len(slots)):
        value = dr.select(index == i, slots[i], value)
    return value


def _slot_write(slots: list, value, index, mask) -> list:
    """``slots`` with ``slots[index] = value`` where ``mask``."""
    return [dr.select(mask & (index == i), value, s) for i, s in enumerate(slots)]


def integrator_class():
    """``WhittedIntegrator`` for the active Mitsuba variant (a ``mi.SamplingIntegrator`` subclass).

    Mitsuba's Python classes are per variant, so the class is made once per variant.
    """
    variant = mi.variant()
    if variant not in _CLASSES:
        _CLASSES[variant] = _make_class()
    return _CLASSES[variant]


def _register():
    cls = integrator_class()
    if getattr(cls, "_registered", False):
        return
    mi.register_integrator("whitted", lambda props: cls(props))
    cls._registered = True


def _make_class():
    # dr.syntax re-compiles the methods below and resolves names as module globals: they use the
    # module's ``mi``/``dr`` (``mi`` dispatches to the active variant), never closure variables.

    class WhittedIntegrator(mi.SamplingIntegrator):
        """docs/whitted.md as a Mitsuba integrator.

        Properties: ``max_depth`` (int, default 5), ``ray_tree`` ('list' | 'tree'), ``shadows``
        (bool, default True; False treats every shadow ray as unoccluded, which exists only to
        show that the image gate notices missing shadows), ``output`` ('radiance' or
        'direction': ``0.5 + 0.5 d`` of the camera ray, for checking the sampling pattern).

        The shapes' materials, ambient and background come from the scene file through
        ``bind(mitsuba_scene)``, which must be called before rendering.
        """

        def __init__(self, props=None):
            props = mi.Properties() if props is None else props
            super().__init__(props)
            self.max_depth = int(props.get("max_depth", 5))
            self.ray_tree = str(props.get("ray_tree", "list"))
            self.shadows = bool(props.get("shadows", True))
            self.output = str(props.get("output", "radiance"))
            if self.max_depth < 0:
                raise ValueError("max_depth must be >= 0")
            if self.ray_tree not in ("list", "tree"):
                raise ValueError(f"ray_tree must be 'list' or 'tree', got {self.ray_tree!r}")
            if self.output not in ("radiance", "direction"):
                raise ValueError(f"output must be 'radiance' or 'direction', got {self.output!r}")
            self.bound = False

        # -- data --------------------------------------------------------------------------------
        def bind(self, ms: MitsubaScene) -> "WhittedIntegrator":
            """Upload the materials of ``ms`` (``to_mitsuba(scene_file)``), one per shape slot."""
            self.table = ShapeTable.build(ms)
            self.registry_slot = mi.UInt32(self.table.registry_slot)
            mats = [s.material.as_arrays() for s in ms.file.shapes]
            for key in ("ka", "kd", "ks"):
                setattr(self, f"mat_{key}", mi.Float(np.concatenate([m[key] for m in mats])))
            for key, attr in (("ns", "ns"), ("reflectivity", "kr"), ("opacity", "opacity"), ("ior", "ior")):
                setattr(self, f"mat_{attr}", mi.Float(np.array([m[key] for m in mats], np.float32)))
            self.ambient = mi.ScalarColor3f(*ms.file.ambient.tolist())
            self.background = mi.ScalarColor3f(*ms.file.background.tolist())
            self.n_lights = len(ms.file.lights)
            self.bound = True
            return self

        def aov_names(self):
            return []

        def to_string(self):
            return (f"WhittedIntegrator[max_depth={self.max_depth}, ray_tree={self.ray_tree!r}, "
                    f"shadows={self.shadows}]")

        # -- hit records -------------------------------------------------------------------------
        def _slot(self, si, active):
            """The shape slot (index into the scene file's shapes, hence its material) of a hit."""
            return dr.gather(mi.UInt32, self.registry_slot, dr.reinterpret_array(mi.UInt32, si.shape), active)

        def _offset_scale(self, si, active):
            """docs/whitted.md's offset scale m of the hit triangle, from its corners in Mitsuba's mesh."""
            mesh = mi.MeshPtr(si.shape)
            fi = mesh.face_indices(si.prim_index, active)
            p0 = mesh.vertex_position(fi.x, active)
            p1 = mesh.vertex_position(fi.y, active)
            p2 = mesh.vertex_position(fi.z, active)
            lo = dr.minimum(dr.minimum(p0, p1), p2)
            hi = dr.maximum(dr.maximum(p0, p1), p2)
            return dr.maximum(dr.maximum(dr.abs(lo), dr.abs(hi)), dr.max(hi - lo))

        @staticmethod
        def _offset(p, ng, scale, d_new):
            """docs/whitted.md: ``p + s OFFSET_ULPS Ng * ulp(m)`` per component, ``s = sign(Ng . d_new)``,
            ulp(m) the float32 spacing in the binade of the offset scale m (at least 2^-63)."""
            bits = dr.reinterpret_array(mi.Vector3i, dr.maximum(scale, 2.0 ** -63)) & 0x7F800000
            ulp = dr.reinterpret_array(mi.Vector3f, bits) * (2.0 ** -23)
            s = dr.select(dr.dot(ng, d_new) >= 0, OFFSET_ULPS, -OFFSET_ULPS)
            return p + ng * (ulp * s)

        # -- shadow rays -------------------------------------------------------------------------
        @dr.syntax
        def _transmittance(self, scene, o, c, active):
            """Product of ``1 - opacity`` over every surface between ``o`` and the light at ``c``."""
            T = mi.Float(1.0)
            go = mi.Bool(active)
            crossings = mi.UInt32(0)
            while go:
                to_c = c - o
                dist = dr.norm(to_c)
                d = to_c / dist
                # (Ray3f's 3-argument constructor takes a time, not a maxt)
                si = scene.ray_intersect(mi.Ray3f(mi.Ray3f(o, d), dist), ray_flags=mi.RayFlags.All, coherent=False,
                                         active=go)
                hit = go & si.is_valid()
                slot = self._slot(si, hit)
                T[hit] *= 1.0 - dr.gather(mi.Float, self.mat_opacity, slot, hit)
                crossings += 1
                go = hit & (T > 0) & (crossings < MAX_SHADOW_CROSSINGS)
                # continue just past the surface crossed, so that it is counted once
                o[go] = self._offset(si.p, si.n, self._offset_scale(si, go), d)
            return T

        # -- one hit -----------------------------------------------------------------------------
        @dr.syntax
        def _local(self, scene, p, ng, scale, n, d, slot, active):
            """L_local of docs/whitted.md at hit point ``p`` (ambient + Phong over point lights).

            The diffuse term is ``kd N.L I / r^2`` as the doc writes it: no 1/pi (Mitsuba's
            ``diffuse`` BSDF would divide by pi), and no Mitsuba BSDF is used.
            """
            ka = dr.gather(mi.Color3f, self.mat_ka, slot, active)
            kd = dr.gather(mi.Color3f, self.mat_kd, slot, active)
            ks = dr.gather(mi.Color3f, self.mat_ks, slot, active)
            ns = dr.gather(mi.Float, self.mat_ns, slot, active)
            L = mi.Color3f(ka * self.ambient)
            if dr.hint(self.n_lights > 0, mode="scalar"):
                emitters = scene.emitters_dr()
                it = dr.zeros(mi.Interaction3f)
                it.p = p
                j = mi.UInt32(0)
                while j < self.n_lights:
                    emitter = dr.gather(mi.EmitterPtr, emitters, j, active)
                    # a point emitter's sample is deterministic: its position, I / r^2
                    ds, I_r2 = emitter.sample_direction(it, mi.Point2f(0.5, 0.5), active)
                    ldir = ds.d
                    nl = dr.dot(n, ldir)
                    lit = active & (nl > 0)
                    S = mi.Float(1.0)
                    if dr.hint(self.shadows, mode="scalar"):
                        S = self._transmittance(scene, self._offset(p, ng, scale, ldir), ds.p, lit)
                    r = n * (2.0 * nl) - ldir
                    rv = dr.maximum(dr.dot(r, -d), 0.0)
                    # rv^ns with 0^0 = 1
                    # (dr.power can return -inf instead of a result below the smallest float)
                    power = dr.power(rv, ns)
                    phong = dr.select(ns == 0, 1.0, dr.select((rv > 0) & (power > 0), power, 0.0))
                    term = (kd * nl + ks * phong) * I_r2 * S
                    L[lit] += term
                    j += 1
            return L

        # -- the ray list / ray tree -------------------------------------------------------------
        @dr.syntax
        def trace(self, scene, ray, active=True):
            """Radiance (Color3f) of camera rays ``ray`` following docs/whitted.md."""
            tree = self.ray_tree == "tree"
            depth_max = self.max_depth
            # Explicit stack of pending rays (origin, direction, weight, depth). The list pushes at
            # most one child per hit (one slot); a depth-first tree walk holds at most one pending
            # sibling per level plus two children. The slots are loop registers addressed by
            # select; Dr.Jit's local memory (dr.alloc_local) corrupted the LLVM kernels that also
            # call Embree here.
            size = depth_max + 2 if tree else 1
            st_o = [mi.Point3f(ray.o)] + [mi.Point3f(0.0)] * (size - 1)
            st_d = [mi.Vector3f(ray.d)] + [mi.Vector3f(0.0)] * (size - 1)
            st_w = [mi.Float(1.0)] + [mi.Float(0.0)] * (size - 1)
            st_k = [mi.UInt32(0)] * size
            sp = dr.select(active, mi.UInt32(1), mi.UInt32(0))
            L = mi.Color3f(0.0)
            while sp > 0:
                sp -= 1
                o = _slot_read(st_o, sp)
                d = _slot_read(st_d, sp)
                w = _slot_read(st_w, sp)
                k = _slot_read(st_k, sp)
                si = scene.ray_intersect(mi.Ray3f(o, d), ray_flags=mi.RayFlags.All, coherent=True)
                hit = si.is_valid()
                L[~hit] += w * self.background

                slot = self._slot(si, hit)
                # Mitsuba's si.n is the unit Ng of the winding and si.sh_frame.n the normalised
                # interpolated vertex normal (Ng itself for a part loaded with face normals),
                # neither turned towards the ray; docs/whitted.md flips both by Ng alone.
                p, ng = si.p, si.n
                scale = self._offset_scale(si, hit)
                dn = dr.dot(ng, d)
                entering = dn < 0
                flip = dn > 0
                n = dr.select(flip, -si.sh_frame.n, si.sh_frame.n)
                L[hit] += w * self._local(scene, p, ng, scale, n, d, slot, hit)

                # secondary rays
                kr = dr.gather(mi.Float, self.mat_kr, slot, hit)
                opacity = dr.gather(mi.Float, self.mat_opacity, slot, hit)
                ior = dr.gather(mi.Float, self.mat_ior, slot, hit)
                more = hit & (k < depth_max)
                d_refl = d - n * (2.0 * dr.dot(d, n))
                eta = dr.select(entering, dr.rcp(ior), ior)
                cos_i = -dr.dot(d, n)
                kk = 1.0 - eta * eta * (1.0 - cos_i * cos_i)
                tir = kk < 0
                d_refr = d * eta + n * (eta * cos_i - dr.sqrt(dr.maximum(kk, 0.0)))
                d_trans = dr.select(tir, d_refl, d_refr)  # total internal reflection
                reflects = more & (kr > 0)
                if dr.hint(tree, mode="scalar"):
                    refracts = more & (opacity < 1)
                else:
                    refracts = more & ~(kr > 0) & (opacity < 1)
                # push the transmitted ray first so that the reflected one is walked first
                for push, d_new, w_new in ((refracts, d_trans, w * (1.0 - opacity)),
                                           (reflects, d_refl, w * kr)):
                    st_o = _slot_write(st_o, self._offset(p, ng, scale, d_new), sp, push)
                    st_d = _slot_write(st_d, d_new, sp, push)
                    st_w = _slot_write(st_w, w_new, sp, push)
                    st_k = _slot_write(st_k, k + 1, sp, push)
                    sp += dr.select(push, mi.UInt32(1), mi.UInt32(0))
            return L

        def sample(self, scene, sampler, ray, medium=None, active=True):
            if not self.bound:
                raise RuntimeError("WhittedIntegrator.bind(mitsuba_scene) must be called before rendering")
            if self.output == "direction":
                return mi.Color3f(0.5 + 0.5 * ray.d), mi.Bool(active), []
            return self.trace(scene, mi.Ray3f(ray), mi.Bool(active)), mi.Bool(active), []

    return WhittedIntegrator


# ---------------------------------------------------------------------------------------------
# rendering
# ---------------------------------------------------------------------------------------------
def _render_frame(mi_scene, integrator, spp: int):
    # Everything the render reads is an argument, so that dr.freeze can record and replay it.
    return mi.render(mi_scene, integrator=integrator, spp=spp, seed=0)


def _split(kw: dict) -> tuple[dict, dict]:
    """(scene overrides, integrator properties) of keyword arguments."""
    return {k: kw.pop(k) for k in _SCENE_KEYS if k in kw}, kw


class Reference:
    """A converted scene ready to render repeatedly (the conversion is paid once).

    ``Reference(source, variant=None, **kw)``; ``render()`` -> (H, W, 3) float32 linear RGB.
    ``kw``: the scene overrides width, height, max_depth, spp (samples per pixel axis), ray_tree
    (None keeps the file's), ``stored_as`` (a float dtype the vertices and normals are rounded
    to, as a renderer storing them so sees them: ``mitsuba_scene.to_mitsuba``), and the
    integrator's shadows / output. ``render(frozen=True)``
    replays a ``dr.freeze`` recording of the render, the integrator passed in as an input; its
    first call checks that the recorded image equals the traced one bit for bit and raises
    otherwise.
    """

    def __init__(self, source, variant: str | None = None, **kw):
        overrides, props = _split(dict(kw))
        stored_as = props.pop("stored_as", None)
        set_variant(variant)
        self.variant = mi.variant()
        self.file = scene_file(source, **overrides)
        self.spp = self.file.spp
        self.converted = to_mitsuba(self.file, stored_as=stored_as)
        self.mi_scene = self.converted.scene
        desc = {"type": "whitted", "max_depth": self.file.max_depth, "ray_tree": self.file.ray_tree, **props}
        self.integrator = mi.load_dict(desc)
        self.integrator.bind(self.converted)
        self._frozen = None

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the image."""
        return self.file.camera.width, self.file.camera.height

    def render(self, frozen: bool = False) -> np.ndarray:
        if mi.variant() != self.variant:
            mi.set_variant(self.variant)
        first = frozen and self._frozen is None
        if first:
            self._frozen = dr.freeze(_render_frame)
        fn = self._frozen if frozen else _render_frame
        out = np.array(fn(self.mi_scene, self.integrator, self.spp ** 2), dtype=np.float32)[..., :3].copy()
        if first and not np.array_equal(out, self.render()):
            self._frozen = None
            raise RuntimeError(f"Mitsuba's frozen render of {self.variant} differs from its traced one")
        return out


def render_whitted(source, variant: str | None = None, **kw) -> np.ndarray:
    """Mitsuba's render of a scene with the ``whitted`` integrator: (H, W, 3) float32 linear RGB.

    ``variant``: 'llvm_ad_rgb', 'cuda_ad_rgb' (or 'llvm'/'cuda'), None = CUDA when available.
    ``kw``: scene overrides (width, height, max_depth, spp, ray_tree), ``stored_as`` (see
    ``Reference``) and integrator properties (shadows, output).
    """
    return Reference(source, variant=variant, **kw).render()


def render_aov(source, variant: str | None = None, stored_as=None, **overrides) -> dict[str, np.ndarray]:
    """Primary hits through Mitsuba's stock ``aov`` integrator, one sample at each pixel centre
    (``stored_as``: see ``Reference``; ``overrides``: the scene's, spp ignored).

    Returns ``t`` (H, W) float32: distance from the eye along the unit ray (0 on a miss), and
    ``tri`` (H, W) int32: the scene triangle hit (docs/scene-format.md's numbering), -1 on a miss.
    """
    activate(variant)
    sf = scene_file(source, **{k: v for k, v in overrides.items() if k != "spp"})
    ms = to_mitsuba(sf, spp=1, stored_as=stored_as)
    aov = mi.load_dict({"type": "aov", "aovs": "dd:depth,pi:prim_index,si:shape_index"})
    out = np.array(mi.render(ms.scene, integrator=aov, spp=1, seed=0), dtype=np.float64)
    depth, prim, shape = out[..., 0], out[..., 1], out[..., 2]
    hit = shape > 0  # a miss leaves a null shape pointer, registry id 0
    tri = ShapeTable.build(ms).triangles(np.rint(shape), np.rint(prim), hit)
    # Mitsuba's rays start on the near plane: add back near / cos(angle to the view axis)
    _, d = camera_rays(ms, 1)
    f = sf.camera.target - sf.camera.eye
    cos = (d.astype(np.float64) @ (f / np.linalg.norm(f))).reshape(depth.shape)
    t = np.where(hit, depth + ms.near / cos, 0.0)
    return {"t": t.astype(np.float32), "tri": tri.reshape(depth.shape)}
