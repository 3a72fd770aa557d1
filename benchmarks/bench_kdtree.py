"""kd-tree builds and traversal shapes side by side: closest hits of the primary rays against the
uniform grid and Mitsuba–Embree in one run.

    python benchmarks/bench_kdtree.py [--scene Bunny ...] [--scale 0.5] [--frames 7]
                                      [--kd NAME=JSON ...] [--no-embree] [--work-only]

Each ``--kd`` contender is a name and a JSON object: ``spec``, a ``gridrt.kdtree`` build spec
(default 'auto'), and ``node_steps``, levels a lane may descend per loop iteration (default the
backend's ``gridrt.kdtraverse.NODE_STEPS``). Per scene, at the paper's resolution times --scale:
each contender's build (seconds, nodes, references per triangle, MiB), its work per primary ray
(triangles tested, loop iterations, as ``count_work.py`` counts them), and closest-hit Mrays/s of
its frozen kernel with the rays on the device, every contender timed call by call in turn
(``harness.timing.time_interleaved``), with the ratios to Embree and to the uniform grid; and how
many rays' hits differ from the uniform grid's (triangle or t; ties between equal-t triangles may).
--work-only stops after the builds and the work counts (they do not depend on the machine's load).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

def _contender(text: str) -> tuple[str, dict]:
    name, _, body = text.partition("=")
    try:
        cfg = json.loads(body) if body else {}
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"--kd {text!r}: not JSON after NAME= ({e})") from None
    if not name or not isinstance(cfg, dict) or set(cfg) - {"spec", "node_steps"}:
        raise argparse.ArgumentTypeError(f"--kd {text!r}: use NAME={{\"spec\": ..., \"node_steps\": n}}")
    return name, cfg


def _differing(a, b) -> int:
    """Rays whose closest hits (valid, t, tri as numpy) differ: hit or not, triangle, or t."""
    import numpy as np
    (v0, t0, tri0), (v1, t1, tri1) = a, b
    return int(((v0 != v1) | (v0 & ((tri0 != tri1) | ~np.isclose(t0, t1, rtol=1e-6)))).sum())


def main(argv=None) -> int:
    import drjit as dr

    import gridrt
    from harness import embree_ref
    from harness.bench import scaled_scene
    from harness.timing import Protocol, time_interleaved, wall_timed

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", nargs="+", default=["Bunny", "stress_teapot_stadium"])
    ap.add_argument("--scale", type=float, default=0.5)
    ap.add_argument("--frames", type=int, default=7)
    # the default tree against gridrt.kdtree.DEEP
    ap.add_argument("--kd", nargs="+", type=_contender, default=[("auto", {}), ("deep", {"spec": gridrt.kdtree.DEEP})])
    ap.add_argument("--no-embree", action="store_true")
    ap.add_argument("--work-only", action="store_true", help="builds and work per ray, no timing")
    a = ap.parse_args(argv)
    print(f"{gridrt.backend.device_name('llvm')}; scale {a.scale}, median of {a.frames}, in turn", flush=True)
    for name in a.scene:
        scene = scaled_scene(name, a.scale)
        o, d = scene.camera.primary_rays()
        calls, hits, keep = {}, {}, []

        def add(label, q, node_steps=None):
            O, D = q.device_rays(o, d)

            def trace(storage, accel, O, D):
                tr = q.structure.traverser(storage, accel, q.grid, q.types, None, q.traverser.name, None, None)
                if node_steps is not None:
                    tr.node_steps = int(node_steps)
                return tr.closest(O, D)
            frozen = dr.freeze(trace)
            first = frozen(q.storage, q.accel, O, D)
            hits[label] = (first.valid.numpy(), first.t.numpy(), first.tri.numpy())
            calls[label] = wall_timed(lambda: (dr.eval(frozen(q.storage, q.accel, O, D)), dr.sync_thread()))
            keep.append((q, O, D, frozen))
            return O, D

        add("uniform", gridrt.HitQuery(scene, "moller", grid="auto", backend="llvm"))
        print(f"{name}: {scene.num_triangles:,} triangles, {len(o):,} rays", flush=True)
        for label, cfg in a.kd:
            t0 = time.perf_counter()
            q = gridrt.HitQuery(scene, "moller", grid=cfg.get("spec", "auto"), backend="llvm", structure="kdtree")
            build = time.perf_counter() - t0
            O, D = add(label, q, cfg.get("node_steps"))
            tr = q.traverser
            if cfg.get("node_steps") is not None:
                tr.node_steps = int(cfg["node_steps"])
            _, work = tr.closest(O, D, count=True)
            iters = work.iterations.numpy()
            inside = iters > 0
            st = q.grid.stats
            print(f"  {label:<10} build {build:6.2f} s, depth {st.depth}, {st.nodes:,} nodes, "
                  f"{st.references / scene.num_triangles:.2f} references a triangle, {st.mean_per_leaf:.1f} a leaf, "
                  f"{st.bytes / 2**20:.1f} MiB; {work.tested.numpy()[inside].mean():.1f} tests and "
                  f"{iters[inside].mean():.1f} iterations a ray in the box; hits differing from the uniform grid's: "
                  f"{_differing(hits['uniform'], hits[label])}", flush=True)
        if a.work_only:
            continue
        if not a.no_embree:
            mref = embree_ref.MitsubaReference(scene, variant="llvm_ad_rgb")
            keep.append(mref)
            calls["Embree"] = wall_timed(embree_ref.mitsuba_timer(mref, o, d, resident=True))
        timed = time_interleaved(calls, Protocol(2, a.frames))
        for label, r in timed.items():
            med = r["wall_s"]["median"]
            line = f"  {label:<10} {len(o) / med / 1e6:7.2f} Mrays/s"
            if "Embree" in timed:
                line += f"  {timed['Embree']['wall_s']['median'] / med:6.3f}x Embree"
            line += f"  {timed['uniform']['wall_s']['median'] / med:7.3f}x uniform"
            print(line, flush=True)
        del keep, calls
    return 0


if __name__ == "__main__":
    sys.exit(main())
