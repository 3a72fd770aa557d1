"""Device grid build (gridrt.grid_device) beside the numpy build: the Dragon at 92^3, the Bunny at 80^3.

Run: .venv/bin/python benchmarks/bench_grid_device.py [--backend cuda|llvm] [--repeat 20] [--profile]

The device time is that of ``build_grid_device_arrays`` on a mesh already on the device, through
``dr.eval`` of both CSR arrays and ``dr.sync_thread``, after one warm-up build that compiles the
kernels (they are cached from then on). Each device build is checked against the numpy build
once. --profile prints, for one build, the kernels Dr.Jit launched and their device time.
Figures only, no asserts beyond that check.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import gridrt  # noqa: E402,F401  (before drjit: sets up the LLVM backend)
from gridrt import backend as gbackend  # noqa: E402
from gridrt.grid import build_grid  # noqa: E402
from gridrt.grid_device import build_grid_device, build_grid_device_arrays, upload_mesh  # noqa: E402
from gridrt.sceneio import read_obj  # noqa: E402

import drjit as dr  # noqa: E402

MESHES = Path(__file__).resolve().parents[1] / "scenes" / "meshes"
CASES = (("Dragon", "dragon.obj.gz", 92), ("Bunny", "stanford-bunny.obj.gz", 80))


def _median_ms(times: list[float]) -> str:
    return f"median {1e3 * statistics.median(times):.2f} ms (min {1e3 * min(times):.2f}, max {1e3 * max(times):.2f})"


def device_build(mesh, spec):
    """One timed build: queue it, run it, wait for the device."""
    g = build_grid_device_arrays(mesh, None, spec)
    dr.eval(g.cell_start, g.tri_index)
    dr.sync_thread()
    return g


def profile(mesh, spec) -> None:
    """Kernels of one build with their device times, from Dr.Jit's kernel history."""
    dr.sync_thread()
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.kernel_history_clear()
    t0 = time.perf_counter()
    device_build(mesh, spec)
    wall = time.perf_counter() - t0
    hist = dr.kernel_history()
    dr.set_flag(dr.JitFlag.KernelHistory, False)
    total = codegen = 0.0
    for h in hist:
        ms = float(h.get("execution_time", 0.0))
        total += ms
        codegen += float(h.get("codegen_time", 0.0))
        kind = str(h.get("type", "")).split(".")[-1]
        print(f"      {kind:<10} size {int(h.get('size', 0)):>10,}  {ms:8.3f} ms"
              f"  ops {int(h.get('operation_count', 0)):>4}")
    print(f"    {len(hist)} launches, {total:.2f} ms on the device, {codegen:.2f} ms of code generation, "
          f"{1e3 * wall:.2f} ms wall")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", choices=("cuda", "llvm"), default=None,
                    help="default: $GRIDRT_BACKEND, else cuda when there is a GPU")
    ap.add_argument("--repeat", type=int, default=20, help="timed device builds per case")
    ap.add_argument("--numpy-repeat", type=int, default=3, help="timed numpy builds per case")
    ap.add_argument("--profile", action="store_true", help="print the kernels of one build")
    args = ap.parse_args()
    backend = gbackend.resolve(args.backend)
    print(f"backend {backend}: {gbackend.device_name(backend)}; drjit {dr.__version__}")

    for name, file, spec in CASES:
        obj = read_obj(MESHES / file)
        v, f = obj.vertices, obj.faces
        times = []
        for _ in range(args.numpy_repeat):
            t0 = time.perf_counter()
            ref = build_grid(v, f, spec)
            times.append(time.perf_counter() - t0)
        np_line = _median_ms(times)

        mesh = upload_mesh(v, f, backend)
        g = build_grid_device(mesh, None, spec)          # warm-up: compiles the kernels
        same = (np.array_equal(g.cell_start, ref.cell_start) and np.array_equal(g.tri_index, ref.tri_index)
                and tuple(g.res) == tuple(ref.res))
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            dg = device_build(mesh, spec)
            times.append(time.perf_counter() - t0)
        s = ref.stats
        print(f"{name}: {len(f):,} triangles, grid {'x'.join(map(str, s.resolution))}, "
              f"{dg.candidates:,} candidate pairs, {s.references:,} references")
        print(f"    numpy build:  {np_line} of {args.numpy_repeat}")
        print(f"    device build: {_median_ms(times)} of {args.repeat}; "
              f"identical to numpy: {'yes' if same else 'NO'}")
        if args.profile:
            profile(mesh, spec)


if __name__ == "__main__":
    main()
