"""Mitsuba 3 reference renders of a gridrt ``Scene``: the ``whitted`` integrator and stock AOVs.

The reference shares nothing with gridrt's renderer except the plain scene data. Mitsuba does the
camera model (its ``perspective`` sensor), the ray-triangle intersection (Embree on
``llvm_ad_rgb``, OptiX on ``cuda_ad_rgb``), the point emitters' ``I / r^2`` and the pixel loop and
film (``mi.render`` with a non-jittered ``stratified`` sampler and a ``box`` filter, so every sample
sits at the centre of its stratum: exactly ``Camera.primary_rays``). The shading model is
docs/whitted.md, implemented here a second time.

Conversion layout: one ``mi.Mesh`` per used material, named ``mat<k>`` (k = index into
``scene.materials``); the mesh's faces are the scene's faces of that material in scene order. A hit
on shape ``mat<k>``, primitive ``i`` is therefore gridrt triangle
``np.flatnonzero(scene.material_ids == k)[i]``; ``ShapeTable`` holds that map as gather tables
keyed by Mitsuba's shape registry id (what ``si.shape`` and the ``aov`` integrator's
``shape_index`` carry).

Typical use::

    img = render_whitted(scene)                 # (H, W, 3) float32 linear RGB
    aov = render_aov(scene)                     # {'t': (H, W) float32, 'tri': (H, W) int32}

``import gridrt`` (done below) must precede the first ``import mitsuba``: it points Dr.Jit at a
libLLVM that Mitsuba's kernels do not crash.
"""
from __future__ import annotations

import dataclasses

import numpy as np

import gridrt  # noqa: F401  (configures DRJIT_LIBLLVM_PATH before drjit/mitsuba load)
from gridrt import backend as _backend

import drjit as dr  # noqa: E402  (after gridrt, see above)
import mitsuba as mi  # noqa: E402
from gridrt.scene import Scene

MITSUBA_VARIANTS = {"llvm": "llvm_ad_rgb", "cuda": "cuda_ad_rgb"}
"""gridrt backend name -> the Mitsuba variant used for the reference."""

OFFSET_ULPS = 64
"""Secondary rays start this many float spacings off the surface (docs/whitted.md, ``offset``)."""

MAX_SHADOW_CROSSINGS = 4096
"""Guard on the number of transparent surfaces a shadow ray may cross (never reached in practice;
it only keeps a degenerate configuration from spinning forever)."""


# ---------------------------------------------------------------------------------------------
# variant handling
# ---------------------------------------------------------------------------------------------
def resolve_variant(variant: str | None = None) -> str:
    """Mitsuba variant name for ``variant`` ('llvm_ad_rgb', 'cuda_ad_rgb', 'llvm', 'cuda' or None).

    None picks CUDA when a GPU is visible, else LLVM (the same rule as ``gridrt.backend``).
    """
    if variant is None:
        variant = "cuda" if _backend.has_cuda() else "llvm"
    variant = MITSUBA_VARIANTS.get(variant, variant)
    if variant not in MITSUBA_VARIANTS.values():
        raise ValueError(f"unknown Mitsuba variant {variant!r}: use one of {sorted(MITSUBA_VARIANTS.values())}")
    return variant


def set_variant(variant: str | None = None):
    """Activate the Mitsuba variant and return the ``mitsuba`` module."""
    variant = resolve_variant(variant)
    _backend.resolve("cuda" if variant.startswith("cuda") else "llvm")  # clear error when unusable
    if mi.variant() != variant:
        mi.set_variant(variant)
    _register()
    return mi


# ---------------------------------------------------------------------------------------------
# scene conversion
# ---------------------------------------------------------------------------------------------
def _scene_scale(scene: Scene) -> float:
    lo, hi = scene.bounds()
    centre = 0.5 * (lo + hi)
    return float(max(np.linalg.norm(hi - lo), np.linalg.norm(scene.camera.eye - centre), 1e-3))


def clip_planes(scene: Scene) -> tuple[float, float]:
    """(near, far) clip distances of the Mitsuba sensor.

    Mitsuba's perspective sensor starts primary rays on the near plane, ``near / cos`` from the eye
    along the ray; the near plane is kept tiny against the scene so that nothing is clipped, and
    ``render_aov`` adds the ``near / cos`` back to report distances from the eye.
    """
    s = _scene_scale(scene)
    return 1e-6 * s, 1e3 * s


