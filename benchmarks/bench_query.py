"""HitQuery side by side: the default intersector (watertight) against Möller–Trumbore, and each
frozen call's wall time against its kernel time, rays already on the device.

    python benchmarks/bench_query.py [--scene Bunny Dragon ...] [--width 1280 --height 960]
                                     [--grid scene|auto|N] [--against REV] [--backend llvm|cuda]
                                     [--frames 9] [--warmup 2] [--out PATH]

Per scene: the camera's primary rays at width x height (1280 x 960: 1.2M rays), uploaded once as
a Dr.Jit (R, 3) tensor, traced by ``HitQuery.run`` (mode 'first', the scene file's grid or
``--grid``, gathers) for each intersector in turn, call by call (``harness.timing.time_interleaved``).
A call's wall time runs from ``run`` to the results being evaluated on the device (inputs checked,
the frozen kernel replayed, outputs wrapped); its kernel time is what Dr.Jit's kernel history
records for it. Prints medians, wall / kernel per intersector, the kernel's size (Dr.Jit IR
operations), watertight's speed relative to moller (wall and kernel), and the recordings each
frozen kernel made (1: every timed call replayed). ``--against REV`` adds the watertight test of
git revision REV (its ``gridrt/intersectors.py``, loaded beside this tree's) as a third contender,
``watertight@REV``, and checks that its hits equal this tree's bit for bit.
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


def register_revision(rev: str) -> str:
    """Register the watertight test of git revision ``rev`` as intersector ``watertight@rev``
    (for this process only) and return that name."""
    import importlib.util
    import subprocess
    import tempfile

    from gridrt import intersectors as isect

    src = subprocess.run(["git", "-C", ROOT, "show", f"{rev}:gridrt/intersectors.py"], check=True,
                         capture_output=True, text=True).stdout
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as f:
        f.write(src)
    spec = importlib.util.spec_from_file_location(f"intersectors_{rev}", f.name)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    os.unlink(f.name)
    name = f"watertight@{rev}"
    isect.INTERSECTORS[name] = isect.Intersector(mod.WatertightRay, mod.watertight)
    return name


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


def bench_scene(name, width, height, backend, protocol, log=print, grid="scene", against=None) -> dict:
    import drjit as dr
    import numpy as np

    import gridrt
    from harness.scenes import load
    from harness.timing import time_interleaved

    scene = load(name)
    cam = dataclasses.replace(scene.camera, width=width, height=height)
    o, d = cam.primary_rays()
    contenders = CONTENDERS + ((against,) if against else ())
    spec = scene.grid if grid == "scene" else grid
    queries = {i: gridrt.HitQuery(scene, i, grid=spec, backend=backend) for i in contenders}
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
    # One more call each, under the timed calls' flags (other flags would record anew): the size
    # of the kernel it launched (Dr.Jit IR operations) and its hits.
    hits = {}
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
        for i, q in queries.items():
            dr.kernel_history()
            hits[i] = q.run(O, D)
            dr.eval(hits[i].hit, hits[i].t, hits[i].tri, hits[i].u, hits[i].v)
            row[i]["kernel_ops"] = max(k.get("operation_count") or 0 for k in dr.kernel_history())
    if against:
        row["same_hits_as_against"] = all(
            np.array_equal(getattr(hits["watertight"], k).numpy(), getattr(hits[against], k).numpy())
            for k in ("hit", "t", "tri", "u", "v"))
    row["watertight_vs_moller_wall"] = row["moller"]["wall_s"] / row["watertight"]["wall_s"]
    row["watertight_vs_moller_kernel"] = row["moller"]["kernel_s"] / row["watertight"]["kernel_s"]
    grid_text = "x".join(map(str, row["grid"]))
    for i in contenders:
        r = row[i]
        log(f"  {scene.name:<10} {i:<11} wall {r['wall_s'] * 1e3:8.2f} ms  kernel {r['kernel_s'] * 1e3:8.2f} ms  "
            f"wall/kernel {r['wall_over_kernel']:.3f}  {r['mrays']:7.1f} Mrays/s  {r['kernel_ops']} ops  "
            f"recordings {r['recordings']}")
    log(f"  {scene.name:<10} grid {grid_text}: watertight speed / moller: {row['watertight_vs_moller_wall']:.3f}x "
        f"(wall), {row['watertight_vs_moller_kernel']:.3f}x (kernel)")
    if against:
        row["watertight_vs_against_wall"] = row[against]["wall_s"] / row["watertight"]["wall_s"]
        row["watertight_vs_against_kernel"] = row[against]["kernel_s"] / row["watertight"]["kernel_s"]
        log(f"  {scene.name:<10} watertight speed / {against}: {row['watertight_vs_against_wall']:.3f}x (wall), "
            f"{row['watertight_vs_against_kernel']:.3f}x (kernel); same hits: {row['same_hits_as_against']}")
    return row


def main(argv=None) -> int:
    import gridrt
    from harness.files import write_lines_and_json
    from gridrt.cli import grid_arg
    from harness.runs import platform_name
    from harness.timing import Protocol

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", nargs="+", default=["Bunny", "Dragon", "Buddha"])
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=960)
    ap.add_argument("--grid", default="scene", type=lambda t: t if t == "scene" else grid_arg(t),
                    help="'scene' (the scene file's grid, default), 'auto', N or NX,NY,NZ")
    ap.add_argument("--against", metavar="REV", help="also time the watertight test of this git revision")
    ap.add_argument("--backend", choices=("llvm", "cuda"))
    ap.add_argument("--frames", type=int, default=9)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--out", help="also write the printed lines to this file, and the rows as JSON beside it")
    a = ap.parse_args(argv)
    backend = gridrt.backend.resolve(a.backend)
    against = register_revision(a.against) if a.against else None
    lines = [f"HitQuery.run, mode 'first', rays on the device ({a.width}x{a.height} primary rays), grid {a.grid}, backend "
             f"{backend}, {platform_name()}; median of {a.frames} calls after {a.warmup} warm-up, contenders "
             "in turn call by call"]
    print(lines[0])
    rows = [bench_scene(s, a.width, a.height, backend, Protocol(a.warmup, a.frames),
                        log=lambda s: (print(s), lines.append(s)), grid=a.grid, against=against) for s in a.scene]
    if a.out:
        write_lines_and_json(a.out, lines, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
