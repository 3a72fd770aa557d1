"""The paper's Tables II-IV and VII-XII, declared (``harness.tablespec``): ours beside the paper's.

In every table a column ``paper_X`` holds the paper's column X of harness/paper_numbers.toml and
``ours_X`` ours beside it. A new table is one ``TableSpec`` in ``PAPER_TABLES``.
"""
from __future__ import annotations

from . import paper
from .measure import measure_compare
from .profiles import BIG, PRI, XII_SCENES
from .runs import Job
from .speeds import BOUND_BY_KERNELS, Speed, basis, contender_speeds, freezing, rate, ratio
from .tableconfigs import (best_grid, compare_cfg, header, res_note, scene_counts, sweep_needs, sweep_records,
                           sweep_speeds)
from .tablefile import Table
from .tablespec import Context, Records, TableSpec

VIII_VARIANTS = ("gpu", "gpu-ml", "gpu-ii")
XII_CONTENDERS = ("cpu-ii", "gpu-ii")


def table_scenes() -> Table:
    """Tables II-IV: each scene's objects, lights and triangles, the paper's beside ours."""
    cols = ["table", "scene", "figure", "paper_objects", "ours_objects", "paper_lights", "ours_lights",
            "paper_triangles", "ours_triangles"]
    rows = []
    for key in ("II", "III", "IV"):
        for r in paper.table(key):
            c = scene_counts(r["scene"])
            rows.append([key, r["scene"], r["figure"], r["objects"], c["objects"], r["lights"], c["lights"],
                         r["triangles"], c["triangles"]])
    notes = ["Objects are the OBJ groups (or files) of our scene, lights its point lights, triangles after "
             "loading. " + paper.load()["shipped"]["Bunny"]["note"]]
    return Table("table_II-IV", "Tables II-IV: test cases (paper beside ours)", cols, rows, notes)


# -- Table VII ---------------------------------------------------------------------------------------
def _vii(ctx: Context, recs: Records):
    spec = paper.load()["tables"]["VII"]
    grid_cols = spec["columns"][1:]
    cols = ["scene"] + [f"{pre}_{c}" for c in grid_cols for pre in ("paper", "ours", "ours_kernel")]
    cols += ["paper_best", "ours_best", "ours_basis"]
    rows = []
    for r in paper.table("VII"):
        s = r["scene"]
        speeds = sweep_speeds(ctx, s, recs)
        row = [s]
        for g, c in zip(spec["grid_sizes"], grid_cols):
            sp = speeds.get(g)
            row += [r[c], rate(sp, "wall"), rate(sp, "kernel")]
        pbest = max(zip(spec["grid_sizes"], grid_cols), key=lambda gc: r[gc[1]])[0]
        measured = [sp for sp in speeds.values() if sp is not None]
        rows.append(row + [pbest, best_grid(ctx, s, recs)[0], basis(measured) if measured else None])
    notes = header(ctx) + [
        f"fps of RT(GPU-ii) (variant gpu-ii). Paper: {spec['gpu']} at 640x480. " + res_note(ctx.profile, PRI),
        "ours_X: fps from the median wall time per frame; ours_kernel_X: fps from the median sum of the frame's "
        "kernel times (dr.kernel_history).",
        f"paper_best / ours_best: the grid n (n x n x n) with the highest fps in the row. Ours is taken on "
        f"ours_basis: 'wall' where every frame of the row takes at most {BOUND_BY_KERNELS}x its kernels' time "
        "(the frames are bound by the tracer), else 'kernel' (host time would decide it otherwise)."]
    return cols, rows, notes


# -- Table VIII ----------------------------------------------------------------------------------------
def _viii_needs(ctx: Context) -> dict:
    """Table VIII's three variants in turn at each swept Pri scene's best grid (the paper's where the
    sweep has none yet)."""
    p, recs = ctx.profile, sweep_records(ctx)
    out = {}
    for r in paper.table("VIII"):
        s = r["scene"]
        if s in p.sweeps:
            g = best_grid(ctx, s, recs)[0] or paper.scene(s)["grid"]
            out[("viii", s)] = Job(compare_cfg(p, s, VIII_VARIANTS, ctx.backend, g), measure_compare, p.protocol)
    return out


