"""``python -m harness validate``: gridrt against Mitsuba's whitted integrator, scene by scene.

    python -m harness validate [--scene NAME|PATH ...] [--variant NAME ...] [--backend llvm|cuda]
                               [--width W] [--spp N] [--out DIR]

For every scene x variant it prints SSIM, PSNR on sRGB, PSNR linear (peak = the reference's
maximum), mean FLIP (``harness.metrics.mean_flip``), the off-pixel fraction (sRGB, 1/255), the
primary-hit agreement with Mitsuba's ``aov`` and the gate's verdict (the thresholds of
``gate.setting_for(width, spp)``: CI at 96 px and spp 1, BOUNCE at 160 px and spp 2, ANY else; fp16
against the scene rounded to half precision, ``gate.STORED_AS``), and writes under
``results/validation/<backend>/<scene>/``: ``mitsuba.{png,exr}``, ``<variant>.{png,exr}``,
``<variant>-error.png`` (absolute difference, ``metrics.error_map``), ``<variant>-flip.png`` (the
FLIP map in magma) and ``summary.json`` / ``summary.csv`` for the whole run (``python -m harness
report`` makes a page of them). The exit status is 1 when any case fails the gate.
"""
from __future__ import annotations

import csv
import gc
import json
import math
import os
import sys
import time

from . import cluster
from .scenes import REPO, scene_paths, size_at_width


def _fmt(x, digits: int) -> str:
    if isinstance(x, str):  # 'inf' from GateResult.as_dict
        return x
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.{digits}f}"


COLUMNS = ("scene", "variant", "ssim", "psnr_srgb", "psnr_linear", "mean_flip", "off_pixels", "hit_agreement",
           "gate")


def _row(r: dict) -> str:
    if "error" in r:
        return f"{r['scene']:<24} {r['variant']:<11} ERROR {r['error']}"
    f = r["figures"]
    hits, flip = f.get("hit_agreement"), f.get("mean_flip")
    return (f"{r['scene']:<24} {r['variant']:<11} {_fmt(f['ssim'], 6):>9} {_fmt(f['psnr_srgb'], 2):>9} "
            f"{_fmt(f['psnr_linear'], 2):>9} {'-' if flip is None else f'{flip:.5f}':>8} {100 * f['off_pixels']:>8.3f}% "
            f"{'-' if hits is None else f'{100 * hits:.3f}%':>9}  {'PASS' if r['passed'] else 'FAIL'}")


HEADER = (f"{'scene':<24} {'variant':<11} {'SSIM':>9} {'PSNR sRGB':>9} {'PSNR lin':>9} {'FLIP':>8} {'off px':>9} "
          f"{'hits':>9}  gate")


_REFERENCE: dict = {}


def _reference(path: str, width: int | None, backend: str, spp: int | None = None,
               variant: str | None = None) -> dict:
    """The scene and Mitsuba's renders of it (whitted, aov) for ``variant`` (its vertices and normals
    rounded as the variant stores them: ``gate.STORED_AS``), or the error making them; the last
    scene's are kept, so that its variants, which follow it, share them."""
    from . import gate
    key = (path, width, backend, spp, gate.STORED_AS.get(variant))
    if key not in _REFERENCE:
        from gridrt.sceneio import load_scene

        from . import mitsuba_ref as mr
        if any(k[:4] != key[:4] for k in _REFERENCE):
            _REFERENCE.clear()
        w, h = size_at_width(path, width)
        try:
            scene = load_scene(path, width=w, height=h, spp=spp)
            t0 = time.perf_counter()
            # the reference reads the file itself, with the same overrides, its vertices stored as
            # the variant stores them
            stored = {"width": w, "height": h, "spp": spp, "stored_as": gate.STORED_AS.get(variant)}
            ref = mr.render_whitted(path, mr.MITSUBA_VARIANTS[backend], **stored)
            aov = mr.render_aov(path, mr.MITSUBA_VARIANTS[backend], **stored)
            _REFERENCE[key] = {"scene": scene, "ref": ref, "aov": aov, "seconds": time.perf_counter() - t0}
        except Exception as e:  # a broken scene must not stop the others
            _REFERENCE[key] = {"error": f"{type(e).__name__}: {e}"}
    return _REFERENCE[key]


def validate_case(path: str, variant: str, backend: str, width: int | None, spp: int | None = None) -> dict:
    """One scene x variant against Mitsuba: {'result' (the summary's entry), 'gate' (GateResult),
    'image', 'error_map', 'reference' ((H, W, 3) float32 each), 'scene_line'}; on failure
    {'result'} with an 'error'. Runs in this process or as a cluster task."""
    import gridrt

    from . import gate, metrics
    name = os.path.splitext(os.path.basename(path))[0]
    m = _reference(path, width, backend, spp, variant)
    if "error" in m:
        return {"result": {"scene": name, "variant": variant, "error": m["error"], "passed": False}}
    scene = m["scene"]
    t0 = time.perf_counter()
    try:
        r = gridrt.Renderer(scene, variant, backend=backend)
        img = r.render()
        hits = r.primary_hits()
        del r
        gc.collect()  # one renderer at a time
    except Exception as e:
        return {"result": {"scene": name, "variant": variant, "error": f"{type(e).__name__}: {e}", "passed": False}}
    setting = gate.setting_for(scene.camera.width if width else None, scene.spp)
    res = gate.check(img, m["ref"], hits, m["aov"], variant=variant, scene=name, setting=setting)
    return {"result": {"scene": name, "variant": variant, "width": scene.camera.width, "height": scene.camera.height,
                       "seconds": time.perf_counter() - t0, "setting": setting.name, **res.as_dict()},
            "gate": res, "image": img, "error_map": metrics.error_map(img, m["ref"]), "reference": m["ref"],
            "scene_line": f"{scene.camera.width}x{scene.camera.height}, {scene.num_triangles:,} triangles, "
                          f"Mitsuba {m['seconds']:.1f} s"}


