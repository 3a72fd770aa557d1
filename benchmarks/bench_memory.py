"""gridrt.memory's estimate of a frame against the peak resident memory the frame really took.

    python benchmarks/bench_memory.py [--backend llvm]

Each configuration runs in a fresh process (peak resident memory is per process): it loads the
scene, builds a Renderer and renders one frame; the figure is the growth of the peak from after
the scene load. Prints scene, size, grid, measured MiB, estimated MiB and their ratio (the
estimate is meant to be at or above 1.0x the measurement, and not far above).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

PROBE = r"""
import json, sys
import gridrt
from gridrt.sceneio import load_scene

def peak():  # VmHWM, not ru_maxrss: that one carries the parent's peak across exec
    with open("/proc/self/status") as f:
        return next(int(l.split()[1]) * 1024 for l in f if l.startswith("VmHWM:"))

path, w, h, grid, spp, backend = sys.argv[1:7]
scene = load_scene(path, width=int(w), height=int(h))
grid = "auto" if grid == "auto" else tuple(int(x) for x in grid.split(","))
before = peak()
r = gridrt.Renderer(scene, "gpu-ii", backend=backend, grid=grid, spp=int(spp))
r.render()
print(json.dumps({"used": peak() - before, "estimate": r.memory.total()}))
"""

CONFIGS = [("Pri_I", 64, 48, "800,800,60", 1), ("Pri_I", 64, 48, "400,400,60", 1), ("Pri_I", 2048, 2048, "2,2,2", 1),
           ("Pri_I", 1024, 1024, "2,2,2", 2), ("Alexandra", 2048, 2048, "6,6,6", 1),
           ("tree_glass", 2048, 2048, "auto", 1), ("Bunny", 1024, 1024, "80,80,80", 1)]


def measure(scene: str, width: int, height: int, grid: str, spp: int = 1, backend: str = "llvm") -> dict:
    """{'used': peak bytes of building and rendering, 'estimate': Renderer.memory.total()}."""
    path = os.path.join(REPO, "scenes", scene + ".toml")
    out = subprocess.run([sys.executable, "-c", PROBE, path, str(width), str(height), grid, str(spp), backend],
                         capture_output=True, text=True, cwd=REPO, timeout=900)
    if out.returncode != 0:
        raise RuntimeError(out.stderr.strip().splitlines()[-1] if out.stderr.strip() else f"exit {out.returncode}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--backend", choices=("llvm", "cuda"), default="llvm")
    a = ap.parse_args(argv)
    print(f"{'scene':<11} {'size':>10} {'spp':>3} {'grid':>11} {'measured MiB':>12} {'estimate MiB':>12} {'ratio':>6}")
    for scene, w, h, grid, spp in CONFIGS:
        m = measure(scene, w, h, grid, spp, a.backend)
        print(f"{scene:<11} {f'{w}x{h}':>10} {spp:>3} {grid:>11} {m['used'] / 2**20:>12.0f} "
              f"{m['estimate'] / 2**20:>12.0f} {m['estimate'] / m['used']:>6.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
