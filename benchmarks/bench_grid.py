"""Grid build times: the Dragon at the paper's 92^3, the Bunny at 'auto', and a ~1M-triangle Dragon.

Run: .venv/bin/python benchmarks/bench_grid.py [--repeat 5] [--no-large]
Prints the median build time of ``repeat`` builds and the grid's stats. Figures only, no asserts.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from gridrt.grid import build_grid  # noqa: E402
from gridrt.sceneio import read_obj  # noqa: E402

MESHES = Path(__file__).resolve().parents[1] / "scenes" / "meshes"


def load_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V,3) float32, faces (F,3) int32) of a shipped mesh."""
    mesh = read_obj(str(path))
    return mesh.vertices, mesh.faces


def subdivide(vertices: np.ndarray, faces: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Split every triangle into m*m (a triangle soup, (F*m*m*3, 3) vertices)."""
    t = vertices[faces].astype(np.float64)                      # (F, 3, 3)
    parts = [[(a, b), (a + 1, b), (a, b + 1)] for a in range(m) for b in range(m - a)]
    parts += [[(a + 1, b), (a + 1, b + 1), (a, b + 1)] for a in range(m) for b in range(m - a - 1)]
    soups = []
    for corners in parts:
        w = np.array([[1 - (i + j) / m, i / m, j / m] for i, j in corners])  # (3 corners, 3 weights)
        soups.append(np.einsum("cw,fwk->fck", w, t))
    tris = np.concatenate(soups).astype(np.float32)
    return tris.reshape(-1, 3), np.arange(len(tris) * 3).reshape(-1, 3)


def bench(name: str, vertices, faces, spec, repeat: int) -> None:
    times, g = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        g = build_grid(vertices, faces, spec)
        times.append(time.perf_counter() - t0)
    s = g.stats
    print(f"{name}: {len(faces):,} triangles, grid {'x'.join(map(str, s.resolution))} ({spec!r}): "
          f"build median {statistics.median(times):.3f} s of {repeat} (min {min(times):.3f}, max {max(times):.3f})")
    print(f"    cells {s.cells:,}, empty {s.empty_fraction:.1%}, references {s.references:,}, "
          f"mean per non-empty {s.mean_per_nonempty:.2f}, max per cell {s.max_per_cell}, "
          f"{s.bytes / 2**20:.1f} MiB")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-large", action="store_true", help="skip the ~1M-triangle scene")
    args = ap.parse_args()
    dragon = load_obj(MESHES / "dragon.obj.gz")
    bench("Dragon", *dragon, 92, args.repeat)
    bench("Bunny", *load_obj(MESHES / "stanford-bunny.obj.gz"), "auto", args.repeat)
    bench("Dragon", *dragon, "auto", args.repeat)
    if not args.no_large:
        bench("Dragon subdivided 3x3", *subdivide(*dragon, 3), "auto", max(1, args.repeat // 2))


if __name__ == "__main__":
    main()
