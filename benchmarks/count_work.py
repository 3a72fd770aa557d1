"""Count the work of primary rays before tuning: triangles tested and cells (or kd-tree nodes)
stepped per ray, and how busy SIMD lanes stay (mean over max iterations in packets of --lanes rays).

    python benchmarks/count_work.py [--scene Bunny] [--grid 40 80 auto] [--intersector moller]
                                    [--structure uniform two-level kdtree]

Each uniform grid is counted with the plain 3D-DDA and with empty-space skipping (``skip_empty``);
another structure once, built with its 'auto' spec (its steps are node steps: a descent, a leaf
entered or a subtree popped).
"""
from __future__ import annotations

import argparse
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def main(argv=None) -> int:
    import gridrt
    from gridrt.intersectors import NAMES as INTERSECTORS
    from gridrt.sceneio import load_scene
    from harness.scenes import find_scene

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="Bunny")
    ap.add_argument("--grid", nargs="+", default=["40", "80", "auto"])
    ap.add_argument("--intersector", default="moller", choices=INTERSECTORS)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--lanes", type=int, default=8)
    ap.add_argument("--backend", choices=("llvm", "cuda"))
    ap.add_argument("--structure", nargs="+", choices=gridrt.structures.NAMES, default=["uniform"])
    a = ap.parse_args(argv)
    scene = load_scene(find_scene(a.scene), width=a.width, height=a.height)
    o, d = scene.camera.primary_rays()
    print(f"{scene.name}: {scene.num_triangles:,} triangles, {len(o):,} primary rays")
    print(f"{'structure':<14} {'skip':<5} {'rays in box':>12} {'tris/ray':>9} {'steps/ray':>10} {'iterations':>10} "
          f"{'lane use':>9}")
    runs = [("uniform", g, skip) for g in a.grid for skip in (False, True)] if "uniform" in a.structure else []
    runs += [(s, "auto", None) for s in a.structure if s != "uniform"]
    for structure, g, skip in runs:
        q = gridrt.HitQuery(scene, a.intersector, grid="auto" if g == "auto" else int(g), backend=a.backend,
                            skip_empty=skip, structure=structure)
        O, D = q.device_rays(o, d)
        _, work = q.traverser.closest(O, D, count=True)
        tested, stepped, iters = work.tested.numpy(), work.stepped.numpy(), work.iterations.numpy()
        inside = iters > 0
        n = len(iters) // a.lanes * a.lanes
        packets = iters[:n].reshape(-1, a.lanes)
        use = packets.sum() / max(1, (packets.max(axis=1) * a.lanes).sum())
        st = q.grid.stats
        label = "x".join(map(str, st.resolution)) if structure == "uniform" else \
            f"{structure} d{st.depth}" if hasattr(st, "depth") else f"{structure} {'x'.join(map(str, st.resolution))}"
        on = "—" if skip is None else "on" if skip else "off"
        print(f"{label:<14} {on:<5} {inside.mean():>12.2f} {tested[inside].mean():>9.1f} "
              f"{stepped[inside].mean():>10.1f} {iters[inside].mean():>10.1f} {use:>9.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
