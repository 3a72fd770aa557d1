"""The image gate on every scene x variant, and proof that the gate rejects broken renders.

Every scene of scenes/*.toml is rendered at the gate's CI setting (width 96, the file's aspect
ratio, spp 1) by each gridrt variant and by Mitsuba's ``whitted`` integrator in the same run (the
Mitsuba image and AOVs are computed once per scene, and once more for fp16 from the scene rounded
as fp16 stores it); the gate must pass. The scenes of ``harness.defects`` also pass at the BOUNCE
setting (160 px, spp 2), and every defect injected into gridrt alone must fail the gate at both
settings. Failures keep both images and an error map under results/gate-failures/<scene>-<variant>/
and say where.

Backend: $GRIDRT_GATE_BACKEND (default llvm).
"""
from __future__ import annotations

import dataclasses
import functools
import gc
import os

import numpy as np
import pytest

import gridrt

from gridrt import Renderer
from gridrt.sceneio import load_scene
from harness import defects, gate
from harness.scenes import scene_paths, size_at_width
from harness import mitsuba_ref as mr  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = scene_paths()
VARIANTS = tuple(gridrt.variants.NAMES)
WIDTH = 96
BACKEND = os.environ.get("GRIDRT_GATE_BACKEND", "llvm")
MI_VARIANT = mr.MITSUBA_VARIANTS[BACKEND]
FAILURES = os.path.join(ROOT, "results", "gate-failures")


def _stem(path: str) -> str:
    return os.path.splitext(os.path.basename(path))[0]


@functools.lru_cache(maxsize=None)
def scene_at_ci_size(path: str):
    w, h = size_at_width(path, WIDTH)
    return load_scene(path, width=w, height=h)


@functools.lru_cache(maxsize=None)
def _reference(path: str, setting: gate.Setting, stored: str | None):
    w, h = size_at_width(path, setting.width)
    kw = {"width": w, "height": h, "spp": setting.spp, "stored_as": gate.STORED_AS.get(stored)}
    return mr.render_whitted(path, MI_VARIANT, **kw), mr.render_aov(path, MI_VARIANT, **kw)


def reference(path: str, variant: str | None = None, setting: gate.Setting = gate.CI):
    """(Mitsuba whitted image, Mitsuba aov) of a scene file, read by the reference itself, at a gate
    setting, its vertices stored as ``variant`` stores them; once per test session."""
    return _reference(path, setting, variant if variant in gate.STORED_AS else None)


def render_gridrt(scene, variant="gpu-ii", structure="uniform"):
    """(image, primary hits) from gridrt; the renderer is released before returning."""
    r = Renderer(scene, variant, backend=BACKEND, structure=structure)
    try:
        return r.render(), r.primary_hits()
    finally:
        # one renderer alive at a time: gridrt's frozen frames misbehave when several coexist
        del r
        gc.collect()


def _report(result, name, variant, img, ref):
    paths = gate.keep_failure(name, variant, img, ref, result, root=FAILURES)
    return f"{name} / {variant}: {result.summary()}\n  kept: " + ", ".join(sorted(set(paths.values())))


@pytest.mark.slow
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("path", SCENES, ids=_stem)
def test_gate_passes(path, variant):
    scene = scene_at_ci_size(path)
    ref, aov = reference(path, variant)
    img, hits = render_gridrt(scene, variant)
    result = gate.check(img, ref, hits, aov, variant=variant, scene=_stem(path), setting=gate.CI)
    if not result.passed:
        pytest.fail(_report(result, _stem(path), variant, img, ref))


@pytest.mark.slow
@pytest.mark.parametrize("structure", [s for s in gridrt.structures.NAMES if s != "uniform"])
@pytest.mark.parametrize("path", SCENES, ids=_stem)
def test_gate_passes_for_every_structure(path, structure):
    """The acceleration structure changes no image: every other structure passes the gate too
    (with the variant of the backend's own kind: gathers on the CPU, textures on CUDA)."""
    variant = "cpu-ii" if BACKEND == "llvm" else "gpu-ii"
    scene = scene_at_ci_size(path)
    ref, aov = reference(path)
    img, hits = render_gridrt(scene, variant, structure)
    result = gate.check(img, ref, hits, aov, variant=variant, scene=_stem(path), setting=gate.CI)
    if not result.passed:
        pytest.fail(_report(result, _stem(path), f"{variant}-{structure}", img, ref))


@pytest.mark.slow
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("path", SCENES, ids=_stem)
def test_no_pixel_is_nan_or_infinite(path, variant):
    """Regression: fp64 rendered tree_glass at 128x96 with one pixel at -inf, (row 72, col 98):
    Dr.Jit 1.5's Float64 dr.power returned -inf for a Phong term (R.V)^120 near 6e-309."""
    w, h = size_at_width(path, 128)
    img, _ = render_gridrt(load_scene(path, width=w, height=h), variant)
    bad = np.argwhere(~np.isfinite(img))
    assert len(bad) == 0, f"{len(bad)} non-finite values, first at (row, col, channel) {tuple(bad[0])}"


