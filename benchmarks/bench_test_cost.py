"""What the watertight test's double-precision parts cost a closest-hit walk: timing-only ablations.

    python benchmarks/bench_test_cost.py [--scene Bunny Dragon Buddha] [--frames 9] [--backend llvm|cuda]

Per scene, 640x480 primary rays on the device, ``Traverser.closest`` at the auto grid with each of
these tests in its place, kernel time per call, contenders call by call in turn
(``harness.timing.time_interleaved``):

- ``watertight``: the registered test (``gridrt.intersectors.watertight``);
- ``copy``: this module's copy of it (the same arithmetic: the copy's own noise);
- ``no-redo``: without the double-precision redo of an exactly-zero edge function;
- ``no-plane``: Woop's single-precision t in place of the double-precision plane distance;
- ``no-both``: neither;
- ``moller``: Möller-Trumbore.

The ablations are not tracers (their hits may differ in the last bits, a few rays by a triangle):
they bound what those parts cost, the walk around them unchanged. Prints kernel ms, Mrays/s and
the speed over ``watertight``.
"""
from __future__ import annotations

import argparse
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import gridrt  # noqa: E402  (before drjit: it points Dr.Jit at libLLVM)
import drjit as dr  # noqa: E402
from gridrt import intersectors as isect  # noqa: E402


def ablated(plane: bool, redo: bool):
    """gridrt.intersectors.watertight with its plane t (``plane``) and its redo (``redo``) or without."""
    @dr.syntax
    def test(ray, v0, v1, v2, tmin, tmax, plane=plane, redo=redo, pick=isect._pick, plane_t=isect.plane_t):
        # (the defaults: a function dr.syntax rewrites sees no closure variables)
        a, b, c = v0 - ray.o, v1 - ray.o, v2 - ray.o
        az, bz, cz = pick(a, ray.kz), pick(b, ray.kz), pick(c, ray.kz)
        ax, ay = pick(a, ray.kx) - ray.sx * az, pick(a, ray.ky) - ray.sy * az
        bx, by = pick(b, ray.kx) - ray.sx * bz, pick(b, ray.ky) - ray.sy * bz
        cx, cy = pick(c, ray.kx) - ray.sx * cz, pick(c, ray.ky) - ray.sy * cz
        uu = cx * by - cy * bx
        vv = ax * cy - ay * cx
        ww = bx * ay - by * ax
        Float = type(uu)
        if dr.hint(redo, mode="scalar"):
            F64 = dr.float64_array_t(Float)
            zero = (uu == 0) | (vv == 0) | (ww == 0)
            if zero:
                uu = Float(F64(cx) * F64(by) - F64(cy) * F64(bx))
                vv = Float(F64(ax) * F64(cy) - F64(ay) * F64(cx))
                ww = Float(F64(bx) * F64(ay) - F64(by) * F64(ax))
        outside = ((uu < 0) | (vv < 0) | (ww < 0)) & ((uu > 0) | (vv > 0) | (ww > 0))
        det = uu + vv + ww
        inv = dr.rcp(det)
        inside = ~outside & (det != 0)
        t = Float(dr.inf)
        if dr.hint(plane, mode="scalar"):
            if inside:
                t = plane_t(ray.o64, ray.d64, v0, v1, v2, Float)
        else:
            t = dr.select(inside, (uu * az + vv * bz + ww * cz) * ray.sz * inv, dr.inf)
        hit = inside & (t >= tmin) & (t <= tmax)
        return hit, t, vv * inv, ww * inv
    return test


def main(argv=None) -> int:
    from gridrt.sceneio import load_scene
    from harness.scenes import find_scene
    from harness.timing import Protocol, kernel_timed, time_interleaved

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", nargs="+", default=["Bunny", "Dragon", "Buddha"])
    ap.add_argument("--frames", type=int, default=9)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--backend", choices=("llvm", "cuda"))
    a = ap.parse_args(argv)
    backend = gridrt.backend.resolve(a.backend)
    W = isect.WatertightRay
    tests = {"watertight": isect.INTERSECTORS["watertight"],
             "copy": isect.Intersector(W, ablated(True, True)),
             "no-redo": isect.Intersector(W, ablated(True, False)),
             "no-plane": isect.Intersector(W, ablated(False, True)),
             "no-both": isect.Intersector(W, ablated(False, False)),
             "moller": isect.INTERSECTORS["moller"]}
    print(f"closest hits, 640x480 primary rays, auto grid, on {gridrt.backend.device_name(backend)}; kernel time, "
          f"medians of {a.frames} after {a.warmup} warm-up, taken in turn")
    for name in a.scene:
        scene = load_scene(find_scene(name), width=640, height=480)
        q = gridrt.HitQuery(scene, "watertight", grid="auto", backend=backend)
        O, D = q.device_rays(*scene.camera.primary_rays())
        tr = q.traverser

        def call(test):
            def run():
                tr.isect = test
                dr.eval(tr.closest(O, D))
                dr.sync_thread()
            return kernel_timed(run)
        t = time_interleaved({k: call(v) for k, v in tests.items()}, Protocol(a.warmup, a.frames))
        rays = dr.width(O)
        base = t["watertight"]["kernel_s"]["median"]
        for k, v in t.items():
            ks = v["kernel_s"]["median"]
            print(f"{name:8} {k:11} kernel {ks * 1e3:7.2f} ms  {rays / ks / 1e6:6.1f} Mrays/s  x{base / ks:5.2f}",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
