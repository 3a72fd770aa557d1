"""Tests of gridrt.grid_device: the device build equals the numpy build of gridrt.grid, array for array.

Runs on the LLVM backend; GRIDRT_TEST_BACKEND=cuda runs the same tests on the GPU.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import gridrt  # noqa: F401  (before drjit)
from gridrt import structures
from gridrt.grid import GridError, build_grid
from gridrt.grid_device import (DeviceMesh, build_grid_device, build_grid_device_arrays,
                                upload_mesh)
from tests.device_builds import BACKEND, bunny, lattice_soup, needs_backend, soup  # noqa: F401 (bunny: a fixture)

import drjit as dr

pytestmark = needs_backend


def assert_same_grid(vertices, faces, spec, **kw):
    """The device grid equals the numpy grid exactly; returns both."""
    ref = build_grid(vertices, faces, spec, **kw)
    got = build_grid_device(vertices, faces, spec, backend=BACKEND, **kw)
    np.testing.assert_array_equal(got.lo, ref.lo)
    np.testing.assert_array_equal(got.hi, ref.hi)
    np.testing.assert_array_equal(got.res, ref.res)
    assert got.cell_start.dtype == np.uint32 and got.tri_index.dtype == np.uint32
    np.testing.assert_array_equal(got.cell_start, ref.cell_start)
    np.testing.assert_array_equal(got.tri_index, ref.tri_index)
    a = dataclasses.replace(got.stats, build_seconds=0.0)
    b = dataclasses.replace(ref.stats, build_seconds=0.0)
    assert a == b
    return ref, got


# -- meshes ------------------------------------------------------------------------------------------



# -- equality with the numpy build -------------------------------------------------------------------

@pytest.mark.parametrize("spec", [1, 2, 7, 32, "auto"])
def test_bunny(bunny, spec):
    assert_same_grid(*bunny, spec)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("spec", [1, 2, 7, 32, "auto", (5, 3, 9), {"density": 4.0}])
def test_random_soup(seed, spec):
    assert_same_grid(*soup(seed, 300, scale=0.25 if seed else 0.05), spec)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("steps", [2, 7])
def test_triangles_on_cell_boundaries(seed, steps):
    v, f = lattice_soup(seed, 200, steps)
    bounds = (np.zeros(3), np.ones(3))
    assert_same_grid(v, f, steps, bounds=bounds)
    assert_same_grid(v, f, steps)           # the padded box: boundaries a hair off the lattice


def test_explicit_bounds_cut_the_mesh():
    v, f = soup(7, 200, 0.3)
    ref, _ = assert_same_grid(v, f, 9, bounds=(np.full(3, 0.25), np.full(3, 0.75)))
    assert 0 < ref.stats.references


def test_mesh_outside_the_bounds():
    v, f = soup(8, 50, 0.1)
    ref, got = assert_same_grid(v, f, 4, bounds=(np.full(3, 5.0), np.full(3, 6.0)))
    assert got.stats.references == 0 and len(got.tri_index) == 0


def test_indexed_mesh_with_unused_and_shared_vertices(bunny):
    v, f = bunny
    keep = f[::7]                                   # most vertices unused, the rest shared
    assert_same_grid(v, keep, 11)


def test_float64_far_from_origin():
    v, f = soup(3, 200, 0.2)
    v = v.astype(np.float64) * 1e-3 + 1e4            # cells of ~1e-5 at coordinates of 1e4
    assert_same_grid(v, f, 16)


@pytest.mark.parametrize("bits", [1, 2, 3])
def test_narrow_radix_digits_give_the_same_grid(bunny, bits):
    ref = build_grid(*bunny, 13)
    got = build_grid_device(*bunny, 13, backend=BACKEND, radix_bits=bits)
    np.testing.assert_array_equal(got.cell_start, ref.cell_start)
    np.testing.assert_array_equal(got.tri_index, ref.tri_index)


# -- the device arrays path --------------------------------------------------------------------------

def test_arrays_path_stays_on_the_device(bunny):
    v, f = bunny
    mesh = upload_mesh(v, f, BACKEND)
    assert isinstance(mesh, DeviceMesh) and mesh.num_triangles == len(f)
    g = build_grid_device_arrays(mesh, None, 20)
    m = gridrt.backend.array_module(BACKEND)
    assert isinstance(g.cell_start, m.UInt32) and isinstance(g.tri_index, m.UInt32)
    assert g.res == (20, 20, 20) and dr.width(g.cell_start) == 20**3 + 1
    ref = build_grid(v, f, 20)
    assert g.references == ref.stats.references == dr.width(g.tri_index)
    np.testing.assert_array_equal(g.cell_start.numpy(), ref.cell_start)
    np.testing.assert_array_equal(g.tri_index.numpy(), ref.tri_index)
    # the same mesh builds again at another size without a new upload
    again = build_grid_device(mesh, None, 7)
    np.testing.assert_array_equal(again.tri_index, build_grid(v, f, 7).tri_index)


def test_device_mesh_takes_no_faces(bunny):
    mesh = upload_mesh(*bunny, BACKEND)
    with pytest.raises(GridError, match="faces=None"):
        build_grid_device_arrays(mesh, bunny[1], 4)


# -- errors ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("vertices, faces, message", [
    (np.zeros((4, 2)), np.zeros((1, 3), int), "vertices must be"),
    (np.zeros((4, 3)), np.zeros((1, 3), float), "faces must be"),
    (np.zeros((4, 3)), np.zeros((0, 3), int), "no triangles"),
    (np.zeros((4, 3)), np.array([[0, 1, 4]]), "face indices"),
    (np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0.0]]), np.array([[0, 1, 2]]), "finite"),
])
@pytest.mark.parametrize("structure", structures.NAMES)
def test_bad_mesh(vertices, faces, message, structure):
    """Every structure's device build checks the mesh as the numpy builds do."""
    with pytest.raises(GridError, match=message):
        structures.get(structure).build_device(vertices, faces, "auto", 2**31, BACKEND)


def test_unused_non_finite_vertex_is_fine():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.inf, 0, 0]])
    assert_same_grid(v, np.array([[0, 1, 2]]), 3)


def test_over_budget(bunny):
    with pytest.raises(GridError, match="max_bytes"):
        build_grid_device(*bunny, 64, backend=BACKEND, max_bytes=10**6)


def test_bad_spec(bunny):
    with pytest.raises(GridError):
        build_grid_device(*bunny, 0, backend=BACKEND)
