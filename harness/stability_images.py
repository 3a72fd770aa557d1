"""The stability suite's image cases (``harness.stability``): shadow acne over scales, and shading
extremes (mirror box, total internal reflection, transparent veils).
"""
from __future__ import annotations

import math

import numpy as np

import gridrt
from gridrt import Camera, Light, Material, Scene

from .shapes import box, icosphere, merge
from .stability_core import ENGINES, CaseTable, Tracer, engine_label
from .stability_hits import SELF_SCALES


# -- case: shadow acne in images ------------------------------------------------------------------------

ACNE_SCALES = SELF_SCALES
MOVE_DIRECTION = np.array([1.0, -0.7, 0.4])
"""Direction the moved scenes go (as the offset sweep's soup)."""
MOVED_SCALES = tuple(10.0 ** k for k in range(-6, 7, 2))
MOVED_TRANSLATIONS = tuple(10.0 ** k for k in range(2, 7))


def variant(isect: str, prec: str):
    """A renderer variant for an intersector and precision: gathers, opaque constants.

    Opaque constants keep one kernel per variant across the scaled copies of a scene.
    """
    from gridrt.variants import Variant
    return Variant(f"stress-{isect}-{prec}", "stress", "gather", False, isect, prec)


def acne_scene(scale: float = 1.0, width: int = 64, height: int = 48, translate: float = 0.0,
               snap: float | None = None) -> Scene:
    """A faceted sphere on a floor under one light, everything scaled by ``scale``, then moved by
    ``translate * MOVE_DIRECTION``.

    The light's intensity grows with scale^2 so that the image does not depend on the scale.
    Coordinates are first rounded to the float32 values they take at ``snap * MOVE_DIRECTION``
    (default: where the scene goes), so that ``acne_scene(s, translate=0, snap=T)`` is exactly
    ``acne_scene(s, translate=T)`` put back in place.
    """
    sv, sf = icosphere(2, 0.5, (0.0, 0.55, 0.0))
    k = 2.0
    fv = np.array([[-k, 0, -k], [k, 0, -k], [k, 0, k], [-k, 0, k]], np.float32)
    ff = np.array([[0, 2, 1], [0, 3, 2]], np.int32)
    V, F = merge((sv, sf), (fv, ff))
    if snap is None:
        snap = translate
    grid = snap * MOVE_DIRECTION
    move = translate * MOVE_DIRECTION

    def place(x):
        # on the float32 grid of the scene moved by ``snap``, then moved by ``translate`` (exact)
        x = np.asarray(x, np.float64) * scale
        return (x + grid).astype(np.float32).astype(np.float64) - grid + move

    mats = [Material("matte", kd=[0.7, 0.7, 0.7])]
    cam = Camera(place([0.3, 1.6, 3.4]), place([0.0, 0.35, 0.0]), fov=40, width=width, height=height)
    light = Light(place([2.0, 3.0, 1.5]), np.full(3, 12.0) * scale ** 2)
    return Scene(place(V).astype(np.float32), F, mats, 0, cam, lights=[light], max_depth=0,
                 name=f"acne@{scale:g}+{translate:g}")


def render(scene: Scene, isect: str, prec: str, backend: str, tr: Tracer | None = None, table=None, row=None):
    """(H, W, 3) image of ``scene``; with a table, its frame time is booked to ``row``."""
    r = gridrt.Renderer(scene, variant(isect, prec), backend=backend,
                        structure=tr.structure if tr is not None else "uniform")
    img = r.render()
    if tr is not None and tr.repeats:
        times = []
        for _ in range(tr.repeats):
            r.render()
            times.append(r.stats["frame_seconds"])
        table.time(row, 1, float(np.median(times)))
    elif table is not None:
        table.time(row, 1, r.stats["frame_seconds"])
    return img


