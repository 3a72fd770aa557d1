"""Frames per second of every variant on one scene (median of repeated frames after warm-up).

    python benchmarks/bench_variants.py [--scene scenes/Pri_V.toml] [--backend cuda|llvm] [--frames 20]
        [--save DIR]   # also write each variant's image as DIR/<scene>-<variant>.npy
        [--general]    # also time the kernel with every effect compiled in (variant+all), in turn

Prints one line per variant: grid, median frame ms and fps, median kernel ms, frame/kernel ratio.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def bench(scene, variant, backend=None, frames=20, warmup=3, general=False):
    """(renderer, image, median frame s, median kernel s) of the specialised kernel, and with
    general=True the same for the all-effects one too, the two timed frame by frame in turn."""
    from gridrt import Renderer
    from harness.measure import Protocol, time_interleaved
    rs = {"special": Renderer(scene, variant, backend=backend)}
    if general:
        rs["general"] = Renderer(scene, variant, backend=backend, general=True)
    img = {}

    def frame(name):
        def run():
            img[name] = rs[name].render()
            return {"wall": rs[name].stats["frame_seconds"], "kernel": rs[name].stats["kernel_seconds"]}
        return run
    t = time_interleaved({name: frame(name) for name in rs}, Protocol(warmup, frames))
    return {name: (rs[name], img[name], t[name]["wall_s"]["median"], t[name]["kernel_s"]["median"]) for name in rs}


def main(argv=None) -> int:
    import gridrt
    from gridrt.sceneio import load_scene

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", default="scenes/Pri_V.toml")
    p.add_argument("--backend", choices=("cuda", "llvm"))
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--variants", nargs="*", default=list(gridrt.variants.NAMES))
    p.add_argument("--width", type=int)
    p.add_argument("--height", type=int)
    p.add_argument("--save")
    p.add_argument("--general", action="store_true",
                   help="also time each variant with every effect compiled in (not only the scene's)")
    a = p.parse_args(argv)
    over = {k: getattr(a, k) for k in ("width", "height") if getattr(a, k)}
    scene = load_scene(a.scene, **over)
    backend = gridrt.backend.resolve(a.backend)
    print(f"{scene.name} {scene.camera.width}x{scene.camera.height}, {scene.num_triangles:,} triangles, "
          f"backend {backend} ({gridrt.backend.device_name(backend)})")
    print(f"{'variant':<11} {'backend':<7} {'grid':<10} {'frame ms':>9} {'fps':>8} {'kernel ms':>10} {'frame/kernel':>12}")
    for v in a.variants:
        vb = gridrt.variants.get(v).backend or backend
        try:
            gridrt.backend.resolve(vb)
        except gridrt.backend.BackendError as e:
            print(f"{v:<11} {vb:<7} left out: {str(e).split(';')[0]}", flush=True)
            continue
        runs = bench(scene, v, vb, a.frames, general=a.general)
        for name, (r, img, wall, kern) in runs.items():
            label = v if name == "special" else v + "+all"
            print(f"{label:<11} {vb:<7} {'x'.join(map(str, r.grid.stats.resolution)):<10} {wall * 1e3:>9.2f} "
                  f"{1 / wall:>8.1f} {kern * 1e3:>10.2f} {wall / kern if kern else float('nan'):>12.2f}", flush=True)
        img = runs["special"][1]
        if a.save:
            os.makedirs(a.save, exist_ok=True)
            np.save(os.path.join(a.save, f"{scene.name}-{v}.npy"), img)
    return 0


if __name__ == "__main__":
    sys.exit(main())
