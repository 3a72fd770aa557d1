"""``python -m harness bench``: gridrt against Mitsuba 3 on identical work, side by side in one run.

    python -m harness bench [--scene NAME ...] [--backend llvm|cuda] [--frames N] [--scale S]
                            [--variant gpu-ii] [--json PATH]

Per scene, at the paper's resolution times --scale, timed frame by frame in turn (medians after
warm-up): Whitted frames of gridrt (frozen where its variant freezes) and of Mitsuba's ``whitted``
integrator (same scene, same ray tree depth; Embree on llvm_ad_rgb, OptiX on cuda_ad_rgb), Mitsuba
both frozen (``Reference.render(frozen=True)``: recorded once, then replayed; its image is checked
to equal the traced one bit for bit) and traced anew; and Mitsuba's casting alone: the integrator's
``trace`` of the sensor's pixel-centre rays, frozen, without the sampler, the film and its
development. Every frame ends with the image in a numpy array on both sides.
Then closest-hit Mrays/s of gridrt's ``HitQuery.run`` (its default, watertight intersector,
gathers, its frozen kernel replayed) and of Mitsuba's ``ray_intersect_preliminary`` on the same
primary rays, both with the rays already on the device, also in turn. Also the gridrt frame's wall time over the sum of its kernels' times.
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import time

from .measure import Protocol, time_interleaved

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER_SCENES = ("Pri_I", "Pri_II", "Pri_III", "Pri_IV", "Pri_V", "Dist_I", "Dist_II", "Dist_III",
                "Alexandra", "Bunny", "Dragon", "Buddha")


def _wall(fn):
    """fn as a ``time_interleaved`` contender: {'wall': seconds of one call, 'kernel': None}."""
    def timed():
        t0 = time.perf_counter()
        fn()
        return {"wall": time.perf_counter() - t0, "kernel": None}
    return timed


def _cast_frame(mi_scene, integrator, width: int, height: int, n: int):
    """Mitsuba's Whitted radiance of the n x n strata centres of every pixel, averaged per pixel
    (Color3f, row-major pixels): the sensor's rays and the integrator's ``trace``, no sampler or film."""
    import drjit as dr
    import mitsuba as mi
    idx = dr.arange(mi.UInt32, width * height * n * n)
    pix = idx // (n * n)
    sub = idx - pix * (n * n)
    x = (mi.Float(pix % width) + (mi.Float(sub % n) + 0.5) * (1.0 / n)) * (1.0 / width)
    y = (mi.Float(pix // width) + (mi.Float(sub // n) + 0.5) * (1.0 / n)) * (1.0 / height)
    ray, _ = mi_scene.sensors()[0].sample_ray(0.0, 0.5, mi.Point2f(x, y), mi.Point2f(0.5, 0.5))
    L = integrator.trace(mi_scene, mi.Ray3f(ray), mi.Bool(True))
    if n > 1:
        dr.eval(L)
        L = mi.Color3f(*[dr.block_sum(L[i], n * n) * (1.0 / (n * n)) for i in range(3)])
    return L


def mitsuba_cast(ref):
    """A frozen ``cast() -> (H, W, 3) float32`` of a ``mitsuba_ref.Reference``: its casting alone."""
    import drjit as dr
    import numpy as np
    cam = ref.scene.camera
    frozen = dr.freeze(_cast_frame)

    def cast():
        L = frozen(ref.mi_scene, ref.integrator, cam.width, cam.height, ref.spp)
        return np.stack([np.asarray(L[i].numpy(), np.float32) for i in range(3)], axis=-1).reshape(
            cam.height, cam.width, 3)
    return cast


def frames(scene, backend: str, variant: str, frames: int, warmup: int) -> dict:
    """Median frame seconds of gridrt, of Mitsuba whitted frozen and traced and of its casting
    alone, timed in turn; gridrt's kernel seconds; gridrt's image against Mitsuba's (PSNR) and
    the casting's image against the render's (max |difference|)."""
    import numpy as np

    import gridrt
    from harness import metrics
    from harness import mitsuba_ref as mr

    ref = mr.Reference(scene, variant=mr.VARIANTS[backend])
    mi_img = ref.render()
    ref.render(frozen=True)  # records, and checks the replay against mi_img bit for bit
    cast = mitsuba_cast(ref)
    cast_img = cast()
    r = gridrt.Renderer(scene, variant, backend=backend)
    last = {}

    def gridrt_frame():
        t0 = time.perf_counter()
        last["img"] = r.render()
        return {"wall": time.perf_counter() - t0, "kernel": r.stats["kernel_seconds"]}

    timed = time_interleaved({"gridrt": gridrt_frame, "frozen": _wall(lambda: ref.render(frozen=True)),
                              "traced": _wall(ref.render), "cast": _wall(cast)}, Protocol(warmup, frames))
    med = {k: v["wall_s"]["median"] for k, v in timed.items()}
    return {"gridrt_frame_s": med["gridrt"], "gridrt_kernel_s": timed["gridrt"]["kernel_s"]["median"],
            "gridrt_frozen": r.frozen, "mitsuba_frozen_s": med["frozen"], "mitsuba_traced_s": med["traced"],
            "mitsuba_cast_s": med["cast"], "grid": list(r.grid.stats.resolution),
            "psnr_srgb_vs_mitsuba": float(metrics.psnr_srgb(last["img"], mi_img)),
            "mitsuba_cast_max_abs": float(np.max(np.abs(cast_img - mi_img)))}


def hit_rates(scene, backend: str, frames: int, warmup: int) -> dict:
    """Closest-hit Mrays/s of gridrt and Mitsuba on the scene's primary rays, rays on the device,
    timed in turn."""
    import drjit as dr

    import gridrt
    from harness import embree_ref

    o, d = scene.camera.primary_rays()
    # HitQuery as a user calls it: its default intersector and storage (gathers: textures are the
    # slower storage on both machines), rays and hits on the device.
    q = gridrt.HitQuery(scene, grid=scene.grid, backend=backend)
    O, D = q.m.TensorXf(o), q.m.TensorXf(d)

    def gr():
        h = q.run(O, D)
        dr.eval(h.hit, h.t, h.tri, h.u, h.v)
        dr.sync_thread()
    mref = embree_ref.MitsubaReference(scene, variant=f"{backend}_ad_rgb")
    mi = embree_ref.mitsuba_timer(mref, o, d, resident=True)
    timed = time_interleaved({"gridrt": _wall(gr), "mitsuba": _wall(mi)}, Protocol(warmup, frames))
    return {"rays": len(o), "gridrt_mrays": len(o) / timed["gridrt"]["wall_s"]["median"] / 1e6,
            "mitsuba_mrays": len(o) / timed["mitsuba"]["wall_s"]["median"] / 1e6}


def scaled_scene(name: str, scale: float = 1.0, grid: str = "auto"):
    """scenes/<name>.toml at its resolution times ``scale``; grid 'auto', 'scene' (the file's) or N."""
    from gridrt.sceneio import load_scene
    path = os.path.join(ROOT, "scenes", f"{name}.toml")
    base = load_scene(path)
    w = max(1, round(base.camera.width * scale))
    h = max(1, round(base.camera.height * scale))
    spec = None if grid == "scene" else grid
    return load_scene(path, width=w, height=h, grid=spec)


def _grid_arg(text: str):
    """'scene' (the file's grid), 'auto' or N."""
    from harness import flags
    value = text if text == "scene" else flags.grid_arg(text)
    if isinstance(value, tuple):
        raise argparse.ArgumentTypeError(f"bench takes 'auto', 'scene' or n, got {text!r}")
    return value


def main(argv=None) -> int:
    import gridrt

    from harness import flags
    ap = flags.Parser(prog="python -m harness bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", action="append", type=flags.scene_in_scenes,
                    help="scene name in scenes/ (repeatable; default: the paper's)")
    ap.add_argument("--backend", choices=("llvm", "cuda"))
    ap.add_argument("--variant", default="gpu-ii", choices=gridrt.variants.NAMES)
    ap.add_argument("--frames", type=flags.positive_int, default=10)
    ap.add_argument("--warmup", type=flags.count, default=2)
    ap.add_argument("--scale", type=flags.positive_float, default=1.0, help="resolution factor (default 1: the paper's)")
    ap.add_argument("--grid", type=_grid_arg, default="auto",
                    help="grid spec for gridrt: 'auto' (default), 'scene' (the file's, i.e. the paper's best), or N")
    ap.add_argument("--json", type=flags.output_file, help="also write the rows as JSON")
    a = ap.parse_args(argv)
    backend = gridrt.backend.resolve(a.backend)
    names = a.scene or list(PAPER_SCENES)
    print(f"gridrt {a.variant} against Mitsuba 3 ({backend}_ad_rgb) on {gridrt.backend.device_name(backend)}; "
          f"median of {a.frames} after {a.warmup} warm-up, contenders in turn. Mitsuba frozen: its render "
          "recorded once and replayed (same image bit for bit); traced: anew every frame; cast: its "
          "integrator on the sensor's rays alone, frozen (no sampler, no film)")
    print(f"{'scene':<10} {'size':>9} {'grid':>12} {'gridrt fps':>10} {'frozen':>4} {'Mi frozen fps':>13} {'ratio':>6} "
          f"{'Mi traced fps':>13} {'ratio':>6} {'Mi cast fps':>11} {'ratio':>6} "
          f"{'gridrt Mray/s':>13} {'Mitsuba Mray/s':>14} {'ratio':>6} {'frame/kernel':>12} {'PSNR':>6}")
    rows = []
    for name in names:
        scene = scaled_scene(name, a.scale, a.grid)
        w, h = scene.camera.width, scene.camera.height
        row = {"scene": name, "width": w, "height": h, "backend": backend, "variant": a.variant}
        row.update(frames(scene, backend, a.variant, a.frames, a.warmup))
        row.update(hit_rates(scene, backend, a.frames, a.warmup))
        rows.append(row)
        fr = 1 / row["gridrt_frame_s"]
        fps = {k: 1 / row[f"mitsuba_{k}_s"] for k in ("frozen", "traced", "cast")}
        print(f"{name:<10} {f'{w}x{h}':>9} {'x'.join(map(str, row['grid'])):>12} {fr:>10.1f} "
              f"{'yes' if row['gridrt_frozen'] else 'no':>4} "
              + " ".join(f"{fps[k]:>{wd}.1f} {fr / fps[k]:>6.2f}" for k, wd in (("frozen", 13), ("traced", 13),
                                                                             ("cast", 11)))
              + f" {row['gridrt_mrays']:>13.1f} {row['mitsuba_mrays']:>14.1f} "
              f"{row['gridrt_mrays'] / row['mitsuba_mrays']:>6.2f} "
              f"{row['gridrt_frame_s'] / max(row['gridrt_kernel_s'], 1e-12):>12.2f} "
              f"{row['psnr_srgb_vs_mitsuba']:>6.1f}", flush=True)
        gc.collect()
    if a.json:
        from harness.files import replacing
        with replacing(a.json) as f:
            json.dump({"device": gridrt.backend.device_name(backend), "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
