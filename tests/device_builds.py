"""Shared by the device builds' tests: the backend they run on (LLVM; GRIDRT_TEST_BACKEND=cuda runs
them on the GPU), and triangle soups, random and on a lattice of cell boundaries."""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

import gridrt
from gridrt.sceneio import read_obj

BACKEND = os.environ.get("GRIDRT_TEST_BACKEND", "llvm")


def _usable(name: str) -> bool:
    try:
        gridrt.backend.resolve(name)
        return True
    except gridrt.BackendError:
        return False


needs_backend = pytest.mark.skipif(not _usable(BACKEND), reason=f"Dr.Jit backend {BACKEND!r} unavailable")


@pytest.fixture(scope="module")
def bunny():
    """The Stanford Bunny: vertices (V, 3) float32, faces (F, 3)."""
    mesh = read_obj(Path(__file__).resolve().parents[1] / "scenes" / "meshes" / "stanford-bunny.obj.gz")
    return mesh.vertices, mesh.faces


def assert_same_build(host, device, arrays, vertices, faces, spec, **kw):
    """``device(vertices, faces, spec, backend=BACKEND, **kw)`` equals ``host(vertices, faces,
    spec)`` exactly: every attribute named in ``arrays`` (dtype, shape, values) and the stats but
    their build time. Returns both."""
    ref = host(vertices, faces, spec)
    got = device(vertices, faces, spec, backend=BACKEND, **kw)
    for name in arrays:
        a, b = np.asarray(getattr(got, name)), np.asarray(getattr(ref, name))
        assert a.dtype == b.dtype and a.shape == b.shape, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert dataclasses.replace(got.stats, build_seconds=0.0) == dataclasses.replace(ref.stats, build_seconds=0.0)
    return ref, got


def soup(seed: int, n: int, scale: float):
    """n random triangles in the unit cube, corners within ``scale`` of a random centre."""
    rng = np.random.default_rng(seed)
    centres = rng.random((n, 1, 3))
    tris = centres + scale * (rng.random((n, 3, 3)) - 0.5)
    return tris.reshape(-1, 3).astype(np.float32), np.arange(3 * n).reshape(-1, 3)


def lattice_soup(seed: int, n: int, steps: int):
    """Triangles with corners on a lattice of 1/steps: faces, edges and corners of cells at
    resolution ``steps`` over the unit box, where the overlap decisions are ties. Includes
    degenerate (repeated-corner and collinear) triangles."""
    rng = np.random.default_rng(seed)
    pts = rng.integers(0, steps + 1, size=(n, 3, 3)).astype(np.float64) / steps
    flat = rng.random(n) < 0.3                      # axis-aligned: one coordinate shared
    axis = rng.integers(0, 3, size=n)
    pts[flat, :, axis[flat]] = pts[flat, :1, axis[flat]]
    pts[0, 1] = pts[0, 0]                           # a repeated corner
    pts[1, 2] = 2 * pts[1, 1] - pts[1, 0]           # collinear corners
    return pts.reshape(-1, 3), np.arange(3 * n).reshape(-1, 3)