def main(argv=None) -> int:
    import gridrt

    from . import flags
    ap = flags.Parser(prog="python -m harness validate", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", action="append", type=flags.scene, help="scene name (scenes/NAME.toml) or path; repeatable; "
                    "default: every scenes/*.toml")
    ap.add_argument("--variant", action="append", choices=gridrt.variants.NAMES, help="gridrt variant; repeatable; default: every variant "
                    "of the backend")
    ap.add_argument("--backend", choices=("llvm", "cuda"), default=None,
                    help="Dr.Jit backend for gridrt and Mitsuba (default: cuda when a GPU is present)")
    ap.add_argument("--width", type=flags.count, default=256,
                    help="image width, height following the scene's aspect ratio (default 256; 0: the "
                         "scene's own size)")
    ap.add_argument("--spp", type=flags.positive_int, default=None,
                    help="samples per pixel axis, n -> n x n strata (default: the scene's)")
    ap.add_argument("--out", type=flags.directory, default=None, help="output directory (default results/validation/<backend>)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar (with --cluster)")
    cluster.add_arguments(ap)
    args = ap.parse_args(argv)

    from gridrt import backend as gbackend

    from . import metrics
    from . import mitsuba_ref as mr
    from .runs import platform_info

    paths = scene_paths(args.scene)
    width = None if args.width == 0 else args.width
    try:
        import OpenImageIO  # noqa: F401
        have_oiio = True
    except ImportError:
        have_oiio = False
        print("validate: OpenImageIO is not installed; images are saved as .npy", file=sys.stderr)

    def save(path_stem: str, img, exr: bool = True) -> None:
        if have_oiio:
            metrics.write_image(path_stem + ".png", img)
            if exr:
                metrics.write_image(path_stem + ".exr", img)
        else:
            import numpy as np
            np.save(path_stem + ".npy", img)

    t_start = time.perf_counter()
    with cluster.session(cluster.spec_from_args(args), args.backend, progress=not args.no_progress,
                         log=lambda m: print(f"validate: {m}", flush=True)) as session:
        backend = session.backend if session else gbackend.resolve(args.backend)
        info = session.platform if session else platform_info()  # the workers' with --cluster
        # By default the variants of this backend: cpu-ii is RT(CPU-ii), the LLVM backend's only.
        variants = args.variant or [v for v in gridrt.variants.NAMES
                                    if gridrt.variants.get(v).backend in (None, backend)]
        out_root = args.out or os.path.join(REPO, "results", "validation", backend)
        cases = [(path, v, backend, width, args.spp) for path in paths for v in variants]
        print(f"gridrt vs Mitsuba {mr.MITSUBA_VARIANTS[backend]} on {backend}: {len(paths)} scenes x {len(variants)} "
              "variants", flush=True)
        found: dict[int, dict] = {}
        scenes_seen = set()
        run = session.map if session else cluster.in_process_map
        for i, out, error in run(validate_case, cases):
            path, v = cases[i][:2]
            name = os.path.splitext(os.path.basename(path))[0]
            if error is not None:  # the task itself was lost (its workers kept dying)
                out = {"result": {"scene": name, "variant": v, "error": error, "passed": False}}
            r = found[i] = out["result"]
            scene_dir = os.path.join(out_root, name)
            os.makedirs(scene_dir, exist_ok=True)
            if "reference" in out and name not in scenes_seen:
                scenes_seen.add(name)
                save(os.path.join(scene_dir, "mitsuba"), out["reference"])
                print(f"  {name}: {out['scene_line']}", flush=True)
            if "error" in r:
                print(f"[{len(found)}/{len(cases)}] {name} {v}: {r['error']}", file=sys.stderr, flush=True)
                continue
            save(os.path.join(scene_dir, v), out["image"])
            save(os.path.join(scene_dir, f"{v}-error"), out["error_map"], exr=False)
            if have_oiio:
                save(os.path.join(scene_dir, f"{v}-flip"),
                     metrics.flip_heatmap(metrics.flip(out["image"], out["reference"])), exr=False)
            print(f"[{len(found)}/{len(cases)}] {name} {v}: {out['gate'].summary()}", flush=True)
    results = [found[i] for i in sorted(found)]
    table = [HEADER] + [_row(r) for r in results]

    print()
    print("\n".join(table))
    failed = [r for r in results if not r["passed"]]
    print(f"\n{len(results) - len(failed)}/{len(results)} pass the gate "
          f"({time.perf_counter() - t_start:.0f} s); images in {out_root}")
    os.makedirs(out_root, exist_ok=True)
    from harness.files import replacing
    with replacing(os.path.join(out_root, "summary.json")) as fh:
        json.dump({"backend": backend, "mitsuba_variant": mr.MITSUBA_VARIANTS[backend], "platform": info,
                   "results": results}, fh, indent=2)
    with replacing(os.path.join(out_root, "summary.csv"), newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(COLUMNS + ("reasons",))
        for r in results:
            f = r.get("figures", {})
            wr.writerow([r["scene"], r["variant"]] + [f.get(k, "") for k in COLUMNS[2:-1]]
                        + ["PASS" if r["passed"] else "FAIL", "; ".join(r.get("reasons", [r.get("error", "")]))])
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
