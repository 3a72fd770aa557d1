"""Ground truth with no integrator of the project's: Mitsuba's stock ``direct`` and ``path`` on
copies of a scene that both they and docs/whitted.md render the same.

    python -m harness groundtruth [--scene NAME ...] [--copy diffuse|mirror ...] [--variant NAME ...]
                                  [--backend llvm|cuda] [--width 96] [--spp 1] [--out DIR]

prints the gate's figures (``harness.gate.GROUND_TRUTH``) per scene x copy x variant and keeps the
images (EXR, or .npy without OpenImageIO) under results/groundtruth/<backend>/ (not in git); the
exit status is 1 when any case fails.

A copy keeps a scene's geometry, camera and lights and replaces its materials:
- ``diffuse``: every material Lambertian with its Kd (Ka = Ks = 0, no mirror, no glass), no
  ambient, no background;
- ``mirror``: as ``diffuse``, but the reflecting materials (Kr > 0) perfect mirrors: Kd = 0 and
  Kr = 1 in gridrt, a ``conductor`` of ``material = none`` (reflectance 1) in Mitsuba.

Mitsuba reads the scene file with the harness's own readers and its ``obj``/``ply`` plugins
(``harness.scenefile``, ``harness.mitsuba_scene``), every BSDF ``twosided`` (docs/whitted.md's
triangles are two-sided), each point light's intensity times pi (its ``diffuse`` BSDF is Kd / pi,
docs/whitted.md's diffuse term has no 1/pi), and the sensor's non-jittered ``stratified`` sampler
at the strata centres. gridrt renders the same copy of the scene its own loader reads.

- ``diffuse`` is rendered by ``direct``: one emitter sample a point light, exactly Kd max(N.L, 0)
  I / r^2 behind an unoccluded shadow ray, as whitted.md.
- ``mirror`` is rendered by ``path`` with ``max_depth`` = the scene's + 2 (Mitsuba counts the
  camera segment and the light connection; whitted.md counts secondary bounces) and Russian
  roulette off. ``path`` also carries light from diffuse surface to diffuse surface, which a
  Whitted tracer does not: a path with j diffuse vertices is weighted by j albedos, Whitted's by
  exactly one (the last). So Mitsuba renders the copy with every albedo scaled by
  ``ALBEDO_SCALE`` = 2^-20 and the image is divided by it (both exact in floating point): the
  one-diffuse-vertex paths come back as they are, the others shrink by 2^-20 per extra diffuse
  vertex (below float32 rounding of the pixel, or under 1e-6 absolute where there is no direct
  light).

A scene with several lights is rendered once per light and summed: the stock integrators choose
one light per sample with the sampler's 1D sample, which at the strata centres is not an even
split. Where Mitsuba's stock plugins cannot check a term the copies leave it out: ambient,
Phong highlights (stock BSDFs are normalised), refraction without Fresnel, and shadows through
transparent surfaces (docs/whitted.md, "What the ground truth checks").
"""
from __future__ import annotations

import dataclasses
import gc
import math
import os
import sys
from collections.abc import Callable

import numpy as np

ALBEDO_SCALE = 2.0 ** -20
"""Albedos of the ``path`` copies are scaled by this, the image divided by it (see the module doc)."""


@dataclasses.dataclass(frozen=True)
class Copy:
    """A ground-truth copy of a scene: which materials mirror, and the stock integrator rendering it.

    integrator(max_depth) -> the integrator's ``mi.load_dict`` description for a scene of that
    docs/whitted.md max_depth; albedo_scale: Mitsuba's albedos are multiplied by it and its image
    divided by it.
    """
    name: str
    mirrors: bool
    integrator: Callable[[int], dict]
    albedo_scale: float = 1.0

    def is_mirror(self, reflectivity: float) -> bool:
        return self.mirrors and reflectivity > 0


COPIES = {c.name: c for c in (
    Copy("diffuse", False, lambda depth: {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0}),
    Copy("mirror", True, lambda depth: {"type": "path", "max_depth": depth + 2, "rr_depth": depth + 3},
         ALBEDO_SCALE),
)}


# ---------------------------------------------------------------------------------------------
# gridrt's side: its own loader, the copy's materials
# ---------------------------------------------------------------------------------------------
def gridrt_scene(path: str, copy: Copy, width: int | None = None, height: int | None = None,
                 spp: int | None = None):
    """The copy as gridrt renders it: ``gridrt.sceneio.load_scene`` with the materials replaced,
    no ambient, no background."""
    from gridrt.scene import Material
    from gridrt.sceneio import load_scene
    scene = load_scene(path, width=width, height=height, spp=spp)
    mats = [Material(name=m.name, kd=np.zeros(3), reflectivity=1.0) if copy.is_mirror(m.reflectivity)
            else Material(name=m.name, kd=m.kd) for m in scene.materials]
    return scene.replace(materials=mats, ambient=np.zeros(3), background=np.zeros(3))


# ---------------------------------------------------------------------------------------------
# Mitsuba's side: the file read by the harness, stock plugins
# ---------------------------------------------------------------------------------------------
def _bsdf(copy: Copy, material) -> dict:
    """The stock BSDF of a harness material (``harness.mtl.MtlMaterial``) in the copy."""
    if copy.is_mirror(material.reflectivity):
        inner = {"type": "conductor", "material": "none"}  # reflectance 1
    else:
        kd = [float(x) * copy.albedo_scale for x in material.kd]
        inner = {"type": "diffuse", "reflectance": {"type": "rgb", "value": kd}}
    return {"type": "twosided", "material": inner}


