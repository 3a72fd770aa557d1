"""`python -m harness tables`: the paper's Tables II-IV and VII-XII regenerated beside its numbers.

    python -m harness tables [--profile tiny|default|full] [--backend llvm|cuda] [--force]
                             [--scenes Pri_I Dragon ...] [--results DIR] [--tables-only] [--max-seconds S]

Measures what the profile asks for (``harness.measure``, records by ``harness.runs`` under DIR/runs/<platform>/,
already measured configurations skipped unless --force), then writes, from the records,

* DIR/tables/table_II-IV.{md,csv}: objects, lights, triangles of each scene, ours and the paper's;
* per platform and backend P (``<platform-slug>.<backend>``) with records:
  table_VII.P (gpu-ii fps of Pri_I-V over grid sizes), table_VIII.P (gpu, gpu-ml, gpu-ii at each
  Pri scene's best grid, best as we measured it), table_IX-XI.P (Dragon, Buddha, Alexandra over
  the paper's grid sizes, beside the paper's three GPUs), table_XII.P (cpu-ii against gpu-ii),
  best_grid.P (our best grid against [cbrt N, 3 cbrt N] and against 'auto'),
  quality.P (SSIM/PSNR against Mitsuba per scene and variant), hits.P (agreement with Embree),
  speed.P (gridrt over Mitsuba's whitted fps, over Embree's Mrays/s), runs.P.csv (every frame
  record with median/min/max wall and kernel times);
* DIR/plots/fps_vs_grid.P.png (ours beside the paper's, each curve over its best) and
  DIR/plots/speed_accuracy.P.png (variants: speed relative to gpu-ii against SSIM, front marked).

In every table a column ``paper_X`` holds the paper's column X of harness/paper_numbers.toml and
``ours_X`` ours beside it.
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import os
import statistics
import sys
import time
from dataclasses import dataclass

from gridrt.intersectors import NAMES as INTERSECTORS

from . import cluster, flags, paper
from .files import replacing
from .measure import (MITSUBA, MITSUBA_TRACED, compare_config, frames_config, measure_compare, measure_frames,
                      measure_hits, measure_quality, scaled_size)
from .runs import (REPO, Job, RunStore, grid_label, platform_info, platform_name, platform_slug, platforms,
                   report_failures, run_jobs)
from .scenes import scene_settings
from .tablefile import Table, write_table
from .timing import Protocol

PRI = tuple(r["scene"] for r in paper.table("III"))
"""The primitive scenes (Table III), swept over Table VII's grid sizes."""
BIG = tuple(s for c in paper.load()["tables"]["IX"]["columns"] if c.endswith("_grid")
            for s in paper.scene_names() if s.lower() == c[:-len("_grid")])
"""The scenes of Tables IX-XI, in Table IX's column order (Dragon, Buddha, Alexandra)."""
XII_SCENES = tuple(r["scene"] for r in paper.table("XII"))
PAPER_SCENES = tuple(paper.scene_names())
VIII_VARIANTS = ("gpu", "gpu-ml", "gpu-ii")


def paper_sweeps() -> dict[str, tuple[int, ...]]:
    """The grid sizes the paper sweeps per scene (Table VII for Pri, Table IX for the others)."""
    out = {s: tuple(paper.load()["tables"]["VII"]["grid_sizes"]) for s in PRI}
    rows = paper.table("IX")
    for s in BIG:
        out[s] = tuple(int(r[f"{s.lower()}_grid"]) for r in rows)
    return out


# ---------------------------------------------------------------------------------------------
# profiles
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Profile:
    """What one `tables` run measures.

    scale: image sizes are the paper's divided by this (timing tables, Mitsuba's frames, the hits
    against Embree); quality_scale likewise for the image comparisons with Mitsuba; sweeps:
    scene -> grid sizes (gpu-ii); xii: scenes of Table XII; quality_scenes x quality_variants: the image-quality grid; intersectors: those
    compared with Embree.
    """
    name: str
    scale: int
    protocol: Protocol
    sweeps: dict
    xii: tuple
    quality_scenes: tuple
    quality_variants: tuple
    quality_scale: int
    intersectors: tuple
    auto: bool = True
    summary: str = ""

    def restrict(self, scenes) -> "Profile":
        """The same profile over only the given scenes (None: all of them)."""
        if not scenes:
            return self
        keep = set(scenes)
        return dataclasses.replace(self, sweeps={s: g for s, g in self.sweeps.items() if s in keep},
                                   xii=tuple(s for s in self.xii if s in keep),
                                   quality_scenes=tuple(s for s in self.quality_scenes if s in keep))

    def describe(self) -> str:
        own = " (the paper's own)" if self.scale == 1 else ""
        return (f"profile `{self.name}`: timing images at 1/{self.scale} of the paper's size per axis{own}, "
                f"{self.protocol.warmup} warm-up + "
                f"{self.protocol.frames} timed frames, fps = 1 / median wall time per frame; the image comparisons "
                f"with Mitsuba at 1/{self.quality_scale}. {self.summary}").strip()


