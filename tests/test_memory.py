"""gridrt.memory: a frame's memory is estimated before anything big is allocated, and a frame over
the budget is refused with a clear error instead of dying (SIGSEGV, MemoryError) half-way."""
from __future__ import annotations

import os
import sys
import time

import pytest

import gridrt
from gridrt import memory
from gridrt.cli import main as cli
from gridrt.sceneio import load_scene

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PRI_I = os.path.join(REPO, "scenes", "Pri_I.toml")


def test_huge_frame_is_refused_before_any_allocation(monkeypatch):
    monkeypatch.setenv(memory.ENV, "16G")  # this machine's default budget, whatever the machine
    scene = load_scene(PRI_I, width=20000, height=20000)
    t0 = time.perf_counter()
    with pytest.raises(memory.MemoryBudgetError, match=r"20000x20000 frame .* needs about .* GiB .* budget"):
        gridrt.Renderer(scene, backend="llvm")
    assert time.perf_counter() - t0 < 5.0  # refused up front, not after building and failing


def test_cli_huge_frame_is_one_line_status_2(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv(memory.ENV, "16G")
    rc = cli(["render", PRI_I, "-o", str(tmp_path / "x.png"), "--width", "20000", "--height", "20000",
              "--backend", "llvm"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "memory" in err[0] and "GRIDRT_MEMORY_BUDGET" in err[0]
    assert not (tmp_path / "x.png").exists()


def test_cli_memory_budget(capsys, tmp_path, monkeypatch):
    monkeypatch.delenv(memory.ENV, raising=False)
    argv = ["render", PRI_I, "-o", str(tmp_path / "x.png"), "--width", "8", "--height", "6", "--backend", "llvm"]
    assert cli(argv + ["--memory-budget", "lots"]) == 2 and "--memory-budget" in capsys.readouterr().err
    assert cli(argv + ["--memory-budget", "4K"]) == 2 and "4K" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists() and memory.ENV not in os.environ


def test_budget_can_be_overridden(monkeypatch):
    scene = load_scene(PRI_I, width=64, height=48)
    monkeypatch.setenv(memory.ENV, "64K")
    assert memory.budget("llvm").host == 64 * 1024
    with pytest.raises(memory.MemoryBudgetError, match="GRIDRT_MEMORY_BUDGET=64K"):
        gridrt.Renderer(scene, backend="llvm")
    monkeypatch.setenv(memory.ENV, "1T")
    big = load_scene(PRI_I, width=20000, height=20000)
    memory.frame_estimate(big, big.grid, 1, "gpu-ii", "llvm").check()  # fits a terabyte
    monkeypatch.setenv(memory.ENV, "lots")
    with pytest.raises(memory.MemoryBudgetError, match="GRIDRT_MEMORY_BUDGET"):
        memory.budget("llvm")


def test_default_budget_is_a_fraction_of_available_memory(monkeypatch):
    monkeypatch.delenv(memory.ENV, raising=False)
    avail = memory.available_host_bytes()
    assert 0 < avail and abs(memory.budget("llvm").host - memory.BUDGET_FRACTION * avail) < 0.05 * avail


def test_the_grid_estimate_counts_empty_reach():
    # Pri_I on an 800x800x60 grid took 1.1 GiB while the old estimate said 146 MiB: the cell
    # records and empty_reach's distance transform, 40 bytes a cell, were not counted.
    scene = load_scene(PRI_I, width=64, height=48)
    est = memory.frame_estimate(scene, (800, 800, 60), 1, "gpu-ii", "llvm")
    assert est.total() > 1.1 * 2**30
    assert est.host["grid records"] == memory.RECORD_BYTES_PER_CELL * 800 * 800 * 60


def test_estimate_grows_with_the_rays():
    scene = load_scene(PRI_I, width=320, height=240)
    one, four = (memory.frame_estimate(scene, 2, spp, "gpu-ii", "llvm").device["rays"] for spp in (1, 2))
    assert four - memory.PIXEL_DEVICE_BYTES * 320 * 240 == 4 * (one - memory.PIXEL_DEVICE_BYTES * 320 * 240)


@pytest.mark.parametrize("width, height, grid", [(64, 48, "400,400,60"), (1024, 1024, "2,2,2")])
def test_estimate_is_at_or_above_the_measured_peak(width, height, grid):
    sys.path.insert(0, REPO)
    from benchmarks.bench_memory import measure
    m = measure("Pri_I", width, height, grid, backend="llvm")
    assert m["used"] <= m["estimate"] <= 2 * m["used"], m
