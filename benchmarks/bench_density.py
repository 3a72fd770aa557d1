"""The uniform grid's resolution for closest hits: 'auto' against grids of other densities, side by side.

    python benchmarks/bench_density.py [--scene Bunny Dragon Buddha] [--density 8 16 64 128]
                                       [--size 640x480] [--frames 9] [--warmup 2] [--backend llvm|cuda]
                                       [--whitted --scale 0.5]

Per scene: the camera's primary rays at --size, uploaded once, traced by ``HitQuery.run`` (its
default intersector, watertight, gathers, frozen) over the 'auto' grid and over a grid of each
``{'density': lam}`` (about lam cells per triangle; 'auto' caps meshes at
``grid.AUTO_MAX_CELLS_PER_TRIANGLE``), contenders call by call in turn
(``harness.timing.time_interleaved``). Prints each grid's resolution, cells per triangle,
references per triangle, Mrays/s from wall and kernel time, its speed over 'auto' (wall), and
whether its hits equal 'auto''s bit for bit (a grid decides which cells are visited, never a hit).
``--whitted`` also times the variant's Whitted frames (``--variant``, the paper's resolution times
``--scale``) with each grid, frame by frame in turn, and checks the images are the same.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def _spec(name: str):
    return "auto" if name == "auto" else {"density": float(name)}


def hit_rates(scene, specs, backend, protocol, size):
    """{spec: (HitQuery, wall_s, kernel_s, same hits as 'auto')} for closest hits at size (w, h)."""
    import dataclasses

    import drjit as dr

    import gridrt
    from harness.timing import kernel_timed, time_interleaved
    cam = dataclasses.replace(scene.camera, width=size[0], height=size[1])
    o, d = cam.primary_rays()
    qs = {s: gridrt.HitQuery(scene, grid=_spec(s), backend=backend) for s in specs}
    O, D = qs[specs[0]].m.TensorXf(o), qs[specs[0]].m.TensorXf(d)
    hits = {}

    def call(s):
        def run():
            h = qs[s].run(O, D)
            dr.eval(h.hit, h.t, h.tri, h.u, h.v)
            dr.sync_thread()
            hits[s] = h
        return kernel_timed(run)
    t = time_interleaved({s: call(s) for s in specs}, protocol)
    fields = ("hit", "t", "tri", "u", "v")
    same = {s: all(np.array_equal(np.asarray(getattr(hits[s], f)), np.asarray(getattr(hits["auto"], f)))
                   for f in fields) for s in specs}
    return len(o), {s: (qs[s], t[s]["wall_s"]["median"], t[s]["kernel_s"]["median"], same[s]) for s in specs}


def frame_rates(name, specs, variant, backend, protocol, scale):
    """{spec: (median frame seconds, same image as 'auto')} of the variant's Whitted frames."""
    import gridrt
    from harness.bench import scaled_scene
    from harness.timing import frame_timed, time_interleaved
    base = scaled_scene(name, scale)
    rs = {}
    for s in specs:
        r = gridrt.Renderer(gridrt.sceneio.load_scene(base.source, width=base.camera.width,
                                                      height=base.camera.height, grid=_spec(s)),
                            variant, backend=backend)
        r.render()
        rs[s] = r
    images = {}
    t = time_interleaved({s: frame_timed(r, images, s) for s, r in rs.items()}, protocol)
    return {s: (t[s]["wall_s"]["median"], bool(np.array_equal(images[s], images["auto"]))) for s in specs}


def main(argv=None) -> int:
    import gridrt
    from harness.bench import image_size
    from harness.timing import Protocol
    from gridrt.sceneio import load_scene
    from harness.scenes import find_scene

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", nargs="+", default=["Bunny", "Dragon", "Buddha"])
    ap.add_argument("--density", nargs="+", type=float, default=[8, 16, 64, 128],
                    help="cells per triangle of the grids set against 'auto'")
    ap.add_argument("--size", type=image_size, default=(640, 480), help="primary rays WxH (default 640x480)")
    ap.add_argument("--backend", choices=("llvm", "cuda"))
    ap.add_argument("--frames", type=int, default=9)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--whitted", action="store_true", help="also time Whitted frames with each grid")
    ap.add_argument("--variant", default="cpu-ii")
    ap.add_argument("--scale", type=float, default=0.5, help="resolution factor of the frames (default 0.5)")
    a = ap.parse_args(argv)
    backend = gridrt.backend.resolve(a.backend)
    protocol = Protocol(a.warmup, a.frames)
    specs = ["auto"] + [f"{x:g}" for x in a.density]
    print(f"closest hits by grid density, HitQuery.run (watertight), {a.size[0]}x{a.size[1]} primary rays, on "
          f"{gridrt.backend.device_name(backend)}; medians of {a.frames} after {a.warmup} warm-up, taken in turn")
    print(f"{'scene':<8} {'grid':>6} {'resolution':>12} {'cells/tri':>9} {'refs/tri':>8} {'Mray/s':>7} "
          f"{'kernel':>7} {'x auto':>6} {'same hits':>9}" + (f" {'fps':>6} {'x auto':>6} {'same image':>10}"
                                                              if a.whitted else ""))
    for name in a.scene:
        scene = load_scene(find_scene(name))
        rays, rates = hit_rates(scene, specs, backend, protocol, a.size)
        frames = frame_rates(name, specs, a.variant, backend, protocol, a.scale) if a.whitted else None
        for s in specs:
            q, wall, kernel, same = rates[s]
            g = q.grid
            cells = int(np.prod(g.res))
            line = (f"{name:<8} {s:>6} {'x'.join(map(str, g.res)):>12} {cells / scene.num_triangles:>9.1f} "
                    f"{len(g.tri_index) / scene.num_triangles:>8.2f} {rays / wall / 1e6:>7.1f} "
                    f"{rays / kernel / 1e6:>7.1f} {rates['auto'][1] / wall:>6.2f} {str(same):>9}")
            if frames:
                sec, same_img = frames[s]
                line += f" {1 / sec:>6.1f} {frames['auto'][0] / sec:>6.2f} {str(same_img):>10}"
            print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
