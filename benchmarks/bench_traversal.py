"""A traversal knob on against off, side by side in one run.

    python benchmarks/bench_traversal.py [--knob skip|tests|aligned|tiles|compact|block|threads|revision]
                                         [--against REV] [--structure uniform|kdtree] [--scene Bunny ...]
                                         [--backend llvm|cuda] [--scale 0.5] [--grid auto|scene|N] [--frames 7]
                                         [--hits traced|frozen]

Knobs: ``skip``, empty-space skipping (``skip_empty``) against the paper's plain 3D-DDA; ``tests``,
two triangle tests per loop iteration against one (``tests_per_iteration``); ``aligned``, storage
arrays on 64-byte boundaries (``layout._aligned``) against arrays 4 bytes off them, which the LLVM
backend reads with one gather per record component instead of packet loads; ``tiles``, primary rays
in strips of ``render.TILE_ROWS`` rows against plain row order (``tile_rows=1``; frames only: a
``HitQuery`` traces rays in the order it is given them); ``compact``, the ray list as a wavefront of
compacted shadow and secondary rays against one kernel (``Renderer(compact=...)``; frames only);
``block``, Dr.Jit's LLVM block size (lanes per task of its thread pool) at
``gridrt.backend.LLVM_BLOCK_SIZE``, which frames set around their launches
(``Renderer(llvm_block_size=...)``), against Dr.Jit's default (the hit rates set it around each
call, as a ``HitQuery`` does not set it itself); ``threads``, Dr.Jit's thread pool at ``THREADS_ON``
workers against its default (one per core; ``dr.set_thread_count``, set around every call, outside
the time taken); ``revision``, this tree's tracer against the ``gridrt`` package of git revision
``--against REV`` (default ``main``), imported beside it in the same process (a change's before and
after, timed in turn).
Per scene, at the paper's resolution times --scale: Whitted frames of the variant with the knob on
and off, timed frame by frame in turn (``harness.timing.time_interleaved``), and the closest-hit
rate of ``HitQuery`` on the camera's primary rays (rays already on the device), also in turn:
``--hits traced`` (default) by bare ``Traverser.closest`` calls (moller), which trace anew every call,
``--hits frozen`` by ``HitQuery.run`` (watertight, its frozen kernel replayed), as ``harness bench``.
Prints medians, the on/off ratios, and whether the two images and the two sets of hits are
identical (they must be: no knob changes the answer).
"""
from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import sys
import time
from unittest import mock

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


KNOBS = {"skip": "skip_empty on against off", "tests": "2 triangle tests per iteration against 1",
         "aligned": "aligned storage against misaligned", "tiles": "4-row strips of pixels against rows",
         "compact": "compacted wavefront against one kernel", "block": "gridrt's LLVM block size against Dr.Jit's default",
         "threads": "1 pool thread against the default", "revision": "this tree's gridrt against --against REV's"}
FRAMES_ONLY = ("tiles", "compact")
"""Knobs of the renderer alone (a HitQuery has no tile order and no ray list)."""
PER_CALL = ("block", "threads")
"""Knobs read at every kernel launch, not when a renderer is built: set around each timed call."""
THREADS_ON = 1
_REVISION = {}
"""The ``gridrt`` package of the ``revision`` knob's other side: {'module': package}."""


