"""Frames are the same bit for bit from run to run and whatever the number of LLVM worker threads:
the ray tree (each pixel's rays summed in one order, not by a scatter_add that adds in the order
threads reach them) and the ray list, one kernel and wavefront."""
from __future__ import annotations

import os

import drjit as dr
import numpy as np
import pytest

import gridrt
from gridrt.sceneio import load_scene

SCENES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scenes")

# (scene, Renderer keywords): the ray tree; the ray list in one kernel and as a compacted, binned
# wavefront (whose counting sort ranks rays in the order threads reach them).
CASES = {"tree": ("tree_glass", {}),
         "list": ("Pri_I", {}),
         "list-wavefront": ("Pri_I", {"compact": True, "bin_rays": True, "freeze": False})}


@pytest.fixture
def thread_count():
    """dr.set_thread_count, put back afterwards."""
    before = dr.thread_count()
    yield dr.set_thread_count
    dr.set_thread_count(before)


@pytest.mark.parametrize("case", CASES)
def test_frames_are_identical_on_any_thread_count(case, thread_count):
    name, kw = CASES[case]
    scene = load_scene(os.path.join(SCENES, name + ".toml"), width=160, height=120)
    r = gridrt.Renderer(scene, backend="llvm", **kw)
    frames = {}
    for threads in (4, 2, 1):
        thread_count(threads)
        frames[threads] = [r.render() for _ in range(3)]
    if case == "tree":
        assert r.stats["rays"]["reflection"] > 0 and r.stats["rays"]["refraction"] > 0  # a real tree
    first = frames[4][0]
    assert np.isfinite(first).all() and first.max() > 0
    for threads, images in frames.items():
        for i, img in enumerate(images):
            differ = int(np.any(img != first, axis=-1).sum())
            assert differ == 0, f"{threads} threads, frame {i}: {differ} of {first.shape[0] * first.shape[1]} pixels differ"
