"""Frames per second of every variant on some scenes (median of repeated frames after warm-up).

    python benchmarks/bench_variants.py [--scene scenes/Pri_V.toml ...] [--backend cuda|llvm] [--frames 20]
        [--save DIR]   # also write each variant's image as DIR/<scene>-<variant>.npy
        [--general]    # also time the kernel with every effect compiled in (variant+all), in turn
        [--json PATH]  # also write the rows

Prints one line per scene and variant: whether frames replay a frozen recording, grid, median frame
ms and fps, median kernel ms, frame/kernel ratio; then the largest frame/kernel ratio.
"""
from __future__ import annotations

import argparse
import gc
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def bench(scene, variant, backend=None, frames=20, warmup=3, general=False):
    """(renderer, image, median frame s, median kernel s) of the specialised kernel, and with
    general=True the same for the all-effects one too, the two timed frame by frame in turn."""
    from gridrt import Renderer
    from harness.timing import Protocol, frame_timed, time_interleaved
    rs = {"special": Renderer(scene, variant, backend=backend)}
    if general:
        rs["general"] = Renderer(scene, variant, backend=backend, general=True)
    img = {}
    t = time_interleaved({name: frame_timed(r, img, name) for name, r in rs.items()}, Protocol(warmup, frames))
    return {name: (rs[name], img[name], t[name]["wall_s"]["median"], t[name]["kernel_s"]["median"]) for name in rs}


def main(argv=None) -> int:
    import gridrt
    from gridrt.sceneio import load_scene

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", nargs="+", default=["scenes/Pri_V.toml"], help="scene files (default: Pri_V)")
    p.add_argument("--backend", choices=("cuda", "llvm"))
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--variants", nargs="*", default=list(gridrt.variants.NAMES))
    p.add_argument("--width", type=int)
    p.add_argument("--height", type=int)
    p.add_argument("--save")
    p.add_argument("--json")
    p.add_argument("--general", action="store_true",
                   help="also time each variant with every effect compiled in (not only the scene's)")
    a = p.parse_args(argv)
    over = {k: getattr(a, k) for k in ("width", "height") if getattr(a, k)}
    backend = gridrt.backend.resolve(a.backend)
    print(f"backend {backend} ({gridrt.backend.device_name(backend)}); median of {a.frames} frames after 3")
    print(f"{'scene':<10} {'size':>9} {'variant':<11} {'backend':<7} {'frozen':<6} {'grid':<11} {'frame ms':>9} "
          f"{'fps':>8} {'kernel ms':>10} {'frame/kernel':>12}")
    rows = []
    for path in a.scene:
        scene = load_scene(path, **over)
        size = f"{scene.camera.width}x{scene.camera.height}"
        for v in a.variants:
            vb = gridrt.variants.get(v).backend or backend
            try:
                gridrt.backend.resolve(vb)
            except gridrt.backend.BackendError as e:
                print(f"{scene.name:<10} {size:>9} {v:<11} {vb:<7} left out: {str(e).split(';')[0]}", flush=True)
                continue
            runs = bench(scene, v, vb, a.frames, general=a.general)
            for name, (r, img, wall, kern) in runs.items():
                label = v if name == "special" else v + "+all"
                replays = r.recordings == 1
                rows.append({"scene": scene.name, "size": size, "variant": label, "backend": vb, "frozen": replays,
                             "grid": list(r.grid.stats.resolution), "frame_s": wall, "kernel_s": kern})
                print(f"{scene.name:<10} {size:>9} {label:<11} {vb:<7} {'yes' if replays else 'no':<6} "
                      f"{'x'.join(map(str, r.grid.stats.resolution)):<11} {wall * 1e3:>9.3f} {1 / wall:>8.1f} "
                      f"{kern * 1e3:>10.3f} {wall / kern if kern else float('nan'):>12.2f}", flush=True)
            if a.save:
                os.makedirs(a.save, exist_ok=True)
                np.save(os.path.join(a.save, f"{scene.name}-{v}.npy"), runs["special"][1])
            del runs
            gc.collect()
    ratios = [r["frame_s"] / r["kernel_s"] for r in rows if r["kernel_s"]]
    if ratios:
        worst = max(rows, key=lambda r: r["frame_s"] / r["kernel_s"] if r["kernel_s"] else 0)
        print(f"frame/kernel: median {np.median(ratios):.2f}, largest {max(ratios):.2f} "
              f"({worst['scene']} {worst['variant']}); {sum(not r['frozen'] for r in rows)} of {len(rows)} not frozen")
    if a.json:
        import json
        from harness.files import replacing
        with replacing(a.json) as f:
            json.dump({"device": gridrt.backend.device_name(backend), "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
