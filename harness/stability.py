"""`python -m harness stability`: numerical stress cases for gridrt and the report results/stability.md.

Every case runs each intersector (classic, moller, watertight) in each precision (fp16 storage,
fp32, fp64) and measures one rate or error per sub-case against a ground truth: the float64 brute
force of ``harness.bruteforce``, or a closed form where one exists (a ray from inside a closed mesh
must hit it; a ray near a zero-area triangle must miss; a closed mirror box returns exactly
``(max_depth + 1) * ka`` in every pixel). Each table also gives the speed of the calls it made.

Cases (``CASES``):

* ``watertight``: rays from inside closed meshes in random directions and aimed exactly at shared
  edges and vertices; the miss rate.
* ``self_intersection``: rays leaving hit points (reflection, refraction, shadow) with the offset
  policy of ``gridrt.whitted``, on spheres whose coordinates range over 1e-8 .. 1e8.
* ``acne``: images of a small scene scaled from 1e-8 to 1e8 against the fp64 image at scale 1.
* ``grazing``: axis-parallel rays, exact +0.0/-0.0 direction components, rays in grid planes,
  through cell corners, and nearly parallel to a triangle.
* ``scale``: a soup scaled from 1e-6 to 1e6 and translated up to 1e7.
* ``degenerate``: collinear and zero-area triangles, slivers, 1000 copies of one triangle.
* ``grid``: 1x1x1, the largest grid under a memory budget, a flat scene, every triangle in one
  cell, one triangle in every cell.
* ``invalid``: rays with NaN/Inf components, tmin > tmax, NaN bounds, a zero direction.
* ``shading``: the Renderer at max_depth 0 and 64, total internal reflection, transparent scenes.

The case functions return ``CaseTable`` objects (the tests assert bounds on them); ``main`` runs them
all and writes the markdown report. What the cases share is in ``harness.stability_core``; the
hit-query cases are in ``harness.stability_hits``, the image cases in ``harness.stability_images``.
"""
from __future__ import annotations

import math
import os
import sys
import time

import numpy as np

from gridrt import structures
from gridrt.intersectors import NAMES as INTERSECTORS
from gridrt.offset import OFFSET_ULPS

from .stability_core import ENGINES, REFERENCE, CaseTable, Tracer, engine_label
from .stability_hits import (case_degenerate, case_grazing, case_grid, case_invalid, case_scale,
                             case_self_intersection, case_watertight)
from .stability_images import case_acne, case_moved, case_shading

REPORT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "results", "stability.md")
"""Where the report goes by default, wherever the command runs from (README: results/stability.md)."""


# -- the report --------------------------------------------------------------------------------------------

CASES = {
    "watertight": case_watertight,
    "self_intersection": case_self_intersection,
    "acne": case_acne,
    "moved": case_moved,
    "grazing": case_grazing,
    "scale": case_scale,
    "degenerate": case_degenerate,
    "grid": case_grid,
    "invalid": case_invalid,
    "shading": case_shading,
}


IMAGE_WIDTHS = {"acne": 64, "moved": 64, "shading": 32}
"""Image width of the cases that render (``ray_scale`` scales their pixel count)."""


def run_cases(tr: Tracer, names, ray_scale: float = 1.0, max_bytes: int = 2**28, log=None) -> list[CaseTable]:
    """Run the named cases; ``ray_scale`` multiplies every case's default ray count."""
    sizes = {"watertight": 20000, "self_intersection": 4000, "grazing": 4000, "scale": 3000,
             "degenerate": 4000, "grid": 3000, "invalid": 2000}
    tables = []
    for name in names:
        t0 = time.perf_counter()
        fn = CASES[name]
        if name in IMAGE_WIDTHS:
            out = fn(tr, width=max(8, int(round(IMAGE_WIDTHS[name] * math.sqrt(ray_scale)))))
        elif name == "grid":
            out = fn(tr, max(100, int(sizes[name] * ray_scale)), max_bytes=max_bytes)
        else:
            out = fn(tr, max(100, int(sizes[name] * ray_scale)))
        tables += out
        if log:
            log(f"{name}: {time.perf_counter() - t0:.1f} s")
    return tables


