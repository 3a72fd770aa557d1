"""HitQuery side by side: the default intersector (watertight) against Möller–Trumbore, and each
frozen call's wall time against its kernel time, rays already on the device.

    python benchmarks/bench_query.py [--scene Bunny Dragon ...] [--width 1280 --height 960]
                                     [--backend llvm|cuda] [--frames 9] [--warmup 2] [--out PATH]

Per scene: the camera's primary rays at width x height (1280 x 960: 1.2M rays), uploaded once as
a Dr.Jit (R, 3) tensor, traced by ``HitQuery.run`` (mode 'first', the scene file's grid, gathers)
for each intersector in turn, call by call (``harness.measure.time_interleaved``). A call's wall
time runs from ``run`` to the results being evaluated on the device (inputs checked, the frozen
kernel replayed, outputs wrapped); its kernel time is what Dr.Jit's kernel history records for
it. Prints medians, wall / kernel per intersector, watertight's speed relative to moller (wall
and kernel), and the recordings each frozen kernel made (1: every timed call replayed).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

CONTENDERS = ("moller", "watertight")


def _timed_call(q, O, D):
    import drjit as dr

    def call():
        with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
            dr.kernel_history()
            t0 = time.perf_counter()
            h = q.run(O, D)
            dr.eval(h.hit, h.t, h.tri, h.u, h.v)
            dr.sync_thread()
            wall = time.perf_counter() - t0
            hist = dr.kernel_history()
        return {"wall": wall, "kernel": sum(k.get("execution_time", 0.0) for k in hist) / 1000.0}
    return call


def bench_scene(name, width, height, backend, protocol, log=print) -> dict:
    import drjit as dr

    import gridrt
    from harness.scenes import load
    from harness.timing import time_interleaved

    scene = load(name)
    cam = dataclasses.replace(scene.camera, width=width, height=height)
    o, d = cam.primary_rays()
    queries = {i: gridrt.HitQuery(scene, i, grid=scene.grid, backend=backend) for i in CONTENDERS}
    m = queries[CONTENDERS[0]].m
    O, D = m.TensorXf(o), m.TensorXf(d)
    dr.make_opaque(O, D)
    res = time_interleaved({i: _timed_call(q, O, D) for i, q in queries.items()}, protocol)
    row = {"scene": scene.name, "rays": len(o), "grid": list(queries["moller"].grid.stats.resolution)}
    for i, r in res.items():
        wall, kernel = r["wall_s"]["median"], r["kernel_s"]["median"]
        row[i] = {"wall_s": wall, "kernel_s": kernel, "wall_over_kernel": wall / kernel,
                  "mrays": len(o) / wall / 1e6, "recordings": queries[i]._kernel.n_recordings
                  if queries[i].frozen else None}
    row["watertight_vs_moller_wall"] = row["moller"]["wall_s"] / row["watertight"]["wall_s"]
    row["watertight_vs_moller_kernel"] = row["moller"]["kernel_s"] / row["watertight"]["kernel_s"]
    for i in CONTENDERS:
        r = row[i]
        log(f"  {scene.name:<10} {i:<11} wall {r['wall_s'] * 1e3:8.2f} ms  kernel {r['kernel_s'] * 1e3:8.2f} ms  "
            f"wall/kernel {r['wall_over_kernel']:.3f}  {r['mrays']:7.1f} Mrays/s  recordings {r['recordings']}")
    log(f"  {scene.name:<10} watertight speed / moller: {row['watertight_vs_moller_wall']:.3f}x (wall), "
        f"{row['watertight_vs_moller_kernel']:.3f}x (kernel)")
    return row


def main(argv=None) -> int:
    import json

    import gridrt
    from harness.runs import platform_name
    from harness.timing import Protocol

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", nargs="+", default=["Bunny", "Dragon", "Buddha"])
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=960)
    ap.add_argument("--backend", choices=("llvm", "cuda"))
    ap.add_argument("--frames", type=int, default=9)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--out", help="also write the printed lines to this file, and the rows as JSON beside it")
    a = ap.parse_args(argv)
    backend = gridrt.backend.resolve(a.backend)
    lines = [f"HitQuery.run, mode 'first', rays on the device ({a.width}x{a.height} primary rays), backend "
             f"{backend}, {platform_name()}; median of {a.frames} calls after {a.warmup} warm-up, contenders "
             "in turn call by call"]
    print(lines[0])
    rows = [bench_scene(s, a.width, a.height, backend, Protocol(a.warmup, a.frames),
                        log=lambda s: (print(s), lines.append(s))) for s in a.scene]
    if a.out:
        with open(a.out, "w") as f:
            f.write("\n".join(lines) + "\n")
        with open(os.path.splitext(a.out)[0] + ".json", "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
