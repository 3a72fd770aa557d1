"""`python -m harness ablate`: sweeps of one knob at a time, and the speed-accuracy trade they span.

    python -m harness ablate [--scene Pri_V Dragon Bunny] [--grid 23 46 92 auto] [--variant gpu fp16 ...]
                             [--max-depth 0 1 5] [--spp 1 2 4] [--structure uniform two-level kdtree]
                             [--mode axes|grid] [--scale 4]
                             [--backend llvm|cuda] [--force] [--results DIR]

    >>> rows = sweep("Pri_V", grids=[1, 2, 4], variants=["gpu-ii", "fp16", "fp64"], max_depths=[1, 5], spps=[1, 2])
    >>> [(r["variant"], r["fps"], r["ssim_ref"]) for r in rows if r["pareto"]]

The knobs: grid size, memory variant (gpu: gathers and opaque constants; gpu-ml: textures and
literals), intersector (gpu-ml: classic; gpu-ii: Möller-Trumbore; watertight), precision (fp16
storage, fp32, fp64: the variants of those names), max_depth, spp and the acceleration structure
(``gridrt.structures``: the uniform grid of the baseline, or another built with its own 'auto'
spec; the structure changes the speed, not the image). ``mode='axes'`` varies one
knob at a time around the baseline (gpu-ii, grid 'auto', the scene's max_depth, spp 1);
``mode='grid'`` measures every combination.

Every configuration records (as a ``harness.runs`` record, kind 'ablate', so a sweep resumes):

* speed: fps (1 / median wall time per frame), the wall and kernel times, and x_base: fps over
  the baseline's fps, the two timed frame by frame in turn (``timing.time_interleaved``) so that
  load from other processes cancels out of the ratio; the Pareto front is taken on x_base;
  fps_mitsuba and fps_mitsuba_traced: Mitsuba's whitted render at the configuration's spp and
  max_depth, frozen (like gridrt's frames) and traced anew, timed in the same turns, and
  x_mitsuba = fps / fps_mitsuba;
* ssim_ref, psnr_ref: against the most accurate configuration of the sweep, the *reference*:
  fp64, the sweep's highest spp and deepest max_depth, at the baseline's grid (the grid changes
  which cells are visited, not the hits);
* ssim_mitsuba, psnr_mitsuba: against Mitsuba's whitted render at the configuration's own spp and
  max_depth (so this isolates gridrt's error from the truncation of the ray tree and sampling);
* hit_disagree, tri_disagree: on the primary rays through the pixel centres, the fraction of rays
  whose hit/miss differs from Embree's (robust mode), and among rays both hit, the fraction on a
  different triangle (the variant's storage, intersector and precision at the configuration's grid);
* acne: the fraction of lit-facing primary hits (pixels whose surface faces some light) whose
  shadow ray towards a light it faces, spawned as the renderer spawns it (from the barycentric
  hit point, a few float spacings along the geometric normal, ``gridrt.offset``), first hits *the
  very triangle it left*: a flat triangle cannot shadow itself, so every such hit is acne;
* acne_no_offset: the same with the shadow ray starting on the surface (no offset), which shows
  how much acne the offset removes at each precision and intersector;
* shadow_mismatch: among pixels whose primary ray hits the same triangle as the fp64 reference's,
  the fraction where some light's lit-ness (facing and unoccluded, offset as the renderer) differs
  from the reference's.

Outputs under results/ablation/: ``<scene>.<platform>.<backend>.{md,csv}``, the fps-SSIM plot
``<scene>.<platform>.<backend>.png`` with the Pareto front (max x_base, max SSIM) marked, and
``summary.<platform>.<backend>.md``.
"""
from __future__ import annotations

import argparse
import itertools
import os
import sys
import time

import numpy as np

from harness import flags
from harness.files import replacing

from . import cluster
from .ablation_figures import BASE_VARIANT, REFERENCE_VARIANT, baseline_of, measure_ablation, structure_of
from .measure import frames_config, scaled_size
from .runs import (REPO, Job, RunStore, grid_label, platform_info, platform_name, platform_slug, report_failures,
                   run_jobs)