def _profiles() -> dict[str, Profile]:
    from gridrt import variants
    sweeps = paper_sweeps()
    return {
        "tiny": Profile("tiny", 8, Protocol(1, 2), {"Pri_I": (1, 2)}, (), ("Pri_I",), ("gpu-ii",), 8, ("moller",),
                        summary="One scene (Pri_I), two grid sizes: a smoke test of the whole pipeline."),
        "default": Profile("default", 2, Protocol(2, 10), sweeps, XII_SCENES, PAPER_SCENES, variants.NAMES, 4,
                           INTERSECTORS, summary="The paper's full grid sweeps, at half the paper's resolution "
                           "and with fewer frames than `full`."),
        "full": Profile("full", 1, Protocol(3, 20), sweeps, XII_SCENES, PAPER_SCENES, variants.NAMES, 2,
                        INTERSECTORS, summary="The paper's sweeps at the paper's resolutions."),
    }


PROFILES = _profiles()


# ---------------------------------------------------------------------------------------------
# configurations
# ---------------------------------------------------------------------------------------------
def frames_cfg(p: Profile, scene: str, variant: str, backend: str, grid) -> dict:
    w, h = scaled_size(scene, p.scale)
    return frames_config(scene, variant, backend, grid=grid, width=w, height=h)


def quality_cfg(p: Profile, scene: str, variant: str, backend: str) -> dict:
    w, h = scaled_size(scene, p.quality_scale)
    return frames_config(scene, variant, backend, width=w, height=h, kind="quality")


RACE = ("gpu-ii", MITSUBA, MITSUBA_TRACED)
"""The speed table's contenders, timed frame by frame in turn: gridrt, Mitsuba frozen and traced."""


def compare_cfg(p: Profile, scene: str, contenders, backend: str, grid) -> dict:
    w, h = scaled_size(scene, p.scale)
    return compare_config(scene, contenders, backend, grid=grid, width=w, height=h)


def speed_grid(p: Profile, scene: str, backend: str, store: RunStore):
    """The grid gridrt races Mitsuba at: the best of the scene's sweep, else the scene file's."""
    return best_grid(p, scene, backend, store)[0] or scene_settings(scene)["grid"]


def hits_cfg(p: Profile, scene: str, intersector: str, backend: str) -> dict:
    w, h = scaled_size(scene, p.scale)
    return {"kind": "hits", "scene": scene, "intersector": intersector, "precision": "fp32", "backend": backend,
            "grid": scene_settings(scene)["grid"], "width": w, "height": h}


def sweep_jobs(p: Profile, backend: str) -> list[Job]:
    """gpu-ii over each swept scene's grid sizes, and at 'auto'."""
    jobs = []
    for scene, grids in p.sweeps.items():
        for g in grids + (("auto",) if p.auto else ()):
            jobs.append(Job(frames_cfg(p, scene, "gpu-ii", backend, g), measure_frames, p.protocol))
    return jobs


def sweep_speeds(p: Profile, scene: str, backend: str, store: RunStore) -> dict:
    """grid n -> Speed of gpu-ii over the scene's sweep (None where not measured)."""
    return {g: _speed(store, frames_cfg(p, scene, "gpu-ii", backend, g)) for g in p.sweeps.get(scene, ())}


def best_grid(p: Profile, scene: str, backend: str, store: RunStore) -> tuple[int | None, float | None]:
    """(n, fps) of the fastest measured grid of the scene's sweep, compared on the sweep's ``basis``
    (wall fps, or kernel fps where some frames are not bound by their kernels); fps is on that
    basis. (None, None) before measuring."""
    speeds = sweep_speeds(p, scene, backend, store)
    on = basis(speeds.values())
    measured = {g: rate(sp, on) for g, sp in speeds.items() if rate(sp, on) is not None}
    if not measured:
        return None, None
    g = max(measured, key=measured.get)
    return g, measured[g]


def viii_cfg(p: Profile, scene: str, backend: str, store: RunStore) -> dict:
    g = best_grid(p, scene, backend, store)[0] or paper.scene(scene)["grid"]
    return compare_cfg(p, scene, VIII_VARIANTS, backend, g)


def xii_cfg(p: Profile, scene: str, grid: int, backend: str) -> dict:
    return compare_cfg(p, scene, ("cpu-ii", "gpu-ii"), backend, grid)


def variant_jobs(p: Profile, backend: str, store: RunStore) -> list[Job]:
    """Table VIII's three variants in turn at each Pri scene's best grid; Table XII's cpu-ii and
    gpu-ii in turn."""
    jobs = [Job(viii_cfg(p, s, backend, store), measure_compare, p.protocol) for s in PRI if s in p.sweeps]
    jobs += [Job(xii_cfg(p, r["scene"], r["grid"], backend), measure_compare, p.protocol)
             for r in paper.table("XII") if r["scene"] in p.xii]
    return jobs