def _sensor_dict(scene: Scene, spp: int) -> dict:
    cam = scene.camera
    near, far = clip_planes(scene)
    return {
        "type": "perspective",
        "fov_axis": "y",
        "fov": float(cam.fov),
        "near_clip": near,
        "far_clip": far,
        "to_world": mi.ScalarTransform4f().look_at(origin=cam.eye.tolist(), target=cam.target.tolist(),
                                                   up=cam.up.tolist()),
        # Non-jittered stratified sampling puts each of the n x n samples at its stratum's centre;
        # with spp = 1 that is the pixel centre.
        "sampler": {"type": "stratified", "sample_count": int(spp) ** 2, "jitter": False},
        "film": {
            "type": "hdrfilm",
            "width": cam.width,
            "height": cam.height,
            "pixel_format": "rgb",
            "component_format": "float32",
            # A box of radius 1/2 gives each sample to the pixel it lies in, with weight 1.
            "rfilter": {"type": "box"},
        },
    }


def _material_faces(scene: Scene) -> list[tuple[int, np.ndarray]]:
    """[(material index k, gridrt triangle ids with material k in scene order)] for used k."""
    return [(int(k), np.flatnonzero(scene.material_ids == k)) for k in np.unique(scene.material_ids)]


def _mesh(name: str, scene: Scene, tri_ids: np.ndarray):
    faces = scene.faces[tri_ids]
    used, local = np.unique(faces.reshape(-1), return_inverse=True)
    has_normals = scene.normals is not None
    mesh = mi.Mesh(name, len(used), len(faces), has_vertex_normals=has_normals, has_vertex_texcoords=False)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(np.ascontiguousarray(scene.vertices[used], np.float32).reshape(-1))
    params["faces"] = mi.UInt32(np.ascontiguousarray(local, np.uint32))
    if has_normals:
        params["vertex_normals"] = mi.Float(np.ascontiguousarray(scene.normals[used], np.float32).reshape(-1))
    params.update()
    return mesh


def to_mitsuba(scene: Scene, spp: int | None = None, variant: str | None = None):
    """The ``mi.Scene`` of ``scene``: meshes, point emitters and the sensor.

    One mesh per used material (id ``mat<k>``), with the scene's vertex normals when it has them;
    a ``point`` emitter per light (``intensity`` = the light's RGB, Mitsuba's point emitter falls
    off as ``I / r^2`` like gridrt's); a ``perspective`` sensor with ``fov_axis='y'`` looking from
    ``eye`` at ``target``. ``spp`` (samples per pixel axis, default ``scene.spp``) sets the
    sensor's stratified sampler. Uses the active Mitsuba variant unless ``variant`` is given.
    """
    if variant is not None:
        set_variant(variant)
    elif mi.variant() is None:
        set_variant(None)
    _register()
    spp = int(scene.spp if spp is None else spp)
    desc = {"type": "scene", "sensor": _sensor_dict(scene, spp)}
    for k, tri_ids in _material_faces(scene):
        desc[f"mat{k}"] = _mesh(f"mat{k}", scene, tri_ids)
    for i, light in enumerate(scene.lights):
        desc[f"light{i}"] = {"type": "point", "position": light.position.tolist(),
                             "intensity": {"type": "rgb", "value": light.intensity.tolist()}}
    return mi.load_dict(desc)


