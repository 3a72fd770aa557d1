"""Our own tables and plots beside the paper's, declared (``harness.tablespec``): the best grid
against the paper's rule, image quality and hits against the references, speed against Mitsuba
and Embree, every frame record; fps against grid size, and speed against accuracy.
"""
from __future__ import annotations

import math
import statistics

from . import paper
from .measure import MITSUBA, MITSUBA_TRACED, measure_compare, measure_frames, scaled_size
from .runs import Job, grid_label
from .scenes import scene_settings
from .speeds import BOUND_BY_KERNELS, Speed, basis, rate, ratio
from .tableconfigs import (RACE, best_grid, compare_cfg, frames_cfg, header, hits_needs, quality_needs, res_note,
                           scene_counts, speed_grid, sweep_needs, sweep_speeds)
from .tablespec import Context, PlotSpec, Records, TableSpec, no_needs


# -- the best grid ------------------------------------------------------------------------------------
def _best_grid(ctx: Context, recs: Records):
    p = ctx.profile
    cols = ["scene", "triangles", "cbrt_n", "three_cbrt_n", "paper_best_grid", "paper_in_range", "ours_best_grid",
            "ours_best_fps", "ours_basis", "ours_in_range", "auto_grid", "auto_fps", "auto_over_best"]
    rows = []
    for s in p.sweeps:
        n = scene_counts(s)["triangles"]
        lo, hi = n ** (1 / 3), 3 * n ** (1 / 3)
        pb = paper.scene(s)["grid"]
        g, fps = best_grid(ctx, s, recs)
        on = basis(sweep_speeds(ctx, s, recs).values())
        auto = recs[("sweep", s, "auto")] if p.auto else None
        auto_grid = "x".join(map(str, auto["grid"]["resolution"])) if auto else None
        auto_fps = rate(Speed.of(auto), on)
        rows.append([s, n, lo, hi, pb, lo <= pb <= hi, g, fps, on if g else None, (lo <= g <= hi) if g else None,
                     auto_grid, auto_fps, ratio(auto_fps, fps)])
    notes = header(ctx) + [
        "The paper (Section V.C) finds the best grid between cbrt(N) and 3 cbrt(N) cells along the shortest "
        "axis (N triangles); our grids are cubic n x n x n, as the paper's, so n is compared directly. "
        "Best = the fastest of the paper's sizes for that scene (our sweep is no finer). 'auto' is gridrt.grid's "
        "rule: Thrane and Simonsen's 3 cbrt(N) cells along the shortest axis with cubic cells, scaled down where "
        "that would exceed 32 cells per triangle (flat scenes such as the Pri floors); "
        "auto_over_best = fps(auto) / fps(best), above 1 when auto beats every swept size. ours_best_fps and "
        f"auto_fps are on ours_basis: wall fps where every frame of the sweep takes at most {BOUND_BY_KERNELS}x its "
        "kernels' time, else kernel fps."]
    return cols, rows, notes


# -- image quality against Mitsuba ------------------------------------------------------------------------
def _quality(ctx: Context, recs: Records):
    p = ctx.profile
    cols = ["scene", "variant", "backend", "grid", "size", "ssim", "psnr_srgb", "psnr_linear", "mean_flip", "off_pixels",
            "fps"]
    rows = []
    for s in p.quality_scenes:
        for v in p.quality_variants:
            cfg, f = recs.config(("quality", s, v)), recs[("quality", s, v)]
            rows.append([s, v, cfg["backend"], grid_label(cfg["grid"]), f"{cfg['width']}x{cfg['height']}",
                         *(None,) * 6] if f is None else
                        [s, v, cfg["backend"], grid_label(cfg["grid"]), f"{cfg['width']}x{cfg['height']}",
                         f["ssim"], f["psnr_srgb"], f["psnr_linear"], f.get("mean_flip"), f["off_pixels"], f["fps"]])
    notes = header(ctx) + [
        "gridrt's image against Mitsuba 3's render of the same scene with the whitted integrator of "
        "harness/mitsuba_ref.py (same camera, spp and max_depth), at the scene's own grid. SSIM and PSNR "
        "(sRGB, peak 1) on the sRGB-encoded images clamped to [0, 1]; psnr_linear on radiance (peak = the "
        "reference's maximum); mean_flip: NVIDIA's LDR-FLIP averaged over the image (harness.metrics.mean_flip; "
        "— in records made before it was measured or where OpenImageIO is missing); off_pixels: fraction of "
        "pixels off by more than 1/255 in some channel.",
        "The paper reports no image quality; this table is ours."]
    return cols, rows, notes