def reference_jobs(p: Profile, backend: str, store: RunStore) -> list[Job]:
    """Per scene: gpu-ii's frames at the scene's grid, gpu-ii and Mitsuba in turn at the best grid,
    the hits of each intersector against Embree's (all at the timing size), and each variant's
    image against Mitsuba's at the quality size (scene by scene, so that a scene loads once)."""
    jobs = []
    for scene in p.quality_scenes:
        grid = scene_settings(scene)["grid"]
        jobs.append(Job(frames_cfg(p, scene, "gpu-ii", backend, grid), measure_frames, p.protocol))
        jobs.append(Job(compare_cfg(p, scene, RACE, backend, speed_grid(p, scene, backend, store)),
                        measure_compare, p.protocol))
        jobs += [Job(hits_cfg(p, scene, i, backend), measure_hits, p.protocol) for i in p.intersectors]
        jobs += [Job(quality_cfg(p, scene, v, backend), measure_quality, p.protocol) for v in p.quality_variants]
    return jobs


def measure_all(p: Profile, backend: str, store: RunStore, force: bool = False, progress: bool = True,
                log=print, deadline: float | None = None, run=run_jobs) -> int:
    """Run every job of the profile not yet measured (all with ``force``); returns how many ran.

    deadline: a ``time.monotonic()`` after which no new configuration starts (a later run goes on).
    run: ``runs.run_jobs`` (in this process) or a cluster ``Session.run_jobs``.
    """
    ran = 0
    phases = [("grid sweeps", lambda: sweep_jobs(p, backend)),
              ("variants", lambda: variant_jobs(p, backend, store)),  # needs the sweeps' best grids
              ("references", lambda: reference_jobs(p, backend, store))]
    seen = set()
    for name, make in phases:
        jobs = [j for j in make() if store.path(j.config) not in seen]
        seen.update(store.path(j.config) for j in jobs)
        before = {store.path(j.config): _mtime(store.path(j.config)) for j in jobs}
        run(jobs, store, force=force, desc=name, progress=progress, log=log, deadline=deadline)
        ran += sum(_mtime(path) != before[path] for path in before)
    return ran


def _mtime(path):
    try:
        return os.stat(path).st_mtime_ns
    except OSError:
        return None


# ---------------------------------------------------------------------------------------------
# speeds and ratios from the records
# ---------------------------------------------------------------------------------------------
def _ratio(a, b):
    return a / b if a is not None and b else None


BOUND_BY_KERNELS = 1.2
"""A frame whose median wall time is within this factor of its kernels' median time is bound by its
kernels: its wall fps is then the tracer's own figure. Past it, launches and host work dominate,
and the kernel fps is what tells how fast the tracer is."""


@dataclass(frozen=True)
class Speed:
    """One configuration's frame rates: ``fps`` = 1 / median wall time per frame, ``kernel_fps`` =
    1 / median summed kernel time per frame (``dr.kernel_history``; None where not recorded)."""
    fps: float
    kernel_fps: float | None = None

    @staticmethod
    def of(figures: dict | None) -> "Speed | None":
        if figures is None:
            return None
        k = (figures.get("kernel_s") or {}).get("median")
        return Speed(figures["fps"], 1.0 / k if k else None)

    @property
    def kernel_bound(self) -> bool:
        return self.kernel_fps is None or self.kernel_fps <= BOUND_BY_KERNELS * self.fps


def basis(speeds) -> str:
    """'wall' when every measured speed is bound by its kernels, else 'kernel': comparisons (best
    grid, variant ratios) then use the kernel fps of all of them, so that host time measured on some
    and not on others cannot decide them."""
    return "wall" if all(sp.kernel_bound for sp in speeds if sp is not None) else "kernel"


def rate(speed: Speed | None, on: str):
    """The fps of ``speed`` on basis ``on`` ('wall' or 'kernel'); None when not measured or on no
    basis (e.g. 'mixed freezing')."""
    if speed is None or on not in ("wall", "kernel"):
        return None
    return speed.fps if on == "wall" else speed.kernel_fps


def _speed(store: RunStore, cfg: dict) -> Speed | None:
    return Speed.of(store.figures(cfg))


def _fps(store: RunStore, cfg: dict):
    return rate(_speed(store, cfg), "wall")


def _contender_speeds(store: RunStore, cfg: dict) -> dict[str, Speed]:
    """name -> Speed of a 'compare' record ({} when not measured)."""
    f = store.figures(cfg)
    return {} if f is None else {n: Speed.of(c) for n, c in f["contenders"].items()}


def _freezing(store: RunStore, cfg: dict) -> set:
    """The freezing states (True, False; None where not recorded) of a 'compare' record's contenders."""
    f = store.figures(cfg)
    return set() if f is None else {c.get("frozen") for c in f["contenders"].values()}


def _contenders(store: RunStore, cfg: dict) -> dict:
    """name -> wall fps of a 'compare' record ({} when not measured)."""
    return {n: sp.fps for n, sp in _contender_speeds(store, cfg).items()}