@dataclasses.dataclass
class ShapeTable:
    """Map from a Mitsuba hit (shape registry id, primitive index) to gridrt data.

    registry_slot (R,) uint32: registry id -> slot (position in ``slot_material``), R = max id + 1
    slot_material (S,) uint32: slot -> index into ``scene.materials``
    slot_base (S,) uint32: slot -> offset of the shape's first face in ``triangle_ids``
    triangle_ids (F,) uint32: ``slot_base[slot] + prim_index`` -> gridrt triangle id
    """
    registry_slot: np.ndarray
    slot_material: np.ndarray
    slot_base: np.ndarray
    triangle_ids: np.ndarray

    @classmethod
    def build(cls, mi_scene, scene: Scene) -> "ShapeTable":
        faces_of = dict(_material_faces(scene))
        regs, mats, bases, ids = [], [], [], []
        base = 0
        for shape in mi_scene.shapes():
            name = shape.id()
            if not name.startswith("mat"):
                raise ValueError(f"shape {name!r} was not made by to_mitsuba")
            k = int(name[3:])
            tri = faces_of[k]
            if shape.primitive_count() != len(tri):
                raise ValueError(f"shape {name!r} has {shape.primitive_count()} faces, the scene {len(tri)}")
            regs.append(int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(shape))[0]))
            mats.append(k)
            bases.append(base)
            ids.append(tri)
            base += len(tri)
        registry_slot = np.zeros(max(regs) + 1, np.uint32)
        registry_slot[regs] = np.arange(len(regs), dtype=np.uint32)
        return cls(registry_slot, np.asarray(mats, np.uint32), np.asarray(bases, np.uint32),
                   np.concatenate(ids).astype(np.uint32))

    def to_gridrt(self, shape_registry_id: np.ndarray, prim_index: np.ndarray, hit: np.ndarray) -> np.ndarray:
        """gridrt triangle ids (int32, -1 where ``hit`` is False) of numpy hit records."""
        reg = np.where(hit, shape_registry_id, 0).astype(np.int64)
        slot = self.registry_slot[np.clip(reg, 0, len(self.registry_slot) - 1)]
        flat = self.slot_base[slot].astype(np.int64) + np.where(hit, prim_index, 0).astype(np.int64)
        tri = self.triangle_ids[np.clip(flat, 0, len(self.triangle_ids) - 1)].astype(np.int32)
        return np.where(hit, tri, -1).astype(np.int32)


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

        Materials, geometry for the normals, ambient and background come from the gridrt scene
        through ``bind(scene, mi_scene)``, which must be called before rendering.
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
        def bind(self, scene: Scene, mi_scene) -> "WhittedIntegrator":
            """Upload the scene's materials and triangles; ``mi_scene`` = ``to_mitsuba(scene)``."""
            table = ShapeTable.build(mi_scene, scene)
            self.table = table
            self.registry_slot = mi.UInt32(table.registry_slot)
            self.slot_base = mi.UInt32(table.slot_base)
            self.triangle_ids = mi.UInt32(table.triangle_ids)
            self.slot_material = mi.UInt32(table.slot_material)
            mats = scene.materials
            self.mat_ka = mi.Float(np.concatenate([m.ka for m in mats]).astype(np.float32))
            self.mat_kd = mi.Float(np.concatenate([m.kd for m in mats]).astype(np.float32))
            self.mat_ks = mi.Float(np.concatenate([m.ks for m in mats]).astype(np.float32))
            self.mat_ns = mi.Float(np.array([m.ns for m in mats], np.float32))
            self.mat_kr = mi.Float(np.array([m.reflectivity for m in mats], np.float32))
            self.mat_opacity = mi.Float(np.array([m.opacity for m in mats], np.float32))
            self.mat_ior = mi.Float(np.array([m.ior for m in mats], np.float32))
            # triangle corners (and corner normals) in gridrt triangle order, (F*3, 3) flattened
            self.tri_p = mi.Float(scene.vertices[scene.faces].reshape(-1).astype(np.float32))
            self.has_normals = scene.normals is not None
            if self.has_normals:
                self.tri_n = mi.Float(scene.normals[scene.faces].reshape(-1).astype(np.float32))
            self.ambient = mi.ScalarColor3f(*scene.ambient.tolist())
            self.background = mi.ScalarColor3f(*scene.background.tolist())
            self.n_lights = len(scene.lights)
            self.bound = True
            return self

        def aov_names(self):
            return []

        def to_string(self):
            return (f"WhittedIntegrator[max_depth={self.max_depth}, ray_tree={self.ray_tree!r}, "
                    f"shadows={self.shadows}]")

        # -- hit records -------------------------------------------------------------------------
        def _hit(self, pi, active):
            """(gridrt triangle id, material index) of a preliminary intersection."""
            reg = dr.reinterpret_array(mi.UInt32, pi.shape)
            slot = dr.gather(mi.UInt32, self.registry_slot, reg, active)
            flat = dr.gather(mi.UInt32, self.slot_base, slot, active) + pi.prim_index
            tri = dr.gather(mi.UInt32, self.triangle_ids, flat, active)
            mat = dr.gather(mi.UInt32, self.slot_material, slot, active)
            return tri, mat

        def _surface(self, tri, uv, active):
            """(hit point from the barycentrics uv, unit Ng, the offset scale of docs/whitted.md)
            on triangle ``tri``. (``o + t d`` would carry the rounding of the ray's origin and
            length, more than the offset allows for.)"""
            p0 = dr.gather(mi.Point3f, self.tri_p, tri * 3 + 0, active)
            p1 = dr.gather(mi.Point3f, self.tri_p, tri * 3 + 1, active)
            p2 = dr.gather(mi.Point3f, self.tri_p, tri * 3 + 2, active)
            p = p0 * (1.0 - uv.x - uv.y) + p1 * uv.x + p2 * uv.y
            lo = dr.minimum(dr.minimum(p0, p1), p2)
            hi = dr.maximum(dr.maximum(p0, p1), p2)
            scale = dr.maximum(dr.maximum(dr.abs(lo), dr.abs(hi)), dr.max(hi - lo))
            return p, dr.normalize(dr.cross(p1 - p0, p2 - p0)), scale

        def _shading_normal(self, tri, uv, ng, active):
            if not self.has_normals:
                return ng
            n0 = dr.gather(mi.Vector3f, self.tri_n, tri * 3 + 0, active)
            n1 = dr.gather(mi.Vector3f, self.tri_n, tri * 3 + 1, active)
            n2 = dr.gather(mi.Vector3f, self.tri_n, tri * 3 + 2, active)
            # Mitsuba's prim_uv are the barycentrics (b1, b2) of corners 1 and 2
            b1, b2 = uv.x, uv.y
            return dr.normalize(n0 * (1.0 - b1 - b2) + n1 * b1 + n2 * b2)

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
                pi = scene.ray_intersect_preliminary(mi.Ray3f(mi.Ray3f(o, d), dist), coherent=False)
                hit = pi.is_valid()
                tri, mat = self._hit(pi, hit)
                T[hit] *= 1.0 - dr.gather(mi.Float, self.mat_opacity, mat, hit)
                crossings += 1
                go = hit & (T > 0) & (crossings < MAX_SHADOW_CROSSINGS)
                # continue just past the surface crossed, so that it is counted once
                q, ng, scale = self._surface(tri, pi.prim_uv, go)
                o[go] = self._offset(q, ng, scale, d)
            return T

        # -- one hit -----------------------------------------------------------------------------
        @dr.syntax
        def _local(self, scene, p, ng, scale, n, d, mat, active):
            """L_local of docs/whitted.md at hit point ``p`` (ambient + Phong over point lights)."""
            ka = dr.gather(mi.Color3f, self.mat_ka, mat, active)
            kd = dr.gather(mi.Color3f, self.mat_kd, mat, active)
            ks = dr.gather(mi.Color3f, self.mat_ks, mat, active)
            ns = dr.gather(mi.Float, self.mat_ns, mat, active)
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
                pi = scene.ray_intersect_preliminary(mi.Ray3f(o, d), coherent=True)
                hit = pi.is_valid()
                L[~hit] += w * self.background

                tri, mat = self._hit(pi, hit)
                p, ng, scale = self._surface(tri, pi.prim_uv, hit)
                dn = dr.dot(ng, d)
                entering = dn < 0
                flip = dn > 0  # triangles are two-sided; the side is decided by Ng alone
                n = self._shading_normal(tri, pi.prim_uv, ng, hit)
                n = dr.select(flip, -n, n)
                L[hit] += w * self._local(scene, p, ng, scale, n, d, mat, hit)

                # secondary rays
                kr = dr.gather(mi.Float, self.mat_kr, mat, hit)
                opacity = dr.gather(mi.Float, self.mat_opacity, mat, hit)
                ior = dr.gather(mi.Float, self.mat_ior, mat, hit)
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
                raise RuntimeError("WhittedIntegrator.bind(scene, mi_scene) must be called before rendering")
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


