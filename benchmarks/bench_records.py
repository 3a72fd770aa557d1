"""Triangle records side by side in one run: through the reference list (storage ``gather``),
one record per reference (storage ``reference``, ``gridrt.layout.ReferenceStorage``) and, with
``--woop``, Woop's unit-triangle transform per reference (defined here, not in gridrt).

    python benchmarks/bench_records.py [--scene Pri_V Dist_I ...] [--scale 0.5] [--frames 9]
                                       [--hit-size 640x480] [--woop] [--backend llvm|cuda]

Per scene (grid auto): Whitted frames of ``cpu-ii`` (``gpu`` on CUDA) with each record format, in
one kernel and as a compacted wavefront (full packets), at the paper's resolution times --scale;
and closest hits of ``HitQuery.run`` with each on the camera's primary rays at --hit-size, rays on
the device (watertight, the default, and moller over ``gather`` and ``reference``; ``woop`` over
its own records). All contenders frame by frame (call by call) in turn
(``harness.timing.time_interleaved``). Prints medians and each format's speed over ``gather``,
and whether images and hits equal ``gather``'s bit for bit (``reference``'s must: its records hold
the same corners; Woop's arithmetic is another, so its hits differ in the last bits and on rays
through edges).

Woop's records (``WoopStorage``): for triangle (v0, v1, v2) with e1 = v1 - v0, e2 = v2 - v0 and
n = e1 x e2, the rows of the inverse of the matrix [e1 e2 n], each with -row . v0 in w, computed in
double precision and stored in single, in reference order; the triangle id is read from the
reference list beside them (an independent fetch, not a dependent one). The test (``woop``): t
from the third row, u and v from the first two (Woop 2004; Aila and Laine 2009).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

FRAME_FORMS = {"one kernel": False, "compacted": True}   # name -> compact


def register_woop() -> None:
    """Register storage 'woop' and intersector 'woop' for this process."""
    import drjit as dr

    from gridrt import intersectors as isect
    from gridrt import layout, memory

    class WoopStorage(layout.GatherStorage):
        kind = "woop"
        DRJIT_STRUCT = dict.fromkeys(layout._DEVICE_FIELDS + ("rows",), object)

        def __init__(self, scene, grid, types):
            super().__init__(scene, grid, types)
            corners = layout._records(scene, grid, np.float32)["triangles"].reshape(-1, 3, 4)[:, :, :3]
            v0, e1, e2 = corners[:, 0], corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
            frame = np.stack([e1, e2, np.cross(e1, e2)], axis=2)          # columns e1 e2 n
            bad = ~np.isfinite(frame).all(axis=(1, 2))                  # zero-area triangles are NaN
            inv = np.linalg.inv(np.where(bad[:, None, None], np.eye(3), frame))
            inv[bad] = np.nan
            rows = np.concatenate([inv, -np.einsum("fij,fj->fi", inv, v0)[:, :, None]], axis=2)
            refs = grid.tri_index.astype(np.int64)
            rec = rows[refs] if len(refs) else np.zeros((1, 3, 4))
            self.rows = types.Float(layout._aligned(rec, np.float32))

        def reference(self, k, active=True):
            tri = self.ref(k, active)
            return tri, tuple(dr.gather(self.t.Vec4, self.rows, 3 * k + j, active) for j in range(3))

    def woop(ray, r0, r1, r2, tmin, tmax):
        o, d = ray
        dot = lambda r, a: dr.fma(r.x, a.x, dr.fma(r.y, a.y, r.z * a.z))  # noqa: E731
        dz = dot(r2, d)
        t = -(dot(r2, o) + r2.w) / dz
        u = dr.fma(t, dot(r0, d), dot(r0, o) + r0.w)
        v = dr.fma(t, dot(r1, d), dot(r1, o) + r1.w)
        hit = (dz != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= tmin) & (t <= tmax)
        return hit, t, u, v

    layout.STORAGES["woop"] = WoopStorage
    memory.STORAGE_BYTES["woop"] = memory.STORAGE_BYTES["reference"]
    isect.INTERSECTORS["woop"] = isect.Intersector(isect.PlainRay, woop)


def frames(scene, variant, backend, protocol, formats) -> dict:
    """formats: name -> (storage, intersector) of the frames' variant."""
    from gridrt import Renderer
    from gridrt.variants import get
    from harness.timing import frame_timed, time_interleaved

    base = get(variant)
    renderers = {(f, form): Renderer(scene, dataclasses.replace(base, name=f"{base.name}/{f}", storage=s, intersector=i),
                                     backend=backend, compact=compact)
                 for form, compact in FRAME_FORMS.items() for f, (s, i) in formats.items()}
    images = {}
    t = time_interleaved({key: frame_timed(r, images, key) for key, r in renderers.items()}, protocol)
    return {form: {f: {"frame_s": t[(f, form)]["wall_s"]["median"],
                       "same": bool(np.array_equal(images[(f, form)], images[("gather", form)]))} for f in formats}
            for form in FRAME_FORMS}