def _res_note(p: Profile, scenes, scale=None) -> str:
    scale = scale or p.scale
    sizes = {}
    for s in scenes:
        sizes.setdefault("%dx%d" % scaled_size(s, scale), []).append(s)
    return "Image sizes: " + "; ".join(f"{k} ({', '.join(v)})" for k, v in sizes.items()) + "."


# ---------------------------------------------------------------------------------------------
# the tables
# ---------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def scene_counts(name: str) -> dict:
    """{'objects', 'lights', 'triangles'} of our scene file (loaded once per process)."""
    from gridrt.sceneio import load_scene
    scene = load_scene(scene_settings(name)["path"], width=8, height=8)
    return {"objects": len(scene.object_names), "lights": len(scene.lights), "triangles": scene.num_triangles}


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


def _header(p: Profile, plat: str, backend: str) -> list[str]:
    return [f"Platform: {plat}; backend {backend.upper()}.", f"Measured with {p.describe()}"]


def table_vii(p, store, plat, backend) -> Table:
    spec = paper.load()["tables"]["VII"]
    grid_cols = spec["columns"][1:]
    cols = ["scene"] + [f"{pre}_{c}" for c in grid_cols for pre in ("paper", "ours", "ours_kernel")]
    cols += ["paper_best", "ours_best", "ours_basis"]
    rows = []
    for r in paper.table("VII"):
        s = r["scene"]
        speeds = sweep_speeds(p, s, backend, store)
        row = [s]
        for g, c in zip(spec["grid_sizes"], grid_cols):
            sp = speeds.get(g)
            row += [r[c], rate(sp, "wall"), rate(sp, "kernel")]
        pbest = max(zip(spec["grid_sizes"], grid_cols), key=lambda gc: r[gc[1]])[0]
        measured = [sp for sp in speeds.values() if sp is not None]
        rows.append(row + [pbest, best_grid(p, s, backend, store)[0], basis(measured) if measured else None])
    notes = _header(p, plat, backend) + [
        f"fps of RT(GPU-ii) (variant gpu-ii). Paper: {spec['gpu']} at 640x480. " + _res_note(p, PRI),
        "ours_X: fps from the median wall time per frame; ours_kernel_X: fps from the median sum of the frame's "
        "kernel times (dr.kernel_history).",
        f"paper_best / ours_best: the grid n (n x n x n) with the highest fps in the row. Ours is taken on "
        f"ours_basis: 'wall' where every frame of the row takes at most {BOUND_BY_KERNELS}x its kernels' time "
        "(the frames are bound by the tracer), else 'kernel' (host time would decide it otherwise)."]
    return Table(f"table_VII.{plat_key(store.slug, backend)}",
                 f"Table VII: fps of RT(GPU-ii) over grid size — ours on {plat} ({backend})", cols, rows, notes)


def table_viii(p, store, plat, backend) -> Table:
    names = {"gpu": "rt_gpu_fps", "gpu-ml": "rt_gpu_ml_fps", "gpu-ii": "rt_gpu_ii_fps"}
    cols = ["scene", "paper_optimal_grid", "ours_optimal_grid"]
    cols += [f"{pre}_{names[v]}" for v in VIII_VARIANTS for pre in ("paper", "ours")]
    cols += [f"ours_kernel_{names[v]}" for v in VIII_VARIANTS]
    cols += ["paper_ml_over_gpu", "ours_ml_over_gpu", "paper_ii_over_ml", "ours_ii_over_ml", "ours_basis"]
    rows = []
    for r in paper.table("VIII"):
        s = r["scene"]
        g = best_grid(p, s, backend, store)[0] if s in p.sweeps else None
        cfg = viii_cfg(p, s, backend, store)
        speeds = _contender_speeds(store, cfg) if g is not None else {}
        speeds = {v: speeds.get(v) for v in VIII_VARIANTS}
        on = basis(speeds.values()) if any(speeds.values()) else None
        if on and len(_freezing(store, cfg)) > 1:
            on = "mixed freezing"  # a frozen variant against one traced anew: no ratio
        fps = {v: rate(speeds[v], on) for v in VIII_VARIANTS}
        row = [s, r["optimal_grid"], g]
        for v in VIII_VARIANTS:
            row += [r[names[v]], rate(speeds[v], "wall")]
        row += [rate(speeds[v], "kernel") for v in VIII_VARIANTS]
        row += [round(r["rt_gpu_ml_fps"] / r["rt_gpu_fps"], 3), _ratio(fps["gpu-ml"], fps["gpu"]),
                round(r["rt_gpu_ii_fps"] / r["rt_gpu_ml_fps"], 3), _ratio(fps["gpu-ii"], fps["gpu-ml"]), on]
        rows.append(row)
    t = paper.load()["text"]
    notes = _header(p, plat, backend) + [
        "Each variant at the scene's best grid as we measured it (Table VII's sweep), the three timed frame by "
        "frame in turn (so ours_rt_gpu_ii_fps is a new measurement, not Table VII's), all three frozen (each "
        "frame replays its recorded kernels; records made before texture variants froze carry no freezing "
        "state, and there gpu alone was frozen: compare them on kernel fps). gpu: global-memory gathers, opaque constants; gpu-ml: textures "
        "and literal constants; gpu-ii: gpu-ml with the Möller-Trumbore test. " + _res_note(p, PRI),
        "ours_rt_*_fps from the median wall time per frame, ours_kernel_* from the median summed kernel time. "
        f"The ratios ours_ml_over_gpu and ours_ii_over_ml are taken on ours_basis: wall fps where all three "
        f"frames take at most {BOUND_BY_KERNELS}x their kernels' time, else kernel fps; none where the three "
        "were not all in the same freezing state ('mixed freezing').",
        f"The paper's text: gpu-ml {t['ml_vs_gpu_speedup']}x gpu, gpu-ii {t['ii_vs_ml_speedup']}x gpu-ml."]
    if backend == "llvm":
        notes.append("On the LLVM backend Dr.Jit emulates textures in software, so 'texture memory' costs "
                     "instead of saving: the ratios say nothing about GPU memory spaces there.")
    return Table(f"table_VIII.{plat_key(store.slug, backend)}",
                 f"Table VIII: the three GPU variants at the best grid — ours on {plat} ({backend})", cols, rows, notes)