def render_reference(path: str, copy: Copy, variant: str | None = None, width: int | None = None,
                     height: int | None = None, spp: int | None = None) -> np.ndarray:
    """Mitsuba's stock render of the copy of a scene file: (H, W, 3) float32 linear RGB."""
    import mitsuba as mi

    from .mitsuba_scene import activate, clip_planes, scene_file, sensor_dict
    from .scenefile import load_shapes
    activate(variant)
    sf = scene_file(path, width=width, height=height, spp=spp)
    integrator = mi.load_dict(copy.integrator(sf.max_depth))
    total = np.zeros((sf.camera.height, sf.camera.width, 3))
    for light in sf.lights:  # one light a render, summed (see the module doc)
        shapes = load_shapes(sf)  # a shape belongs to one scene
        bbox = mi.ScalarBoundingBox3f()
        for shape, sd in zip(shapes, sf.shapes):
            shape.set_bsdf(mi.load_dict(_bsdf(copy, sd.material)))
            bbox.expand(shape.bbox())
        desc = {"type": "scene", "sensor": sensor_dict(sf, *clip_planes(sf, bbox)),
                "light": {"type": "point", "position": light.position.tolist(),
                          "intensity": {"type": "rgb", "value": (math.pi * light.intensity).tolist()}}}
        desc.update({f"shape{k}": s for k, s in enumerate(shapes)})
        total += np.array(mi.render(mi.load_dict(desc), integrator=integrator, spp=sf.spp ** 2, seed=0),
                          np.float64)[..., :3]
    return (total / copy.albedo_scale).astype(np.float32)


# ---------------------------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------------------------
SCENES = ("Dist_I", "Alexandra")
"""The paper scenes the tests and the command's default check: mirrors, and lights in the open
(Dist_I) and in a closed room (Alexandra, where ``path`` carries the most diffuse-to-diffuse light)."""


def check_case(path: str, copy: Copy, variant: str, reference: np.ndarray, backend: str | None = None,
               width: int | None = None, height: int | None = None, spp: int | None = None):
    """(GateResult, gridrt image) of a variant on the copy, against ``reference`` (Mitsuba's), with
    the thresholds ``gate.GROUND_TRUTH``."""
    import gridrt

    from . import gate
    scene = gridrt_scene(path, copy, width, height, spp)
    r = gridrt.Renderer(scene, variant, backend=backend)
    try:
        img = r.render()
    finally:
        del r  # one renderer alive at a time
        gc.collect()
    return gate.check(img, reference, thresholds=gate.GROUND_TRUTH), img


def main(argv=None) -> int:
    import gridrt

    from . import flags, metrics
    from . import mitsuba_scene as ms
    from .scenes import REPO, scene_paths, size_at_width
    ap = flags.Parser(prog="python -m harness groundtruth", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", action="append", type=flags.scene, help=f"repeatable; default: {' '.join(SCENES)}")
    ap.add_argument("--copy", action="append", choices=tuple(COPIES), help="repeatable; default: every copy")
    ap.add_argument("--variant", action="append", choices=gridrt.variants.NAMES,
                    help="repeatable; default: every fp32 and fp64 variant of the backend")
    ap.add_argument("--backend", choices=("llvm", "cuda"), default=None)
    ap.add_argument("--width", type=flags.positive_int, default=96, help="image width (default 96)")
    ap.add_argument("--spp", type=flags.positive_int, default=None, help="samples per pixel axis (default: the scene's)")
    ap.add_argument("--out", type=flags.directory, default=None, help="images here (default results/groundtruth/<backend>)")
    args = ap.parse_args(argv)
    backend = gridrt.backend.resolve(args.backend)
    variants = args.variant or [v for v in gridrt.variants.NAMES if gridrt.variants.get(v).precision != "fp16"
                                and gridrt.variants.get(v).backend in (None, backend)]
    out = args.out or os.path.join(REPO, "results", "groundtruth", backend)
    try:
        import OpenImageIO  # noqa: F401
        save = metrics.write_image
    except ImportError:  # (the GPU machine has none)
        def save(path, img):
            np.save(os.path.splitext(path)[0] + ".npy", img)
    failed = total = 0
    for path in scene_paths(args.scene or list(SCENES)):
        name = os.path.splitext(os.path.basename(path))[0]
        w, h = size_at_width(path, args.width)
        for cname in args.copy or COPIES:
            copy = COPIES[cname]
            ref = render_reference(path, copy, ms.MITSUBA_VARIANTS[backend], w, h, args.spp)
            folder = os.path.join(out, f"{name}-{cname}")
            os.makedirs(folder, exist_ok=True)
            save(os.path.join(folder, "mitsuba.exr"), ref)
            for v in variants:
                res, img = check_case(path, copy, v, ref, backend, w, h, args.spp)
                save(os.path.join(folder, f"{v}.exr"), img)
                total += 1
                failed += not res.passed
                print(f"{name:<12} {cname:<8} {v:<11} {res.summary()}", flush=True)
    print(f"\n{total - failed}/{total} match Mitsuba's stock integrators; images in {out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
