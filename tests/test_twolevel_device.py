"""Tests of gridrt.twolevel_device: the device build equals the numpy build of gridrt.twolevel, array
for array (top records, leaf resolutions, leaf CSR arrays, stats); its budget and errors.

Runs on the LLVM backend; GRIDRT_TEST_BACKEND=cuda runs the same tests on the GPU.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import gridrt  # noqa: F401  (before drjit)
from gridrt.grid_device import upload_mesh
from gridrt.sceneio import load_scene
from gridrt.twolevel import TwoLevelError, build_twolevel
from gridrt.twolevel_device import build_twolevel_device, build_twolevel_device_arrays
from harness.rays import random_soup
from tests.device_builds import BACKEND, assert_same_build, bunny, lattice_soup, needs_backend, soup  # noqa: F401 (bunny: a fixture)

import drjit as dr

ROOT = Path(__file__).resolve().parents[1]
pytestmark = needs_backend

ARRAYS = ("lo", "hi", "res", "top", "leaf_res", "window", "spanning", "cell_start", "tri_index")


def assert_same_twolevel(vertices, faces, spec="auto", **kw):
    """The device two-level grid equals the numpy one exactly; returns both."""
    return assert_same_build(build_twolevel, build_twolevel_device, ARRAYS, vertices, faces, spec, **kw)


# -- equality with the numpy build -------------------------------------------------------------------

@pytest.mark.parametrize("spec", ["auto", {"top": 0.05, "leaf": 3.0}, {"top": 2.0, "leaf": 0.5}, {"leaf": 12.0}])
def test_bunny(bunny, spec):
    ref, _ = assert_same_twolevel(*bunny, spec)
    assert ref.stats.max_leaf_resolution > 1 and 0 < ref.stats.empty_top_fraction < 1


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("spec", ["auto", {"top": 0.3, "leaf": 2.0}])
def test_random_soup_with_degenerate_and_axis_plane_triangles(seed, spec):
    """harness.rays.random_soup's special cases: box-spanning, axis-plane (on top cell
    boundaries), sliver and zero-area triangles, shared edges."""
    assert_same_twolevel(*random_soup(400, seed=seed, size=0.2), spec)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("steps", [2, 8])
def test_triangles_on_cell_boundaries(seed, steps):
    """Corners on a lattice of 1/steps (ties of the overlap test at both levels), repeated-corner
    and collinear triangles."""
    assert_same_twolevel(*lattice_soup(seed, 300, steps), {"top": 0.02 * steps, "leaf": 2.0})


def test_clusters_far_apart_give_long_reaches():
    """Two clusters in opposite corners of a long box: most top cells are empty, with reaches
    up to the box's length (the device's distance passes against scipy's transform)."""
    a, fa = soup(1, 150, 0.02)
    b, fb = soup(2, 150, 0.02)
    v = np.concatenate([a * [0.1, 0.1, 0.1], b * [0.1, 0.1, 0.1] + [3.9, 0.9, 0.4]])
    ref, _ = assert_same_twolevel(v, np.concatenate([fa, fb + len(a)]), {"top": 4.0})
    empty = ref.top[:, 1] == 0
    assert empty.mean() > 0.9 and ref.top[empty, 0].max() > 10


def test_stadium_scene():
    """A knot in a hall a thousand times its size: the hall's few big triangles cross many top cells."""
    scene = load_scene(ROOT / "scenes" / "stress_teapot_stadium.toml")
    assert_same_twolevel(scene.vertices, scene.faces)


def test_float64_far_from_origin():
    v, f = soup(3, 300, 0.2)
    assert_same_twolevel(v.astype(np.float64) * 1e-3 + 1e4, f, {"top": 0.5})


@pytest.mark.parametrize("bits", [1, 3])
def test_narrow_radix_digits_give_the_same_grid(bunny, bits):
    assert_same_twolevel(*bunny, {"top": 0.05, "leaf": 3.0}, radix_bits=bits)


def test_arrays_path_stays_on_the_device(bunny):
    mesh = upload_mesh(*bunny, BACKEND)
    g = build_twolevel_device_arrays(mesh, None, {"top": 0.1})
    m = gridrt.backend.array_module(BACKEND)
    for a in (g.top, g.cell_start, g.tri_index):
        assert isinstance(a, m.UInt32)
    ref = build_twolevel(*bunny, {"top": 0.1})
    assert g.references == ref.stats.references == dr.width(g.tri_index)
    np.testing.assert_array_equal(g.top.numpy().reshape(-1, 8), ref.top)
    np.testing.assert_array_equal(g.tri_index.numpy(), ref.tri_index)
    # the same mesh builds again at other densities without a new upload
    again = build_twolevel_device(mesh, None, {"leaf": 1.0})
    np.testing.assert_array_equal(again.cell_start, build_twolevel(*bunny, {"leaf": 1.0}).cell_start)


# -- budget and errors -------------------------------------------------------------------------------

def test_budget_names_the_level(bunny):
    with pytest.raises(TwoLevelError, match=r"two-level top grid \d+x\d+x\d+ .* more than max_bytes=100,000; "
                                            r"lower \{'top': lam\} or raise max_bytes"):
        build_twolevel_device(*bunny, backend=BACKEND, max_bytes=100_000)
    with pytest.raises(TwoLevelError, match=r"two-level leaf level .* more than max_bytes=40,000,000; "
                                            r"lower \{'leaf': lam\} or raise max_bytes"):
        build_twolevel_device(*bunny, {"leaf": 200.0}, backend=BACKEND, max_bytes=40_000_000)
    assert build_twolevel_device(*bunny, {"leaf": 1.0}, backend=BACKEND, max_bytes=40_000_000).stats.cells > 0


@pytest.mark.parametrize("spec, message", [
    (80, "unknown two-level spec 80"),
    ({"density": 2}, r"unknown two-level spec keys \['density'\]"),
    ({"leaf": 0}, "two-level leaf density must be a finite number > 0"),
    ({"top": float("nan")}, "two-level top density must be a finite number > 0"),
])
def test_bad_spec(bunny, spec, message):
    with pytest.raises(TwoLevelError, match=message):
        build_twolevel_device(*bunny, spec, backend=BACKEND)