def _worst(table: CaseTable, rows, columns=None):
    vals = []
    for row in rows:
        for c in columns or table.columns:
            v = table.cells.get((row, c))
            if isinstance(v, (int, float)):
                vals.append(v)
    return max(vals) if vals else float("nan")


def headline(tables: list[CaseTable]) -> list[str]:
    """The report's summary lines (percentages of rays or pixels)."""
    by = {t.key: t for t in tables}
    pct = lambda x: "n/a" if x != x else ("0" if x == 0 else f"{100 * x:.3g}%")
    out = []
    if "watertight" in by:
        t = by["watertight"]
        out.append("Watertightness (worst miss rate of rays that must hit, over random, edge and vertex "
                   "rays, a sphere at 0 and at 1.5e5, a plane at x = 1e6): "
                   + ", ".join(f"{i} fp32 {pct(_worst(t, [engine_label(i, 'fp32')]))}" for i in INTERSECTORS)
                   + f"; watertight fp64 {pct(_worst(t, [engine_label('watertight', 'fp64')]))}; "
                   f"the float64 brute force itself {pct(_worst(t, [REFERENCE]))}.")
    if "self_intersection" in by and "lost_by_scale" in by:
        t, s = by["self_intersection"], by["lost_by_scale"]
        rows32 = [engine_label(i, p) for i in INTERSECTORS for p in ("fp32", "fp64")]
        out.append(f"Self-intersection (hit points with coordinates 1e-8 .. 1e8, offsets of "
                   f"{OFFSET_ULPS} float spacings): "
                   + ", ".join(f"{r} {pct(_worst(t, [r], ['reflection self-hit', 'refraction self-hit', 'shadow self-hit']))}"
                               for r in rows32)
                   + f" of reflection, refraction and shadow rays hit the surface they left; "
                   f"{pct(_worst(s, rows32))} of refracted rays miss the far side of the sphere, at any scale.")
    if "acne" in by and "leaks" in by:
        a, l = by["acne"], by["leaks"]
        rows32 = [engine_label(i, p) for i in INTERSECTORS for p in ("fp32", "fp64")]
        out.append(f"Shadow acne in images (fp32/fp64), scenes scaled 1e-8 .. 1e8: "
                   + ", ".join(f"{r} {pct(_worst(a, [r]))}" for r in rows32)
                   + f" of pixels; light leaks at most {pct(_worst(l, rows32))}.")
    if "moved" in by:
        t = by["moved"]
        scaled = [c for c in t.columns if c.startswith("s=")]
        moved = [c for c in t.columns if c.startswith("T=")]
        near = [c for c in moved if float(c[2:]) <= 1e4]
        far = [c for c in moved if float(c[2:]) > 1e4]
        r32 = [engine_label(i, "fp32") for i in INTERSECTORS]
        r64 = [engine_label(i, "fp64") for i in INTERSECTORS]
        out.append(f"Scaled or moved images (pixels off by 1/255 against the scene in place): scaled "
                   f"1e-6 .. 1e6 at most {pct(_worst(t, r32 + r64, scaled))} (fp32/fp64); moved up to 1e6, "
                   f"fp64 at most {pct(_worst(t, r64, moved))}; fp32 at most {pct(_worst(t, r32, near))} up to "
                   f"1e4 and " + ", ".join(f"{pct(_worst(t, r32, [c]))} at {c[2:]}" for c in far)
                   + " (its hit points there are coarser than the scene's detail).")
    if "scale" in by and "offset" in by:
        rows = [engine_label(i, "fp32") for i in INTERSECTORS]
        out.append("Scale sweep 1e-6 .. 1e6 and offsets up to 1e7 (fp32 mismatch rate against the brute force): "
                   + ", ".join(f"{r} {pct(max(_worst(by['scale'], [r]), _worst(by['offset'], [r])))}" for r in rows)
                   + ".")
    if "degenerate" in by:
        t = by["degenerate"]
        out.append(f"Degenerate triangles: rays within 1e-6 of collinear or zero-area triangles hit them at a "
                   f"rate of {pct(_worst(t, [engine_label(*e) for e in ENGINES], ['collinear / zero-area']))} "
                   f"(every engine); slivers 1e-7 wide: "
                   f"watertight fp32 {pct(t.get('watertight', 'fp32', 'sliver 1e-07'))}, fp64 "
                   f"{pct(t.get('watertight', 'fp64', 'sliver 1e-07'))}.")
    if "invalid" in by:
        t = by["invalid"]
        out.append(f"Invalid rays (NaN/Inf, tmin > tmax, NaN bounds, zero direction): hit rate "
                   f"{pct(_worst(t, t.rows()))}, no exceptions.")
    nan = sum(getattr(t, "nan", 0) for t in tables)
    if "shading" in by:
        out.append(f"Shading extremes: mirror box at depth 64 within "
                   f"{_worst(by['shading'], by['shading'].rows(), ['mirror box, depth 64']):.2g} of 65 ka, "
                   f"total internal reflection within "
                   f"{_worst(by['shading'], by['shading'].rows(), ['TIR cube, depth 64']):.2g}; "
                   f"NaN or infinite pixel values in all rendered images: {nan}.")
    return out


