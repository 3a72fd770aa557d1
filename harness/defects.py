"""Defects injected into gridrt alone, to show that the image gate fails them.

    python -m harness defects [--backend llvm|cuda] [--variant cpu-ii] [--out FILE]

Each ``Defect`` patches one piece of gridrt's own code (its MTL reader, its scene-file settings,
its material storage, its shader) for the time of a ``with defect.inject():`` block; the
Mitsuba reference, rendered outside the block, is untouched. Load the scene inside the block
too: the loader defects act while the scene file is read.

    with DEFECTS["dimmer_lights"].inject():
        scene = load_scene(path, width=96, height=72)
        img = gridrt.Renderer(scene, "cpu-ii").render()

``scenes`` names the scenes on which the defect is checked (the gate's tests and ``python -m
harness defects``), chosen where it changes the image; elsewhere it may change little or
nothing: Alexandra's one mirror is a convex sphere, so ``max_depth = 1`` changes it only where
interpolated normals send a reflected ray back into the sphere.

The command renders, at each gate setting (``harness.gate.CI`` and ``BOUNCE``), every defect's
scenes correctly and with the defect, each against Mitsuba's reference, and prints the gate's
figures and verdicts: the measurement behind the thresholds of ``harness.gate``.
"""
from __future__ import annotations

import contextlib
import dataclasses
import gc
import os
import sys
from collections.abc import Callable
from unittest import mock

import numpy as np


@dataclasses.dataclass(frozen=True)
class Defect:
    name: str
    what: str                                           # one line, for reports
    scenes: tuple[str, ...]                             # where it changes the image
    inject: Callable[[], contextlib.AbstractContextManager]


def _swapped_kd(parse_mtl):
    """gridrt's MTL reader with Kd read as (B, G, R)."""
    def parse(path):
        return {name: (dataclasses.replace(m, kd=m.kd[::-1].copy()), line)
                for name, (m, line) in parse_mtl(path).items()}
    return parse


def _loader_kd_swapped():
    from gridrt import sceneio
    return mock.patch.object(sceneio, "parse_mtl", _swapped_kd(sceneio.parse_mtl))


def _loader_normals_dropped():
    from gridrt import sceneio
    read = sceneio.read_mesh
    return mock.patch.object(sceneio, "read_mesh", lambda path: dataclasses.replace(read(path), normals=None))


def _loader_fov_horizontal():
    import math

    from gridrt import sceneio
    camera = sceneio.Camera

    def horizontal(width, height, fov=45.0, **kw):  # the file's vertical fov taken as the horizontal angle
        vertical = 2 * math.degrees(math.atan(math.tan(math.radians(fov) / 2) * height / width))
        return camera(width=width, height=height, fov=vertical, **kw)
    return mock.patch.object(sceneio, "Camera", horizontal)


def _no_specular():
    from gridrt.whitted import Shader
    features = Shader.compiled_features

    def without_specular(scene, general=False):
        return {**features(scene, general), "specular": False}
    return mock.patch.object(Shader, "compiled_features", staticmethod(without_specular))


def _phong_exponent_doubled():
    from gridrt import layout
    table = layout._material_table

    def doubled(scene):
        t = table(scene).copy()
        t[0::layout.MATERIAL_TEXELS, 3] *= 2.0  # texel 0 of a material: ka.rgb, ns
        return t
    return mock.patch.object(layout, "_material_table", doubled)


def _max_depth_one():
    from gridrt import sceneio
    settings = sceneio._file_settings

    def depth_one(doc, render):
        return {**settings(doc, render), "max_depth": 1}
    return mock.patch.object(sceneio, "_file_settings", depth_one)


def _dimmer_lights():
    from gridrt.whitted import Shader
    constants = Shader.constants

    def dimmer(scene, make):
        lights = [dataclasses.replace(lt, intensity=np.float32(0.97) * lt.intensity) for lt in scene.lights]
        return constants(scene.replace(lights=lights), make)
    return mock.patch.object(Shader, "constants", staticmethod(dimmer))