class Reference:
    """A converted scene ready to render repeatedly (the conversion is paid once).

    ``Reference(scene, variant=None, spp=None, **integrator_props)``; ``render()`` -> (H, W, 3)
    float32 linear RGB. ``integrator_props`` override max_depth / ray_tree (default: the scene's)
    and set shadows / output. ``render(frozen=True)`` replays a ``dr.freeze`` recording of the
    render, the integrator passed in as an input; its first call checks that the recorded image
    equals the traced one bit for bit and raises otherwise.
    """

    def __init__(self, scene: Scene, variant: str | None = None, spp: int | None = None, **props):
        set_variant(variant)
        self.variant = mi.variant()
        self.scene = scene
        self.spp = int(scene.spp if spp is None else spp)
        self.mi_scene = to_mitsuba(scene, spp=self.spp)
        desc = {"type": "whitted", "max_depth": scene.max_depth, "ray_tree": scene.ray_tree}
        desc.update(props)
        self.integrator = mi.load_dict(desc)
        self.integrator.bind(scene, self.mi_scene)
        self._frozen = None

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


def render_whitted(scene: Scene, variant: str | None = None, spp: int | None = None, **props) -> np.ndarray:
    """Mitsuba's render of ``scene`` with the ``whitted`` integrator: (H, W, 3) float32 linear RGB.

    ``variant``: 'llvm_ad_rgb', 'cuda_ad_rgb' (or 'llvm'/'cuda'), None = CUDA when available.
    ``spp``: samples per pixel axis (n -> n x n strata centres), default ``scene.spp``.
    ``props``: integrator properties (max_depth, ray_tree, shadows, output).
    """
    return Reference(scene, variant=variant, spp=spp, **props).render()