from .scenes import scene_settings
from .timing import Protocol

__all__ = ["ABLATION_VARIANTS", "BASE_GRID", "BASE_VARIANT", "REFERENCE_VARIANT", "baseline_of", "configurations",
           "main", "measure_ablation", "pareto_front", "structure_of", "sweep"]

DEFAULT_SCENES = ("Pri_V", "Dragon", "Bunny")
ABLATION_VARIANTS = ("gpu", "gpu-ml", "gpu-ii", "watertight", "fp16", "fp64")
"""The ablated variants on any backend; on LLVM cpu-ii joins them (gathers with Möller-Trumbore:
it separates the storage from the intersector; on CUDA it would change the backend too)."""
BASE_GRID = "auto"
DEPTHS = (0, 1, 2, 5)
SPPS = (1, 2, 4)


# ---------------------------------------------------------------------------------------------
# the Pareto front
# ---------------------------------------------------------------------------------------------
def pareto_front(points) -> list[int]:
    """Indices of the points no other point dominates, both coordinates maximised, by ascending x.

    points: sequence of (x, y). Point i is dominated when some j has x_j >= x_i and y_j >= y_i with
    one of them strict. Duplicated points are all kept. NaN points are never on the front.

    >>> pareto_front([(1, 0.9), (2, 0.8), (1.5, 0.7), (3, 0.5), (0.5, 0.95)])
    [4, 0, 1, 3]
    """
    pts = [(float(x), float(y)) for x, y in points]
    keep = []
    for i, (xi, yi) in enumerate(pts):
        if np.isnan(xi) or np.isnan(yi):
            continue
        if not any((xj >= xi and yj >= yi and (xj > xi or yj > yi)) for j, (xj, yj) in enumerate(pts)
                   if j != i and not (np.isnan(xj) or np.isnan(yj))):
            keep.append(i)
    return sorted(keep, key=lambda i: (pts[i][0], -pts[i][1]))


# ---------------------------------------------------------------------------------------------
# configurations
# ---------------------------------------------------------------------------------------------
def default_grids(scene: str) -> list:
    """Grid sizes n around the paper's range: cbrt(N) times 1/2, 1, 2, 3 (N triangles), the scene
    file's own grid, and 'auto'."""
    from gridrt.sceneio import load_scene as _load
    n = _load(scene_settings(scene)["path"], width=8, height=8).num_triangles
    sizes = {max(1, round(n ** (1 / 3) * f)) for f in (0.5, 1.0, 2.0, 3.0)}
    own = scene_settings(scene)["grid"]
    if isinstance(own, int):
        sizes.add(own)
    return sorted(sizes) + ["auto"]


def configurations(scene: str, grids, variants, max_depths, spps, backend: str, width: int, height: int,
                   mode: str = "axes", structures=("uniform",)) -> tuple[list[dict], dict]:
    """(the sweep's configurations with an 'axis' label each, the reference configuration).

    The baseline is gpu-ii at grid 'auto', the scene's max_depth, spp 1; the reference the fp64
    render at the deepest max_depth and highest spp, at the baseline's grid. Both are part of the
    sweep.
    """
    s = scene_settings(scene)
    base = {"grid": BASE_GRID, "variant": BASE_VARIANT, "max_depth": s["max_depth"], "spp": 1}
    ref_depth = max(list(max_depths) + [base["max_depth"]])
    ref_spp = max(list(spps) + [base["spp"]])

    def cfg(grid, variant, depth, spp, structure="uniform"):
        if structure != "uniform":
            grid = "auto"   # a grid size is the uniform grid's
        c = frames_config(scene, variant, backend, grid=grid, width=width, height=height, spp=spp, max_depth=depth,
                          kind="ablate")
        c.update(base_grid=base["grid"], ref_spp=ref_spp, ref_depth=ref_depth)
        if structure != "uniform":   # uniform configurations keep the keys they were stored under
            c["structure"] = structure
        return c

    out, seen = [], set()

    def add(c, axis):
        key = (grid_label(c["grid"]), c["variant"], c["max_depth"], c["spp"], structure_of(c))
        if key not in seen:
            seen.add(key)
            out.append((c, axis))

    if mode == "grid":
        for g, v, d, n, st in itertools.product(grids, variants, max_depths, spps, structures):
            add(cfg(g, v, d, n, st), "grid")
    elif mode == "axes":
        add(cfg(base["grid"], base["variant"], base["max_depth"], base["spp"]), "base")
        for g in grids:
            add(cfg(g, base["variant"], base["max_depth"], base["spp"]), "grid")
        for v in variants:
            add(cfg(base["grid"], v, base["max_depth"], base["spp"]), "variant")
        for d in max_depths:
            add(cfg(base["grid"], base["variant"], d, base["spp"]), "max_depth")
        for n in spps:
            add(cfg(base["grid"], base["variant"], base["max_depth"], n), "spp")
        for st in structures:
            add(cfg(base["grid"], base["variant"], base["max_depth"], base["spp"], st), "structure")
    else:
        raise ValueError(f"mode must be 'axes' or 'grid', got {mode!r}")
    ref = cfg(base["grid"], REFERENCE_VARIANT, ref_depth, ref_spp)
    add(ref, "reference")
    configs = []
    for c, axis in out:
        configs.append(dict(c, axis=axis))
    return configs, ref


