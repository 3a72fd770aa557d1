"""Acceleration structures beside the uniform grid: builds, errors, and the same hits and images.

The hit tests against the brute force (tests/test_intersect.py), Embree (tests/test_hits_embree.py)
and the gate (tests/test_gate.py) run for every structure; here: each structure's own invariants,
its errors, and images of every scene equal to the uniform grid's.
"""
from __future__ import annotations

import gc
import glob
import os

import numpy as np
import pytest

import gridrt
from gridrt import structures
from gridrt.kdtree import LEAF, KdTreeError, build_kdtree
from gridrt.sceneio import load_scene
from gridrt.twolevel import TwoLevelError
from harness.rays import random_rays, random_soup

from . import analytic

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = sorted(glob.glob(os.path.join(ROOT, "scenes", "*.toml")))
OTHERS = [s for s in structures.NAMES if s != "uniform"]


def _leaf_of(tree, p):
    """(P,) leaf node of points p (P, 3), descending by p[axis] < split (numpy)."""
    node = np.zeros(len(p), np.int64)
    for _ in range(tree.depth + 1):
        w0 = tree.nodes[node, 0]
        inner = (w0 & 3) != LEAF
        if not inner.any():
            break
        axis = (w0 & 3).astype(np.int64)
        split = tree.nodes[node, 1].view(np.float32).astype(np.float64)
        below = p[np.arange(len(p)), np.minimum(axis, 2)] < split
        node = np.where(inner, (w0 >> 4).astype(np.int64) + ~below, node)
    return node


def test_kdtree_leaves_hold_every_triangle_at_each_of_its_points():
    V, F = random_soup(800, seed=21, size=0.1)
    tree = build_kdtree(V, F)
    rng = np.random.default_rng(0)
    uv = rng.random((len(F), 2))
    uv = np.where(uv.sum(axis=1, keepdims=True) > 1, 1 - uv, uv)
    corners = V.astype(np.float64)[F]
    for sample in (uv, np.zeros_like(uv), np.array([[1.0, 0.0]] * len(F))):     # inside, at vertices
        p = corners[:, 0] + sample[:, :1] * (corners[:, 1] - corners[:, 0]) + sample[:, 1:] * (corners[:, 2] - corners[:, 0])
        leaf = _leaf_of(tree, p)
        w0, w1 = tree.nodes[leaf, 0], tree.nodes[leaf, 1]
        assert np.all(w0 & 3 == LEAF)
        for i in range(len(F)):
            assert i in tree.tri_index[w0[i] >> 2:w1[i]], f"triangle {i} is missing from the leaf of its point"
    s = tree.stats
    assert s.references == len(tree.tri_index) >= len(F)
    assert s.nodes == len(tree.nodes) and s.depth == tree.depth <= 8 + 1.3 * np.log2(len(F)) + 1
    assert s.bytes == tree.nodes.nbytes + tree.cell_start.nbytes + tree.tri_index.nbytes
    assert s.leaves + 1 == len(tree.cell_start) - 1 and s.max_per_leaf >= s.mean_per_leaf > 0
    # the SAH shares the triangles out: far fewer per leaf than in the whole mesh
    assert s.mean_per_leaf < 16


def _leaf_boxes(tree):
    """{leaf node: (lo, hi)} float64 boxes of the leaves holding triangles, from the splits."""
    boxes, todo = {}, [(0, tree.lo.astype(np.float64), tree.hi.astype(np.float64))]
    while todo:
        node, lo, hi = todo.pop()
        w0, w1 = int(tree.nodes[node, 0]), tree.nodes[node, 1]
        if w0 & 3 == LEAF:
            if w1 > w0 >> 2:
                boxes[node] = (lo, hi)
            continue
        axis, split = w0 & 3, float(np.array(w1, np.uint32).view(np.float32))
        below_hi, above_lo = hi.copy(), lo.copy()
        below_hi[axis] = above_lo[axis] = split
        todo += [((w0 >> 4), lo, below_hi), ((w0 >> 4) + 1, above_lo, hi)]
    return boxes


def _strays(tree, V, F, tol):
    """References whose triangle does not reach their leaf's box grown by tol (separating axes)."""
    from gridrt.grid import _overlap
    strays = 0
    for node, (lo, hi) in _leaf_boxes(tree).items():
        w0, w1 = tree.nodes[node]
        tris = tree.tri_index[w0 >> 2:w1]
        t = V.astype(np.float64)[F[tris]]
        w = (t - (lo - tol)) / ((hi + tol) - (lo - tol))
        zero = np.zeros(len(tris), np.int64)
        strays += int((~_overlap(w, np.arange(len(tris)), (zero, zero, zero))).sum())
    return strays


def test_kdtree_leaves_hold_only_the_triangles_that_reach_them():
    """Perfect splits: a triangle whose box straddles a plane goes to a side only where part of
    the triangle lies (the box alone would send long thin triangles into leaves they miss)."""
    V, F = random_soup(800, seed=21, size=0.1)
    tol = 1e-5 * float(np.ptp(V, axis=0).max())
    assert _strays(build_kdtree(V, F), V, F, tol) > 100
    assert _strays(build_kdtree(V, F, {"clip": True}), V, F, tol) == 0


