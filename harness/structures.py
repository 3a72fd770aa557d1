"""``python -m harness structures``: the acceleration structures side by side, with Mitsuba's BVH.

    python -m harness structures [--scene NAME ...] [--structure uniform two-level kdtree] [--backend llvm|cuda]
                                 [--variant cpu-ii] [--scale 0.5] [--frames 5] [--warmup 2] [--results DIR]

Per scene (default: the paper's twelve and the stress scenes), per structure of
``gridrt.structures`` (built with its 'auto' spec): build ms (the numpy build, as the Renderer
times it), MiB (the structure as stored, ``stats.bytes``: a grid's cell offsets and references, a
kd-tree's nodes, leaf offsets and references), closest-hit Mrays/s of ``HitQuery`` (Möller–Trumbore,
gathers) on the primary rays with the rays on the device, its kernel frozen (replayed, not traced
anew each call), and Whitted fps of ``Renderer`` (frozen frames); beside them Mitsuba 3's ``ray_intersect_preliminary`` Mrays/s and frozen ``whitted`` fps
(Embree on llvm_ad_rgb, OptiX on cuda_ad_rgb) on the same rays and scene. All contenders of a
scene take turns call by call (``timing.time_interleaved``): the frames in one round, the hits in
another, so the ratios hold on a loaded machine.

Writes ``<results>/tables/structures.<platform>.<backend>.{md,csv}`` and the plot of fps against
build time ``<results>/plots/structures.<platform>.<backend>.png``.
"""
from __future__ import annotations

import gc
import os
import sys
import time

from . import paper
from .bench import scaled_scene
from .runs import REPO, platform_name, platform_slug
from .timing import Protocol, time_interleaved

STRESS_SCENES = ("stress_teapot_stadium", "stress_thin", "stress_million")
COLUMNS = ["scene", "structure", "build_ms", "MiB", "Mrays/s", "x Mitsuba rays", "fps", "x Mitsuba fps"]
MITSUBA = "Mitsuba"


def _wall(fn):
    """fn as a ``time_interleaved`` contender: {'wall': seconds of one call, 'kernel': None}."""
    def timed():
        t0 = time.perf_counter()
        fn()
        return {"wall": time.perf_counter() - t0, "kernel": None}
    return timed


def measure_scene(scene, structures, backend: str, variant: str, protocol: Protocol) -> dict:
    """{structure or 'Mitsuba': {build_s, bytes, mrays, fps}} of one scene, every contender in turn."""
    import drjit as dr

    import gridrt
    from harness import embree_ref
    from harness import mitsuba_ref as mr

    o, d = scene.camera.primary_rays()
    out = {}
    frames, hits, keep = {}, {}, []
    for name in structures:
        spec = gridrt.structures.get(name).scene_spec("auto")
        r = gridrt.Renderer(scene, variant, backend=backend, grid=spec, structure=name)
        q = gridrt.HitQuery(scene, "moller", grid=spec, backend=backend, structure=name)
        O, D = q.device_rays(o, d)
        keep.append((r, q, O, D))
        out[name] = {"build_s": r.stats["grid_seconds"], "bytes": int(r.grid.stats.bytes),
                     "stats": r.grid.stats.as_dict()}

        def frame(r=r):
            t0 = time.perf_counter()
            r.render()
            return {"wall": time.perf_counter() - t0, "kernel": r.stats["kernel_seconds"]}

        def trace(storage, accel, O, D, q=q):
            tr = q.structure.traverser(storage, accel, q.grid, q.types, None, q.traverser.name, None, None)
            return tr.closest(O, D)
        frozen = dr.freeze(trace)

        def closest(q=q, O=O, D=D, frozen=frozen):
            dr.eval(frozen(q.storage, q.accel, O, D))
            dr.sync_thread()
        frames[name], hits[name] = frame, _wall(closest)
    ref = mr.Reference(scene, variant=mr.MITSUBA_VARIANTS[backend])
    ref.render(frozen=True)
    frames[MITSUBA] = _wall(lambda: ref.render(frozen=True))
    mref = embree_ref.MitsubaReference(scene, variant=f"{backend}_ad_rgb")
    hits[MITSUBA] = _wall(embree_ref.mitsuba_timer(mref, o, d, resident=True))
    out[MITSUBA] = {"build_s": None, "bytes": None}
    timed_frames = time_interleaved(frames, protocol)
    timed_hits = time_interleaved(hits, protocol)
    for name in out:
        out[name]["fps"] = timed_frames[name]["fps"]
        out[name]["mrays"] = len(o) / timed_hits[name]["wall_s"]["median"] / 1e6
    del keep, ref, mref
    gc.collect()
    return out