def _measured(c: dict) -> dict:
    """A configuration without its label (the label does not change what is measured)."""
    return {k: v for k, v in c.items() if k != "axis"}


# ---------------------------------------------------------------------------------------------
# the sweep
# ---------------------------------------------------------------------------------------------
def _row(config: dict, record: dict | None) -> dict:
    row = dict(config)
    if record is None:
        return row
    f = record["figures"]
    row.update({k: v for k, v in f.items() if not isinstance(v, dict)})
    row["wall_ms"] = f["wall_s"]["median"] * 1e3
    row["kernel_ms"] = f["kernel_s"]["median"] * 1e3 if f.get("kernel_s") else None
    g = f["grid"]   # the structure's stats: a grid's resolution, or a tree's node count
    row["grid_resolution"] = "x".join(map(str, g["resolution"])) if "resolution" in g else f"{g['nodes']} nodes"
    return row


def sweep(scene: str, grids=None, variants=None, max_depths=None, spps=None, *, backend: str | None = None,
          scale: int = 2, protocol: Protocol = Protocol(2, 5), mode: str = "axes", store: RunStore | None = None,
          force: bool = False, progress: bool = True, log=print, width: int | None = None,
          height: int | None = None, run=run_jobs, structures=None) -> list[dict]:
    """Measure an ablation sweep of one scene; one row (dict) per configuration.

    scene: a name of scenes/ (or a path to its .toml). grids, variants, max_depths, spps: the
    values of each knob (None: ``default_grids``, ``ABLATION_VARIANTS``, ``DEPTHS``, ``SPPS``). Images at
    1/scale of the scene's size unless width and height are given. Each row holds the
    configuration (kind, scene, variant, backend, grid, width, height, spp, max_depth, base_grid,
    ref_spp, ref_depth, axis, and structure where not uniform; structures: None for the uniform grid
    alone), the figures of ``measure_ablation`` (fps, x_base, ssim_ref, ...),
    and ``pareto``: whether it is on the (x_base, ssim_ref) front of the sweep. run:
    ``runs.run_jobs`` (in this process) or a cluster ``Session.run_jobs``.
    """
    configs = sweep_configs(scene, grids, variants, max_depths, spps, backend=backend, scale=scale, mode=mode,
                            width=width, height=height, structures=structures)
    records = run(sweep_jobs(configs, protocol), store or RunStore(), force=force, desc=f"ablate {scene}",
                  progress=progress, log=log)
    return sweep_rows(configs, records)