DEFECTS = {d.name: d for d in (
    Defect("loader_normals_dropped", "gridrt's mesh reader drops the vertex normals", ("Dist_I",),
           _loader_normals_dropped),
    Defect("loader_kd_swapped", "gridrt's MTL reader swaps Kd's red and blue", ("Dist_I", "Alexandra"),
           _loader_kd_swapped),
    Defect("loader_fov_horizontal", "gridrt's scene reader takes the vertical fov as the horizontal one",
           ("Dist_I",), _loader_fov_horizontal),
    Defect("no_specular", "the shader leaves out the Phong specular term", ("Dist_I", "Alexandra"), _no_specular),
    Defect("phong_exponent_x2", "the material storage doubles every Phong exponent ns", ("Dist_I", "Alexandra"),
           _phong_exponent_doubled),
    Defect("max_depth_1", "the scene reader takes max_depth = 1 instead of the file's",
           ("Dist_I", "Alexandra", "Pri_III"), _max_depth_one),
    Defect("dimmer_lights", "the shader's lights are 3% dimmer", ("Dist_I", "Alexandra"), _dimmer_lights),
)}
NAMES = tuple(DEFECTS)
LOADER = tuple(n for n in NAMES if n.startswith("loader_"))
"""The defects of gridrt's scene-file reading, which the reference (reading the file itself) does
not share."""


def render(path: str, setting, defect: Defect | None = None, variant: str = "cpu-ii", backend: str = "llvm"):
    """gridrt's (image (H, W, 3), primary hits) of a scene file at a gate ``Setting``'s size and
    sampling, with ``defect`` injected (None: as it is). The scene is loaded inside the defect."""
    import gridrt
    from gridrt.sceneio import load_scene

    from .scenes import size_at_width
    w, h = size_at_width(path, setting.width)
    with defect.inject() if defect else contextlib.nullcontext():
        scene = load_scene(path, width=w, height=h, spp=setting.spp)
        r = gridrt.Renderer(scene, variant, backend=backend)
        try:
            return r.render(), r.primary_hits()
        finally:
            del r  # one renderer alive at a time
            gc.collect()


def reference(path: str, setting, backend: str = "llvm"):
    """Mitsuba's (whitted image, aov) of a scene file at a gate ``Setting``'s size and sampling."""
    from . import mitsuba_ref as mr
    from .scenes import size_at_width
    w, h = size_at_width(path, setting.width)
    variant = mr.MITSUBA_VARIANTS[backend]
    return (mr.render_whitted(path, variant, width=w, height=h, spp=setting.spp),
            mr.render_aov(path, variant, width=w, height=h))


def main(argv=None) -> int:
    import gridrt

    from . import flags, gate
    from .files import replacing
    from .runs import platform_info
    from .scenes import find_scene
    ap = flags.Parser(prog="python -m harness defects", description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", choices=("llvm", "cuda"), default="llvm")
    ap.add_argument("--variant", default=None, choices=gridrt.variants.NAMES, help="gridrt variant (default: cpu-ii on llvm, gpu-ii on cuda)")
    ap.add_argument("--out", type=flags.output_file, default=None, help="also write the table to this file")
    args = ap.parse_args(argv)
    variant = args.variant or ("cpu-ii" if args.backend == "llvm" else "gpu-ii")
    width = max(len("correct"), *map(len, NAMES))
    info = platform_info()
    lines = [f"Defects injected into gridrt alone ({variant}, {args.backend}; {info.get('cpu', '')}): "
             "`python -m harness defects`", "",
             f"{'setting':<8} {'scene':<12} {'render':<{width}} {'SSIM':>9} {'PSNR':>7} {'off px':>8} {'hits':>8}  gate"]
    print("\n".join(lines), flush=True)
    wrong = 0
    for setting in (gate.CI, gate.BOUNCE):
        for name in dict.fromkeys(s for d in DEFECTS.values() for s in d.scenes):
            path = find_scene(name)
            ref, aov = reference(path, setting, args.backend)
            for defect in (None, *[d for d in DEFECTS.values() if name in d.scenes]):
                img, hits = render(path, setting, defect, variant, args.backend)
                res = gate.check(img, ref, hits, aov, variant=variant, scene=name, setting=setting)
                f = res.figures
                wrong += res.passed != (defect is None)
                line = (f"{setting.name:<8} {name:<12} {defect.name if defect else 'correct':<{width}} {f['ssim']:>9.6f} "
                        f"{f['psnr_srgb']:>7.2f} {100 * f['off_pixels']:>7.3f}% {100 * f['hit_agreement']:>7.3f}%  "
                        f"{'PASS' if res.passed else 'FAIL'}")
                lines.append(line)
                print(line, flush=True)
    lines += ["", f"{wrong} verdicts wrong (a correct render failing or a defect passing)"]
    print(lines[-1])
    if args.out:
        with replacing(args.out) as fh:
            fh.write("\n".join(lines) + "\n")
    return 1 if wrong else 0


if __name__ == "__main__":
    sys.exit(main())