def load_revision(rev: str):
    """The ``gridrt`` package of git revision ``rev`` as a package of its own (``gridrt_REV``),
    unpacked into a temporary folder; its modules import each other relatively."""
    import importlib
    import subprocess
    import tempfile
    sha = subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", rev], check=True, capture_output=True,
                         text=True).stdout.strip()
    name = f"gridrt_{sha}"
    folder = tempfile.mkdtemp(prefix="gridrt-rev-")
    tar = subprocess.run(["git", "-C", ROOT, "archive", sha, "gridrt"], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", folder], input=tar, check=True)
    os.rename(os.path.join(folder, "gridrt"), os.path.join(folder, name))
    sys.path.insert(0, folder)
    _REVISION["module"] = importlib.import_module(name)
    return _REVISION["module"]


def package(name: str, on: bool):
    """The gridrt package a contender is built with: the revision's for the ``revision`` knob
    off, else this tree's."""
    import gridrt
    return _REVISION["module"] if name == "revision" and not on else gridrt


def same_scene(scene, pkg):
    """``scene`` as a Scene of ``pkg`` (read again from its file, at its size and grid)."""
    import gridrt
    if pkg is gridrt:
        return scene
    cam = scene.camera
    return pkg.sceneio.load_scene(scene.source, width=cam.width, height=cam.height, grid=scene.grid)


@contextlib.contextmanager
def thread_count(n: int):
    """Dr.Jit's thread pool at ``n`` workers inside the context."""
    import drjit as dr
    old = dr.thread_count()
    dr.set_thread_count(n)
    try:
        yield
    finally:
        dr.set_thread_count(old)


def knob(name: str, on: bool, backend: str, frames: bool = True):
    """(context manager, Renderer (frames) or HitQuery keyword arguments) with the knob set.

    Module settings are read when a renderer or query is built or first traced, so build and
    render once inside the context."""
    from gridrt import backend as gbackend
    from gridrt import layout
    if name == "revision":  # the package is the knob (``package``)
        return contextlib.nullcontext(), {}
    if name == "skip":
        return contextlib.nullcontext(), {"skip_empty": on}
    if name == "compact":
        return contextlib.nullcontext(), {"compact": on}
    if name == "tests":
        return contextlib.nullcontext(), {"tests_per_iteration": 2 if on else 1}
    if name == "block":
        size = gbackend.LLVM_BLOCK_SIZE if on else None
        # a frame sets its block size around its own launches; a HitQuery's bare calls do not
        return (contextlib.nullcontext(), {"llvm_block_size": size}) if frames else (gbackend.llvm_block_size(size), {})
    if name == "threads":
        return (thread_count(THREADS_ON) if on else contextlib.nullcontext()), {}
    if on:  # the other knobs are on in the tracer as it stands
        return contextlib.nullcontext(), {}
    if name == "aligned":
        aligned = layout._aligned
        return mock.patch.object(layout, "_aligned", lambda a, dtype, align=64: _misaligned(aligned(a, dtype, align))), {}
    return contextlib.nullcontext(), {"tile_rows": 1}


def per_call(name: str, on: bool, backend: str, frames: bool):
    """The knob's setting for one timed call (a no-op for knobs set when building)."""
    return knob(name, on, backend, frames)[0] if name in PER_CALL else contextlib.nullcontext()


def _misaligned(a: np.ndarray) -> np.ndarray:
    """A copy of ``a`` whose data starts 4 bytes past a 64-byte boundary."""
    raw = np.empty(a.nbytes + 68, np.uint8)
    start = (-raw.ctypes.data) % 64 + 4
    out = raw[start:start + a.nbytes].view(a.dtype)
    out[:] = a
    return out


def frames(scene, variant, backend, protocol, name, structure="uniform"):
    from harness.timing import frame_timed, time_interleaved
    rs = {}
    for on in (False, True):
        setting, kw = knob(name, on, backend)
        pkg = package(name, on)
        with setting:
            rs[on] = pkg.Renderer(same_scene(scene, pkg), variant, backend=backend, structure=structure, **kw)
            rs[on].render()  # traced (and frozen) with the knob set
    images = {}
    t = time_interleaved({on: frame_timed(r, images, on, lambda on=on: per_call(name, on, backend, frames=True))
                          for on, r in rs.items()}, protocol)
    same = bool(np.array_equal(images[False], images[True]))
    return rs[True], {on: t[on]["wall_s"]["median"] for on in rs}, same


def hit_rates(scene, backend, repeats, name, structure="uniform", frozen=False):
    """({False: Mrays/s, True: Mrays/s}, same hits) of the knob off and on, call by call in turn.

    frozen=False: ``Traverser.closest`` (moller) called bare, traced anew every call; True:
    ``HitQuery.run`` as a user calls it (its default intersector, watertight), its frozen kernel
    recorded in the first call (with the knob set) and replayed, as ``harness bench`` times it."""
    import drjit as dr

    o, d = scene.camera.primary_rays()
    qs = {}
    for on in (False, True):
        setting, kw = knob(name, on, backend, frames=False)
        pkg = package(name, on)
        with setting:
            grid = scene.grid if structure == "uniform" else "auto"   # a kd-tree picks its own planes
            isect = () if frozen else ("moller",)
            qs[on] = pkg.HitQuery(same_scene(scene, pkg), *isect, grid=grid, backend=backend, structure=structure,
                                  **kw)
    if frozen:
        O, D = qs[True].m.TensorXf(o), qs[True].m.TensorXf(d)
    else:
        O, D = qs[True].device_rays(o, d)

    def call(q):
        if not frozen:
            return list(q.traverser.closest(O, D))
        h = q.run(O, D)
        return [h.hit, h.t, h.tri, h.u, h.v]
    secs, hits = {False: [], True: []}, {}
    for i in range(repeats + 1):
        for on, q in qs.items():
            with per_call(name, on, backend, frames=False):  # set outside the time taken
                t0 = time.perf_counter()
                res = call(q)
                dr.eval(res)
                dr.sync_thread()
                dt = time.perf_counter() - t0
            if i:
                secs[on].append(dt)
            else:
                hits[on] = [a.numpy() for a in res]
    same = all(np.array_equal(a, b) for a, b in zip(hits[False], hits[True]))
    return {on: len(o) / statistics.median(s) / 1e6 for on, s in secs.items()}, same


def main(argv=None) -> int:
    import gridrt
    from harness.bench import scaled_scene
    from harness.measure import Protocol

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--knob", choices=tuple(KNOBS), default="skip")
    ap.add_argument("--scene", nargs="+", default=["Pri_V", "Dist_III", "Alexandra", "Bunny", "Dragon", "Buddha"])
    ap.add_argument("--variant", default="gpu-ii")
    ap.add_argument("--backend", choices=("llvm", "cuda"))
    ap.add_argument("--scale", type=float, default=1.0, help="resolution factor (default 1: the paper's)")
    ap.add_argument("--grid", default="auto", help="'auto' (default), 'scene' (the file's), or N")
    ap.add_argument("--frames", type=int, default=7)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--structure", choices=gridrt.structures.NAMES, default="uniform",
                    help="the acceleration structure (default uniform; the grid-only knobs need it)")
    ap.add_argument("--hits", choices=("traced", "frozen"), default="traced",
                    help="closest hits by bare Traverser.closest calls (moller, traced every call; default) or by "
                         "HitQuery.run (watertight, frozen), as harness bench takes them")
    ap.add_argument("--against", metavar="REV", default="main", help="the revision of --knob revision (default main)")
    a = ap.parse_args(argv)
    if a.knob == "revision":
        load_revision(a.against)
    backend = gridrt.backend.resolve(gridrt.variants.get(a.variant).backend or a.backend)
    against = f" ({a.against})" if a.knob == "revision" else ""
    print(f"{KNOBS[a.knob]}{against}, {a.variant}, on {gridrt.backend.device_name(backend)}; "
          f"medians of {a.frames} after {a.warmup} warm-up, taken in turn")
    print(f"{'scene':<10} {'size':>9} {'grid':>12} {'off fps':>8} {'on fps':>8} {'x':>5} {'same image':>10} "
          f"{'off Mray/s':>10} {'on Mray/s':>10} {'x':>5} {'same hits':>9}")
    for name in a.scene:
        scene = scaled_scene(name, a.scale, a.grid)
        w, h = scene.camera.width, scene.camera.height
        r, wall, same_img = frames(scene, a.variant, backend, Protocol(a.warmup, a.frames), a.knob, a.structure)
        rays = "-"
        if a.knob not in FRAMES_ONLY:
            rate, same_hits = hit_rates(scene, backend, a.frames, a.knob, a.structure, a.hits == "frozen")
            rays = (f"{rate[False]:>10.1f} {rate[True]:>10.1f} {rate[True] / rate[False]:>5.2f} "
                    f"{str(same_hits):>9}")
        stats = r.grid.stats
        shape = f"depth {stats.depth}" if hasattr(stats, "depth") else "x".join(map(str, stats.resolution))
        print(f"{name:<10} {f'{w}x{h}':>9} {shape:>12} "
              f"{1 / wall[False]:>8.1f} {1 / wall[True]:>8.1f} {wall[False] / wall[True]:>5.2f} {str(same_img):>10} "
              f"{rays}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
