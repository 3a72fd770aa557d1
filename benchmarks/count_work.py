"""Count the work of primary rays before tuning: triangles tested and cells (or kd-tree nodes)
stepped per ray, and how busy SIMD lanes stay (mean over max iterations in packets of --lanes rays).

    python benchmarks/count_work.py [--scene Bunny] [--grid 40 80 auto] [--intersector moller]
                                    [--structure uniform two-level kdtree]

Each uniform grid is counted with the plain 3D-DDA and with empty-space skipping (``skip_empty``);
another structure once, built with its 'auto' spec (its steps are node steps: a descent, a leaf
entered or a subtree popped). ``--repeats`` also counts, per ray in the box (as the table), the
tests of a triangle already tested as the last or one of the last two before it (a triangle
referenced by several cells is tested in each: what skipping such a reference, or mailboxing, would
save), the tests that meet the triangle (t in any range) and those that give a new closest hit.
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
    ap.add_argument("--repeats", action="store_true",
                    help="also count repeated tests of the last one or two triangles (uniform grids)")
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
        if a.repeats and skip:
            r = repeats(q, O, D)
            print(f"{'':<14} {'':<5} per ray: {r['tested']:.2f} tests, {r['last1']:.2f} of the triangle tested last, "
                  f"{r['last2']:.2f} of one of the last two; {r['met']:.2f} meet it, {r['closer']:.2f} give a closer hit")
    return 0


def repeats(q, O, D) -> dict:
    """Means over the rays in the grid's box: tests, repeats of the last (last1) and of one of the
    last two (last2) triangles tested, tests meeting the triangle (met), new closest hits (closer)."""
    import drjit as dr

    from gridrt import visitors as V

    class Tally:
        DRJIT_STRUCT = dict.fromkeys(("best", "l1", "l2", "tested", "last1", "last2", "met", "closer"), object)

        def __init__(self, best=None, l1=None, l2=None, tested=None, last1=None, last2=None, met=None, closer=None):
            self.best, self.l1, self.l2 = best, l1, l2
            self.tested, self.last1, self.last2, self.met, self.closer = tested, last1, last2, met, closer

    class Counting(V.Closest):
        def start(self):
            U = self.types.m.UInt32
            return Tally(super().start(), U(V.INVALID), U(V.INVALID), *(U(0) for _ in range(5)))

        def visit(self, s, k, where, active):
            tri, (v0, v1, v2) = self.storage.reference(k)
            hit, th, u, v = self.isect.test(self.ray, v0, v1, v2, self.lo_t, self.hi_t)
            U = self.types.m.UInt32
            one = lambda c: dr.select(c, U(1), U(0))  # noqa: E731
            closer = hit & (th < s.best.t)
            best, _ = super().visit(s.best, k, where, active)
            return Tally(best, U(tri), U(s.l1), s.tested + 1, s.last1 + one(tri == s.l1),
                         s.last2 + one((tri == s.l1) | (tri == s.l2)), s.met + one(dr.isfinite(th)),
                         s.closer + one(closer)), None

        def horizon(self, s):
            return s.best.t

        def result(self, s):
            return s

    tr = q.traverser
    entry = tr.dda.enter(O, D, 0.0, dr.inf, True)
    visitor = tr._visitor(Counting, O, D, 0.0, dr.inf)
    s, _ = tr.dda.walk(entry, visitor, visitor.start(), tr.per_iteration)
    dr.eval(s, entry.search)
    box = entry.search.numpy()
    return {f: getattr(s, f).numpy()[box].mean() for f in ("tested", "last1", "last2", "met", "closer")}


if __name__ == "__main__":
    sys.exit(main())