def case_acne(tr: Tracer, width: int = 64, seed: int = 0, scales=ACNE_SCALES, engines=ENGINES) -> list[CaseTable]:
    acne = CaseTable("acne", "Shadow acne in images, by scale",
                 "Fraction of pixels darker than the reference by more than 0.01 + 2% (acne: a surface "
                 "shadowing itself) for a faceted sphere on a floor under one light, the whole scene scaled "
                 "by s (light intensity by s^2, so the image should not change). Reference: moller fp64 "
                 "at s = 1.", unit="fps")
    leak = CaseTable("leaks", "Light leaks in images, by scale",
                 "Fraction of pixels brighter than the reference by more than 0.01 + 2% (a shadow ray "
                 "escaping through the occluder, or a wrong surface), same images.", unit="fps")
    height = width * 3 // 4
    ref = render(acne_scene(1.0, width, height), "moller", "fp64", tr.backend)
    nan = 0
    for scale in scales:
        scene = acne_scene(scale, width, height)
        col = f"{scale:.0e}"
        for isect, prec in engines:
            row = engine_label(isect, prec)
            try:
                img = render(scene, isect, prec, tr.backend, tr, acne, row)
            except ValueError as e:
                if prec != "fp16" or "float16" not in str(e):
                    raise
                acne.set(row, col, "beyond fp16 range")
                leak.set(row, col, "beyond fp16 range")
                continue
            nan += int(np.isnan(img).sum())
            tol = 0.01 + 0.02 * ref
            acne.set(row, col, float(np.mean(np.any(img < ref - tol, axis=2))))
            leak.set(row, col, float(np.mean(np.any(img > ref + tol, axis=2))))
            leak.speed[row] = acne.speed.get(row, (0, 0.0))
    acne.notes.append(f"NaN pixel values across all {len(scales) * len(engines)} images: {nan}.")
    acne.nan = nan
    return [acne, leak]


# -- case: shading extremes --------------------------------------------------------------------------------

KA = 0.01
CRITICAL_COS = math.sqrt(1.0 - 1.0 / 1.5 ** 2)
"""A ray inside glass of ior 1.5 is totally reflected where the cosine of incidence is below this."""


def _inside_camera(width):
    # Off-axis, so that no pixel ray runs exactly along a symmetry plane of the box.
    return Camera([0.0, 0.0, 0.0], [0.1234, 0.0567, -1.0], [0.0, 1.0, 0.0], fov=90, width=width, height=width)


def mirror_box(max_depth: int, width: int = 32) -> Scene:
    """The camera inside a closed box of perfect mirrors with ambient ka: every pixel is
    exactly (max_depth + 1) * ka (no ray can escape a closed box)."""
    V, F = box([-1, -1, -1], [1, 1, 1])
    mat = Material("mirror", ka=[KA] * 3, kd=[0, 0, 0], reflectivity=1.0)
    return Scene(V, F, [mat], 0, _inside_camera(width), ambient=[1, 1, 1], max_depth=max_depth, name="mirror box")


def tir_cube(max_depth: int = 64, width: int = 32) -> Scene:
    """The camera inside a clear glass cube (ior 1.5, ambient ka). A pixel ray whose largest
    direction cosine is below CRITICAL_COS is totally reflected at every wall: (max_depth + 1) ka;
    any other leaves through the first wall it meets: ka (black background)."""
    V, F = box([-1, -1, -1], [1, 1, 1])
    mat = Material("glass", ka=[KA] * 3, kd=[0, 0, 0], opacity=0.0, ior=1.5)
    return Scene(V, F, [mat], 0, _inside_camera(width), ambient=[1, 1, 1], max_depth=max_depth, name="TIR cube")


def tir_expected(scene: Scene):
    """(expected image (H, W), mask of pixels far enough from the TIR threshold to judge)."""
    _, d = scene.camera.primary_rays(1)
    big = np.abs(d.astype(np.float64)).max(axis=1)
    value = np.where(big < CRITICAL_COS, (scene.max_depth + 1) * KA, KA)
    shape = (scene.camera.height, scene.camera.width)
    return value.reshape(shape), (np.abs(big - CRITICAL_COS) > 2e-3).reshape(shape)


def veil_scene(veil: bool, all_clear: bool = False, max_depth: int = 4, width: int = 32) -> Scene:
    """A lit floor under a veil: opacity 0, ior 1 and black, so that it must change nothing. With
    ``all_clear`` the floor is clear glass too (ior 1.3) and max_depth is 64."""
    floor = (np.array([[-3, 0, -3], [3, 0, -3], [3, 0, 3], [-3, 0, 3]], np.float32), np.array([[0, 2, 1], [0, 3, 2]], np.int32))
    cover = (np.array([[-1.5, 1, -1.3], [1.6, 1, -1.3], [1.6, 1, 1.4], [-1.5, 1, 1.4]], np.float32),
             np.array([[0, 2, 1], [0, 3, 2]], np.int32))
    parts = [floor] + ([cover] if veil else [])
    V, F = merge(*parts)
    mats = [Material("floor", kd=[0.6, 0.5, 0.4], ks=[0.2] * 3, ns=20,
                     opacity=0.0 if all_clear else 1.0, ior=1.3),
            Material("veil", kd=[0, 0, 0], opacity=0.0, ior=1.0)]
    ids = np.concatenate([np.zeros(2, np.int32), np.ones(len(F) - 2, np.int32)])
    cam = Camera([0.2, 2.5, 2.7], [0, 0, 0], fov=50, width=width, height=width)
    return Scene(V, F, mats, ids, cam, lights=[Light([0.3, 3.0, 0.2], [20, 20, 20])],
                 max_depth=64 if all_clear else max_depth, name="veil")