def _viii(ctx: Context, recs: Records):
    names = {"gpu": "rt_gpu_fps", "gpu-ml": "rt_gpu_ml_fps", "gpu-ii": "rt_gpu_ii_fps"}
    cols = ["scene", "paper_optimal_grid", "ours_optimal_grid"]
    cols += [f"{pre}_{names[v]}" for v in VIII_VARIANTS for pre in ("paper", "ours")]
    cols += [f"ours_kernel_{names[v]}" for v in VIII_VARIANTS]
    cols += ["paper_ml_over_gpu", "ours_ml_over_gpu", "paper_ii_over_ml", "ours_ii_over_ml", "ours_basis"]
    rows = []
    swept = sweep_records(ctx)
    for r in paper.table("VIII"):
        s = r["scene"]
        g = best_grid(ctx, s, swept)[0] if ("viii", s) in recs else None
        figures = recs[("viii", s)] if g is not None else None
        speeds = contender_speeds(figures)
        speeds = {v: speeds.get(v) for v in VIII_VARIANTS}
        on = basis(speeds.values()) if any(speeds.values()) else None
        if on and len(freezing(figures)) > 1:
            on = "mixed freezing"  # a frozen variant against one traced anew: no ratio
        fps = {v: rate(speeds[v], on) for v in VIII_VARIANTS}
        row = [s, r["optimal_grid"], g]
        for v in VIII_VARIANTS:
            row += [r[names[v]], rate(speeds[v], "wall")]
        row += [rate(speeds[v], "kernel") for v in VIII_VARIANTS]
        row += [round(r["rt_gpu_ml_fps"] / r["rt_gpu_fps"], 3), ratio(fps["gpu-ml"], fps["gpu"]),
                round(r["rt_gpu_ii_fps"] / r["rt_gpu_ml_fps"], 3), ratio(fps["gpu-ii"], fps["gpu-ml"]), on]
        rows.append(row)
    t = paper.load()["text"]
    notes = header(ctx) + [
        "Each variant at the scene's best grid as we measured it (Table VII's sweep), the three timed frame by "
        "frame in turn (so ours_rt_gpu_ii_fps is a new measurement, not Table VII's), all three frozen (each "
        "frame replays its recorded kernels; records made before texture variants froze carry no freezing "
        "state, and there gpu alone was frozen: compare them on kernel fps). gpu: global-memory gathers, opaque constants; gpu-ml: textures "
        "and literal constants; gpu-ii: gpu-ml with the Möller-Trumbore test. " + res_note(ctx.profile, PRI),
        "ours_rt_*_fps from the median wall time per frame, ours_kernel_* from the median summed kernel time. "
        f"The ratios ours_ml_over_gpu and ours_ii_over_ml are taken on ours_basis: wall fps where all three "
        f"frames take at most {BOUND_BY_KERNELS}x their kernels' time, else kernel fps; none where the three "
        "were not all in the same freezing state ('mixed freezing').",
        f"The paper's text: gpu-ml {t['ml_vs_gpu_speedup']}x gpu, gpu-ii {t['ii_vs_ml_speedup']}x gpu-ml."]
    if ctx.backend == "llvm":
        notes.append("On the LLVM backend Dr.Jit emulates textures in software, so 'texture memory' costs "
                     "instead of saving: the ratios say nothing about GPU memory spaces there.")
    return cols, rows, notes


# -- Tables IX-XI ----------------------------------------------------------------------------------------
def _ix_xi(ctx: Context, recs: Records):
    p = ctx.profile
    papers = {k: paper.table(k) for k in ("IX", "X", "XI")}
    gpus = {k: paper.load()["tables"][k]["gpu"] for k in papers}
    cols = []
    for s in BIG:
        k = s.lower()
        cols += [f"{k}_grid"] + [f"paper_{t}_{k}_fps" for t in papers] + [f"ours_{k}_fps", f"ours_kernel_{k}_fps"]
    rows = []
    for i in range(len(papers["IX"])):
        row = []
        for s in BIG:
            k = s.lower()
            g = papers["IX"][i][f"{k}_grid"]
            sp = Speed.of(recs[("sweep", s, g)]) if g in p.sweeps.get(s, ()) else None
            row += [g] + [papers[t][i][f"{k}_fps"] for t in papers] + [rate(sp, "wall"), rate(sp, "kernel")]
        rows.append(row)
    notes = header(ctx) + [
        "fps of RT(GPU-ii) over grid size. Paper: " + ", ".join(f"Table {t} = {g}" for t, g in gpus.items())
        + "; Dragon and Buddha at 640x480, Alexandra at 800x600. " + res_note(p, BIG),
        "ours_*_fps from the median wall time per frame, ours_kernel_*_fps from the median summed kernel time."]
    return cols, rows, notes


