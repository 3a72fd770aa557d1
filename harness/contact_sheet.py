"""`python -m harness.contact_sheet`: every scene in scenes/ rendered with gpu-ii, on one sheet.

Writes results/scenes.png. Scenes render at their own aspect ratio, scaled to --width pixels wide.
"""
from __future__ import annotations

import sys
import time

from .scenes import scene_paths, size_at_width


def render_all(paths, width=320, variant="gpu-ii", backend=None, log=print):
    from gridrt import Renderer
    from gridrt.sceneio import load_scene

    out = []
    for i, path in enumerate(paths):
        w, h = size_at_width(path, width)
        scene = load_scene(path, width=w, height=h)
        t0 = time.perf_counter()
        r = Renderer(scene, variant, backend=backend)
        img = r.render()
        log(f"[{i + 1}/{len(paths)}] {scene.name}: {scene.num_triangles:,} triangles, "
            f"{time.perf_counter() - t0:.1f} s")
        out.append((scene, img))
    return out


def sheet(rendered, path, columns=4):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gridrt.image import srgb_encode

    rows = (len(rendered) + columns - 1) // columns
    fig, axes = plt.subplots(rows, columns, figsize=(4 * columns, 3.4 * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, (scene, img) in zip(axes.flat, rendered):
        ax.imshow(srgb_encode(img))
        ax.set_title(f"{scene.name}\n{scene.num_objects} objects, {scene.num_lights} lights, "
                     f"{scene.num_triangles:,} triangles", fontsize=9)
    fig.tight_layout()
    from harness.files import replacing
    with replacing(path, "wb") as f:
        fig.savefig(f, format="png", dpi=90)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    from . import flags
    p = flags.Parser(prog="python -m harness.contact_sheet", description=__doc__)
    p.add_argument("--scenes", nargs="*", type=flags.existing_file, help="scene files (default: scenes/*.toml)")
    p.add_argument("--width", type=flags.positive_int, default=320)
    p.add_argument("--backend", choices=("cuda", "llvm"))
    p.add_argument("-o", "--output", type=flags.output_file, default="results/scenes.png")
    a = p.parse_args(argv)
    rendered = render_all(a.scenes or scene_paths(), a.width, backend=a.backend)
    print("wrote", sheet(rendered, a.output))
    return 0


if __name__ == "__main__":
    sys.exit(main())
