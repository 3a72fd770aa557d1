"""Does mean FLIP separate correct renders from broken ones at the gate's size?

    python benchmarks/flip_separation.py [--width 96] [--backend llvm]

Renders every scene of scenes/*.toml with every variant of the backend and the broken renders of
tests/test_gate.py (shadows off; the camera turned by one pixel; indices of refraction 10% low),
each against Mitsuba's whitted render of the same scene, and prints each one's mean FLIP beside
SSIM, PSNR and off pixels; then the largest mean FLIP of the correct renders (fp16 apart: its gate
is looser) against the smallest of the broken ones. A FLIP threshold can gate only if the first is
below the second.
"""
from __future__ import annotations

import argparse
import dataclasses
import gc
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--width", type=int, default=96)
    ap.add_argument("--backend", default="llvm", choices=("llvm", "cuda"))
    args = ap.parse_args(argv)

    import gridrt
    from gridrt.sceneio import load_scene
    from harness import gate
    from harness import mitsuba_ref as mr
    from harness.scenes import find_scene, scene_paths, size_at_width

    mi = mr.MITSUBA_VARIANTS[args.backend]
    variants = [v for v in gridrt.variants.NAMES if gridrt.variants.get(v).backend in (None, args.backend)]
    scenes = {}

    def scene(name):
        if name not in scenes:
            path = find_scene(name)
            w, h = size_at_width(path, args.width)
            s = load_scene(path, width=w, height=h)
            scenes[name] = (s, mr.render_whitted(s, mi), mr.render_aov(s, mi))
        return scenes[name]

    def render(s, variant="gpu-ii"):
        r = gridrt.Renderer(s, variant, backend=args.backend)
        try:
            return r.render(), r.primary_hits()
        finally:
            del r
            gc.collect()

    rows = []  # (kind, what, figures)

    def add(kind, what, img, ref, hits=None, aov=None, variant=None):
        res = gate.check(img, ref, hits, aov, variant=variant)
        rows.append((kind, what, res.figures, res.passed))
        f = res.figures
        print(f"{kind:<8} {what:<36} FLIP {f['mean_flip']:.5f}  SSIM {f['ssim']:.6f}  PSNR {f['psnr_srgb']:6.2f}  "
              f"off {100 * f['off_pixels']:6.3f}%  {'PASS' if res.passed else 'FAIL'}", flush=True)

    for path in scene_paths():
        name = os.path.splitext(os.path.basename(path))[0]
        s, ref, aov = scene(name)
        for v in variants:
            img, hits = render(s, v)
            add("fp16" if v == "fp16" else "correct", f"{name} {v}", img, ref, hits, aov, v)
        if name not in ("Pri_III", "Dist_I", "Bunny", "tree_glass"):
            scenes.pop(name)

    for name in ("Pri_III", "Dist_I"):
        s, ref, _ = scene(name)
        add("broken", f"{name} shadows off", mr.render_whitted(s, mi, shadows=False), ref)
    for name in ("Bunny", "Dist_I"):
        s, ref, aov = scene(name)
        cam = s.camera
        right, _, _ = cam.basis()
        dist = np.linalg.norm(cam.target.astype(np.float64) - cam.eye)
        pixel = 2 * np.tan(np.radians(cam.fov) / 2) / cam.height * dist
        img, hits = render(s.replace(camera=dataclasses.replace(cam, target=cam.target + right * pixel)))
        add("broken", f"{name} camera 1 px", img, ref, hits, aov)
    for name in ("Dist_I", "tree_glass"):
        s, ref, aov = scene(name)
        mats = [dataclasses.replace(m, ior=m.ior * 0.9) if m.opacity < 1 else m for m in s.materials]
        img, hits = render(s.replace(materials=mats))
        add("broken", f"{name} ior x 0.9", img, ref, hits, aov)

    def worst(kind, best):
        sel = [(f["mean_flip"], what) for k, what, f, _ in rows if k == kind]
        return best(sel) if sel else (float("nan"), "-")

    hi, hi_what = worst("correct", max)
    hi16, hi16_what = worst("fp16", max)
    lo, lo_what = worst("broken", min)
    print(f"\nwidth {args.width}, {args.backend}: largest mean FLIP of a correct render {hi:.5f} ({hi_what}); "
          f"fp16 {hi16:.5f} ({hi16_what}); smallest of a broken render {lo:.5f} ({lo_what})")
    print("FLIP separates correct (fp16 apart) from broken renders" if hi < lo else
          "FLIP does not separate correct from broken renders: no threshold on it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
