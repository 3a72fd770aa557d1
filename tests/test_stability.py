"""Numerical stress cases of harness.stability, with bounds (LLVM backend, small ray counts).

Exact zeros are asserted where exact answers exist (watertight rays, zero-area triangles, invalid
rays, the closed-form images); elsewhere the bounds sit above the measured rates with room for
other seeds, and well below what a broken traversal or intersector produces. The expensive cases
(images, secondary rays) run a subset of intersector x precision combinations.
"""
from __future__ import annotations

import ctypes

import drjit as dr
import numpy as np
import pytest

import gridrt
from gridrt.grid import GridError, build_grid
from harness.bruteforce import intersect_bruteforce
from harness.rays import random_rays
from harness import stability as st
from harness.rays import random_soup
from harness.shapes import icosphere
from harness.stability_core import PRECISIONS
from harness.stability_hits import largest_grid, near_segment_rays
from harness.stability_images import acne_scene

FP32 = [(i, "fp32") for i in st.INTERSECTORS]
FP64 = [(i, "fp64") for i in st.INTERSECTORS]
ROBUST = [("moller", "fp32"), ("watertight", "fp32")] + FP64   # fp32 engines that should agree exactly


@pytest.fixture(scope="module", params=["uniform", "two-level", "kdtree"])
def tr(request):
    return st.Tracer("llvm", repeats=0, structure=request.param)


def _rows(engines):
    return [st.engine_label(*e) for e in engines]


def _max(table, engines, columns=None):
    vals = [table.cells[(r, c)] for r in _rows(engines) for c in (columns or table.columns)]
    assert all(isinstance(v, float) for v in vals), vals
    return max(vals)


# -- watertightness --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def watertight(tr):
    return st.case_watertight(tr, n=1500)[0]


def test_watertight_intersector_never_misses_in_fp32_and_fp64(watertight):
    assert _max(watertight, [("watertight", "fp32"), ("watertight", "fp64")]) == 0.0
    at_origin = [c for c in watertight.columns if c.startswith("sphere at 0:")]
    assert _max(watertight, [("watertight", "fp16")], at_origin) == 0.0


def test_other_intersectors_miss_only_at_edges(watertight):
    random = [c for c in watertight.columns if c.endswith(": random")]
    assert _max(watertight, FP32, random) <= 0.01
    assert _max(watertight, [("classic", "fp64"), ("moller", "fp64")], random) == 0.0
    # Not watertight, but a broken traversal would lose far more than this.
    assert _max(watertight, FP32) < 0.4


def test_fp16_reports_scenes_beyond_its_range(watertight):
    far = [c for c in watertight.columns if not c.startswith("sphere at 0:")]
    for isect in st.INTERSECTORS:
        for c in far:
            assert watertight.get(isect, "fp16", c) == "beyond fp16 range"


def test_ray_far_from_the_origin_through_an_edge_hits():
    """Regression: the DDA set-up in float32 shifted the grid by a tenth of a cell at x = 1.5e5,
    and this ray (through an edge of a closed sphere, from inside) fell between cells."""
    V, F = icosphere(3, 1.0, (1.5e5, 0.0, 0.0))
    o = np.array([[1.4999947e05, 5.6664463e-02, -5.3143603e-01]], np.float32)
    d = np.array([[0.00297947, -0.02683462, -0.31721774]], np.float32)
    for grid in ("auto", 1):
        h = gridrt.intersect((V, F), o, d, intersector="watertight", grid=grid, backend="llvm")
        assert h.hit.all(), grid


def test_fp16_storage_refuses_coordinates_it_cannot_hold():
    """Regression: vertices beyond 65504 were stored as inf and every ray silently missed."""
    V, F = icosphere(1, 1.0, (1.5e5, 0.0, 0.0))
    with pytest.raises(ValueError, match="float16.*fp32"):
        gridrt.intersect((V, F), V[:1], np.ones((1, 3)), precision="fp16", backend="llvm")
    with pytest.raises(ValueError, match="float16"):
        gridrt.Renderer(acne_scene(1e5, 8, 6), "fp16", backend="llvm")


# -- self-intersection and acne ------------------------------------------------------------------------

SELF_ENGINES = FP32 + [("watertight", "fp64"), ("moller", "fp16")]


@pytest.fixture(scope="module")
def self_tables(tr):
    return st.case_self_intersection(tr, n=300, engines=SELF_ENGINES, scales=(1e-8, 1e-4, 1.0, 1e4, 1e8))


def test_secondary_rays_never_hit_the_surface_they_leave(self_tables):
    _, by_scale, _ = self_tables
    sound = [("moller", "fp32"), ("watertight", "fp32"), ("watertight", "fp64")]
    assert _max(by_scale, sound) == 0.0
    # The classic test squares cross products of edges: at 1e-8 (edges of 1e-9) they underflow
    # float32, whatever the offset (the same rays self-hit with 4, 8 or 16 spacings).
    assert _max(by_scale, [("classic", "fp32")], ["1e-04", "1e+00", "1e+04", "1e+08"]) == 0.0
    assert by_scale.get("classic", "fp32", "1e-08") <= 0.005