def sweep_configs(scene: str, grids=None, variants=None, max_depths=None, spps=None, *, backend: str | None = None,
                  scale: int = 2, mode: str = "axes", width: int | None = None,
                  height: int | None = None, structures=None) -> list[dict]:
    """The configurations of ``sweep`` (its arguments, the same defaults), each with its 'axis'."""
    from gridrt import backend as gbackend
    backend = gbackend.resolve(backend)
    if width is None or height is None:
        width, height = scaled_size(scene, scale)
    variants = variants or (ABLATION_VARIANTS + ("cpu-ii",) if backend == "llvm" else ABLATION_VARIANTS)
    return configurations(scene, list(grids or default_grids(scene)), list(variants),
                          list(max_depths if max_depths is not None else DEPTHS),
                          list(spps or SPPS), backend, width, height, mode, tuple(structures or ("uniform",)))[0]


def sweep_jobs(configs: list[dict], protocol: Protocol) -> list[Job]:
    return [Job(_measured(c), measure_ablation, protocol) for c in configs]


def sweep_rows(configs: list[dict], records: list[dict | None]) -> list[dict]:
    """``sweep``'s rows of configurations and their records (None: not measured)."""
    rows = [_row(c, r) for c, r in zip(configs, records)]
    ok = [i for i, r in enumerate(rows) if r.get("fps") is not None]
    front = pareto_front([(rows[i]["x_base"], rows[i]["ssim_ref"]) for i in ok])
    on = {ok[i] for i in front}
    for i, r in enumerate(rows):
        r["pareto"] = i in on
    return rows


# ---------------------------------------------------------------------------------------------
# outputs
# ---------------------------------------------------------------------------------------------
COLUMNS = ["axis", "structure", "variant", "grid", "grid_resolution", "max_depth", "spp", "fps", "x_base", "fps_mitsuba",
           "x_mitsuba", "fps_mitsuba_traced", "wall_ms", "kernel_ms",
           "ssim_ref", "psnr_ref", "ssim_mitsuba", "psnr_mitsuba", "hit_disagree", "tri_disagree", "acne",
           "acne_no_offset", "shadow_mismatch", "pareto"]


def short_label(r: dict) -> str:
    """'gpu-ii' for the baseline, else what differs from it: 'fp16', 'g46', 'd1', 'spp2' ..."""
    parts = []
    if r["variant"] != BASE_VARIANT:
        parts.append(r["variant"])
    if grid_label(r["grid"]) != grid_label(r["base_grid"]):
        parts.append(f"g{grid_label(r['grid'])}")
    if r["max_depth"] != scene_settings(r["scene"])["max_depth"]:
        parts.append(f"d{r['max_depth']}")
    if r["spp"] != 1:
        parts.append(f"spp{r['spp']}")
    if structure_of(r) != "uniform":
        parts.append(structure_of(r))
    return " ".join(parts) or BASE_VARIANT


def write_outputs(scene: str, rows: list[dict], folder: str, plat: str, tag: str) -> list[str]:
    """The sweep's table (md, csv) and its fps-SSIM plot; returns the paths."""
    from .plots import speed_accuracy
    from .tablefile import Table, write_table
    r0 = rows[0]
    table = Table(f"{scene}.{tag}", f"Ablation of {scene} — {plat} ({r0['backend']})", COLUMNS,
                  [[grid_label(r["grid"]) if c == "grid" else structure_of(r) if c == "structure" else r.get(c)
                    for c in COLUMNS] for r in rows],
                  [f"{r0['width']}x{r0['height']} pixels; baseline: {BASE_VARIANT}, grid {r0['base_grid']}, spp 1, "
                   f"the scene's max_depth; reference: {REFERENCE_VARIANT}, spp {r0['ref_spp']} "
                   f"({r0['ref_spp']} x {r0['ref_spp']} samples per pixel), max_depth {r0['ref_depth']}, the "
                   "baseline's grid. fps = 1/median wall time per frame; x_base = fps over the baseline's fps, the "
                   "two timed frame by frame in turn with Mitsuba's whitted render of the row's spp and max_depth, "
                   "frozen (fps_mitsuba: recorded once with dr.freeze and replayed, the same image bit for bit) and "
                   "traced anew (fps_mitsuba_traced); x_mitsuba = fps / fps_mitsuba, frozen against frozen. "
                   "ssim_ref/psnr_ref against the reference; "
                   "*_mitsuba against Mitsuba at the row's own spp and max_depth; hit_disagree/tri_disagree against "
                   "Embree on the primary rays; acne: fraction of lit-facing pixels whose offset shadow ray hits the "
                   "triangle it left; acne_no_offset: the same from the surface itself; shadow_mismatch: pixels "
                   "whose lit-ness differs from the fp64 reference's (harness/ablate.py defines each). "
                   "pareto: on the (x_base, ssim_ref) front."])
    paths = write_table(table, folder)
    pts = [{"x": r["x_base"], "y": r["ssim_ref"], "label": short_label(r), "group": r["axis"]}
           for r in rows if r.get("fps") is not None]
    front = pareto_front([(p["x"], p["y"]) for p in pts])
    paths.append(speed_accuracy(pts, front, os.path.join(folder, f"{scene}.{tag}.png"),
                                f"{scene}: speed against SSIM to the reference ({r0['width']}x{r0['height']}, {plat})",
                                xlabel=f"fps / baseline fps ({BASE_VARIANT}, grid {r0['base_grid']}, spp 1; "
                                       "timed in turn)",
                                ylabel="SSIM against the fp64 / highest-spp / deepest reference"))
    return paths