def _sphere_on_a_floor(structure: str, half: float):
    """A small sphere over a floor 2 * half wide (the teapot in a stadium), its query, and 2000
    rays into the sphere: (F, q, O, D)."""
    v, f = analytic.icosphere(3)
    floor = np.array([[-half, -1.0, -half], [half, -1.0, -half], [half, -1.0, half], [-half, -1.0, half]], np.float32)
    V = np.concatenate([v, floor]).astype(np.float32)
    F = np.concatenate([f, len(v) + np.array([[0, 1, 2], [0, 2, 3]])]).astype(np.int32)
    q = gridrt.HitQuery((V, F), "moller", backend="llvm", structure=structure)
    rng = np.random.default_rng(1)
    o = np.tile(np.float32([0, 0, 5]), (2000, 1))
    d = (rng.uniform(-0.1, 0.1, (2000, 3)) - [0, 0, 1]).astype(np.float32)
    return F, q, *q.device_rays(o, d)


def test_kdtree_cuts_away_the_empty_space_around_a_small_object():
    """A small sphere in a large empty box: a ray into the sphere's leaves tests a handful of
    triangles, not all of them."""
    F, q, O, D = _sphere_on_a_floor("kdtree", 1e3)
    hit, work = q.traverser.closest(O, D, count=True)
    assert hit.valid.numpy().all()
    assert work.tested.numpy().mean() < 0.05 * len(F)
    assert work.stepped.numpy().max() <= 4 * (q.grid.depth + 1)