# ---------------------------------------------------------------------------------------------
# the gate must reject broken renders
# ---------------------------------------------------------------------------------------------
def _scene_path(name):
    return os.path.join(ROOT, "scenes", f"{name}.toml")


def _must_fail(result, what):
    assert not result.passed, f"the gate passed a render with {what}: {result.summary()}"


@pytest.mark.parametrize("name", ["Pri_III", "Dist_I"])
def test_gate_rejects_missing_shadows(name):
    path = _scene_path(name)
    scene = scene_at_ci_size(path)
    ref, _ = reference(path)
    broken = mr.render_whitted(scene, MI_VARIANT, shadows=False)
    _must_fail(gate.check(broken, ref, scene=name, setting=gate.CI), "shadows off")


@pytest.mark.parametrize("name", ["Bunny", "Dist_I"])
def test_gate_rejects_camera_shifted_by_one_pixel(name):
    path = _scene_path(name)
    scene = scene_at_ci_size(path)
    ref, aov = reference(path)
    cam = scene.camera
    r, _, _ = cam.basis()
    dist = np.linalg.norm(cam.target.astype(np.float64) - cam.eye)
    pixel = 2 * np.tan(np.radians(cam.fov) / 2) / cam.height * dist
    shifted = scene.replace(camera=dataclasses.replace(cam, target=cam.target + r * pixel))
    img, hits = render_gridrt(shifted)
    result = gate.check(img, ref, hits, aov, scene=name, setting=gate.CI)
    _must_fail(result, "a camera turned by one pixel")
    assert result.figures["hit_agreement"] < gate.CI.thresholds.hit_agreement


@pytest.mark.parametrize("name", ["Dist_I", "tree_glass"])
def test_gate_rejects_wrong_index_of_refraction(name):
    path = _scene_path(name)
    scene = scene_at_ci_size(path)
    ref, aov = reference(path)
    mats = [dataclasses.replace(m, ior=m.ior * 0.9) if m.opacity < 1 else m for m in scene.materials]
    assert any(m.opacity < 1 for m in scene.used_materials()), "the scene has no refractive material"
    img, hits = render_gridrt(scene.replace(materials=mats))
    result = gate.check(img, ref, hits, aov, scene=name, setting=gate.CI)
    _must_fail(result, "indices of refraction 10% low")
    assert result.figures["hit_agreement"] == 1.0  # only the shading tells


DEFECT_SCENES = tuple(dict.fromkeys(s for d in defects.DEFECTS.values() for s in d.scenes))
SETTINGS = (gate.CI, gate.BOUNCE)


@pytest.mark.slow
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("name", DEFECT_SCENES)
def test_gate_passes_at_the_bounce_setting(name, variant):
    """The defects' scenes pass at BOUNCE too, so that failing there is the defect's doing."""
    ref, aov = reference(_scene_path(name), variant, gate.BOUNCE)
    img, hits = defects.render(_scene_path(name), gate.BOUNCE, None, variant, BACKEND)
    result = gate.check(img, ref, hits, aov, variant=variant, scene=name, setting=gate.BOUNCE)
    if not result.passed:
        pytest.fail(_report(result, f"{name}-bounce", variant, img, ref))


@pytest.mark.parametrize("setting", SETTINGS, ids=lambda s: s.name)
@pytest.mark.parametrize("defect, name", [(d, s) for d in defects.DEFECTS.values() for s in d.scenes],
                         ids=lambda x: getattr(x, "name", x))
def test_gate_fails_a_defect_of_gridrt_alone(defect, name, setting):
    """A defect injected into gridrt, not into the reference, fails the gate on SSIM or PSNR (not
    only on the off-pixel fraction) at both settings."""
    variant = "cpu-ii" if BACKEND == "llvm" else "gpu-ii"
    ref, aov = reference(_scene_path(name), setting=setting)
    img, hits = defects.render(_scene_path(name), setting, defect, variant, BACKEND)
    result = gate.check(img, ref, hits, aov, variant=variant, scene=name, setting=setting)
    _must_fail(result, defect.what)
    assert any(r.startswith(("SSIM", "PSNR")) for r in result.reasons), \
        f"{defect.what}: only the off-pixel fraction tells: {result.summary()}"


def test_gate_accepts_the_reference_itself():
    path = _scene_path("Dist_I")
    ref, aov = reference(path)
    result = gate.check(ref, ref, (aov["t"], aov["tri"]), aov, setting=gate.CI)
    assert result.passed and result.figures["hit_agreement"] == 1.0


def test_keep_failure_writes_images(tmp_path):
    a = np.zeros((8, 12, 3), np.float32)
    b = a.copy()
    b[2, 3] = 1.0
    result = gate.check(a, b)
    assert not result.passed and result.reasons
    paths = gate.keep_failure("my scene", "gpu-ii", a, b, result, root=str(tmp_path))
    assert os.path.dirname(paths["gridrt"]).endswith("my_scene-gpu-ii")
    for p in paths.values():
        assert os.path.getsize(p) > 0