# -- hits against Embree -------------------------------------------------------------------------------------
def _hits(ctx: Context, recs: Records):
    p = ctx.profile
    cols = ["scene", "intersector", "rays", "hit_agree", "tri_agree", "dt_median", "dt_max", "gridrt_mrays",
            "embree_mrays", "gridrt_over_embree"]
    rows = []
    for s in p.quality_scenes:
        for i in p.intersectors:
            f = recs[("hits", s, i)]
            rows.append([s, i] + ([None] * 8 if f is None else
                                  [f["rays"], f["hit_agree"], f["tri_agree"], f["dt_median"], f["dt_max"],
                                   f["mrays"], f["embree_mrays"], ratio(f["mrays"], f["embree_mrays"])]))
    notes = header(ctx) + [
        "Closest hits of each scene's primary rays (pixel centres) through gridrt (fp32, the scene's grid) "
        "and Embree (robust mode). hit_agree: fraction with the same hit/miss; tri_agree: same triangle among "
        "rays both hit; dt: |dt|/t on those. Mrays/s: median call, numpy "
        "rays in and hits out; Embree (embreex) traces on one thread, gridrt on all cores of its backend. "
        + res_note(p, p.quality_scenes)]
    return cols, rows, notes


# -- speed against Mitsuba and Embree ---------------------------------------------------------------------------
def _speed_needs(ctx: Context) -> dict:
    """Per scene: gpu-ii at the scene file's grid; gpu-ii and Mitsuba (frozen, traced) in turn at the
    sweep's best grid; moller's hits against Embree's."""
    p, b = ctx.profile, ctx.backend
    out = {}
    for s in p.quality_scenes:
        out[("scene_grid", s)] = Job(frames_cfg(p, s, "gpu-ii", b, scene_settings(s)["grid"]), measure_frames,
                                     p.protocol)
        out[("race", s)] = Job(compare_cfg(p, s, RACE, b, speed_grid(ctx, s)), measure_compare, p.protocol)
    if "moller" in p.intersectors:
        out.update({k: job for k, job in hits_needs(ctx).items() if k[2] == "moller"})
    return out


def _speed(ctx: Context, recs: Records):
    p = ctx.profile
    cols = ["scene", "size", "scene_grid", "gridrt_fps_scene_grid", "race_grid", "gridrt_fps", "gridrt_frozen",
            "mitsuba_frozen_fps", "gridrt_over_mitsuba_frozen", "mitsuba_traced_fps", "gridrt_over_mitsuba_traced",
            "gridrt_mrays", "embree_mrays", "gridrt_over_embree"]
    rows = []
    for s in p.quality_scenes:
        g0 = recs.config(("scene_grid", s))["grid"]
        g = recs.config(("race", s))["grid"]
        f = recs[("race", s)] or {"contenders": {}}
        race = {n: c["fps"] for n, c in f["contenders"].items()}
        gr = race.get("gpu-ii")
        h = recs[("hits", s, "moller")] if ("hits", s, "moller") in recs else None
        w, ht = scaled_size(s, p.scale)
        rows.append([s, f"{w}x{ht}", grid_label(g0), rate(Speed.of(recs[("scene_grid", s)]), "wall"),
                     grid_label(g), gr, f["contenders"].get("gpu-ii", {}).get("frozen"),
                     race.get(MITSUBA), ratio(gr, race.get(MITSUBA)),
                     race.get(MITSUBA_TRACED), ratio(gr, race.get(MITSUBA_TRACED)),
                     h and h["mrays"], h and h["embree_mrays"], ratio(h and h["mrays"], h and h["embree_mrays"])])
    notes = header(ctx) + [
        "Whole frames: gridrt gpu-ii against Mitsuba 3's whitted integrator (harness/mitsuba_ref.py) on the same "
        "scene, image size, spp and max_depth, the three timed frame by frame in turn, each frame until the image "
        "is in a numpy array (Mitsuba's includes its sampler and film development). Mitsuba frozen: its render "
        "recorded once with dr.freeze, the integrator an input, and replayed (its image checked to equal the "
        "traced one bit for bit); traced: anew every frame. gridrt_frozen: whether gridrt's frames were frozen "
        "(every variant is, CUDA texture variants unless GRIDRT_FREEZE_CUDA_TEXTURES=0); compare like with like. gridrt at race_grid: the best grid of our sweep where the scene has one, "
        "else the scene file's. gridrt_fps_scene_grid: gpu-ii at the scene file's grid (the paper's best), "
        "measured on its own.",
        "Primary hits at the scene file's grid: gridrt's moller intersector (HitQuery.run, which traces its Dr.Jit "
        "program anew at every call) against Embree (robust, one thread), numpy in and out. "
        + res_note(p, p.quality_scenes)]
    return cols, rows, notes