def table_ix_xi(p, store, plat, backend) -> Table:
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
            sp = _speed(store, frames_cfg(p, s, "gpu-ii", backend, g)) if g in p.sweeps.get(s, ()) else None
            row += [g] + [papers[t][i][f"{k}_fps"] for t in papers] + [rate(sp, "wall"), rate(sp, "kernel")]
        rows.append(row)
    notes = _header(p, plat, backend) + [
        "fps of RT(GPU-ii) over grid size. Paper: " + ", ".join(f"Table {t} = {g}" for t, g in gpus.items())
        + "; Dragon and Buddha at 640x480, Alexandra at 800x600. " + _res_note(p, BIG),
        "ours_*_fps from the median wall time per frame, ours_kernel_*_fps from the median summed kernel time."]
    return Table(f"table_IX-XI.{plat_key(store.slug, backend)}",
                 f"Tables IX-XI: Dragon, Buddha, Alexandra over grid size — ours on {plat} ({backend})",
                 cols, rows, notes)


def table_xii(p, store, plat, backend) -> Table:
    cols = ["scene", "grid", "paper_cpu_fps", "ours_cpu_fps", "ours_kernel_cpu_fps", "paper_gpu_fps", "ours_gpu_fps",
            "ours_kernel_gpu_fps", "paper_acceleration", "ours_acceleration", "ours_basis"]
    rows = []
    for r in paper.table("XII"):
        s, g = r["scene"], r["grid"]
        speeds = _contender_speeds(store, xii_cfg(p, s, g, backend)) if s in p.xii else {}
        cpu, gpu = speeds.get("cpu-ii"), speeds.get("gpu-ii")
        on = basis([cpu, gpu]) if cpu or gpu else None
        rows.append([s, g, r["cpu_fps"], rate(cpu, "wall"), rate(cpu, "kernel"), r["gpu_fps"], rate(gpu, "wall"),
                     rate(gpu, "kernel"), r["acceleration"], _ratio(rate(gpu, on), rate(cpu, on)), on])
    notes = _header(p, plat, backend) + [
        "CPU = RT(CPU-ii) (variant cpu-ii: gathers, literals, Möller-Trumbore, always on the LLVM backend); "
        "GPU = RT(GPU-ii) (variant gpu-ii: textures, literals, Möller-Trumbore); "
        "acceleration = GPU fps / CPU fps on ours_basis (wall fps where both frames take at most "
        f"{BOUND_BY_KERNELS}x their kernels' time, else kernel fps); the two are timed frame by frame in turn. "
        "Paper: GTX260 PC. "
        + _res_note(p, XII_SCENES)]
    if backend == "llvm":
        notes.append("**This machine has no GPU: the 'GPU' column is gpu-ii on the LLVM backend too**, so both "
                     "columns run on the same CPU; they differ only in storage (cpu-ii gathers, gpu-ii reads "
                     "textures, which Dr.Jit emulates on a CPU), so the 'acceleration' is that of gathers over "
                     "emulated textures, inverted. Besides, two identical renderers in one process drift apart "
                     "on LLVM: three identical gpu-ii renderers of Dist_I timed in turn ran at 28.5, 37.3 and "
                     "29.5 fps whatever the order of the turns, so read LLVM ratios within about 0.7-1.3 as equal.")
    return Table(f"table_XII.{plat_key(store.slug, backend)}",
                 f"Table XII: RT(CPU-ii) against RT(GPU-ii) — ours on {plat} ({backend})", cols, rows, notes)


