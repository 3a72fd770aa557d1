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
Every contender's kernel time is kept beside its wall time (the sum of the call's
``dr.kernel_history`` entries: Dr.Jit kernels, and on CUDA OptiX launches), so frames and casts
compare both ways: wall against wall, kernels against kernels.
Then closest hits on the scene's primary rays at each of ``--hit-sizes`` (default 640x480 and
1920x1080), the rays already on the device: gridrt's ``HitQuery.run`` as a user calls it (its
default, watertight intersector, gathers, its frozen kernel replayed) against Mitsuba's
``ray_intersect_preliminary`` (coherent, as for camera rays; frozen too), in turn: Mrays/s from
wall time per call and from kernel time.
"""
from __future__ import annotations

import argparse
import gc
import json
import sys
import time

from . import paper
from .scenes import find_scene
from .timing import Protocol, kernel_timed, time_interleaved



def _median(timing: dict, key: str):
    """The median of a ``time_interleaved`` figure ('wall_s' or 'kernel_s'), None if not taken."""
    return (timing.get(key) or {}).get("median")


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
    width, height = ref.size
    frozen = dr.freeze(_cast_frame)

    def cast():
        L = frozen(ref.mi_scene, ref.integrator, width, height, ref.spp)
        return np.stack([np.asarray(L[i].numpy(), np.float32) for i in range(3)], axis=-1).reshape(
            height, width, 3)
    return cast


def frames(scene, backend: str, variant: str, frames: int, warmup: int) -> dict:
    """Median frame seconds of gridrt, of Mitsuba whitted frozen and traced and of its casting
    alone, timed in turn; gridrt's kernel seconds; gridrt's image against Mitsuba's (PSNR) and
    the casting's image against the render's (max |difference|)."""
    import numpy as np

    import gridrt
    from harness import metrics
    from harness import mitsuba_ref as mr

    ref = mr.Reference(scene, variant=mr.MITSUBA_VARIANTS[backend])
    mi_img = ref.render()
    contenders = {"traced": kernel_timed(ref.render)}
    try:  # Mitsuba frozen wherever it freezes
        ref.render(frozen=True)  # records, and checks the replay against mi_img bit for bit
        cast = mitsuba_cast(ref)
        cast_img = cast()
        contenders.update(frozen=kernel_timed(lambda: ref.render(frozen=True)), cast=kernel_timed(cast))
        frozen_error = None
    except RuntimeError as e:
        frozen_error = f"{type(e).__name__}: {e}"
    r = gridrt.Renderer(scene, variant, backend=backend)
    last = {}

    def gridrt_frame():
        t0 = time.perf_counter()
        last["img"] = r.render()
        return {"wall": time.perf_counter() - t0, "kernel": r.stats["kernel_seconds"]}

    timed = time_interleaved({"gridrt": gridrt_frame, **contenders}, Protocol(warmup, frames))
    med = {k: _median(v, "wall_s") for k, v in timed.items()}
    kern = {k: _median(v, "kernel_s") for k, v in timed.items()}
    return {"gridrt_frame_s": med["gridrt"], "gridrt_kernel_s": kern["gridrt"],
            "gridrt_frozen": r.frozen, "mitsuba_frozen_s": med.get("frozen"), "mitsuba_traced_s": med["traced"],
            "mitsuba_cast_s": med.get("cast"), "mitsuba_frozen_kernel_s": kern.get("frozen"),
            "mitsuba_cast_kernel_s": kern.get("cast"), "mitsuba_frozen_error": frozen_error,
            "grid": list(r.grid.stats.resolution),
            "psnr_srgb_vs_mitsuba": float(metrics.psnr_srgb(last["img"], mi_img)),
            "mitsuba_cast_max_abs": None if frozen_error else float(np.max(np.abs(cast_img - mi_img)))}


def _preliminary(mi_scene, ray):
    """Mitsuba's closest hits of ``ray``: (t, prim_index, prim_uv), what gridrt's query returns."""
    pi = mi_scene.ray_intersect_preliminary(ray, coherent=True)
    return pi.t, pi.prim_index, pi.prim_uv


def hit_rates(scene, backend: str, frames: int, warmup: int, sizes=((640, 480),)) -> dict:
    """Closest hits of gridrt and Mitsuba on the scene's primary rays at each (width, height) of
    ``sizes``, rays on the device, both calls frozen and timed in turn. Per size WxH the row gets
    ``hits_WxH``: {'rays', 'gridrt_mrays', 'gridrt_kernel_mrays', 'mitsuba_mrays',
    'mitsuba_kernel_mrays'} (from median wall and median kernel time per call)."""
    import dataclasses

    import drjit as dr

    import gridrt
    from harness import embree_ref

    out = {}
    # HitQuery as a user calls it: its default intersector and storage (gathers: textures are the
    # slower storage on both machines), rays and hits on the device.
    q = gridrt.HitQuery(scene, grid=scene.grid, backend=backend)
    mref = embree_ref.MitsubaReference(scene, variant=f"{backend}_ad_rgb")
    cast = dr.freeze(_preliminary)
    for w, h in sizes:
        cam = dataclasses.replace(scene.camera, width=w, height=h)
        o, d = cam.primary_rays()
        O, D = q.m.TensorXf(o), q.m.TensorXf(d)
        ray = mref.device_rays(o, d)

        def gr():
            hits = q.run(O, D)
            dr.eval(hits.hit, hits.t, hits.tri, hits.u, hits.v)
            dr.sync_thread()

        def mt():
            dr.eval(cast(mref.scene, ray))
            dr.sync_thread()
        timed = time_interleaved({"gridrt": kernel_timed(gr), "mitsuba": kernel_timed(mt)}, Protocol(warmup, frames))
        rays = len(o)
        rate = lambda seconds: rays / seconds / 1e6 if seconds else None  # noqa: E731
        out[f"hits_{w}x{h}"] = {"rays": rays, **{f"{k}{kind}_mrays": rate(_median(timed[k], key))
                                                for k in ("gridrt", "mitsuba")
                                                for kind, key in (("", "wall_s"), ("_kernel", "kernel_s"))}}
        if w == scene.camera.width and h == scene.camera.height or "rays" not in out:
            main = out[f"hits_{w}x{h}"]
            out.update(rays=rays, gridrt_mrays=main["gridrt_mrays"], mitsuba_mrays=main["mitsuba_mrays"])
        del O, D, ray
        gc.collect()
    return out


def image_size(text: str) -> tuple[int, int]:
    """(width, height) of an argument 'WxH' such as 640x480 (argparse's ``type=``; the benchmarks
    share it)."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH such as 640x480, got {text!r}") from None
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError(f"width and height must be >= 1, got {text!r}")
    return w, h