def _device(backend: str) -> str:
    from gridrt.backend import device_name
    return f"{backend.upper()} backend on {device_name(backend)}"


def report(tables: list[CaseTable], backend: str, command: str, seconds: float) -> str:
    import drjit as dr
    lines = ["# Numerical stability and robustness", "",
             f"Generated by `{command}` in {seconds:.0f} s; {_device(backend)}; Dr.Jit {dr.__version__}, "
             f"numpy {np.__version__}.", "",
             "Columns are sub-cases; rows are intersector x precision ('fp16' stores vertices in half "
             "precision and computes in fp32). Rates are fractions of rays (or pixels). The last column is "
             "the speed of the calls that produced the row (hit queries: numpy in, numpy out, grid build "
             "excluded; images: frames per second).", "", "## Headline", ""]
    lines += [f"* {h}" for h in headline(tables)]
    lines += ["", "## Cases", ""]
    for t in tables:
        lines.append(t.markdown())
    return "\n".join(lines)


def write_text(path: str, text: str) -> str:
    """Write ``text`` to ``path`` through a temporary file and a rename: a run that fails half-way
    leaves the previous report whole."""
    from harness.files import replacing
    with replacing(path) as fh:
        fh.write(text)
    return path


def main(argv=None) -> int:
    from . import flags
    p = flags.Parser(prog="python -m harness stability", description=__doc__.split("\n")[0])
    p.add_argument("--backend", choices=("cuda", "llvm"))
    p.add_argument("--cases", nargs="+", choices=tuple(CASES), default=list(CASES), metavar="CASE",
                   help=f"cases to run (default all: {', '.join(CASES)})")
    p.add_argument("--ray-scale", type=flags.positive_float, default=1.0,
                   help="multiply every case's ray count (and image size) by this factor (default 1)")
    p.add_argument("--repeats", type=flags.count, default=2, help="timed calls after the first (0: time the first)")
    p.add_argument("--max-bytes", type=flags.positive_int, default=2**28, help="memory budget of the largest-grid case")
    p.add_argument("--structure", choices=structures.NAMES, default="uniform",
                   help="acceleration structure (default uniform)")
    p.add_argument("-o", "--output", type=flags.output_file,
                   help="the report (default: results/stability.md in the repository; "
                   "results/stability.STRUCTURE.md for another structure)")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    tr = Tracer(args.backend, args.repeats, args.structure)
    if args.output is None:
        args.output = REPORT if args.structure == "uniform" else f"{os.path.splitext(REPORT)[0]}.{args.structure}.md"
    log = lambda msg: print(msg, file=sys.stderr, flush=True)
    tables = run_cases(tr, args.cases, args.ray_scale, args.max_bytes, log)
    command = "python -m harness stability " + " ".join(argv if argv is not None else sys.argv[1:])
    text = report(tables, tr.backend, command.strip(), time.perf_counter() - t0)
    write_text(args.output, text)
    for line in headline(tables):
        print("*", line)
    print("wrote", args.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