def hits(scene, size, backend, protocol, queries_of) -> dict:
    """queries_of: label -> (storage, intersector)."""
    import drjit as dr

    import gridrt
    from harness.timing import time_interleaved

    cam = dataclasses.replace(scene.camera, width=size[0], height=size[1])
    o, d = cam.primary_rays()
    queries = {k: gridrt.HitQuery(scene, i, grid="auto", backend=backend, storage=s) for k, (s, i) in queries_of.items()}
    m = next(iter(queries.values())).m
    O, D = m.TensorXf(o), m.TensorXf(d)
    dr.make_opaque(O, D)
    last = {}

    def call(key):
        def run():
            t0 = time.perf_counter()
            h = queries[key].run(O, D)
            dr.eval(h.hit, h.t, h.tri, h.u, h.v)
            dr.sync_thread()
            last[key] = h
            return {"wall": time.perf_counter() - t0}
        return run
    t = time_interleaved({key: call(key) for key in queries}, protocol)
    out = {}
    for k, (s, i) in queries_of.items():
        ref = last[f"{'moller' if i == 'woop' else i}/gather"]
        out[k] = {"mrays": len(o) / t[k]["wall_s"]["median"] / 1e6,
                  "same": all(np.array_equal(getattr(last[k], a).numpy(), getattr(ref, a).numpy())
                              for a in ("hit", "t", "tri", "u", "v"))}
    return out


def main(argv=None) -> int:
    import gridrt
    from harness.files import write_lines_and_json
    from harness.bench import image_size, scaled_scene
    from harness.runs import platform_name
    from harness.timing import Protocol

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", nargs="+", default=["Pri_V", "Dist_I", "Alexandra", "Bunny", "Dragon", "Buddha"])
    ap.add_argument("--backend", choices=("llvm", "cuda"))
    ap.add_argument("--scale", type=float, default=0.5, help="frame resolution factor (default 0.5)")
    ap.add_argument("--hit-size", type=image_size, default=(640, 480), help="primary rays WxH of the hit query")
    ap.add_argument("--woop", action="store_true", help="also Woop's unit-triangle records")
    ap.add_argument("--frames", type=int, default=9)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--out", help="also write the printed lines to this file, and the rows as JSON beside it")
    a = ap.parse_args(argv)
    backend = gridrt.backend.resolve(a.backend)
    variant = "cpu-ii" if backend == "llvm" else "gpu"
    own = gridrt.variants.get(variant).intersector
    formats = {"gather": ("gather", own), "reference": ("reference", own)}
    queries = {f"{i}/{s}": (s, i) for i in ("watertight", "moller") for s in ("gather", "reference")}
    if a.woop:
        register_woop()
        formats["woop"] = ("woop", "woop")
        queries["woop/woop"] = ("woop", "woop")
    lines = [f"Triangle records side by side, grid auto, {platform_name()}, backend {backend}; median of {a.frames} "
             f"after {a.warmup} warm-up, contenders in turn. Frames: {variant} at {a.scale} x the paper's "
             f"resolution, ms and speed over 'gather'; hits: HitQuery.run at {a.hit_size[0]}x{a.hit_size[1]}, rays on "
             "the device, Mrays/s and speed over the same intersector's 'gather' (woop: over moller's); "
             "'=' marks an image or hits equal to gather's bit for bit"]
    head = f"{'scene':<10}" + "".join(f" {form + ': ' + f:>24}" for form in FRAME_FORMS for f in formats) + \
        "".join(f" {q:>24}" for q in queries)
    print(lines[0])
    print(head)
    lines.append(head)
    rows = []
    for name in a.scene:
        scene = scaled_scene(name, a.scale, "auto")
        row = {"scene": name, "frames": frames(scene, variant, backend, Protocol(a.warmup, a.frames), formats),
               "hits": hits(scene, a.hit_size, backend, Protocol(a.warmup, a.frames), queries)}
        rows.append(row)
        cells = ""
        for form in FRAME_FORMS:
            fr = row["frames"][form]
            for f in formats:
                x = fr["gather"]["frame_s"] / fr[f]["frame_s"]
                cells += f" {fr[f]['frame_s'] * 1e3:>12.2f} {x:>9.2f}{'=' if fr[f]['same'] else ' '}"
        for q, (s, i) in queries.items():
            h = row["hits"][q]
            base = row["hits"][f"{'moller' if i == 'woop' else i}/gather"]["mrays"]
            cells += f" {h['mrays']:>12.1f} {h['mrays'] / base:>9.2f}{'=' if h['same'] else ' '}"
        line = f"{name:<10}{cells}"
        print(line, flush=True)
        lines.append(line)
    if a.out:
        write_lines_and_json(a.out, lines, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
