"""The ablation sweep: configurations, the Pareto front, and a tiny sweep measured end to end."""
from __future__ import annotations

import math
import os

import pytest

from harness import ablate, runs
from harness.timing import Protocol


# -- the Pareto front (fps and SSIM both maximised) -------------------------------------------------
def test_pareto_front_of_a_hand_made_set():
    pts = [(10, 0.90),   # 0 front: fastest among the accurate ones
           (5, 0.99),    # 1 front
           (8, 0.85),    # 2 dominated by 0
           (20, 0.50),   # 3 front: fastest of all
           (1, 0.999),   # 4 front: most accurate
           (10, 0.80),   # 5 dominated by 0 (same fps, less accurate)
           (0.5, 0.999)]  # 6 dominated by 4 (same SSIM, slower)
    assert ablate.pareto_front(pts) == [4, 1, 0, 3]


def test_pareto_front_edge_cases():
    assert ablate.pareto_front([]) == []
    assert ablate.pareto_front([(1, 1)]) == [0]
    assert ablate.pareto_front([(1, 1), (1, 1)]) == [0, 1]          # equal points both stay
    assert ablate.pareto_front([(1, 1), (2, 2), (3, 3)]) == [2]      # one point dominates all
    assert ablate.pareto_front([(1, float("nan")), (0.5, 0.5)]) == [1]


# -- configurations -----------------------------------------------------------------------------------
def test_axes_configurations_vary_one_knob_around_the_baseline():
    configs, ref = ablate.configurations("Pri_V", [1, 2, 4], ["gpu-ii", "fp16"], [1, 5], [1, 3], "llvm", 40, 30)
    axes = [c["axis"] for c in configs]
    assert axes.count("base") == 1 and axes.count("reference") == 1
    knobs = {(c["grid"], c["variant"], c["max_depth"], c["spp"]) for c in configs}
    assert len(knobs) == len(configs)  # the baseline is not repeated along each axis
    assert knobs == {("auto", "gpu-ii", 5, 1), (1, "gpu-ii", 5, 1), (2, "gpu-ii", 5, 1), (4, "gpu-ii", 5, 1),
                     ("auto", "fp16", 5, 1), ("auto", "gpu-ii", 1, 1), ("auto", "gpu-ii", 5, 3),
                     ("auto", "fp64", 5, 3)}
    assert (ref["variant"], ref["spp"], ref["max_depth"], ref["grid"]) == ("fp64", 3, 5, "auto")
    assert all(c["base_grid"] == "auto" and (c["ref_spp"], c["ref_depth"]) == (3, 5) for c in configs)
    grid_mode, _ = ablate.configurations("Pri_V", [1, 2], ["gpu-ii", "fp16"], [1, 5], [1], "llvm", 40, 30, "grid")
    assert len(grid_mode) == 2 * 2 * 2 + 1


def test_structures_are_one_more_axis():
    configs, _ = ablate.configurations("Pri_V", [1, 2], ["gpu-ii"], [5], [1], "llvm", 40, 30,
                                       structures=("uniform", "kdtree"))
    kd = [c for c in configs if c["axis"] == "structure"]
    assert [(c["structure"], c["grid"], c["variant"]) for c in kd] == [("kdtree", "auto", "gpu-ii")]
    assert all("structure" not in c for c in configs if c["axis"] != "structure")   # stored keys unchanged
    assert "structure" not in ablate.baseline_of(kd[0])
    grid_mode, _ = ablate.configurations("Pri_V", [1, 2], ["gpu-ii"], [5], [1], "llvm", 40, 30, "grid",
                                         structures=("uniform", "kdtree"))
    # the kd-tree has no grid size: one kd-tree configuration, not one per size
    assert sorted(ablate.structure_of(c) for c in grid_mode if c["axis"] == "grid") == ["kdtree", "uniform", "uniform"]


# -- a tiny sweep, measured ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("ablation")
    store = runs.RunStore(str(root / "runs"))
    rows = ablate.sweep("Pri_I", grids=[2], variants=["gpu-ii", "fp16"], max_depths=[1], spps=[1], width=32,
                        height=24, protocol=Protocol(1, 1), store=store, progress=False,
                        structures=["uniform", "kdtree"])
    return root, store, rows


def test_tiny_sweep_records_speed_and_accuracy(tiny):
    _, _, rows = tiny
    assert [(r["axis"], r["variant"], r["grid"], r["max_depth"]) for r in rows] == [
        ("base", "gpu-ii", "auto", 5), ("grid", "gpu-ii", 2, 5), ("variant", "fp16", "auto", 5),
        ("max_depth", "gpu-ii", "auto", 1), ("structure", "gpu-ii", "auto", 5), ("reference", "fp64", "auto", 5)]
    kd = rows[4]
    assert kd["structure"] == "kdtree" and ablate.short_label(kd) == "kdtree"
    assert kd["ssim_ref"] == pytest.approx(rows[0]["ssim_ref"], abs=1e-6)   # the same image as the baseline
    assert rows[0]["x_base"] == 1.0
    for r in rows:
        assert r["fps"] > 0 and r["wall_ms"] > 0 and r["fps_base"] > 0
        assert r["x_base"] == pytest.approx(r["fps"] / r["fps_base"])
        assert r["fps_mitsuba"] > 0 and r["fps_mitsuba_traced"] > 0  # Mitsuba frozen and traced, in turn
        assert r["x_mitsuba"] == pytest.approx(r["fps"] / r["fps_mitsuba"])
        assert 0 < r["ssim_ref"] <= 1 and 0 < r["ssim_mitsuba"] <= 1
        for k in ("hit_disagree", "tri_disagree", "acne", "acne_no_offset", "shadow_mismatch"):
            assert 0 <= r[k] <= 1, k
    ref = rows[-1]
    assert ref["ssim_ref"] == 1.0 and math.isinf(ref["psnr_ref"])
    assert ref["shadow_mismatch"] == 0.0
    assert rows[0]["ssim_mitsuba"] > 0.99  # gpu-ii renders what Mitsuba renders
    front = ablate.pareto_front([(r["x_base"], r["ssim_ref"]) for r in rows])
    assert [r["pareto"] for r in rows] == [i in front for i in range(len(rows))]


def test_tiny_sweep_resumes_and_writes_its_outputs(tiny):
    root, store, rows = tiny
    before = {n: os.stat(os.path.join(store.folder, n)).st_mtime_ns for n in os.listdir(store.folder)}
    again = ablate.sweep("Pri_I", grids=[2], variants=["gpu-ii", "fp16"], max_depths=[1], spps=[1], width=32,
                         height=24, protocol=Protocol(1, 1), store=store, progress=False,
                         structures=["uniform", "kdtree"])
    assert {n: os.stat(os.path.join(store.folder, n)).st_mtime_ns for n in os.listdir(store.folder)} == before
    assert [r["fps"] for r in again] == [r["fps"] for r in rows]
    paths = ablate.write_outputs("Pri_I", rows, str(root / "out"), "test platform", "test.llvm")
    assert sorted(os.path.basename(p) for p in paths) == ["Pri_I.test.llvm.csv", "Pri_I.test.llvm.md",
                                                          "Pri_I.test.llvm.png"]
    assert all(os.path.getsize(p) > 0 for p in paths)
    assert "## Pri_I" in "\n".join(ablate.summarise({"Pri_I": rows}))