def rows_of(scene_name: str, figures: dict) -> list[list]:
    """Table rows of one scene: one per structure, then Mitsuba's, ratios to Mitsuba's."""
    mi = figures[MITSUBA]
    rows = []
    for name, f in figures.items():
        build = None if f["build_s"] is None else f["build_s"] * 1e3
        mib = None if f["bytes"] is None else f["bytes"] / 2**20
        rows.append([scene_name, name, build, mib, f["mrays"], f["mrays"] / mi["mrays"], f["fps"], f["fps"] / mi["fps"]])
    return rows


def write_outputs(rows: list[list], folder: str, tag: str, title: str, notes: list[str]) -> list[str]:
    """The table (md, csv) and the plot of fps against build time; returns the paths."""
    from .plots import fps_vs_build
    from .tablefile import Table, write_table
    paths = write_table(Table(f"structures.{tag}", title, COLUMNS, rows, notes), os.path.join(folder, "tables"))
    points = {}
    for scene, name, build, _, _, _, fps, _ in rows:
        if build is not None:
            points.setdefault(name, []).append((scene, build, fps))
    paths.append(fps_vs_build(points, os.path.join(folder, "plots", f"structures.{tag}.png"), title))
    return paths


def main(argv=None) -> int:
    import gridrt

    from . import flags
    ap = flags.Parser(prog="python -m harness structures", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", nargs="+", type=flags.scene_in_scenes, default=list(paper.scene_names()) + list(STRESS_SCENES))
    ap.add_argument("--structure", nargs="+", choices=gridrt.structures.NAMES, default=list(gridrt.structures.NAMES))
    ap.add_argument("--backend", choices=("llvm", "cuda"))
    ap.add_argument("--variant", choices=gridrt.variants.NAMES, help="default: cpu-ii on llvm, gpu on cuda "
                    "(gathers, frozen)")
    ap.add_argument("--scale", type=flags.positive_float, default=0.5, help="resolution factor (default 0.5)")
    ap.add_argument("--frames", type=flags.positive_int, default=5, help="timed frames")
    ap.add_argument("--warmup", type=flags.positive_int, default=2, help="untimed frames (at least 1: it compiles)")
    ap.add_argument("--results", type=flags.directory, default=os.path.join(REPO, "results"))
    a = ap.parse_args(argv)
    backend = gridrt.backend.resolve(a.backend)
    variant = a.variant or ("cpu-ii" if backend == "llvm" else "gpu")
    protocol = Protocol(a.warmup, a.frames)
    device = gridrt.backend.device_name(backend)
    print(f"structures {' '.join(a.structure)} and Mitsuba 3 ({backend}_ad_rgb) on {device}; {variant}, "
          f"scale {a.scale}, median of {a.frames} after {a.warmup} warm-up, in turn", flush=True)
    rows = []
    t0 = time.perf_counter()
    command = "python -m harness structures " + " ".join(argv if argv is not None else sys.argv[1:])
    tag = f"{platform_slug()}.{backend}"
    for name in a.scene:
        scene = scaled_scene(name, a.scale)
        figs = measure_scene(scene, a.structure, backend, variant, protocol)
        for r in rows_of(name, figs):
            rows.append(r)
            print(" | ".join(f"{v:.3g}" if isinstance(v, float) else str(v) for v in r), flush=True)
        # written after every scene: a run cut short keeps what it measured
        notes = [f"`{command.strip()}` ({time.perf_counter() - t0:.0f} s). {device}, {variant} ({backend}), "
                 f"images at {a.scale} x the paper's resolution. build_ms: the structure's numpy build; MiB: the "
                 "structure as stored; Mrays/s: closest hits of the primary rays, rays on the device, gridrt's "
                 "kernel frozen (Mitsuba: ray_intersect_preliminary, called from Python each time); fps: Whitted frames (Mitsuba: its whitted integrator, frozen). "
                 "Every contender of a scene timed in turn, medians; x Mitsuba: same-run ratios."]
        paths = write_outputs(rows, a.results, tag, f"Acceleration structures — {platform_name()} ({backend})", notes)
    for p in paths if rows else []:
        print("wrote", os.path.relpath(p, a.results), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
