"""Frames per second of every variant on one scene (median of repeated frames after warm-up).

    python benchmarks/bench_variants.py [--scene scenes/Pri_V.toml] [--backend cuda|llvm] [--frames 20]
        [--save DIR]   # also write each variant's image as DIR/<scene>-<variant>.npy
        [--general]    # also time the kernel with every effect compiled in (variant+all)

Prints one line per variant: grid, median frame ms and fps, median kernel ms, frame/kernel ratio.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np


def bench(scene, variant, backend=None, frames=20, warmup=3, general=False):
    from gridrt import Renderer
    r = Renderer(scene, variant, backend=backend, general=general)
    img = None
    for _ in range(warmup):
        img = r.render()
    walls, kernels = [], []
    for _ in range(frames):
        r.render()
        walls.append(r.stats["frame_seconds"])
        kernels.append(r.stats["kernel_seconds"])
    return r, img, float(np.median(walls)), float(np.median(kernels))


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
        r, img, wall, kern = bench(scene, v, vb, a.frames)
        print(f"{v:<11} {vb:<7} {'x'.join(map(str, r.grid.stats.resolution)):<10} {wall * 1e3:>9.2f} {1 / wall:>8.1f} "
              f"{kern * 1e3:>10.2f} {wall / kern if kern else float('nan'):>12.2f}", flush=True)
        if a.general:
            rg, _, gwall, gkern = bench(scene, v, vb, a.frames, general=True)
            print(f"{v + '+all':<11} {vb:<7} {'x'.join(map(str, rg.grid.stats.resolution)):<10} {gwall * 1e3:>9.2f} "
                  f"{1 / gwall:>8.1f} {gkern * 1e3:>10.2f} {gwall / gkern if gkern else float('nan'):>12.2f}", flush=True)
        if a.save:
            os.makedirs(a.save, exist_ok=True)
            np.save(os.path.join(a.save, f"{scene.name}-{v}.npy"), img)
    return 0


if __name__ == "__main__":
    sys.exit(main())