def test_refraction_is_never_lost_at_any_scale(self_tables):
    """Regression: the offset 1e-4 (1 + max|p|) carried every refracted ray past a sphere of
    radius <= 1e-6; scale-free offsets lose none from 1e-8 to 1e8."""
    _, _, lost = self_tables
    assert _max(lost, FP32 + [("watertight", "fp64")]) == 0.0
    assert lost.get("moller", "fp16", "1e+08") == "beyond fp16 range"


def test_no_shadow_acne_from_1e_minus_8_to_1e8(tr):
    engines = FP32 + [("moller", "fp64")]
    acne, leaks = st.case_acne(tr, width=32, scales=(1e-8, 1e-4, 1.0, 1e4, 1e8), engines=engines)
    assert acne.nan == 0
    assert _max(acne, engines) <= 0.01
    assert _max(leaks, engines) <= 0.01


def test_images_do_not_change_when_the_scene_is_scaled_or_moved(tr):
    """Regression: with the offset 1e-4 (1 + max|p|), the acne scene moved by 1e4 had 6.4% of its
    pixels off. Now no pixel changes at any scale 1e-6..1e6, nor moved up to 1e3 (beyond, offsets of
    float32 spacings are coarse for a unit-size scene: results/stability.md)."""
    engines = [("moller", "fp32"), ("watertight", "fp32"), ("moller", "fp64")]
    table = st.case_moved(tr, scales=(1e-6, 1e6), translations=(1e3, 1e6), engines=engines)[0]
    assert table.nan == 0
    assert _max(table, engines, ["s=1e-06", "s=1e+06", "T=1e+03"]) <= 0.001
    # the measure sees a difference where there is one: fp32 hit points at 1e6 are 1/16 apart
    assert table.get("moller", "fp32", "T=1e+06") > 0.01


# -- rays and geometry ------------------------------------------------------------------------------

def test_grazing_axis_parallel_and_grid_aligned_rays(tr):
    table = st.case_grazing(tr, n=1000)[0]
    assert _max(table, FP32 + FP64) <= 0.005
    assert _max(table, [(i, "fp16") for i in st.INTERSECTORS]) <= 0.1


def test_scale_and_offset_sweeps(tr):
    scale, offset = st.case_scale(tr, n=800)
    assert _max(scale, ROBUST) <= 0.005
    assert _max(offset, ROBUST) <= 0.005
    assert _max(scale, [("classic", "fp32")]) <= 0.05
    assert _max(offset, [("classic", "fp32")]) <= 0.05
    assert scale.get("watertight", "fp16", "1e+06") == "beyond fp16 range"


def test_degenerate_triangles(tr):
    table = st.case_degenerate(tr, n=1000)[0]
    every = [(i, p) for p in PRECISIONS for i in st.INTERSECTORS]
    # Zero-area triangles are never hit, in any precision.
    assert _max(table, every, ["collinear / zero-area"]) == 0.0
    copies = ["1000 copies: first hit", "1000 copies: all-hits count"]
    assert _max(table, FP32 + FP64, copies) == 0.0
    slivers = [c for c in table.columns if c.startswith("sliver")]
    assert _max(table, FP64, slivers) == 0.0
    assert _max(table, [("moller", "fp32"), ("watertight", "fp32")], ["sliver 1e-04"]) <= 0.02


def test_zero_area_triangles_are_missed_by_rays_grazing_them():
    """Regression: rays within 1e-6 of exactly collinear triangles hit them (moller, watertight)."""
    V = np.array([[0, 0, 0], [1, 1, 1], [0.5, 0.5, 0.5], [0.25, 0.5, 0.75], [0.75, 1.5, 2.25], [1.0, 2.0, 3.0]],
                 np.float32)
    F = np.array([[0, 1, 2], [3, 4, 5]], np.int32)
    o, d = near_segment_rays(V, F, 4000, seed=9)
    for prec in PRECISIONS:
        for isect in st.INTERSECTORS:
            h = gridrt.intersect((V, F), o, d, intersector=isect, precision=prec, backend="llvm")
            assert not h.hit.any(), (isect, prec, int(h.hit.sum()))


def test_grid_extremes(tr):
    table = st.case_grid(tr, n=800, max_bytes=4 * 2**20)[0]
    assert _max(table, ROBUST) <= 0.005
    assert _max(table, [("classic", "fp32")]) <= 0.02


def test_largest_grid_under_a_budget_is_the_largest():
    V, F = random_soup(50, 1)
    budget = 2**20
    n = largest_grid(V, F, budget)
    build_grid(V, F, n, max_bytes=budget)
    with pytest.raises(GridError, match="max_bytes"):
        build_grid(V, F, n + 1, max_bytes=budget)


def test_invalid_rays_miss_and_never_raise(tr):
    table = st.case_invalid(tr, n=300, engines=FP32 + [("watertight", "fp64"), ("moller", "fp16")])[0]
    assert _max(table, FP32 + [("watertight", "fp64"), ("moller", "fp16")]) == 0.0


