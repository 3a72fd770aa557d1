"""The ray list's forms side by side in one run: one kernel, compacted, binned, compacted and binned.

    python benchmarks/bench_wavefront.py [--scene Pri_V Dist_I ...] [--variant cpu-ii]
                                         [--backend llvm|cuda] [--scale 0.5] [--frames 9]

Per scene, at the paper's resolution times --scale (grid auto): Whitted frames of
``Renderer(compact=..., bin_rays=...)`` in four forms, frame by frame in turn
(``harness.timing.time_interleaved``): ``one`` (the symbolic loop over bounces in one kernel),
``compact`` (a wavefront of compacted shadow and secondary rays), ``bin`` (a wavefront whose
bounces are ordered by origin cell and direction octant, ``gridrt.whitted.RayBins``) and
``compact+bin``. On LLVM the last one cannot be frozen (``Renderer`` says why) and is traced anew
each frame, so only its kernel time compares with the others'. Prints each form's median frame and
kernel milliseconds, their speed relative to ``one``, and whether every image equals ``one``'s
bit for bit.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

FORMS = {"one": (False, False), "compact": (True, False), "bin": (False, True), "compact+bin": (True, True)}
"""name -> (compact, bin_rays)."""


def bench_scene(scene, variant, backend, protocol) -> dict:
    from gridrt import Renderer
    from harness.timing import frame_timed, time_interleaved

    renderers = {}
    for name, (compact, bins) in FORMS.items():
        frozen = not (compact and bins and backend == "llvm")
        renderers[name] = Renderer(scene, variant, backend=backend, compact=compact, bin_rays=bins, freeze=frozen)
    images = {}
    t = time_interleaved({name: frame_timed(r, images, name) for name, r in renderers.items()}, protocol)
    row = {"scene": scene.name, "size": [scene.camera.width, scene.camera.height],
           "rays": {k: int(v) for k, v in renderers["one"].count_rays().items()}}
    for name, r in renderers.items():
        row[name] = {"frame_s": t[name]["wall_s"]["median"], "kernel_s": t[name]["kernel_s"]["median"],
                     "frozen": r.frozen, "same_image": bool(np.array_equal(images[name], images["one"]))}
    return row


def main(argv=None) -> int:
    import gridrt
    from harness.files import write_lines_and_json
    from harness.bench import scaled_scene
    from harness.runs import platform_name
    from harness.timing import Protocol

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", nargs="+", default=["Pri_V", "Dist_I", "Alexandra", "Bunny", "Dragon", "Buddha"])
    ap.add_argument("--variant", default="cpu-ii")
    ap.add_argument("--backend", choices=("llvm", "cuda"))
    ap.add_argument("--scale", type=float, default=0.5, help="resolution factor (default 0.5)")
    ap.add_argument("--frames", type=int, default=9)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--out", help="also write the printed lines to this file, and the rows as JSON beside it")
    a = ap.parse_args(argv)
    backend = gridrt.backend.resolve(gridrt.variants.get(a.variant).backend or a.backend)
    lines = [f"Whitted frames of {a.variant} in four forms of the ray list, grid auto, {platform_name()}, backend "
             f"{backend}; median of {a.frames} after {a.warmup} warm-up, forms frame by frame in turn. "
             "frame/kernel ms; x: speed over 'one' (frame | kernel); same: image equals 'one's bit for bit"]
    head = f"{'scene':<10} {'size':>9} {'bounce/prim':>11}" + "".join(
        f" {name + ' ms':>20} {'x':>11}" for name in FORMS) + f" {'same':>5}"
    rows = []
    for line in lines + [head]:
        print(line)
    lines.append(head)
    for name in a.scene:
        scene = scaled_scene(name, a.scale, "auto")
        row = bench_scene(scene, a.variant, backend, Protocol(a.warmup, a.frames))
        rows.append(row)
        one = row["one"]
        rays = row["rays"]
        bounce = (rays.get("reflection", 0) + rays.get("refraction", 0)) / rays["primary"]
        cells = []
        for form in FORMS:
            r = row[form]
            frame = f"{r['frame_s'] * 1e3:.2f}" + ("" if r["frozen"] else "*")
            cells.append(f" {frame + ' / ' + format(r['kernel_s'] * 1e3, '.2f'):>20} "
                         f"{one['frame_s'] / r['frame_s']:>5.2f}|{one['kernel_s'] / r['kernel_s']:<5.2f}")
        same = all(row[f]["same_image"] for f in FORMS)
        line = f"{scene.name:<10} {'x'.join(map(str, row['size'])):>9} {bounce:>11.3f}" + "".join(cells) + f" {str(same):>5}"
        print(line, flush=True)
        lines.append(line)
    note = "* traced anew each frame (not frozen): compare its kernel time only"
    print(note)
    lines.append(note)
    if a.out:
        write_lines_and_json(a.out, lines, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
