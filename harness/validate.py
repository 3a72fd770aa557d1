"""``python -m harness validate``: gridrt against Mitsuba's whitted integrator, scene by scene.

    python -m harness validate [--scene NAME|PATH ...] [--variant NAME ...] [--backend llvm|cuda]
                               [--width W] [--out DIR]

For every scene x variant it prints SSIM, PSNR on sRGB, PSNR linear (peak = the reference's
maximum), mean FLIP (``harness.metrics.mean_flip``), the off-pixel fraction (sRGB, 1/255), the
primary-hit agreement with Mitsuba's ``aov`` and the gate's verdict, and writes under
``results/validation/<backend>/<scene>/``: ``mitsuba.{png,exr}``, ``<variant>.{png,exr}``,
``<variant>-error.png`` (absolute difference, ``metrics.error_map``), ``<variant>-flip.png`` (the
FLIP map in magma) and ``summary.json`` / ``summary.csv`` for the whole run (``python -m harness
report`` makes a page of them). The exit status is 1 when any case fails the gate.
"""
from __future__ import annotations

import csv
import gc
import glob
import json
import math
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _scene_paths(names: list[str] | None) -> list[str]:
    if not names:
        return sorted(glob.glob(os.path.join(ROOT, "scenes", "*.toml")))
    from .hits import find_scene
    return [find_scene(name) for name in names]


def size_at_width(path: str, width: int | None) -> tuple[int | None, int | None]:
    """(width, height) keeping the file's aspect ratio; (None, None) keeps the file's size."""
    if width is None:
        return None, None
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    with open(path, "rb") as fh:
        render = tomllib.load(fh).get("render", {})
    w0, h0 = int(render.get("width", 640)), int(render.get("height", 480))
    return width, max(1, round(width * h0 / w0))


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
    ap.add_argument("--out", type=flags.directory, default=None, help="output directory (default results/validation/<backend>)")
    args = ap.parse_args(argv)

    from gridrt import backend as gbackend
    from gridrt.sceneio import load_scene

    from . import gate, metrics
    from . import mitsuba_ref as mr

    backend = gbackend.resolve(args.backend)
    # By default the variants of this backend: cpu-ii is RT(CPU-ii), the LLVM backend's only.
    variants = args.variant or [v for v in gridrt.variants.NAMES if gridrt.variants.get(v).backend in (None, backend)]
    paths = _scene_paths(args.scene)
    out_root = args.out or os.path.join(ROOT, "results", "validation", backend)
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

    total = len(paths) * len(variants)
    done = 0
    results = []
    t_start = time.perf_counter()
    print(f"gridrt vs Mitsuba {mr.VARIANTS[backend]} on {backend}: {len(paths)} scenes x {len(variants)} variants",
          flush=True)
    table = [HEADER]
    for path in paths:
        name = os.path.splitext(os.path.basename(path))[0]
        scene_dir = os.path.join(out_root, name)
        os.makedirs(scene_dir, exist_ok=True)
        w, h = size_at_width(path, width)
        try:
            scene = load_scene(path, width=w, height=h)
            t0 = time.perf_counter()
            ref = mr.render_whitted(scene, mr.VARIANTS[backend])
            aov = mr.render_aov(scene, mr.VARIANTS[backend])
            t_ref = time.perf_counter() - t0
            save(os.path.join(scene_dir, "mitsuba"), ref)
        except Exception as e:  # a broken scene must not stop the others
            for v in variants:
                done += 1
                results.append({"scene": name, "variant": v, "error": f"{type(e).__name__}: {e}", "passed": False})
                table.append(_row(results[-1]))
            print(f"[{done}/{total}] {name}: {type(e).__name__}: {e}", file=sys.stderr, flush=True)
            continue
        print(f"  {name}: {scene.camera.width}x{scene.camera.height}, {scene.num_triangles:,} triangles, "
              f"Mitsuba {t_ref:.1f} s", flush=True)
        for v in variants:
            done += 1
            t0 = time.perf_counter()
            try:
                r = gridrt.Renderer(scene, v, backend=backend)
                img = r.render()
                hits = r.primary_hits()
                del r
                gc.collect()  # one renderer at a time
            except Exception as e:
                results.append({"scene": name, "variant": v, "error": f"{type(e).__name__}: {e}", "passed": False})
                print(f"[{done}/{total}] {name} {v}: {results[-1]['error']}", file=sys.stderr, flush=True)
                table.append(_row(results[-1]))
                continue
            res = gate.check(img, ref, hits, aov, variant=v)
            save(os.path.join(scene_dir, v), img)
            save(os.path.join(scene_dir, f"{v}-error"), metrics.error_map(img, ref), exr=False)
            if have_oiio:
                save(os.path.join(scene_dir, f"{v}-flip"), metrics.flip_heatmap(metrics.flip(img, ref)), exr=False)
            results.append({"scene": name, "variant": v, "width": scene.camera.width,
                            "height": scene.camera.height, "seconds": time.perf_counter() - t0, **res.as_dict()})
            table.append(_row(results[-1]))
            print(f"[{done}/{total}] {name} {v}: {res.summary()}", flush=True)

    print()
    print("\n".join(table))
    failed = [r for r in results if not r["passed"]]
    print(f"\n{len(results) - len(failed)}/{len(results)} pass the gate "
          f"({time.perf_counter() - t_start:.0f} s); images in {out_root}")
    os.makedirs(out_root, exist_ok=True)
    from harness.files import replacing
    from harness.measure import platform_info
    with replacing(os.path.join(out_root, "summary.json")) as fh:
        json.dump({"backend": backend, "mitsuba_variant": mr.VARIANTS[backend], "platform": platform_info(),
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