def _render_checked(scene, isect, prec, tr, table, row, counter):
    img = render(scene, isect, prec, tr.backend, tr, table, row)
    counter["images"] += 1
    counter["nan"] += int(np.isnan(img).sum())
    counter["inf"] += int(np.isinf(img).sum())
    return img


def case_shading(tr: Tracer, width: int = 32, engines=ENGINES) -> list[CaseTable]:
    table = CaseTable("shading", "Shading extremes (Renderer)",
                  "Largest absolute pixel error against a closed form: a camera inside a closed mirror box "
                  f"(every pixel (max_depth + 1) * ka, ka = {KA}) at max_depth 0 and 64; inside a glass cube "
                  "where rays below the critical angle are totally reflected 64 times (pixels within 2e-3 "
                  "of the critical cosine left out); a black, clear, ior-1 veil over a lit floor, against "
                  "the image without it. 'all clear, depth 64': the fraction of pixels outside "
                  "[0, (max_depth + 1) x the brightest direct term] when every surface is clear glass.",
                  unit="fps", percent=False)
    counter = {"images": 0, "nan": 0, "inf": 0}
    for isect, prec in engines:
        row = engine_label(isect, prec)
        for depth in (0, 64):
            img = _render_checked(mirror_box(depth, width), isect, prec, tr, table, row, counter)
            table.set(row, f"mirror box, depth {depth}", float(np.abs(img - (depth + 1) * KA).max()))
        scene = tir_cube(64, width)
        img = _render_checked(scene, isect, prec, tr, table, row, counter)
        want, judge = tir_expected(scene)
        table.set(row, "TIR cube, depth 64", float(np.abs(img - want[..., None])[judge].max()))
        with_veil = _render_checked(veil_scene(True, width=width), isect, prec, tr, table, row, counter)
        without = _render_checked(veil_scene(False, width=width), isect, prec, tr, table, row, counter)
        table.set(row, "clear veil vs none", float(np.abs(with_veil - without).max()))
        scene = veil_scene(True, all_clear=True, width=width)
        img = _render_checked(scene, isect, prec, tr, table, row, counter)
        light = scene.lights[0]
        # Brightest possible local term: kd + ks at normal incidence, the light 1 unit away at least.
        peak = float((scene.materials[0].kd + scene.materials[0].ks).max() * light.intensity.max() / 1.0)
        bound = (scene.max_depth + 1) * peak
        out = ~np.isfinite(img) | (img < 0) | (img > bound)
        table.set(row, "all clear, depth 64", float(np.mean(np.any(out, axis=2))))
    table.notes.append(f"NaN values in {counter['images']} images: {counter['nan']}; infinite values: "
                       f"{counter['inf']}.")
    table.nan = counter["nan"] + counter["inf"]
    return [table]


def case_moved(tr: Tracer, width: int = 64, scales=MOVED_SCALES, translations=MOVED_TRANSLATIONS,
               engines=ENGINES) -> list[CaseTable]:
    from .metrics import off_pixel_fraction
    table = CaseTable("moved", "Images of a scaled or moved scene against the scene in place",
                  "Fraction of pixels off by more than 1/255 (sRGB) between the acne scene (a unit-size "
                  "sphere on a floor) scaled by s (light intensity by s^2) or moved by T (1, -0.7, 0.4), "
                  "and the same engine's image of the scene in place. The moved scene's coordinates are "
                  "first rounded to the float32 values they take there, and the scene in place is that "
                  "very geometry moved back (exactly): only the arithmetic at large coordinates differs, "
                  "hit points and the offsets of secondary rays (target <= 0.1%).", unit="fps")
    height = width * 3 // 4
    columns = [(f"s={x:.0e}", x, 0.0) for x in scales] + [(f"T={x:.0e}", 1.0, x) for x in translations]
    for isect, prec in engines:
        row = engine_label(isect, prec)
        for col, scale, move in columns:
            try:
                ref = render(acne_scene(1.0, width, height, 0.0, snap=move), isect, prec, tr.backend)
                img = render(acne_scene(scale, width, height, move), isect, prec, tr.backend, tr, table, row)
            except ValueError as e:
                if prec != "fp16" or "float16" not in str(e):
                    raise
                table.set(row, col, "beyond fp16 range")
                continue
            table.nan += int(np.count_nonzero(~np.isfinite(img)))
            table.set(row, col, off_pixel_fraction(img, ref))
    return [table]