def test_kdtree_counting_work_leaves_hits_unchanged():
    V, F = random_soup(300, seed=4, size=0.2)
    q = gridrt.HitQuery((V, F), "moller", backend="llvm", structure="kdtree")
    o, d = random_rays((V, F), 3000, seed=5)
    O, D = q.device_rays(o, d)
    plain = q.traverser.closest(O, D)
    counted, work = q.traverser.closest(O, D, count=True)
    for a, b in zip(plain, counted):
        assert np.array_equal(a.numpy(), b.numpy())
    hit, tested, steps, iters = plain.valid.numpy(), work.tested.numpy(), work.stepped.numpy(), work.iterations.numpy()
    assert np.all(tested[hit] >= 1)
    n, k = q.traverser.per_iteration, q.traverser.node_steps
    # an iteration tests up to n triangles after up to k node steps (one node step a leaf's exit)
    assert np.all(iters >= np.maximum((tested + n - 1) // n, (steps + k - 1) // k))
    assert np.all(iters <= tested + steps + 1)


@pytest.mark.parametrize("half", [50.0, 1e3])
def test_twolevel_refines_the_cell_of_a_small_dense_object(half):
    """A sphere on a large floor (the teapot in a stadium): the top cell holding it gets a fine
    grid over the sphere's box, the floor in its spanning list, and a ray into it tests a handful
    of triangles, and hits what the uniform grid hits."""
    F, q, O, D = _sphere_on_a_floor("two-level", half)
    assert q.grid.stats.max_leaf_resolution > 1
    hit, work = q.traverser.closest(O, D, count=True)
    assert hit.valid.numpy().all()
    assert work.tested.numpy().mean() < 0.02 * len(F)
    _, ref, *_ = _sphere_on_a_floor("uniform", half)
    for a, b in zip(ref.traverser.closest(O, D), hit):
        assert np.array_equal(a.numpy(), b.numpy())
    for a, b in zip(q.traverser.closest(O, D), hit):
        assert np.array_equal(a.numpy(), b.numpy())
    n = q.traverser.per_iteration
    tested, steps, iters = work.tested.numpy(), work.stepped.numpy(), work.iterations.numpy()
    assert np.all(iters >= (tested + n - 1) // n) and np.all(iters <= tested + steps + 1)


@pytest.mark.parametrize("structure", OTHERS)
def test_every_query_agrees_with_the_uniform_grid(structure):
    V, F = random_soup(600, seed=7, size=0.15)
    o, d = random_rays((V, F), 20_000, seed=8)
    for mode in ("first", "any", "all"):
        a = gridrt.intersect((V, F), o, d, mode=mode, backend="llvm", max_hits=8)
        b = gridrt.intersect((V, F), o, d, mode=mode, backend="llvm", max_hits=8, structure=structure)
        assert np.array_equal(a.hit, b.hit), mode
        if mode == "first":
            same = a.tri == b.tri
            assert same.mean() > 0.999 and np.array_equal(a.t[same], b.t[same])
            # a different triangle only where two tie in t (the soup's triangles cross each other)
            assert np.all(np.abs(a.t[~same] - b.t[~same]) <= 1e-6 * np.abs(a.t[~same])), "only ties may differ"
        if mode == "all":
            held = a.count <= 8   # rays with more crossings than slots may keep other ones
            assert np.array_equal(a.count, b.count) and held.mean() > 0.9
            assert np.array_equal(np.sort(a.t[held], axis=1), np.sort(b.t[held], axis=1))


def test_unknown_structures_and_specs_are_clear_errors():
    V, F = analytic.icosphere(1)
    with pytest.raises(ValueError, match="unknown structure 'bvh'; choose one of uniform, two-level, kdtree"):
        gridrt.HitQuery((V, F), structure="bvh", backend="llvm")
    with pytest.raises(KdTreeError, match="unknown kd-tree spec 80"):
        gridrt.HitQuery((V, F), grid=80, structure="kdtree", backend="llvm")
    with pytest.raises(KdTreeError, match="max_depth must be an integer in"):
        build_kdtree(V, F, {"max_depth": 0})
    with pytest.raises(KdTreeError, match="unknown kd-tree spec keys"):
        build_kdtree(V, F, {"depth": 4})
    with pytest.raises(KdTreeError, match="intersect_cost"):
        build_kdtree(V, F, {"intersect_cost": -1.0})
    with pytest.raises(KdTreeError, match="clip must be True or False, got 1"):
        build_kdtree(V, F, {"clip": 1})
    with pytest.raises(ValueError, match="unknown structure"):
        gridrt.Renderer(analytic.inside_sphere(), "cpu-ii", backend="llvm", structure=3)
    with pytest.raises(TwoLevelError, match="unknown two-level spec 80"):
        gridrt.HitQuery((V, F), grid=80, structure="two-level", backend="llvm")


def test_kdtree_build_keeps_to_its_memory_budget():
    V, F = random_soup(2000, seed=9, size=0.05)
    with pytest.raises(KdTreeError, match=r"more than max_bytes=100,000; lower \{'max_depth': d\} or raise max_bytes"):
        build_kdtree(V, F, max_bytes=100_000)
    shallow = build_kdtree(V, F, {"max_depth": 6}, max_bytes=4_000_000)
    assert shallow.depth <= 6


def _render(scene, structure, variant="cpu-ii"):
    r = gridrt.Renderer(scene, variant, backend="llvm", structure=structure)
    try:
        return r.render(), r.primary_hits(), r.stats
    finally:
        del r
        gc.collect()   # one renderer alive at a time (frozen frames)


@pytest.mark.slow
@pytest.mark.parametrize("structure", OTHERS)
@pytest.mark.parametrize("path", SCENES, ids=lambda p: os.path.splitext(os.path.basename(p))[0])
def test_images_are_the_uniform_grids(path, structure):
    """Every scene, 64 pixels wide: the same primary hits but where two triangles tie in t, and
    the same image but at those pixels and the rays that follow them."""
    from harness.validate import size_at_width
    w, h = size_at_width(path, 64)
    scene = load_scene(path, width=w, height=h)
    img, (t, tri), _ = _render(scene, "uniform")
    img2, (t2, tri2), stats = _render(scene, structure)
    assert stats["structure"] == structure
    same = tri == tri2
    assert np.array_equal(t[same], t2[same])
    assert np.all(np.abs(t[~same] - t2[~same]) <= 1e-5 * np.abs(t[~same])), "only ties may differ"
    off = np.abs(img - img2).max(axis=2) > 1e-5
    assert off.mean() <= 0.002, f"{off.sum()} of {off.size} pixels differ"


@pytest.mark.parametrize("structure", OTHERS)
@pytest.mark.parametrize("variant", ["gpu", "gpu-ii", "watertight", "fp64"])
def test_images_in_other_variants(variant, structure):
    """Opaque constants (gpu), texture storage (gpu-ii), the watertight test and double precision."""
    scene = analytic.mirror_and_wall()
    img, _, _ = _render(scene, "uniform", variant)
    img2, _, stats = _render(scene, structure, variant)
    assert np.array_equal(img, img2)
    assert stats["structure"] == structure and stats["device_bytes"] > 0


def test_structures_table_has_a_row_per_structure_and_ratios_to_mitsuba(tmp_path):
    from harness import structures as hs
    figs = {"uniform": {"build_s": 0.010, "bytes": 2**20, "mrays": 5.0, "fps": 50.0},
            "kdtree": {"build_s": 0.100, "bytes": 2**21, "mrays": 20.0, "fps": 80.0},
            hs.MITSUBA: {"build_s": None, "bytes": None, "mrays": 40.0, "fps": 100.0}}
    rows = hs.rows_of("Bunny", figs)
    assert [r[:2] for r in rows] == [["Bunny", "uniform"], ["Bunny", "kdtree"], ["Bunny", "Mitsuba"]]
    assert rows[1][2:] == [100.0, 2.0, 20.0, 0.5, 80.0, 0.8]
    assert rows[2][2:4] == [None, None] and rows[2][5] == rows[2][7] == 1.0
    paths = hs.write_outputs(rows, str(tmp_path), "test.llvm", "title", ["a note"])
    assert sorted(os.path.basename(p) for p in paths) == ["structures.test.llvm.csv", "structures.test.llvm.md",
                                                          "structures.test.llvm.png"]
    md = open(paths[0]).read()
    assert "| Bunny | kdtree | 100.0 | 2.00 | 20.0 | 0.50 | 80.0 | 0.80 |" in md