# -- the kd-tree's stack ------------------------------------------------------------------------------

def _printed(capfd) -> str:
    """What the process wrote to stdout and stderr since the last call (Dr.Jit's kernels print with
    C stdio, flushed first)."""
    ctypes.CDLL(None).fflush(None)
    out = capfd.readouterr()
    return out.out + out.err


def _stack_rays(tree, V, F, n, seed):
    """Random rays around the soup (axis-parallel, tiny and zero direction components among them),
    and as many again starting exactly on split planes of the tree, moving along and across them."""
    o, d = random_rays((V, F), n, seed=seed)
    rng = np.random.default_rng(seed)
    inner = np.flatnonzero(tree.nodes[:, 0] & 3 != 3)
    pick = inner[rng.integers(0, len(inner), n)]
    axis = (tree.nodes[pick, 0] & 3).astype(np.int64)
    o2 = rng.uniform(V.min(axis=0), V.max(axis=0), (n, 3)).astype(np.float32)
    o2[np.arange(n), axis] = tree.nodes[pick, 1].view(np.float32)
    d2 = rng.normal(size=(n, 3)).astype(np.float32)
    d2[np.arange(n // 2), axis[:n // 2]] = 0.0          # half of them in the plane
    return np.concatenate([o, o2]), np.concatenate([d, d2])


def test_kdtree_stack_stays_in_bounds_on_every_query(capfd):
    """Dr.Jit's debug mode range-checks every local-memory access and gather: no query reads or
    writes the traversal stack (or a node, a reference) out of bounds, and the hits are the brute
    force's (all hits included: a ray lying in a split plane crosses on both of its sides)."""
    V, F = random_soup(300, seed=12, size=0.15)
    _printed(capfd)
    with dr.scoped_set_flag(dr.JitFlag.Debug, True):
        # the check is live and its report reaches this test
        buf = dr.alloc_local(dr.llvm.UInt32, 2)
        buf[dr.opaque(dr.llvm.UInt32, 2)] = dr.llvm.UInt32(1)
        dr.eval(buf[dr.llvm.UInt32(0)])
        assert "out-of-bounds write to position 2 in an array of size 2" in _printed(capfd)
        q = gridrt.HitQuery((V, F), "watertight", backend="llvm", structure="kdtree", freeze=False)
        o, d = _stack_rays(q.grid, V, F, 2000, seed=3)
        hits = {mode: q.run(o, d, mode=mode) for mode in ("first", "any", "all")}
        O, D = q.device_rays(o, d)
        dr.eval(q.traverser.transmittance(O, D))
        printed = _printed(capfd)
    assert "out-of-bounds" not in printed, printed[:2000]
    ok = np.isfinite(o).all(axis=1) & np.isfinite(d).all(axis=1)
    ref = intersect_bruteforce(V, F, o[ok], d[ok], edge_eps=0)
    first = hits["first"]
    assert np.mean(first.hit[ok] != ref.hit) < 0.002
    both = first.hit[ok] & ref.hit
    assert np.allclose(first.t[ok][both], ref.t[both], rtol=1e-4)
    assert np.array_equal(hits["any"].hit, first.hit)
    assert np.array_equal(hits["all"].hit, first.hit)


# -- shading ---------------------------------------------------------------------------------------

def test_shading_extremes_match_closed_forms(tr):
    engines = FP32 + [("moller", "fp64"), ("moller", "fp16")]
    table = st.case_shading(tr, width=16, engines=engines)[0]
    assert table.nan == 0
    assert _max(table, engines, ["mirror box, depth 0", "mirror box, depth 64", "TIR cube, depth 64"]) <= 1e-5
    assert _max(table, engines, ["clear veil vs none"]) <= 1e-3
    assert _max(table, engines, ["all clear, depth 64"]) == 0.0


# -- the report ------------------------------------------------------------------------------------

def test_report_is_written_whole_or_not_at_all(tmp_path, monkeypatch):
    from harness.__main__ import main
    out = tmp_path / "results" / "stability.md"
    assert main(["stability", "--backend", "llvm", "--cases", "grazing", "--ray-scale", "0.05", "--repeats", "0",
                 "-o", str(out)]) == 0
    text = out.read_text()
    assert "## Headline" in text and "Grazing" in text and "| watertight fp32 |" in text
    # A run that fails half-way leaves the previous report as it was, and no temporary file.
    def fail(*args, **kwargs):
        raise RuntimeError("interrupted")
    monkeypatch.setattr(st, "run_cases", fail)
    with pytest.raises(RuntimeError):
        st.main(["--backend", "llvm", "--cases", "grazing", "-o", str(out)])
    assert out.read_text() == text
    with pytest.raises(TypeError):
        st.write_text(str(out), None)        # fails inside the write
    assert out.read_text() == text
    assert [p.name for p in out.parent.iterdir()] == ["stability.md"]