def summarise(results: dict[str, list[dict]]) -> list[str]:
    """Markdown lines: per scene, the baseline, the front, and what each knob costs or buys."""
    lines = []
    for scene, rows in results.items():
        ok = [r for r in rows if r.get("fps") is not None]
        if not ok:
            continue
        base = next((r for r in ok if r["axis"] == "base"), ok[0])
        ref = next((r for r in ok if r["axis"] == "reference"), None)
        lines += [f"## {scene}", "",
                  f"Baseline gpu-ii, grid {grid_label(base['base_grid'])} ({base['grid_resolution']}), spp 1, "
                  f"{base['width']}x{base['height']}: {base['fps']:.2f} fps, SSIM {base['ssim_ref']:.4f} to the "
                  "reference" + (f" (which runs at {ref['x_base']:.3f} x the baseline's speed)" if ref else "") + ".",
                  "", "| on the front | fps | x baseline | x Mitsuba frozen | SSIM to ref | PSNR to ref | "
                  "SSIM to Mitsuba | acne | acne without offset |", "|---|---|---|---|---|---|---|---|---|"]
        for r in sorted((r for r in ok if r["pareto"]), key=lambda r: -r["x_base"]):
            sm = "—" if r.get("ssim_mitsuba") is None else f"{r['ssim_mitsuba']:.4f}"
            xm = "—" if r.get("x_mitsuba") is None else f"{r['x_mitsuba']:.2f}"
            lines.append(f"| {short_label(r)} | {r['fps']:.2f} | {r['x_base']:.2f} | {xm} | {r['ssim_ref']:.4f} | "
                         f"{r['psnr_ref']:.1f} | {sm} | {r.get('acne', float('nan')):.2e} | "
                         f"{r.get('acne_no_offset', float('nan')):.2e} |")
        lines.append("")
    return lines


def _grid_arg(text: str):
    """'auto' or n (the sweeps are over cubic grids, as the paper's)."""
    from gridrt.cli import grid_arg
    value = grid_arg(text)
    if isinstance(value, tuple):
        raise argparse.ArgumentTypeError(f"ablate sweeps cubic grids: give 'auto' or n, got {text!r}")
    return value


