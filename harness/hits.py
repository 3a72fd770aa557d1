"""`python -m harness hits`: gridrt's hits against Embree's (and Mitsuba's) on the same rays.

    python -m harness hits [--scene bunny | PATH] [--rays primary|random|both] [--width W]
                           [--intersector moller,classic,watertight] [--backend llvm|cuda] ...

For each ray set and intersector it prints the number of rays, the hit/miss agreement with Embree
(robust mode), the triangle agreement on the rays both hit, the median and maximum |dt|/t on those,
and the Mrays/s of gridrt and Embree (and Mitsuba's ``ray_intersect_preliminary``) timed in the
same run on the same rays. ``hit_agreement`` is the comparison itself, shared with the tests and
the ablation scripts.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from gridrt.intersectors import NAMES as INTERSECTORS
from gridrt.layout import PRECISIONS

from .scenes import find_scene, load

DEFAULT_SCENE = "bunny"


def _field(h, name):
    value = h[name] if isinstance(h, dict) else getattr(h, name)
    value = np.asarray(value)
    return value[:, 0] if value.ndim == 2 else value  # mode 'all': the closest hit


def hit_agreement(a, b, exclude=None) -> dict:
    """Compare the closest hits of two engines on the same R rays.

    a, b: anything with hit, t, tri (R,) (``gridrt.Hits``, ``ReferenceHits``, Embree's or Mitsuba's
    results from ``harness.embree_ref``, or dicts); 2-D fields (mode 'all') use their first column.
    exclude: optional (R,) bool of rays to leave out (say, rays the brute force calls ambiguous).

    Returns a dict: rays (compared), hit_agree (fraction with the same hit/miss), only_a, only_b
    (rays hit by one engine only), common (rays both hit), tri_agree (fraction of common hits on
    the same triangle; 1.0 when there are none), tri_differ (count), dt_median and dt_max (|dt|/t
    over common hits on the same triangle; 0.0 when there are none).
    """
    ha, hb = _field(a, "hit").astype(bool), _field(b, "hit").astype(bool)
    if ha.shape != hb.shape:
        raise ValueError(f"the two results cover different rays: {ha.shape} and {hb.shape}")
    keep = np.ones(ha.shape, bool) if exclude is None else ~np.asarray(exclude, bool)
    ha, hb = ha[keep], hb[keep]
    ta, tb = _field(a, "t")[keep].astype(np.float64), _field(b, "t")[keep].astype(np.float64)
    ia, ib = _field(a, "tri")[keep], _field(b, "tri")[keep]
    common = ha & hb
    same = common & (ia == ib)
    with np.errstate(divide="ignore", invalid="ignore"):
        dt = np.abs(ta[same] - tb[same]) / np.abs(tb[same])
    dt = dt[np.isfinite(dt)]
    n = int(ha.size)
    nc = int(common.sum())
    return {
        "rays": n,
        "hit_agree": float(np.mean(ha == hb)) if n else 1.0,
        "only_a": int(np.sum(ha & ~hb)),
        "only_b": int(np.sum(hb & ~ha)),
        "common": nc,
        "tri_agree": float(same.sum() / nc) if nc else 1.0,
        "tri_differ": int(nc - same.sum()),
        "dt_median": float(np.median(dt)) if dt.size else 0.0,
        "dt_max": float(dt.max()) if dt.size else 0.0,
    }


def _grid_arg(text: str):
    """'scene' (the file's grid), or a grid spec as ``gridrt render --grid`` takes it."""
    from gridrt.cli import grid_arg
    return text if text == "scene" else grid_arg(text)


def _intersectors(text: str) -> list[str]:
    names = list(INTERSECTORS) if text == "all" else [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in names if s not in INTERSECTORS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"intersectors are {', '.join(INTERSECTORS)} or 'all', got {text!r}")
    return names


def _parser() -> argparse.ArgumentParser:
    from . import flags
    p = flags.Parser(prog="python -m harness hits",
                     description="gridrt hits against Embree (robust) and Mitsuba on the same rays")
    p.add_argument("--scene", default=DEFAULT_SCENE, type=flags.scene,
                   help=f"scene name in scenes/ or a .toml path (default: {DEFAULT_SCENE})")
    p.add_argument("--rays", choices=("primary", "random", "both"), default="primary")
    p.add_argument("--width", type=flags.positive_int, help="primary rays at this width, the camera's aspect kept (default: the scene's)")
    p.add_argument("--random-count", type=flags.positive_int, default=100_000, help="number of random rays (default 100000)")
    p.add_argument("--seed", type=flags.count, default=0, help="seed of the random rays")
    p.add_argument("--intersector", type=_intersectors, default=list(INTERSECTORS),
                   help="comma-separated list or 'all' (default: all three)")
    p.add_argument("--backend", choices=("llvm", "cuda"), help="gridrt's backend (default: cuda when present)")
    p.add_argument("--precision", choices=PRECISIONS, default="fp32")
    p.add_argument("--grid", type=_grid_arg, default="scene", help="'scene' (the file's), 'auto', N or NX,NY,NZ")
    p.add_argument("--repeats", type=flags.positive_int, default=5, help="timed repeats after one warm-up (default 5)")
    p.add_argument("--no-timing", action="store_true", help="only compare hits")
    p.add_argument("--no-mitsuba", action="store_true", help="leave Mitsuba out")
    p.add_argument("--json", metavar="PATH", type=flags.output_file, help="also write the rows as JSON")
    return p


def _fmt_rate(x):
    return "-" if x is None else f"{x:.2f}"


def run(scene, ray_sets: dict, intersectors, *, backend=None, precision="fp32", grid="scene",
        repeats=5, timing=True, mitsuba=True, log=print) -> list[dict]:
    """Compare and time gridrt against Embree (and Mitsuba) on each ray set; one row per
    (ray set, engine). ray_sets: name -> (origins (R, 3), directions (R, 3)) float32."""
    from gridrt import HitQuery, backend as gbackend
    from .embree_ref import (EmbreeReference, MitsubaReference, embree_timer, mitsuba_available,
                             mitsuba_timer, time_mrays)

    resolved = gbackend.resolve(backend)
    spec = scene.grid if grid == "scene" else grid
    embree = EmbreeReference(scene)
    mref = None
    if mitsuba:
        variant = "cuda_ad_rgb" if resolved == "cuda" else "llvm_ad_rgb"
        why = mitsuba_available(variant)
        if why is None:
            mref = MitsubaReference(scene, variant)
        else:
            log(f"mitsuba left out: {why}")

    queries, builds = {}, {}
    for name in intersectors:
        t0 = time.perf_counter()
        queries[name] = HitQuery(scene, intersector=name, grid=spec, backend=resolved, precision=precision)
        builds[name] = time.perf_counter() - t0

    rows = []
    for set_name, (o, d) in ray_sets.items():
        ref = embree.intersect(o, d)
        t_embree = time_mrays(embree_timer(embree, o, d), len(o), 1, repeats).mrays if timing else None
        t_mi = None
        if mref is not None:
            mh = mref.intersect(o, d)
            if timing:
                t_mi = time_mrays(mitsuba_timer(mref, o, d), len(o), 1, repeats).mrays
            rows.append({"rays_set": set_name, "engine": f"mitsuba {mref.variant}", "build_s": None,
                         **hit_agreement(mh, ref), "mrays": t_mi, "embree_mrays": t_embree, "mitsuba_mrays": t_mi})
        for name, q in queries.items():
            h = q.run(o, d)
            rate = time_mrays(lambda: q.run(o, d), len(o), 1, repeats).mrays if timing else None
            rows.append({"rays_set": set_name, "engine": f"gridrt {name}", "build_s": builds[name],
                         **hit_agreement(h, ref), "mrays": rate, "embree_mrays": t_embree, "mitsuba_mrays": t_mi})
    return rows


def print_table(rows, out=sys.stdout):
    head = ("rays", "engine", "n", "hit/miss agree", "tri agree", "dt/t median", "dt/t max",
            "Mrays/s", "Embree Mrays/s", "Mitsuba Mrays/s")
    table = [head]
    for r in rows:
        table.append((r["rays_set"], r["engine"], str(r["rays"]), f"{100 * r['hit_agree']:.4f}%",
                      f"{100 * r['tri_agree']:.4f}%", f"{r['dt_median']:.2e}", f"{r['dt_max']:.2e}",
                      _fmt_rate(r["mrays"]), _fmt_rate(r["embree_mrays"]), _fmt_rate(r["mitsuba_mrays"])))
    widths = [max(len(row[i]) for row in table) for i in range(len(head))]
    for k, row in enumerate(table):
        print("  ".join(c.rjust(w) if i >= 2 else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths))), file=out)
        if k == 0:
            print("  ".join("-" * w for w in widths), file=out)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from gridrt import SceneError
    from .rays import primary_rays, random_rays

    try:
        path = find_scene(args.scene)
        scene = load(path)
    except (FileNotFoundError, SceneError) as e:
        print(f"hits: {e}", file=sys.stderr)
        return 2
    ray_sets = {}
    if args.rays in ("primary", "both"):
        o, d = primary_rays(scene.camera, width=args.width)
        w = args.width or scene.camera.width
        ray_sets[f"primary {w}x{len(o) // w}"] = (o, d)
    if args.rays in ("random", "both"):
        ray_sets[f"random {args.random_count}"] = random_rays(scene, args.random_count, args.seed)
    from gridrt import backend as gbackend
    backend = gbackend.resolve(args.backend)
    print(f"scene {scene.name} ({os.path.relpath(path)}): {scene.num_triangles} triangles; gridrt on {backend} "
          f"({args.precision}, grid {scene.grid if args.grid == 'scene' else args.grid!r}); Embree robust, one "
          f"thread (embreex); median of {args.repeats} calls after a warm-up, numpy rays in, hits out, builds excluded")
    rows = run(scene, ray_sets, args.intersector, backend=backend, precision=args.precision,
               grid=args.grid, repeats=args.repeats, timing=not args.no_timing, mitsuba=not args.no_mitsuba)
    print_table(rows)
    if args.json:
        from harness.files import replacing
        with replacing(args.json) as fh:
            json.dump({"scene": scene.name, "path": path, "triangles": scene.num_triangles, "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
