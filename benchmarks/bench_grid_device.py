"""Device builds (Dr.Jit) of each structure beside its numpy build: the Dragon and the Bunny, the
uniform grid at the paper's resolutions (92^3, 80^3), the two-level grid and the kd-tree at 'auto'.

Run: .venv/bin/python benchmarks/bench_grid_device.py [--backend cuda|llvm]
     [--structure uniform two-level kdtree] [--rounds 3] [--repeat 20] [--profile]

The device time is that of the structure's ``*_device_arrays`` build on a mesh already on the
device, through ``dr.eval`` of its arrays and ``dr.sync_thread``, after one warm-up build that
compiles the kernels (they are cached from then on). The numpy time is its host build from the
mesh arrays. The contenders are interleaved: each of ``--rounds`` rounds runs one numpy build,
then ``--repeat / --rounds`` device builds. Each device build is checked against the numpy build
once (every stored array equal). Besides the times: the stored MiB and references (the stats of
``Grid.stats``' sense). --profile prints, for one device build, the kernels Dr.Jit launched and
their device time. Figures only, no asserts beyond that check.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import gridrt  # noqa: E402,F401  (before drjit: sets up the LLVM backend)
from gridrt import backend as gbackend  # noqa: E402
from gridrt.grid import build_grid  # noqa: E402
from gridrt.grid_device import build_grid_device, build_grid_device_arrays, upload_mesh  # noqa: E402
from gridrt.kdtree import build_kdtree  # noqa: E402
from gridrt.kdtree_device import build_kdtree_device, build_kdtree_device_arrays  # noqa: E402
from gridrt.sceneio import read_obj  # noqa: E402
from gridrt.twolevel import build_twolevel  # noqa: E402
from gridrt.twolevel_device import build_twolevel_device, build_twolevel_device_arrays  # noqa: E402

import drjit as dr  # noqa: E402

MESHES = Path(__file__).resolve().parents[1] / "scenes" / "meshes"
CASES = (("Dragon", "dragon.obj.gz", 92), ("Bunny", "stanford-bunny.obj.gz", 80))


@dataclass(frozen=True)
class Contender:
    """One structure's two builds: ``host(v, f, spec)`` and ``device(mesh, spec)`` (the built
    object with numpy arrays), ``arrays(mesh, spec)`` (device arrays, the timed call), the device
    arrays to evaluate of its result, the stored arrays to compare, its spec per case (from the
    paper's grid size) and what its stats say of its shape."""
    host: Callable
    device: Callable
    arrays: Callable
    outputs: Callable
    stored: tuple
    spec: Callable
    shape: Callable = lambda stats: "x".join(map(str, stats.resolution))


CONTENDERS = {
    "uniform": Contender(
        host=build_grid, device=lambda mesh, spec: build_grid_device(mesh, None, spec),
        arrays=lambda mesh, spec: build_grid_device_arrays(mesh, None, spec),
        outputs=lambda g: (g.cell_start, g.tri_index),
        stored=("lo", "hi", "res", "cell_start", "tri_index"), spec=lambda paper_n: paper_n),
    "two-level": Contender(
        host=build_twolevel, device=lambda mesh, spec: build_twolevel_device(mesh, None, spec),
        arrays=lambda mesh, spec: build_twolevel_device_arrays(mesh, None, spec),
        outputs=lambda g: (g.top, g.cell_start, g.tri_index),
        stored=("lo", "hi", "res", "top", "leaf_res", "window", "spanning", "cell_start", "tri_index"),
        spec=lambda paper_n: "auto"),
    "kdtree": Contender(
        host=build_kdtree, device=lambda mesh, spec: build_kdtree_device(mesh, None, spec),
        arrays=lambda mesh, spec: build_kdtree_device_arrays(mesh, None, spec),
        outputs=lambda g: (g.node0, g.node1, g.cell_start, g.tri_index),
        stored=("lo", "hi", "nodes", "cell_start", "tri_index", "depth"), spec=lambda paper_n: "auto",
        shape=lambda stats: f"depth {stats.depth}, {stats.nodes:,} nodes"),
}


def _median_ms(times: list[float]) -> str:
    return f"median {1e3 * statistics.median(times):.2f} ms (min {1e3 * min(times):.2f}, max {1e3 * max(times):.2f})"


def device_build(c: Contender, mesh, spec):
    """One timed build: queue it, run it, wait for the device."""
    g = c.arrays(mesh, spec)
    dr.eval(*c.outputs(g))
    dr.sync_thread()
    return g


def profile(c: Contender, mesh, spec) -> None:
    """Kernels of one build with their device times, from Dr.Jit's kernel history."""
    dr.sync_thread()
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.kernel_history_clear()
    t0 = time.perf_counter()
    device_build(c, mesh, spec)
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
    ap.add_argument("--structure", nargs="+", choices=tuple(CONTENDERS), default=list(CONTENDERS))
    ap.add_argument("--rounds", type=int, default=3, help="rounds of one numpy build and its device builds")
    ap.add_argument("--repeat", type=int, default=20, help="timed device builds per case, over all rounds")
    ap.add_argument("--profile", action="store_true", help="print the kernels of one device build")
    args = ap.parse_args()
    backend = gbackend.resolve(args.backend)
    print(f"backend {backend}: {gbackend.device_name(backend)}; drjit {dr.__version__}")
    per_round = max(1, args.repeat // args.rounds)

    for name, file, paper_n in CASES:
        obj = read_obj(MESHES / file)
        v, f = obj.vertices, obj.faces
        mesh = upload_mesh(v, f, backend)
        print(f"{name}: {len(f):,} triangles")
        for sname in args.structure:
            c = CONTENDERS[sname]
            spec = c.spec(paper_n)
            ref = c.host(v, f, spec)
            got = c.device(mesh, spec)                  # warm-up: compiles the kernels
            same = all(np.array_equal(getattr(got, k), getattr(ref, k)) for k in c.stored)
            host_t, dev_t = [], []
            for _ in range(args.rounds):
                t0 = time.perf_counter()
                c.host(v, f, spec)
                host_t.append(time.perf_counter() - t0)
                for _ in range(per_round):
                    t0 = time.perf_counter()
                    device_build(c, mesh, spec)
                    dev_t.append(time.perf_counter() - t0)
            s = ref.stats
            ratio = statistics.median(host_t) / statistics.median(dev_t)
            print(f"  {sname} {c.shape(s)}: {s.references:,} references, {s.bytes / 2**20:.1f} MiB stored")
            print(f"    numpy build:  {_median_ms(host_t)} of {len(host_t)}")
            print(f"    device build: {_median_ms(dev_t)} of {len(dev_t)}; {ratio:.1f}x the numpy build's "
                  f"speed; identical to numpy: {'yes' if same else 'NO'}")
            if args.profile:
                profile(c, mesh, spec)


if __name__ == "__main__":
    main()