def render_aov(scene: Scene, variant: str | None = None) -> dict[str, np.ndarray]:
    """Primary hits through Mitsuba's stock ``aov`` integrator, one sample at each pixel centre.

    Returns ``t`` (H, W) float32: distance from the eye along the unit ray (0 on a miss), and
    ``tri`` (H, W) int32: the gridrt triangle id hit, -1 on a miss.
    """
    set_variant(variant)
    mi_scene = to_mitsuba(scene, spp=1)
    aov = mi.load_dict({"type": "aov", "aovs": "dd:depth,pi:prim_index,si:shape_index"})
    out = np.array(mi.render(mi_scene, integrator=aov, spp=1, seed=0), dtype=np.float64)
    depth, prim, shape = out[..., 0], out[..., 1], out[..., 2]
    hit = shape > 0  # a miss leaves a null shape pointer, registry id 0
    tri = ShapeTable.build(mi_scene, scene).to_gridrt(np.rint(shape), np.rint(prim), hit)
    # Mitsuba's rays start on the near plane: add back near / cos(angle to the view axis)
    near, _ = clip_planes(scene)
    _, d = scene.camera.primary_rays(1)
    _, _, f = scene.camera.basis()
    cos = (d.astype(np.float64) @ f).reshape(depth.shape)
    t = np.where(hit, depth + near / cos, 0.0)
    return {"t": t.astype(np.float32), "tri": tri.reshape(depth.shape)}


def sensor_rays(scene: Scene, spp: int = 1, variant: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Mitsuba's camera rays at the strata centres, in ``Camera.primary_rays`` order.

    Returns origins and unit directions (H*W*spp^2, 3) float32 from ``sensor.sample_ray``.
    The origins lie on the near plane (see ``clip_planes``).
    """
    set_variant(variant)
    cam = scene.camera
    sensor = mi.load_dict(_sensor_dict(scene, spp))
    n = int(spp)
    sub = (np.arange(n) + 0.5) / n
    ys = (np.arange(cam.height)[:, None, None, None] + sub[None, None, :, None]) / cam.height
    xs = (np.arange(cam.width)[None, :, None, None] + sub[None, None, None, :]) / cam.width
    ys, xs = np.broadcast_arrays(ys, xs)
    pos = mi.Point2f(xs.reshape(-1).astype(np.float32), ys.reshape(-1).astype(np.float32))
    ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
    return (np.array(ray.o, np.float32).T.copy(), np.array(ray.d, np.float32).T.copy())
