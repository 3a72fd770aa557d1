"""The ground-truth tier: gridrt against Mitsuba's stock ``direct`` and ``path`` integrators on the
diffuse and mirror copies of paper scenes (``harness.groundtruth``), no integrator of the project's
in the loop.

Backend: $GRIDRT_GATE_BACKEND (default llvm).
"""
from __future__ import annotations

import dataclasses
import functools
import os

import pytest

import gridrt
from harness import defects, gate, groundtruth
from harness import mitsuba_ref as mr
from harness.scenes import find_scene, size_at_width

BACKEND = os.environ.get("GRIDRT_GATE_BACKEND", "llvm")
MI_VARIANT = mr.MITSUBA_VARIANTS[BACKEND]
WIDTH = 96
# fp16's vertices are rounded to half precision, which the stock reference (reading the file) is not
VARIANTS = [v for v in gridrt.variants.NAMES if v not in gate.STORED_AS]
REFERENCE_VARIANT = "cpu-ii" if BACKEND == "llvm" else "gpu-ii"


def _size(name: str) -> tuple[int, int]:
    return size_at_width(find_scene(name), WIDTH)


@functools.lru_cache(maxsize=None)
def reference(name: str, copy: str):
    """Mitsuba's stock render of a copy, once per test session."""
    w, h = _size(name)
    return groundtruth.render_reference(find_scene(name), groundtruth.COPIES[copy], MI_VARIANT, w, h)


def _check(name: str, copy: groundtruth.Copy, variant: str, ref):
    w, h = _size(name)
    return groundtruth.check_case(find_scene(name), copy, variant, ref, BACKEND, w, h)


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("copy", tuple(groundtruth.COPIES))
@pytest.mark.parametrize("name", groundtruth.SCENES)
def test_every_fp32_variant_matches_mitsubas_stock_integrators(name, copy, variant):
    result, _ = _check(name, groundtruth.COPIES[copy], variant, reference(name, copy))
    assert result.passed, f"{name} {copy} {variant}: {result.summary()}"


def test_lights_are_summed_one_at_a_time():
    """Pri_III has two lights: the stock integrators' one-light-a-sample choice at the strata
    centres would weight one of them twice and drop the other."""
    w, h = _size("Pri_III")
    copy = groundtruth.COPIES["diffuse"]
    ref = groundtruth.render_reference(find_scene("Pri_III"), copy, MI_VARIANT, w, h)
    result, _ = _check("Pri_III", copy, REFERENCE_VARIANT, ref)
    assert result.passed, result.summary()


def test_the_ground_truth_fails_a_loader_defect():
    """gridrt's MTL reader swapping Kd's red and blue: the ground truth reads the file itself."""
    copy = groundtruth.COPIES["diffuse"]
    with defects.DEFECTS["loader_kd_swapped"].inject():
        result, _ = _check("Dist_I", copy, REFERENCE_VARIANT, reference("Dist_I", "diffuse"))
    assert not result.passed and result.figures["psnr_srgb"] < gate.GROUND_TRUTH.psnr_srgb, result.summary()


def test_path_without_the_albedo_scale_adds_light_whitted_lacks():
    """Unscaled, ``path`` carries diffuse-to-diffuse light: the mirror copy of Alexandra (a closed
    room) then fails, so the scale is what makes ``path`` a Whitted ground truth."""
    w, h = _size("Alexandra")
    unscaled = dataclasses.replace(groundtruth.COPIES["mirror"], albedo_scale=1.0)
    ref = groundtruth.render_reference(find_scene("Alexandra"), unscaled, MI_VARIANT, w, h)
    result, _ = _check("Alexandra", unscaled, REFERENCE_VARIANT, ref)
    assert not result.passed and result.figures["psnr_srgb"] < 40, result.summary()
