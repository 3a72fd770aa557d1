"""Primary rays in 4-row strips (``gridrt.render.TILE_ROWS``) against plain row order, side by side.

    python benchmarks/bench_tiles.py [--scene Bunny Dragon ...] [--variant cpu-ii] [--backend llvm|cuda]
                                     [--scale 0.5] [--frames 9]

Two renderers per scene, one recorded with TILE_ROWS = 1 (row-major lanes), one with the default;
their frames are timed in turn. Prints median fps of each and the ratio. Same image by construction
(the frame is gathered back into pixel order), which the tests check.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main(argv=None) -> int:
    import gridrt
    from gridrt import render
    from harness.bench import scaled_scene

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", nargs="+", default=["Bunny", "Dragon", "Buddha", "Pri_V", "Alexandra"])
    ap.add_argument("--variant", default="cpu-ii")
    ap.add_argument("--backend", choices=("llvm", "cuda"))
    ap.add_argument("--scale", type=float, default=0.5)
    ap.add_argument("--frames", type=int, default=9)
    a = ap.parse_args(argv)
    backend = gridrt.backend.resolve(gridrt.variants.get(a.variant).backend or a.backend)
    default = render.TILE_ROWS
    print(f"{a.variant}: {default}-row strips against rows, on {gridrt.backend.device_name(backend)}; "
          f"medians of {a.frames}, taken in turn")
    for name in a.scene:
        scene = scaled_scene(name, a.scale)
        renderers = {}
        for rows in (1, default):
            render.TILE_ROWS = rows  # read when the frame is first traced (and frozen)
            renderers[rows] = gridrt.Renderer(scene, a.variant, backend=backend)
            renderers[rows].render()
            renderers[rows].render()
        render.TILE_ROWS = default
        secs = {rows: [] for rows in renderers}
        for _ in range(a.frames):
            for rows, r in renderers.items():
                r.render()
                secs[rows].append(r.stats["frame_seconds"])
        plain, tiled = statistics.median(secs[1]), statistics.median(secs[default])
        print(f"{name:<10} {scene.camera.width}x{scene.camera.height}: rows {1 / plain:.1f} fps, "
              f"strips {1 / tiled:.1f} fps, x{plain / tiled:.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
