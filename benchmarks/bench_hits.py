"""Closest-hit throughput: gridrt beside Embree (embreex) and Mitsuba 3 on identical rays.

Run: .venv/bin/python benchmarks/bench_hits.py [--scenes Bunny Dragon] [--width 640 --height 480]
                                               [--intersector moller|classic|watertight|all]
                                               [--grid scene 80 auto ...] [--skip on|off|both]
                                               [--backend llvm|cuda] [--repeats 7] [--json PATH]

For each scene: its camera's primary rays at width x height (the camera's vertical field of view
kept), traced by every engine in the same process, one after the other, on the same numpy arrays:

* gridrt ``HitQuery.run`` (numpy in, Hits out; all cores of the backend);
* Embree through embreex in robust mode (numpy in and out; embreex traces on one thread);
* Mitsuba's ``ray_intersect_preliminary`` on llvm_ad_rgb (cuda_ad_rgb with --backend cuda):
  numpy in and out like the others, and with the rays already on the device (the query alone).

Each figure is the median Mrays/s of ``repeats`` calls after one warm-up call; scene loading and
every engine's acceleration-structure build are excluded, and gridrt's grid build is reported on
its own (median of three builds). Figures only, no asserts.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import gridrt  # noqa: E402  (before mitsuba: sets DRJIT_LIBLLVM_PATH)
from gridrt import HitQuery  # noqa: E402
from gridrt.grid import build_grid  # noqa: E402
from gridrt.intersectors import NAMES as INTERSECTORS  # noqa: E402
from gridrt.sceneio import load_scene  # noqa: E402
from harness import embree_ref  # noqa: E402
from harness.hits import hit_agreement  # noqa: E402
from harness.scenes import find_scene  # noqa: E402
from harness.timing import Protocol, time_calls  # noqa: E402



def bench_scene(name: str, width: int, height: int, intersectors, backend: str, repeats: int, log=print,
                grids=("scene",), skips=(None,)) -> list[dict]:
    """One row per engine for the scene's primary rays; see the module docstring."""
    path = find_scene(name)
    scene = load_scene(path)
    cam = dataclasses.replace(scene.camera, width=width, height=height)
    o, d = cam.primary_rays()
    n = len(o)
    rows = []
    log(f"\n{scene.name}: {scene.num_triangles:,} triangles, {width}x{height} primary rays ({n:,}), grid {scene.grid!r}")

    ref = None
    embree_rate = None
    try:
        emb = embree_ref.EmbreeReference(scene)
    except ImportError as e:
        log(f"  embree left out: {e}")
    else:
        ref = emb.intersect(o, d)
        t = embree_ref.time_mrays(embree_ref.embree_timer(emb, o, d), n, 1, repeats)
        embree_rate = t.mrays
        rows.append({"scene": scene.name, "engine": "embree (robust, 1 thread)", "mrays": t.mrays,
                     "timing": t.as_dict(), "hit_fraction": float(ref.hit.mean())})

    variant = "cuda_ad_rgb" if backend == "cuda" else "llvm_ad_rgb"
    mitsuba_rate = None
    why = embree_ref.mitsuba_available(variant)
    if why is None:
        mref = embree_ref.MitsubaReference(scene, variant)
        mh = mref.intersect(o, d)
        for resident in (False, True):
            t = embree_ref.time_mrays(embree_ref.mitsuba_timer(mref, o, d, resident=resident), n, 1, repeats)
            label = f"mitsuba {variant}" + (" (rays on device)" if resident else "")
            row = {"scene": scene.name, "engine": label, "mrays": t.mrays, "timing": t.as_dict()}
            if ref is not None:
                row["agreement_with_embree"] = hit_agreement(mh, ref)
            rows.append(row)
            if not resident:
                mitsuba_rate = t.mrays
    else:
        log(f"  mitsuba left out: {why}")

    for grid_spec in grids:
        grid = scene.grid if grid_spec == "scene" else grid_spec
        build = time_calls(lambda: build_grid(scene.vertices, scene.faces, grid), Protocol(1, 3))[0]["wall_s"]["median"]
        for name_i in intersectors:
            for skip in skips:
                t0 = time.perf_counter()
                q = HitQuery(scene, intersector=name_i, grid=grid, backend=backend, skip_empty=skip)
                setup = time.perf_counter() - t0
                h = q.run(o, d)
                t = embree_ref.time_mrays(lambda: q.run(o, d), n, 1, repeats)
                res = "x".join(map(str, q.grid.stats.resolution))
                skip_label = "" if skip is None else f", skip {'on' if skip else 'off'}"
                row = {"scene": scene.name, "engine": f"gridrt {name_i} ({backend}, {res}{skip_label})",
                       "mrays": t.mrays, "timing": t.as_dict(), "grid": res, "skip_empty": q.traverser.skip_empty,
                       "grid_build_s": build, "query_setup_s": setup,
                       "vs_embree": t.mrays / embree_rate if embree_rate else None,
                       "vs_mitsuba": t.mrays / mitsuba_rate if mitsuba_rate else None}
                if ref is not None:
                    row["agreement_with_embree"] = hit_agreement(h, ref)
                rows.append(row)

    for r in rows:
        extra = ""
        if r.get("vs_embree") is not None or r.get("vs_mitsuba") is not None:
            extra = "  x{:.2f} of Embree, x{:.2f} of Mitsuba".format(r.get("vs_embree") or float("nan"),
                                                                      r.get("vs_mitsuba") or float("nan"))
        if "grid_build_s" in r:
            extra += f"  (grid build {r['grid_build_s']:.3f} s, query setup {r['query_setup_s']:.3f} s)"
        a = r.get("agreement_with_embree")
        if a is not None:
            extra += f"  [hits vs Embree {100 * a['hit_agree']:.3f}%, tri {100 * a['tri_agree']:.3f}%]"
        log(f"  {r['engine']:<52} {r['mrays']:8.2f} Mrays/s  (median of {r['timing']['repeats']}, "
            f"{r['timing']['median_s'] * 1e3:.1f} ms){extra}")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["Bunny", "Dragon"], help="scene names in scenes/ or .toml paths")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--intersector", default="moller", help=f"{', '.join(INTERSECTORS)}, a comma list, or all")
    ap.add_argument("--backend", choices=("llvm", "cuda"), help="gridrt's backend (default: cuda when present)")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--grid", nargs="+", default=["scene"], type=lambda g: g if g in ("scene", "auto") else int(g),
                    help="grid specs: 'scene' (the file's, default), 'auto' or N")
    ap.add_argument("--skip", choices=("on", "off", "both", "default"), default="default",
                    help="empty-space skipping (default: the backend's default)")
    ap.add_argument("--json", metavar="PATH", help="also write the rows as JSON")
    args = ap.parse_args(argv)
    names = list(INTERSECTORS) if args.intersector == "all" else args.intersector.split(",")
    for s in names:
        if s not in INTERSECTORS:
            ap.error(f"unknown intersector {s!r}")
    backend = gridrt.backend.resolve(args.backend)
    print(f"closest-hit throughput; gridrt backend {backend}; {os.cpu_count()} CPU cores visible; "
          f"median of {args.repeats} calls after one warm-up; builds excluded")
    rows = []
    for s in args.scenes:
        skips = {"on": (True,), "off": (False,), "both": (False, True), "default": (None,)}[args.skip]
        rows += bench_scene(s, args.width, args.height, names, backend, args.repeats, grids=args.grid, skips=skips)
    if args.json:
        from harness.files import replacing
        with replacing(args.json) as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