def table_best_grid(p, store, plat, backend) -> Table:
    cols = ["scene", "triangles", "cbrt_n", "three_cbrt_n", "paper_best_grid", "paper_in_range", "ours_best_grid",
            "ours_best_fps", "ours_basis", "ours_in_range", "auto_grid", "auto_fps", "auto_over_best"]
    rows = []
    for s in p.sweeps:
        n = scene_counts(s)["triangles"]
        lo, hi = n ** (1 / 3), 3 * n ** (1 / 3)
        pb = paper.scene(s)["grid"]
        g, fps = best_grid(p, s, backend, store)
        on = basis(sweep_speeds(p, s, backend, store).values())
        auto = store.figures(frames_cfg(p, s, "gpu-ii", backend, "auto")) if p.auto else None
        auto_grid = "x".join(map(str, auto["grid"]["resolution"])) if auto else None
        auto_fps = rate(Speed.of(auto), on)
        rows.append([s, n, lo, hi, pb, lo <= pb <= hi, g, fps, on if g else None, (lo <= g <= hi) if g else None,
                     auto_grid, auto_fps, _ratio(auto_fps, fps)])
    notes = _header(p, plat, backend) + [
        "The paper (Section V.C) finds the best grid between cbrt(N) and 3 cbrt(N) cells along the shortest "
        "axis (N triangles); our grids are cubic n x n x n, as the paper's, so n is compared directly. "
        "Best = the fastest of the paper's sizes for that scene (our sweep is no finer). 'auto' is gridrt.grid's "
        "rule: Thrane and Simonsen's 3 cbrt(N) cells along the shortest axis with cubic cells, scaled down where "
        "that would exceed 32 cells per triangle (flat scenes such as the Pri floors); "
        "auto_over_best = fps(auto) / fps(best), above 1 when auto beats every swept size. ours_best_fps and "
        f"auto_fps are on ours_basis: wall fps where every frame of the sweep takes at most {BOUND_BY_KERNELS}x its "
        "kernels' time, else kernel fps."]
    return Table(f"best_grid.{plat_key(store.slug, backend)}",
                 f"Best grid size against cbrt(N)..3 cbrt(N) and 'auto' — ours on {plat} ({backend})",
                 cols, rows, notes)


def table_quality(p, store, plat, backend) -> Table:
    cols = ["scene", "variant", "backend", "grid", "size", "ssim", "psnr_srgb", "psnr_linear", "mean_flip", "off_pixels",
            "fps"]
    rows = []
    for s in p.quality_scenes:
        for v in p.quality_variants:
            cfg = quality_cfg(p, s, v, backend)
            f = store.figures(cfg)
            rows.append([s, v, cfg["backend"], grid_label(cfg["grid"]), f"{cfg['width']}x{cfg['height']}",
                         *(None,) * 6] if f is None else
                        [s, v, cfg["backend"], grid_label(cfg["grid"]), f"{cfg['width']}x{cfg['height']}",
                         f["ssim"], f["psnr_srgb"], f["psnr_linear"], f.get("mean_flip"), f["off_pixels"], f["fps"]])
    notes = _header(p, plat, backend) + [
        "gridrt's image against Mitsuba 3's render of the same scene with the whitted integrator of "
        "harness/mitsuba_ref.py (same camera, spp and max_depth), at the scene's own grid. SSIM and PSNR "
        "(sRGB, peak 1) on the sRGB-encoded images clamped to [0, 1]; psnr_linear on radiance (peak = the "
        "reference's maximum); mean_flip: NVIDIA's LDR-FLIP averaged over the image (harness.metrics.mean_flip; "
        "— in records made before it was measured or where OpenImageIO is missing); off_pixels: fraction of "
        "pixels off by more than 1/255 in some channel.",
        "The paper reports no image quality; this table is ours."]
    return Table(f"quality.{plat_key(store.slug, backend)}",
                 f"Image quality against Mitsuba — ours on {plat} ({backend})", cols, rows, notes)


def table_hits(p, store, plat, backend) -> Table:
    cols = ["scene", "intersector", "rays", "hit_agree", "tri_agree", "dt_median", "dt_max", "gridrt_mrays",
            "embree_mrays", "gridrt_over_embree"]
    rows = []
    for s in p.quality_scenes:
        for i in p.intersectors:
            f = store.figures(hits_cfg(p, s, i, backend))
            rows.append([s, i] + ([None] * 8 if f is None else
                                  [f["rays"], f["hit_agree"], f["tri_agree"], f["dt_median"], f["dt_max"],
                                   f["mrays"], f["embree_mrays"], _ratio(f["mrays"], f["embree_mrays"])]))
    notes = _header(p, plat, backend) + [
        "Closest hits of each scene's primary rays (pixel centres) through gridrt (fp32, the scene's grid) "
        "and Embree (robust mode). hit_agree: fraction with the same hit/miss; tri_agree: same triangle among "
        "rays both hit; dt: |dt|/t on those. Mrays/s: median call, numpy "
        "rays in and hits out; Embree (embreex) traces on one thread, gridrt on all cores of its backend. "
        + _res_note(p, p.quality_scenes)]
    return Table(f"hits.{plat_key(store.slug, backend)}",
                 f"Hit agreement with Embree — ours on {plat} ({backend})", cols, rows, notes)