# -- Table XII --------------------------------------------------------------------------------------------
def _xii_needs(ctx: Context) -> dict:
    """Table XII's cpu-ii and gpu-ii in turn, at the paper's grid of each of its scenes."""
    p = ctx.profile
    return {("xii", r["scene"]): Job(compare_cfg(p, r["scene"], XII_CONTENDERS, ctx.backend, r["grid"]),
                                     measure_compare, p.protocol)
            for r in paper.table("XII") if r["scene"] in p.xii}


def _xii(ctx: Context, recs: Records):
    cols = ["scene", "grid", "paper_cpu_fps", "ours_cpu_fps", "ours_kernel_cpu_fps", "paper_gpu_fps", "ours_gpu_fps",
            "ours_kernel_gpu_fps", "paper_acceleration", "ours_acceleration", "ours_basis"]
    rows = []
    for r in paper.table("XII"):
        s, g = r["scene"], r["grid"]
        speeds = contender_speeds(recs[("xii", s)]) if ("xii", s) in recs else {}
        cpu, gpu = speeds.get("cpu-ii"), speeds.get("gpu-ii")
        on = basis([cpu, gpu]) if cpu or gpu else None
        rows.append([s, g, r["cpu_fps"], rate(cpu, "wall"), rate(cpu, "kernel"), r["gpu_fps"], rate(gpu, "wall"),
                     rate(gpu, "kernel"), r["acceleration"], ratio(rate(gpu, on), rate(cpu, on)), on])
    notes = header(ctx) + [
        "CPU = RT(CPU-ii) (variant cpu-ii: gathers, literals, Möller-Trumbore, always on the LLVM backend); "
        "GPU = RT(GPU-ii) (variant gpu-ii: textures, literals, Möller-Trumbore); "
        "acceleration = GPU fps / CPU fps on ours_basis (wall fps where both frames take at most "
        f"{BOUND_BY_KERNELS}x their kernels' time, else kernel fps); the two are timed frame by frame in turn. "
        "Paper: GTX260 PC. "
        + res_note(ctx.profile, XII_SCENES)]
    if ctx.backend == "llvm":
        notes.append("**This machine has no GPU: the 'GPU' column is gpu-ii on the LLVM backend too**, so both "
                     "columns run on the same CPU; they differ only in storage (cpu-ii gathers, gpu-ii reads "
                     "textures, which Dr.Jit emulates on a CPU), so the 'acceleration' is that of gathers over "
                     "emulated textures, inverted. Besides, two identical renderers in one process drift apart "
                     "on LLVM: three identical gpu-ii renderers of Dist_I timed in turn ran at 28.5, 37.3 and "
                     "29.5 fps whatever the order of the turns, so read LLVM ratios within about 0.7-1.3 as equal.")
    return cols, rows, notes


PAPER_TABLES = (
    TableSpec("table_VII", "Table VII: fps of RT(GPU-ii) over grid size — ours on {plat} ({backend})",
              sweep_needs, _vii, phase="grid sweeps"),
    TableSpec("table_VIII", "Table VIII: the three GPU variants at the best grid — ours on {plat} ({backend})",
              _viii_needs, _viii, phase="variants"),
    TableSpec("table_IX-XI", "Tables IX-XI: Dragon, Buddha, Alexandra over grid size — ours on {plat} ({backend})",
              sweep_needs, _ix_xi, phase="grid sweeps"),
    TableSpec("table_XII", "Table XII: RT(CPU-ii) against RT(GPU-ii) — ours on {plat} ({backend})",
              _xii_needs, _xii, phase="variants"),
)
"""The paper's tables of one platform and backend, in the order they are written."""
