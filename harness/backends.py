"""``python -m harness backends``: the same variant's images on CUDA and on LLVM, compared directly.

    python -m harness backends save --backend cuda [--scene NAME ...] [--variant gpu-ii ...] [--width 160] --out DIR
    python -m harness backends compare DIR [--backend llvm] [--out results/validation-summary/NAME.md]

One code renders on both backends, so their images should differ only by the order of floating-
point operations (fused multiply-adds, the GPU's approximate rcp/sqrt): ``save`` renders every
scene x variant on one backend (the GPU machine, which has no libLLVM) into ``DIR/images.npz``
(float32, with the device named); ``compare`` renders the same on this machine's backend and
prints, per pair, SSIM, PSNR (sRGB and linear), the off-pixel fraction (1/255 on sRGB) and the
largest linear difference, and writes the table as Markdown. The exit status is 1 when any pair
falls below ``AGREEMENT``.
"""
from __future__ import annotations

import gc
import json
import os
import sys

import numpy as np

from . import gate
from .scenes import scene_paths, size_at_width

DEFAULT_VARIANTS = ("gpu", "gpu-ii", "watertight")

# What two backends of one tracer agree to, measured (results/validation-summary/cuda-vs-llvm.h200.md:
# an NVIDIA H200 against a 2-core AMD EPYC, 160 px wide, gpu / gpu-ii / watertight on every scene):
# 43 of 48 pairs within 1.4e-4 (PSNR >= 104 dB); the other 5 differ in one or two pixels where a ray
# passes an edge (the GPU's fused multiply-adds and approximate rcp/sqrt): SSIM >= 0.997353, PSNR
# >= 44.63 dB (stress_million, gpu), off pixels <= 0.010 %. The thresholds leave a margin under
# those; the off-pixel limit is five times the worst measured.
AGREEMENT = gate.Thresholds(ssim=0.995, psnr_srgb=40.0, off_pixels=0.0005)


def render_all(paths, variants, backend: str, width: int, log=print) -> dict[str, np.ndarray]:
    """{'<scene>/<variant>': (H, W, 3) float32} rendered on ``backend``."""
    import gridrt
    from gridrt.sceneio import load_scene
    out = {}
    for i, path in enumerate(paths, 1):
        name = os.path.splitext(os.path.basename(path))[0]
        w, h = size_at_width(path, width)
        scene = load_scene(path, width=w, height=h)
        for v in variants:
            r = gridrt.Renderer(scene, v, backend=backend)
            out[f"{name}/{v}"] = r.render()
            del r
            gc.collect()
        log(f"[{i}/{len(paths)}] {name} {w}x{h}: {', '.join(variants)}")
    return out


def save(args) -> int:
    import gridrt
    backend = gridrt.backend.resolve(args.backend)
    paths = scene_paths(args.scene)
    images = render_all(paths, args.variant or DEFAULT_VARIANTS, backend, args.width)
    os.makedirs(args.out, exist_ok=True)
    meta = {"backend": backend, "device": gridrt.backend.device_name(backend), "width": args.width}
    np.savez_compressed(os.path.join(args.out, "images.npz"), __meta__=np.array(json.dumps(meta)), **images)
    print(f"{len(images)} images from {meta['device']} in {os.path.join(args.out, 'images.npz')}")
    return 0


def compare(args) -> int:
    import gridrt
    from harness import metrics
    from harness.files import replacing
    data = np.load(os.path.join(args.dir, "images.npz"))
    meta = json.loads(str(data["__meta__"]))
    theirs = {k: data[k] for k in data.files if k != "__meta__"}
    backend = gridrt.backend.resolve(args.backend)
    if backend == meta["backend"]:
        raise SystemExit(f"backends compare: the images in {args.dir} are from {backend} already")
    scenes = sorted({k.split("/")[0] for k in theirs})
    variants = sorted({k.split("/")[1] for k in theirs})
    paths = scene_paths(scenes)
    ours = render_all(paths, variants, backend, meta["width"])
    here = gridrt.backend.device_name(backend)
    lines = [f"# {meta['backend']} against {backend}: the same variant's images", "",
             f"{meta['backend']}: {meta['device']}; {backend}: {here}; {meta['width']} px wide. "
             f"`python -m harness backends compare` (thresholds: SSIM >= {AGREEMENT.ssim}, PSNR >= "
             f"{AGREEMENT.psnr_srgb} dB, off pixels <= {100 * AGREEMENT.off_pixels:g}%).", "",
             "| scene | variant | SSIM | PSNR sRGB | PSNR linear | off pixels | max abs | verdict |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | --- |"]
    failed = 0
    for key in sorted(theirs):
        scene, variant = key.split("/")
        f = metrics.compare(theirs[key], ours[key])
        ok = (f["ssim"] >= AGREEMENT.ssim and f["psnr_srgb"] >= AGREEMENT.psnr_srgb
              and f["off_pixels"] <= AGREEMENT.off_pixels)
        failed += not ok
        lines.append(f"| {scene} | {variant} | {f['ssim']:.6f} | {f['psnr_srgb']:.2f} | {f['psnr_linear']:.2f} | "
                     f"{100 * f['off_pixels']:.3f}% | {f['max_abs']:.2e} | {'agree' if ok else 'DIFFER'} |")
    lines += ["", f"{len(theirs) - failed}/{len(theirs)} pairs agree."]
    print("\n".join(lines))
    if args.out:
        with replacing(args.out) as fh:
            fh.write("\n".join(lines) + "\n")
    return 1 if failed else 0


def main(argv=None) -> int:
    import gridrt

    from . import flags
    ap = flags.Parser(prog="python -m harness backends", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    s = sub.add_parser("save", help="render every scene x variant on one backend into DIR/images.npz")
    s.add_argument("--backend", choices=("llvm", "cuda"))
    s.add_argument("--scene", action="append", type=flags.scene, help="scene name or path; repeatable; default: every scenes/*.toml")
    s.add_argument("--variant", action="append", choices=gridrt.variants.NAMES, help=f"repeatable; default: {' '.join(DEFAULT_VARIANTS)}")
    s.add_argument("--width", type=flags.positive_int, default=160, help="image width (default 160: the images travel back)")
    s.add_argument("--out", type=flags.directory, required=True)
    c = sub.add_parser("compare", help="render the same here and compare")
    c.add_argument("dir", type=flags.existing_directory, help="a folder holding images.npz from 'save'")
    c.add_argument("--backend", choices=("llvm", "cuda"))
    c.add_argument("--out", type=flags.output_file, help="also write the table as Markdown")
    args = ap.parse_args(argv)
    return save(args) if args.command == "save" else compare(args)


if __name__ == "__main__":
    sys.exit(main())
