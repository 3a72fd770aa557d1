"""Can this Dr.Jit freeze a frame that reads CUDA hardware textures? Run on the GPU machine:

    python tools/probe_texture_freeze.py [--scene Pri_V] [--frames 20]

Renders the texture variant gpu-ii traced anew every frame (the default on CUDA) and, in a child
process (a failed replay aborts the process), frozen with ``gridrt.render.FREEZE_CUDA_TEXTURES``
on. Prints whether the frozen frames match the traced ones bit for bit, and both frame and kernel
times (medians).
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def frames(scene_name: str, n: int, frozen: bool, save: str | None = None) -> str:
    import gridrt
    from gridrt import render
    from gridrt.sceneio import load_scene
    render.FREEZE_CUDA_TEXTURES = frozen
    scene = load_scene(os.path.join(ROOT, "scenes", f"{scene_name}.toml"))
    r = gridrt.Renderer(scene, "gpu-ii", backend="cuda")
    img = [r.render() for _ in range(3)][-1]
    walls, kernels = [], []
    for _ in range(n):
        r.render()
        walls.append(r.stats["frame_seconds"])
        kernels.append(r.stats["kernel_seconds"])
    if save:
        np.save(save, img)
    return (f"{'frozen' if r.frozen else 'traced'}: frame {1e3 * statistics.median(walls):.2f} ms, "
            f"kernels {1e3 * statistics.median(kernels):.2f} ms")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="Pri_V")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        print(frames(a.scene, a.frames, True, a.child), flush=True)
        return 0
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        traced, frozen = os.path.join(tmp, "traced.npy"), os.path.join(tmp, "frozen.npy")
        print(frames(a.scene, a.frames, False, traced), flush=True)
        child = subprocess.run([sys.executable, __file__, "--scene", a.scene, "--frames", str(a.frames),
                                "--child", frozen], capture_output=True, text=True)
        if child.returncode != 0:
            print(f"frozen: the child process failed (status {child.returncode}):\n{child.stderr[-2000:]}")
            return 1
        print(child.stdout.strip())
        same = np.array_equal(np.load(traced), np.load(frozen))
        print(f"frozen frames match the traced ones bit for bit: {same}")
        return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