def table_speed(p, store, plat, backend) -> Table:
    cols = ["scene", "size", "scene_grid", "gridrt_fps_scene_grid", "race_grid", "gridrt_fps", "gridrt_frozen",
            "mitsuba_frozen_fps", "gridrt_over_mitsuba_frozen", "mitsuba_traced_fps", "gridrt_over_mitsuba_traced",
            "gridrt_mrays", "embree_mrays", "gridrt_over_embree"]
    rows = []
    for s in p.quality_scenes:
        g0 = scene_settings(s)["grid"]
        g = speed_grid(p, s, backend, store)
        f = store.figures(compare_cfg(p, s, RACE, backend, g)) or {"contenders": {}}
        race = {n: c["fps"] for n, c in f["contenders"].items()}
        gr = race.get("gpu-ii")
        h = store.figures(hits_cfg(p, s, "moller", backend)) if "moller" in p.intersectors else None
        w, ht = scaled_size(s, p.scale)
        rows.append([s, f"{w}x{ht}", grid_label(g0), _fps(store, frames_cfg(p, s, "gpu-ii", backend, g0)),
                     grid_label(g), gr, f["contenders"].get("gpu-ii", {}).get("frozen"),
                     race.get(MITSUBA), _ratio(gr, race.get(MITSUBA)),
                     race.get(MITSUBA_TRACED), _ratio(gr, race.get(MITSUBA_TRACED)),
                     h and h["mrays"], h and h["embree_mrays"], _ratio(h and h["mrays"], h and h["embree_mrays"])])
    notes = _header(p, plat, backend) + [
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
        + _res_note(p, p.quality_scenes)]
    return Table(f"speed.{plat_key(store.slug, backend)}",
                 f"Speed against Mitsuba and Embree — ours on {plat} ({backend})", cols, rows, notes)


def table_runs(store, backend, p: Profile) -> Table:
    cols = ["kind", "scene", "variant", "backend", "grid", "resolution", "size", "fps", "wall_ms_median",
            "wall_ms_min", "wall_ms_max", "kernel_ms_median", "kernel_ms_min", "kernel_ms_max", "first_frame_s",
            "load_s", "grid_s", "upload_s", "frames", "date"]
    ms = lambda d, key: None if not d else d[key] * 1e3  # noqa: E731
    rows = []
    for kind in ("frames", "compare", "quality"):
        for rec in store.records(kind):
            c, figs = rec["config"], rec["figures"]
            if c.get("backend") != backend:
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
    return Table(f"runs.{plat_key(store.slug, backend)}", f"Every frame record on {store.slug} ({backend})", cols,
                 rows, ["Wall: launch to synchronised frame; kernel: the sum of the frame's dr.kernel_history times "
                        f"(none for Mitsuba). {p.describe()}"])


def plat_key(slug: str, backend: str) -> str:
    return f"{slug}.{backend}"


# ---------------------------------------------------------------------------------------------
# plots
# ---------------------------------------------------------------------------------------------
def plot_fps_vs_grid(p, store, plat, backend, folder) -> str | None:
    from .plots import fps_vs_grid
    panels = {}
    vii = {r["scene"]: r for r in paper.table("VII")}
    vii_spec = paper.load()["tables"]["VII"]
    for s, grids in p.sweeps.items():
        ours = [(g, _fps(store, frames_cfg(p, s, "gpu-ii", backend, g))) for g in grids]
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
    return fps_vs_grid(panels, os.path.join(folder, f"fps_vs_grid.{plat_key(store.slug, backend)}.png"),
                       f"fps against grid size, each curve over its best — ours on {plat} "
                       f"({backend}, 1/{p.scale} size)")


def variant_front(p, store, backend) -> list[dict]:
    """Per variant: geometric mean over scenes of fps relative to gpu-ii, and mean SSIM against Mitsuba."""
    out = []
    for v in p.quality_variants:
        rel, ssim = [], []
        for s in p.quality_scenes:
            f = store.figures(quality_cfg(p, s, v, backend))
            base = store.figures(quality_cfg(p, s, "gpu-ii", backend))
            if f and base:
                rel.append(f["fps"] / base["fps"])
                ssim.append(f["ssim"])
        if rel:
            out.append({"variant": v, "x": math.exp(statistics.fmean(math.log(r) for r in rel)),
                        "y": statistics.fmean(ssim), "min_ssim": min(ssim), "scenes": len(rel), "label": v})
    return out


