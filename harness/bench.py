"""``python -m harness bench``: gridrt against Mitsuba 3 on identical work, side by side in one run.

    python -m harness bench [--scene NAME ...] [--backend llvm|cuda] [--frames N] [--scale S]
                            [--variant gpu-ii] [--json PATH]

Per scene, at the paper's resolution times --scale: Whitted frames of gridrt and of Mitsuba's
``whitted`` integrator (same scene, same ray tree depth; Embree on llvm_ad_rgb, OptiX on
cuda_ad_rgb), and closest-hit Mrays/s of gridrt's ``HitQuery`` (Möller–Trumbore, gathers) and of
Mitsuba's ``ray_intersect_preliminary`` on the same primary rays, both with the rays already on
the device.
Also the frame's wall time over the sum of its kernels' times. Medians after warm-up.
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER_SCENES = ("Pri_I", "Pri_II", "Pri_III", "Pri_IV", "Pri_V", "Dist_I", "Dist_II", "Dist_III",
                "Alexandra", "Bunny", "Dragon", "Buddha")


def _median_seconds(fn, frames: int, warmup: int) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(frames):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def frames(scene, backend: str, variant: str, frames: int, warmup: int) -> dict:
    """Median frame seconds of gridrt and Mitsuba whitted, and gridrt's kernel seconds."""
    import gridrt
    from harness import metrics
    from harness import mitsuba_ref as mr

    ref = mr.Reference(scene, variant=mr.VARIANTS[backend])
    mi_img = ref.render()
    mi_wall = _median_seconds(ref.render, frames, warmup)
    del ref
    gc.collect()
    r = gridrt.Renderer(scene, variant, backend=backend)
    img = r.render()
    kernels = []

    def frame():
        r.render()
        kernels.append(r.stats["kernel_seconds"])
    gr_wall = _median_seconds(frame, frames, warmup)
    return {"gridrt_frame_s": gr_wall, "gridrt_kernel_s": statistics.median(kernels[warmup:]),
            "mitsuba_frame_s": mi_wall, "grid": list(r.grid.stats.resolution),
            "psnr_srgb_vs_mitsuba": float(metrics.psnr_srgb(img, mi_img))}


def hit_rates(scene, backend: str, frames: int, warmup: int) -> dict:
    """Closest-hit Mrays/s of gridrt and Mitsuba on the scene's primary rays, rays on the device."""
    import drjit as dr

    import gridrt
    from harness import embree_ref

    o, d = scene.camera.primary_rays()
    # HitQuery's own storage (gathers): textures are the slower storage on both machines.
    q = gridrt.HitQuery(scene, "moller", grid=scene.grid, backend=backend)
    O, D = q.device_rays(o, d)

    def gr():
        res = q.traverser.closest(O, D)
        dr.eval(res)
        dr.sync_thread()
    gr_s = _median_seconds(gr, frames, warmup)
    mref = embree_ref.MitsubaReference(scene, variant=f"{backend}_ad_rgb")
    mi_s = embree_ref.time_mrays(embree_ref.mitsuba_timer(mref, o, d, resident=True), len(o), warmup, frames).median_s
    return {"rays": len(o), "gridrt_mrays": len(o) / gr_s / 1e6, "mitsuba_mrays": len(o) / mi_s / 1e6}


def scaled_scene(name: str, scale: float = 1.0, grid: str = "auto"):
    """scenes/<name>.toml at its resolution times ``scale``; grid 'auto', 'scene' (the file's) or N."""
    from gridrt.sceneio import load_scene
    path = os.path.join(ROOT, "scenes", f"{name}.toml")
    base = load_scene(path)
    w = max(1, round(base.camera.width * scale))
    h = max(1, round(base.camera.height * scale))
    spec = None if grid == "scene" else ("auto" if grid == "auto" else int(grid))
    return load_scene(path, width=w, height=h, grid=spec)


def main(argv=None) -> int:
    import gridrt

    ap = argparse.ArgumentParser(prog="python -m harness bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", action="append", help="scene name in scenes/ (repeatable; default: the paper's)")
    ap.add_argument("--backend", choices=("llvm", "cuda"))
    ap.add_argument("--variant", default="gpu-ii")
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--scale", type=float, default=1.0, help="resolution factor (default 1: the paper's)")
    ap.add_argument("--grid", default="auto", help="grid spec for gridrt: 'auto' (default), 'scene' (the file's, "
                    "i.e. the paper's best), or N")
    ap.add_argument("--json", help="also write the rows as JSON")
    a = ap.parse_args(argv)
    backend = gridrt.backend.resolve(a.backend)
    names = a.scene or list(PAPER_SCENES)
    print(f"gridrt {a.variant} against Mitsuba 3 ({backend}_ad_rgb) on {gridrt.backend.device_name(backend)}; "
          f"median of {a.frames} after {a.warmup} warm-up")
    print(f"{'scene':<10} {'size':>9} {'grid':>12} {'gridrt fps':>10} {'Mitsuba fps':>11} {'ratio':>6} "
          f"{'gridrt Mray/s':>13} {'Mitsuba Mray/s':>14} {'ratio':>6} {'frame/kernel':>12} {'PSNR':>6}")
    rows = []
    for name in names:
        scene = scaled_scene(name, a.scale, a.grid)
        w, h = scene.camera.width, scene.camera.height
        row = {"scene": name, "width": w, "height": h, "backend": backend, "variant": a.variant}
        row.update(frames(scene, backend, a.variant, a.frames, a.warmup))
        row.update(hit_rates(scene, backend, a.frames, a.warmup))
        rows.append(row)
        fr, fm = 1 / row["gridrt_frame_s"], 1 / row["mitsuba_frame_s"]
        print(f"{name:<10} {f'{w}x{h}':>9} {'x'.join(map(str, row['grid'])):>12} {fr:>10.1f} {fm:>11.1f} "
              f"{fr / fm:>6.2f} {row['gridrt_mrays']:>13.1f} {row['mitsuba_mrays']:>14.1f} "
              f"{row['gridrt_mrays'] / row['mitsuba_mrays']:>6.2f} "
              f"{row['gridrt_frame_s'] / max(row['gridrt_kernel_s'], 1e-12):>12.2f} "
              f"{row['psnr_srgb_vs_mitsuba']:>6.1f}", flush=True)
        gc.collect()
    if a.json:
        from harness.files import replacing
        with replacing(a.json) as f:
            json.dump({"device": gridrt.backend.device_name(backend), "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
