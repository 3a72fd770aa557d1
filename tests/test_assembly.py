"""gridrt.assembly: one pipeline under Renderer and HitQuery, its build selectable, its knobs
parameters (LLVM backend)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import gridrt
from gridrt import HitQuery, Renderer, structures
from gridrt.assembly import TriangleSoup, assemble
from harness.rays import random_rays, random_soup

from .test_render import all_effects_scene


@pytest.fixture(scope="module")
def scene():
    return all_effects_scene(40, 30)


def test_device_grid_build_renders_the_host_image(scene):
    host = Renderer(scene, "gpu", backend="llvm")
    device = Renderer(scene, "gpu", backend="llvm", grid_build="device")
    assert np.array_equal(device.grid.cell_start, host.grid.cell_start)
    assert np.array_equal(device.grid.tri_index, host.grid.tri_index)
    assert np.array_equal(device.render(), host.render())


@pytest.mark.parametrize("structure, spec", [("uniform", 12), ("two-level", "auto"), ("kdtree", "auto")])
def test_device_build_gives_the_host_hits(structure, spec):
    v, f = random_soup(300, seed=3)
    o, d = random_rays((v, f), 2000, seed=4)
    host = HitQuery((v, f), "moller", grid=spec, backend="llvm", structure=structure)
    device = HitQuery((v, f), "moller", grid=spec, backend="llvm", structure=structure, grid_build="device")
    np.testing.assert_array_equal(device.assembly.built.tri_index, host.assembly.built.tri_index)
    a, b = host.run(o, d), device.run(o, d)
    assert a.hit.any()
    for k in ("hit", "t", "tri", "u", "v"):
        assert np.array_equal(getattr(b, k), getattr(a, k)), k


def test_a_triangle_soup_builds_no_scene(monkeypatch):
    """A (vertices, faces) query stores its triangles without a stand-in Scene (which would need
    a camera and a grid spec it has no use for)."""
    v, f = random_soup(50, seed=5)
    o, d = random_rays((v, f), 500, seed=6)
    want = HitQuery((v, f), backend="llvm").run(o, d)
    monkeypatch.setattr(gridrt.scene.Scene, "__post_init__", lambda self: pytest.fail("built a Scene"))
    got = HitQuery((v, f), backend="llvm").run(o, d)
    assert np.array_equal(got.tri, want.tri) and np.array_equal(got.t, want.t)


def test_renderer_and_query_share_the_assembly(scene):
    """The renderer's closest hits are the query's over the same scene, storage and intersector
    (the renderer makes its rays on the device, the camera in numpy: t agrees to rounding)."""
    r = Renderer(scene, "gpu", backend="llvm")
    q = HitQuery(scene, r.variant.intersector, grid=scene.grid, backend="llvm", precision=r.variant.precision,
                 storage=r.variant.storage)
    t, tri = r.primary_hits()
    o, d = scene.camera.primary_rays()
    h = q.run(o, d)
    assert np.array_equal(h.tri.reshape(tri.shape), tri)
    np.testing.assert_allclose(np.where(h.hit, h.t, np.inf).reshape(t.shape), t, rtol=1e-6)


@pytest.mark.parametrize("per_iteration", [1, 2])
def test_tests_per_iteration_is_a_parameter_that_keeps_the_answer(scene, per_iteration):
    r = Renderer(scene, "gpu-ii", backend="llvm", tests_per_iteration=per_iteration)
    assert r.assembly.per_iteration == per_iteration
    assert np.array_equal(r.render(), Renderer(scene, "gpu-ii", backend="llvm").render())


@pytest.mark.parametrize("kw, word", [({"grid_build": "gpu"}, "grid_build"), ({"tests_per_iteration": 3}, "tests_per"),
                                      ({"tile_rows": 0}, "tile_rows"), ({"llvm_block_size": 0}, "llvm_block_size")])
def test_bad_knobs_are_named(scene, kw, word):
    with pytest.raises(ValueError, match=word):
        Renderer(scene, "gpu-ii", backend="llvm", **kw)


def test_a_structure_without_a_device_build_says_so():
    v, f = random_soup(20, seed=7)
    host_only = dataclasses.replace(structures.get("kdtree"), name="host-only kdtree", build_device=None)
    with pytest.raises(ValueError, match="'host-only kdtree' has no device build"):
        assemble(TriangleSoup(v, f), "llvm", structure=host_only, grid_build="device")


def test_literal_constants_leave_nothing_opaque():
    v, f = random_soup(20, seed=8)
    asm = assemble(TriangleSoup(v, f), "llvm", opaque=False)
    assert asm.opaque is None and asm.traverser(literal=True) is not None


def test_cuda_textures_freeze_unless_the_environment_says_not(monkeypatch):
    """The one freezing rule of frames and queries: everything freezes, except CUDA hardware
    textures under GRIDRT_FREEZE_CUDA_TEXTURES=0."""
    import dataclasses

    from gridrt import assembly
    v, f = random_soup(20, seed=9)
    textures = assemble(TriangleSoup(v, f), "llvm", storage="texture")
    gathers = assemble(TriangleSoup(v, f), "llvm", storage="gather")
    on_cuda = {k: dataclasses.replace(a, backend="cuda") for k, a in (("texture", textures), ("gather", gathers))}
    assert all(a.freezes(True) for a in (textures, gathers, *on_cuda.values()))
    assert not any(a.freezes(False) for a in (textures, gathers, *on_cuda.values()))
    monkeypatch.setattr(assembly, "FREEZE_CUDA_TEXTURES", False)
    assert textures.freezes(True) and on_cuda["gather"].freezes(True) and not on_cuda["texture"].freezes(True)