def plot_speed_accuracy(p, store, plat, backend, folder) -> str | None:
    from .ablate import pareto_front
    from .plots import speed_accuracy
    pts = variant_front(p, store, backend)
    if not pts:
        return None
    front = pareto_front([(q["x"], q["y"]) for q in pts])
    return speed_accuracy(pts, front, os.path.join(folder, f"speed_accuracy.{plat_key(store.slug, backend)}.png"),
                          f"variants: speed against accuracy, mean over {pts[0]['scenes']} scenes — {plat} ({backend})",
                          xlabel="fps relative to gpu-ii (geometric mean over scenes)",
                          ylabel="SSIM against Mitsuba (mean over scenes)", logx=False)


# ---------------------------------------------------------------------------------------------
# the whole run
# ---------------------------------------------------------------------------------------------
def groups(p: Profile, root: str) -> list[tuple[RunStore, str]]:
    """(store, backend) of every platform under root holding some of the profile's sweep records."""
    out = []
    for slug in platforms(root):
        store = RunStore(root, slug)
        for backend in ("cuda", "llvm"):
            cfgs = [j.config for j in sweep_jobs(p, backend)] + [quality_cfg(p, s, "gpu-ii", backend)
                                                                 for s in p.quality_scenes]
            if any(store.has(c) for c in cfgs):
                out.append((store, backend))
    return out


def write_all(p: Profile, results: str) -> list[str]:
    """Write every table and plot of the profile from the records under ``results/runs``."""
    root = os.path.join(results, "runs")
    tables_dir, plots_dir = os.path.join(results, "tables"), os.path.join(results, "plots")
    written = write_table(table_scenes(), tables_dir)
    index = [f"# Tables ({p.name} profile)", "", p.describe(), "", "- [Tables II-IV](table_II-IV.md)"]
    for store, backend in groups(p, root):
        info = next(iter(store.records()), {}).get("platform")
        plat = platform_name(info) if info else store.slug
        for make in (table_vii, table_viii, table_ix_xi, table_xii, table_best_grid, table_quality, table_hits,
                     table_speed):
            t = make(p, store, plat, backend)
            written += write_table(t, tables_dir)
            index.append(f"- [{t.title}]({t.stem}.md)")
        written += write_table(table_runs(store, backend, p), tables_dir)
        for plot in (plot_fps_vs_grid, plot_speed_accuracy):
            path = plot(p, store, plat, backend, plots_dir)
            if path:
                written.append(path)
                index.append(f"- plot: [{os.path.basename(path)}](../plots/{os.path.basename(path)})")
    index_path = os.path.join(tables_dir, f"index.{p.name}.md")
    with replacing(index_path) as f:
        f.write("\n".join(index) + "\n")
    written.append(index_path)
    return written


def _parser() -> argparse.ArgumentParser:
    ap = flags.Parser(prog="python -m harness tables", description=__doc__.split("\n")[0])
    ap.add_argument("--profile", choices=tuple(PROFILES), default="default")
    ap.add_argument("--backend", choices=("llvm", "cuda"), help="default: CUDA when a GPU is present, else LLVM")
    ap.add_argument("--force", action="store_true", help="re-measure configurations already on disk")
    ap.add_argument("--scenes", nargs="+", choices=PAPER_SCENES, metavar="SCENE",
                    help="measure only these of the paper's scenes (tables still list every paper row)")
    ap.add_argument("--results", type=flags.directory, default=os.path.join(REPO, "results"),
                    help="results folder (default: results/)")
    ap.add_argument("--max-seconds", type=flags.nonnegative_float, help="start no new measurement after this many seconds, "
                    "then write the tables of what is measured (the next run goes on from there)")
    ap.add_argument("--tables-only", action="store_true",
                    help="measure nothing: write the tables and plots from the records already there")
    ap.add_argument("--no-progress", action="store_true")
    cluster.add_arguments(ap)
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from gridrt import backend as gbackend
    p = PROFILES[args.profile].restrict(args.scenes)
    t0 = time.perf_counter()
    deadline = None if args.max_seconds is None else time.monotonic() + args.max_seconds
    spec = None if args.tables_only else cluster.spec_from_args(args)
    with cluster.session(spec, args.backend, progress=not args.no_progress,
                         log=lambda m: print(f"tables: {m}", flush=True)) as session:
        backend = session.backend if session else gbackend.resolve(args.backend)
        info = session.platform if session else platform_info()
        store = RunStore(os.path.join(args.results, "runs"), platform_slug(info))
        print(f"tables: {p.describe()}\nplatform {platform_name(info)} -> {store.folder}; backend {backend}",
              flush=True)
        ran = 0 if args.tables_only else measure_all(
            p, backend, store, force=args.force, progress=not args.no_progress, deadline=deadline,
            log=lambda m: print(f"tables: {m}", file=sys.stderr, flush=True),
            run=session.run_jobs if session else run_jobs)
    t1 = time.perf_counter()
    written = write_all(p, args.results)
    t2 = time.perf_counter()
    print(f"tables: measured {ran} configurations in {t1 - t0:.0f} s, wrote {len(written)} files in "
          f"{t2 - t1:.0f} s under {args.results}", flush=True)
    return report_failures("tables", store)


if __name__ == "__main__":
    sys.exit(main())
