"""Tests of gridrt.kdtree_device: the device build equals the numpy build of gridrt.kdtree, array for
array (nodes with their planes and empty-child bits, leaf CSR arrays, depth, stats); its budget and
errors.

Runs on the LLVM backend; GRIDRT_TEST_BACKEND=cuda runs the same tests on the GPU.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import gridrt  # noqa: F401  (before drjit)
from gridrt.grid_device import upload_mesh
from gridrt.kdtree import LEAF, KdTreeError, build_kdtree
from gridrt.kdtree_device import build_kdtree_device, build_kdtree_device_arrays
from gridrt.sceneio import load_scene
from harness.rays import random_soup
from tests.device_builds import BACKEND, assert_same_build, bunny, lattice_soup, needs_backend, soup  # noqa: F401 (bunny: a fixture)

import drjit as dr

ROOT = Path(__file__).resolve().parents[1]
pytestmark = needs_backend

ARRAYS = ("lo", "hi", "nodes", "cell_start", "tri_index", "depth")


def assert_same_kdtree(vertices, faces, spec="auto", **kw):
    """The device kd-tree equals the numpy one exactly; returns both."""
    return assert_same_build(build_kdtree, build_kdtree_device, ARRAYS, vertices, faces, spec, **kw)


# -- equality with the numpy build -------------------------------------------------------------------

def test_bunny(bunny):
    ref, _ = assert_same_kdtree(*bunny)
    s = ref.stats
    assert s.depth > 20 and s.empty_leaves > 0 and s.leaves > 1000


@pytest.mark.parametrize("spec", [{"max_depth": 1}, {"max_depth": 6}, {"intersect_cost": 8.0},
                                  {"empty_bonus": 0.0}, {"empty_bonus": 0.9, "max_depth": 12}])
def test_specs(spec):
    """Each parameter of the spec reaches the device build: depth limits, costs, the empty bonus."""
    assert_same_kdtree(*random_soup(600, seed=5, size=0.1), spec)


@pytest.mark.parametrize("seed", range(3))
def test_random_soup_with_degenerate_and_axis_plane_triangles(seed):
    """harness.rays.random_soup's special cases: box-spanning, axis-plane, sliver and zero-area
    triangles, shared edges."""
    assert_same_kdtree(*random_soup(500, seed=seed, size=0.2))


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("steps", [2, 8])
def test_triangles_on_lattice_planes(seed, steps):
    """Corners on a lattice of 1/steps: boxes on bin walls and planes, equal SAH costs (the first
    cheapest wall must win on both), repeated-corner and collinear triangles."""
    assert_same_kdtree(*lattice_soup(seed, 300, steps))


def test_flat_scene():
    """Every triangle in one plane: one axis of every node is the padding's thin slab."""
    v, f = soup(4, 300, 0.1)
    v = np.asarray(v, np.float64).copy()
    v[:, 1] = 0.5
    assert_same_kdtree(v, f)


def test_stadium_scene():
    """A knot in a hall a thousand times its size: levels of empty space cut away first."""
    scene = load_scene(ROOT / "scenes" / "stress_teapot_stadium.toml")
    ref, _ = assert_same_kdtree(scene.vertices, scene.faces)
    assert ref.stats.empty_leaves > 0


def test_float64_far_from_origin():
    v, f = soup(3, 300, 0.2)
    assert_same_kdtree(v.astype(np.float64) * 1e-3 + 1e4, f)


def test_narrow_radix_digits_give_the_same_tree():
    assert_same_kdtree(*random_soup(400, seed=8), radix_bits=1)


def test_arrays_path_stays_on_the_device(bunny):
    mesh = upload_mesh(*bunny, BACKEND)
    g = build_kdtree_device_arrays(mesh, None, {"max_depth": 10})
    m = gridrt.backend.array_module(BACKEND)
    for a in (g.node0, g.node1, g.cell_start, g.tri_index):
        assert isinstance(a, m.UInt32)
    ref = build_kdtree(*bunny, {"max_depth": 10})
    np.testing.assert_array_equal(np.stack([g.node0.numpy(), g.node1.numpy()], axis=1), ref.nodes)
    assert g.depth == ref.depth == 10 and dr.width(g.tri_index) == ref.stats.references
    leaves = ref.nodes[:, 0] & 3 == LEAF
    assert leaves.any() and (~leaves).any()


# -- budget and errors -------------------------------------------------------------------------------

def test_budget_names_the_level(bunny):
    with pytest.raises(KdTreeError, match=r"kd-tree level 0 \(1 nodes, 69,451 triangle references\) .* more than "
                                          r"max_bytes=1,000,000; lower \{'max_depth': d\} or raise max_bytes"):
        build_kdtree_device(*bunny, backend=BACKEND, max_bytes=1_000_000)
    # enough for the first levels, not for the deeper ones, where the references multiply
    with pytest.raises(KdTreeError, match=r"kd-tree level [1-9]\d* .* more than max_bytes=20,000,000"):
        build_kdtree_device(*bunny, backend=BACKEND, max_bytes=20_000_000)
    assert build_kdtree_device(*bunny, {"max_depth": 4}, backend=BACKEND, max_bytes=20_000_000).depth == 4


@pytest.mark.parametrize("spec, message", [
    (64, "unknown kd-tree spec 64"),
    ({"density": 2}, r"unknown kd-tree spec keys \['density'\]"),
    ({"max_depth": 0}, "kd-tree max_depth must be an integer in"),
    ({"intersect_cost": -1.0}, "kd-tree intersect_cost must be a finite number > 0"),
    ({"clip": True}, r"perfect splits \(\{'clip': True\}\) are built with numpy only"),
])
def test_bad_spec(spec, message):
    v, f = random_soup(50, seed=1)
    with pytest.raises(KdTreeError, match=message):
        build_kdtree_device(v, f, spec, backend=BACKEND)
