"""The Mitsuba reference reads the scene file itself (issue 13 item 1): a defect injected into
gridrt's loader alone leaves the reference's image bit for bit as it was, and the gate fails
gridrt's image.

Before, the reference rendered the Scene gridrt's loader made, so these passed the gate at 79 dB
(normals dropped), 80 dB (Kd red and blue swapped) and 123 dB (fov read as horizontal).
"""
from __future__ import annotations

import functools
import gc
import os

import numpy as np
import pytest

import gridrt
from gridrt import sceneio
from harness import defects, gate
from harness import mitsuba_ref as mr
from harness.scenes import find_scene, size_at_width

BACKEND = os.environ.get("GRIDRT_GATE_BACKEND", "llvm")
PATH = find_scene("Dist_I")  # smooth vertex normals, coloured materials
WIDTH = 96


def _reference():
    w, h = size_at_width(PATH, WIDTH)
    return (mr.render_whitted(PATH, mr.MITSUBA_VARIANTS[BACKEND], width=w, height=h),
            mr.render_aov(PATH, mr.MITSUBA_VARIANTS[BACKEND], width=w, height=h))


@functools.lru_cache(maxsize=None)
def clean_reference():
    return _reference()


def _gridrt():
    w, h = size_at_width(PATH, WIDTH)
    r = gridrt.Renderer(sceneio.load_scene(PATH, width=w, height=h), "gpu-ii", backend=BACKEND)
    try:
        return r.render(), r.primary_hits()
    finally:
        del r
        gc.collect()


def test_gate_passes_without_a_defect():
    ref, aov = clean_reference()
    img, hits = _gridrt()
    result = gate.check(img, ref, hits, aov, variant="gpu-ii")
    assert result.passed, result.summary()


@pytest.mark.parametrize("defect", defects.LOADER)
def test_a_gridrt_loader_defect_fails_the_gate_and_leaves_the_reference(defect):
    ref, aov = clean_reference()
    with defects.DEFECTS[defect].inject():
        img, hits = _gridrt()
    assert not np.array_equal(img, ref)  # the defect reached gridrt
    again, aov_again = _reference()
    assert np.array_equal(again, ref) and np.array_equal(aov_again["tri"], aov["tri"])
    result = gate.check(img, ref, hits, aov, variant="gpu-ii")
    assert not result.passed, f"{defect}: {result.summary()}"