# -- every frame record -------------------------------------------------------------------------------------------
def _runs(ctx: Context, recs: Records):
    cols = ["kind", "scene", "variant", "backend", "grid", "resolution", "size", "fps", "wall_ms_median",
            "wall_ms_min", "wall_ms_max", "kernel_ms_median", "kernel_ms_min", "kernel_ms_max", "first_frame_s",
            "load_s", "grid_s", "upload_s", "frames", "date"]
    ms = lambda d, key: None if not d else d[key] * 1e3  # noqa: E731
    rows = []
    for kind in ("frames", "compare", "quality"):
        for rec in ctx.store.records(kind):
            c, figs = rec["config"], rec["figures"]
            if c.get("backend") != ctx.backend:
                continue
            entries = figs["contenders"].items() if kind == "compare" else [(c["variant"], figs)]
            for name, f in entries:
                k = f.get("kernel_s") or {}
                rows.append([kind, c["scene"], name, f.get("backend", c["backend"]) if name != MITSUBA else "mitsuba",
                             grid_label(c.get("grid", "")),
                             "x".join(map(str, f.get("grid", {}).get("resolution", []))) or None,
                             f"{c['width']}x{c['height']}", f["fps"], ms(f["wall_s"], "median"), ms(f["wall_s"], "min"),
                             ms(f["wall_s"], "max"), ms(k, "median"), ms(k, "min"), ms(k, "max"),
                             f.get("first_frame_s"), f.get("load_s", figs.get("load_s")), f.get("grid_s"),
                             f.get("upload_s"), f.get("frames"), rec["date"]])
    notes = ["Wall: launch to synchronised frame; kernel: the sum of the frame's dr.kernel_history times "
             f"(none for Mitsuba). {ctx.profile.describe()}"]
    return cols, rows, notes


OUR_TABLES = (
    TableSpec("best_grid", "Best grid size against cbrt(N)..3 cbrt(N) and 'auto' — ours on {plat} ({backend})",
              sweep_needs, _best_grid, phase="grid sweeps"),
    TableSpec("quality", "Image quality against Mitsuba — ours on {plat} ({backend})", quality_needs, _quality,
              phase="references"),
    TableSpec("hits", "Hit agreement with Embree — ours on {plat} ({backend})", hits_needs, _hits,
              phase="references"),
    TableSpec("speed", "Speed against Mitsuba and Embree — ours on {plat} ({backend})", _speed_needs, _speed,
              phase="references"),
)
"""Our tables of one platform and backend, after the paper's, in the order they are written."""

RUNS_TABLE = TableSpec("runs", "Every frame record on {slug} ({backend})", no_needs, _runs)
"""Every record of the platform and backend (written after the tables, and not in the index)."""


# -- plots ------------------------------------------------------------------------------------------------------------
def _fps_vs_grid(ctx: Context, recs: Records, path: str) -> str | None:
    from .plots import fps_vs_grid
    p, backend = ctx.profile, ctx.backend
    panels = {}
    vii = {r["scene"]: r for r in paper.table("VII")}
    vii_spec = paper.load()["tables"]["VII"]
    for s, grids in p.sweeps.items():
        ours = [(g, rate(Speed.of(recs[("sweep", s, g)]), "wall")) for g in grids]
        if not any(y for _, y in ours):
            continue
        curves = {f"ours ({backend})": ours}
        if s in vii:
            curves[f"paper {vii_spec['gpu']}"] = [(g, vii[s][c]) for g, c in zip(vii_spec["grid_sizes"],
                                                                                 vii_spec["columns"][1:])]
        else:
            k = s.lower()
            for t in ("IX", "X", "XI"):
                curves[f"paper {paper.load()['tables'][t]['gpu']}"] = [(r[f"{k}_grid"], r[f"{k}_fps"])
                                                                      for r in paper.table(t)]
        panels[s] = curves
    if not panels:
        return None
    return fps_vs_grid(panels, path, f"fps against grid size, each curve over its best — ours on {ctx.plat} "
                                     f"({backend}, 1/{p.scale} size)")


def variant_front(ctx: Context, recs: Records) -> list[dict]:
    """Per variant: geometric mean over scenes of fps relative to gpu-ii, and mean SSIM against Mitsuba."""
    p = ctx.profile
    out = []
    for v in p.quality_variants:
        rel, ssim = [], []
        for s in p.quality_scenes:
            f = recs[("quality", s, v)]
            base = recs[("quality", s, "gpu-ii")] if ("quality", s, "gpu-ii") in recs else None
            if f and base:
                rel.append(f["fps"] / base["fps"])
                ssim.append(f["ssim"])
        if rel:
            out.append({"variant": v, "x": math.exp(statistics.fmean(math.log(r) for r in rel)),
                        "y": statistics.fmean(ssim), "min_ssim": min(ssim), "scenes": len(rel), "label": v})
    return out


def _speed_accuracy(ctx: Context, recs: Records, path: str) -> str | None:
    from .ablate import pareto_front
    from .plots import speed_accuracy
    pts = variant_front(ctx, recs)
    if not pts:
        return None
    front = pareto_front([(q["x"], q["y"]) for q in pts])
    return speed_accuracy(pts, front, path,
                          f"variants: speed against accuracy, mean over {pts[0]['scenes']} scenes — {ctx.plat} "
                          f"({ctx.backend})",
                          xlabel="fps relative to gpu-ii (geometric mean over scenes)",
                          ylabel="SSIM against Mitsuba (mean over scenes)", logx=False)


PLOTS = (PlotSpec("fps_vs_grid", sweep_needs, _fps_vs_grid),
         PlotSpec("speed_accuracy", quality_needs, _speed_accuracy))
"""The plots of one platform and backend."""
