"""Frames per second of Mitsuba's ``whitted`` integrator and gridrt on the same scene and image.

    python benchmarks/bench_mitsuba.py [--scene NAME|PATH ...] [--width W] [--frames N]
                                       [--warmup K] [--backend llvm|cuda] [--variant gpu-ii]

Both renderers trace docs/whitted.md with the same rays; Mitsuba uses its own BVH (Embree on
LLVM, OptiX on CUDA), gridrt its uniform grid. Each is warmed up (kernel compilation and caches)
and then timed over N frames; the medians are printed side by side. "frame" is wall time from the
call to an (H, W, 3) numpy image; "kernels" is the device time Dr.Jit's kernel history reports.
"gridrt/Mi" is gridrt's frame rate over Mitsuba's. The two images are also compared (PSNR on
sRGB), so a fast wrong frame does not go unnoticed.
"""
from __future__ import annotations

import argparse
import gc
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import gridrt  # noqa: E402  (before drjit/mitsuba)


def _timed(fn, frames: int, warmup: int, kernel_seconds):
    """Median wall and kernel seconds of ``fn()`` over ``frames`` calls after ``warmup`` calls."""
    import drjit as dr
    for _ in range(warmup):
        img = fn()
    walls, kernels = [], []
    for _ in range(frames):
        with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
            dr.kernel_history()  # drop older entries
            t0 = time.perf_counter()
            img = fn()
            walls.append(time.perf_counter() - t0)
            kernels.append(kernel_seconds(dr.kernel_history()))
    return img, statistics.median(walls), statistics.median(kernels)


def _history_seconds(hist) -> float:
    return sum(k.get("execution_time", 0.0) for k in hist) / 1000.0


def bench(path: str, width: int | None, frames: int, warmup: int, backend: str, variant: str) -> dict:
    from gridrt.sceneio import load_scene
    from harness import metrics
    from harness import mitsuba_ref as mr
    from harness.validate import _size

    w, h = _size(path, width)
    scene = load_scene(path, width=w, height=h)

    ref = mr.Reference(scene, variant=mr.VARIANTS[backend])
    mi_img, mi_wall, mi_kern = _timed(ref.render, frames, warmup, _history_seconds)
    del ref
    gc.collect()

    r = gridrt.Renderer(scene, variant, backend=backend)
    # gridrt's render() runs with its own kernel history and keeps the figure in stats
    gr_img, gr_wall, gr_kern = _timed(r.render, frames, warmup, lambda _h: r.stats.get("kernel_seconds", 0.0))
    del r
    gc.collect()

    cmp = metrics.compare(gr_img, mi_img)
    return {"scene": os.path.splitext(os.path.basename(path))[0], "width": scene.camera.width,
            "height": scene.camera.height, "triangles": scene.num_triangles,
            "mitsuba_wall": mi_wall, "mitsuba_kernels": mi_kern, "gridrt_wall": gr_wall, "gridrt_kernels": gr_kern,
            "psnr_srgb": cmp["psnr_srgb"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", action="append", help="scene name or path (repeatable; default Bunny)")
    ap.add_argument("--width", type=int, default=640, help="image width, aspect from the scene (0: the file's)")
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--backend", choices=("llvm", "cuda"), default=None)
    ap.add_argument("--variant", default="gpu-ii", help="gridrt variant (default gpu-ii)")
    args = ap.parse_args(argv)

    from gridrt import backend as gbackend
    from harness.validate import _scene_paths

    backend = gbackend.resolve(args.backend)
    if gridrt.variants.get(args.variant).backend not in (None, backend):
        raise SystemExit(f"variant {args.variant} runs on {gridrt.variants.get(args.variant).backend} only")
    paths = _scene_paths(args.scene or ["Bunny"])
    width = None if args.width == 0 else args.width
    print(f"backend {backend}; Mitsuba whitted ({'OptiX' if backend == 'cuda' else 'Embree'}) vs gridrt "
          f"{args.variant}; median of {args.frames} frames after {args.warmup} warm-up frames", flush=True)
    head = (f"{'scene':<22} {'size':>9} {'triangles':>10} | {'Mitsuba fps':>11} {'kernels ms':>10} | "
            f"{'gridrt fps':>10} {'kernels ms':>10} | {'gridrt/Mi':>9} {'PSNR':>7}")
    rows = []
    for path in paths:
        r = bench(path, width, args.frames, args.warmup, backend, args.variant)
        rows.append(r)
        psnr = "inf" if r["psnr_srgb"] == float("inf") else f"{r['psnr_srgb']:.1f}"
        line = (f"{r['scene']:<22} {r['width']:>4}x{r['height']:<4} {r['triangles']:>10,} | "
                f"{1 / r['mitsuba_wall']:>11.2f} {1e3 * r['mitsuba_kernels']:>10.2f} | "
                f"{1 / r['gridrt_wall']:>10.2f} {1e3 * r['gridrt_kernels']:>10.2f} | "
                f"{r['mitsuba_wall'] / r['gridrt_wall']:>8.2f}x {psnr:>7}")
        if len(rows) == 1:
            print(head)
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