def _parser() -> argparse.ArgumentParser:
    from gridrt import structures, variants
    ap = flags.Parser(prog="python -m harness ablate", description=__doc__.split("\n")[0])
    ap.add_argument("--scene", nargs="+", type=flags.scene, default=list(DEFAULT_SCENES))
    ap.add_argument("--grid", nargs="+", type=_grid_arg, help="grid sizes n or 'auto' (default: per scene, "
                    "cbrt(N) times 1/2, 1, 2, 3, the scene file's grid, and auto)")
    ap.add_argument("--variant", nargs="+", choices=variants.NAMES,
                    help=f"default: {' '.join(ABLATION_VARIANTS)} (and cpu-ii on LLVM)")
    ap.add_argument("--max-depth", nargs="+", type=flags.count, help=f"default: {' '.join(map(str, DEPTHS))}")
    ap.add_argument("--spp", nargs="+", type=flags.positive_int, help=f"samples per pixel axis (default: {' '.join(map(str, SPPS))})")
    ap.add_argument("--structure", nargs="+", choices=structures.NAMES, default=["uniform"],
                    help="acceleration structures (default: uniform; others build with their 'auto' spec)")
    ap.add_argument("--mode", choices=("axes", "grid"), default="axes",
                    help="axes: one knob at a time around the baseline; grid: every combination")
    ap.add_argument("--scale", type=flags.positive_int, default=2,
                    help="images at 1/scale of the scene's size (default 2)")
    ap.add_argument("--warmup", type=flags.positive_int, default=2, help="untimed frames (at least 1: it compiles)")
    ap.add_argument("--frames", type=flags.positive_int, default=5, help="timed frames")
    ap.add_argument("--backend", choices=("llvm", "cuda"))
    ap.add_argument("--force", action="store_true")
    ap.add_argument("--results", type=flags.directory, default=os.path.join(REPO, "results"))
    ap.add_argument("--no-progress", action="store_true")
    cluster.add_arguments(ap)
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from gridrt import backend as gbackend
    folder = os.path.join(args.results, "ablation")
    results = {}
    t0 = time.perf_counter()
    with cluster.session(cluster.spec_from_args(args), args.backend, progress=not args.no_progress,
                         log=lambda m: print(f"ablate: {m}", flush=True)) as session:
        backend = session.backend if session else gbackend.resolve(args.backend)
        info = session.platform if session else platform_info()
        store = RunStore(os.path.join(args.results, "runs"), platform_slug(info))
        tag = f"{store.slug}.{backend}"
        plat = platform_name(info)
        plans = {scene: sweep_configs(scene, args.grid, args.variant, args.max_depth, args.spp, backend=backend,
                                      scale=args.scale, mode=args.mode, structures=args.structure)
                 for scene in args.scene}
        # every scene's configurations in one sweep, so that a cluster has them all to spread
        jobs = [j for configs in plans.values() for j in sweep_jobs(configs, Protocol(args.warmup, args.frames))]
        run = session.run_jobs if session else run_jobs
        records = iter(run(jobs, store, force=args.force, desc="ablate", progress=not args.no_progress,
                           log=lambda m: print(f"ablate: failed: {m}", file=sys.stderr, flush=True)))
    for scene, configs in plans.items():
        results[scene] = rows = sweep_rows(configs, [next(records) for _ in configs])
        for p in write_outputs(scene, rows, folder, plat, tag):
            print(f"ablate: wrote {os.path.relpath(p, args.results)}", flush=True)
    lines = [f"# Ablation summary — {plat} ({backend})", "",
             "Each scene's Pareto front of (speed, SSIM to its reference), fastest first. 'x baseline' is the "
             f"fps over the baseline's ({BASE_VARIANT}, grid {BASE_GRID}, spp 1), the two timed frame by frame in "
             "turn so that load from other processes cancels out; the front is taken on it. 'x Mitsuba frozen' is "
             "the fps over that of Mitsuba's whitted render at the row's spp and max_depth, frozen as gridrt's "
             "frames are (recorded once with dr.freeze, replayed; the same image bit for bit), timed in the same "
             "turns (the tables beside this file also give it traced anew). acne: lit-facing pixels "
             "whose shadow ray, offset as the renderer offsets it, hits the triangle it left; 'acne without "
             "offset': the same ray from the surface itself. The tables and plots beside this file hold every "
             "configuration.", ""] + summarise(results)
    path = os.path.join(folder, f"summary.{tag}.md")
    with replacing(path) as f:
        f.write("\n".join(lines) + "\n")
    print(f"ablate: {sum(len(r) for r in results.values())} configurations in {time.perf_counter() - t0:.0f} s; "
          f"summary {os.path.relpath(path, args.results)}", flush=True)
    return report_failures("ablate", store)


if __name__ == "__main__":
    sys.exit(main())