def scaled_scene(name: str, scale: float = 1.0, grid: str = "auto"):
    """scenes/<name>.toml at its resolution times ``scale``; grid 'auto', 'scene' (the file's) or N."""
    from gridrt.sceneio import load_scene
    path = find_scene(name)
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
    ap.add_argument("--hit-sizes", nargs="+", default=[(640, 480), (1920, 1080)], type=image_size,
                    help="primary-ray image sizes WxH of the closest-hit comparison (default 640x480 1920x1080)")
    ap.add_argument("--json", type=flags.output_file, help="also write the rows as JSON")
    a = ap.parse_args(argv)
    backend = gridrt.backend.resolve(a.backend)
    names = a.scene or paper.scene_names()
    print(f"gridrt {a.variant} against Mitsuba 3 ({backend}_ad_rgb) on {gridrt.backend.device_name(backend)}; "
          f"median of {a.frames} after {a.warmup} warm-up, contenders in turn. Mitsuba frozen: its render "
          "recorded once and replayed (same image bit for bit); traced: anew every frame; cast: its "
          "integrator on the sensor's rays alone, frozen (no sampler, no film). kernel: fps from the "
          "frame's kernel time alone")
    print(f"{'scene':<10} {'size':>9} {'grid':>12} {'gridrt fps':>10} {'frozen':>4} {'Mi frozen fps':>13} {'ratio':>6} "
          f"{'Mi traced fps':>13} {'ratio':>6} {'Mi cast fps':>11} {'ratio':>6} {'gridrt kernel':>13} "
          f"{'Mi kernel':>9} {'ratio':>6} {'frame/kernel':>12} {'PSNR':>6}")
    rows = []
    fps = lambda seconds: 1 / seconds if seconds else float("nan")  # noqa: E731
    for name in names:
        scene = scaled_scene(name, a.scale, a.grid)
        w, h = scene.camera.width, scene.camera.height
        row = {"scene": name, "width": w, "height": h, "backend": backend, "variant": a.variant}
        row.update(frames(scene, backend, a.variant, a.frames, a.warmup))
        row.update(hit_rates(scene, backend, a.frames, a.warmup, a.hit_sizes))
        rows.append(row)
        fr = fps(row["gridrt_frame_s"])
        mi = {k: fps(row[f"mitsuba_{k}_s"]) for k in ("frozen", "traced", "cast")}
        gk, mk = fps(row["gridrt_kernel_s"]), fps(row["mitsuba_frozen_kernel_s"])
        print(f"{name:<10} {f'{w}x{h}':>9} {'x'.join(map(str, row['grid'])):>12} {fr:>10.1f} "
              f"{'yes' if row['gridrt_frozen'] else 'no':>4} "
              + " ".join(f"{mi[k]:>{wd}.1f} {fr / mi[k]:>6.2f}" for k, wd in (("frozen", 13), ("traced", 13),
                                                                            ("cast", 11)))
              + f" {gk:>13.1f} {mk:>9.1f} {gk / mk:>6.2f} {fr and gk / fr:>12.2f} "
              f"{row['psnr_srgb_vs_mitsuba']:>6.1f}", flush=True)
        if row["mitsuba_frozen_error"]:
            print(f"  Mitsuba's render did not freeze here: {row['mitsuba_frozen_error']}", flush=True)
        gc.collect()
    print("\nClosest hits, rays on the device, both calls frozen: Mrays/s from wall time per call | from kernel time")
    print(f"{'scene':<10} {'rays':>10} {'gridrt':>8} {'Mitsuba':>8} {'ratio':>6} | {'gridrt':>8} {'Mitsuba':>8} {'ratio':>6}")
    for row in rows:
        for w, h in a.hit_sizes:
            r = row[f"hits_{w}x{h}"]
            ratio = lambda x, y: x / y if x and y else float("nan")  # noqa: E731
            nan = lambda x: float("nan") if x is None else x  # noqa: E731
            print(f"{row['scene']:<10} {f'{w}x{h}':>10} {nan(r['gridrt_mrays']):>8.1f} {nan(r['mitsuba_mrays']):>8.1f} "
                  f"{ratio(r['gridrt_mrays'], r['mitsuba_mrays']):>6.2f} | {nan(r['gridrt_kernel_mrays']):>8.1f} "
                  f"{nan(r['mitsuba_kernel_mrays']):>8.1f} "
                  f"{ratio(r['gridrt_kernel_mrays'], r['mitsuba_kernel_mrays']):>6.2f}", flush=True)
    if a.json:
        from harness.files import replacing
        with replacing(a.json) as f:
            json.dump({"device": gridrt.backend.device_name(backend), "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
