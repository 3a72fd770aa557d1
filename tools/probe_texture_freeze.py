"""Can this Dr.Jit freeze a function that reads a hardware texture? A minimal reproducer.

    python tools/probe_texture_freeze.py [--backend cuda|llvm]

One ``Texture2f`` (16x16, one channel, nearest filter, ``use_accel=True``) is read by a function
frozen with ``dr.freeze`` in each of the forms a caller can give it:

* ``direct``: the texture is an argument;
* ``struct``: it is a member of a ``DRJIT_STRUCT`` argument;
* ``dataclass``: it is a field of a dataclass argument;
* ``state_fn``: it is returned by ``state_fn`` (the function reads it from its closure);
* ``closure``: the function reads it from its closure only (Dr.Jit 1.5 captures closures);

each with the texture built ``migrate=True`` (Dr.Jit's default: on CUDA the data then lives only in
the CUDA array and the texture's tensor is released) and ``migrate=False`` (the tensor is kept).
Every form runs in a child process, because a failed replay can abort the process. A form passes
when four calls (one recording, three replays) return the unfrozen result bit for bit and the
function was recorded once. Prints one line a form and exits 0 when at least one form passes.

``--gridrt SCENE`` checks gridrt's own frames instead: ``gpu-ii`` (textures) rendered traced and, in
a child process, frozen; passes when every frozen frame equals the traced one bit for bit after a
single recording, and prints both frame and kernel times (medians).
"""
import argparse
import subprocess
import sys
from dataclasses import dataclass

FORMS = ("direct", "struct", "dataclass", "state_fn", "closure")


def child(backend, form, migrate):
    # No `from __future__ import annotations` here: Dr.Jit traverses a dataclass by its field
    # annotations, which must be types, not strings.
    import drjit as dr
    import numpy as np

    m = getattr(dr, backend)
    data = np.arange(16 * 16, dtype=np.float32).reshape(16, 16, 1)
    tex = m.Texture2f(m.TensorXf(data), use_accel=True, migrate=migrate,
                      filter_mode=dr.FilterMode.Nearest, wrap_mode=dr.WrapMode.Clamp)

    def read(t, k):
        pos = m.Array2f((m.Float(k % 16) + 0.5) / 16, (m.Float(k // 16) + 0.5) / 16)
        return t.eval(pos)[0] * 2.0

    class Struct:
        DRJIT_STRUCT = {"tex": m.Texture2f, "scale": m.Float}

        def __init__(self, tex=None, scale=None):
            self.tex, self.scale = tex, scale

    @dataclass
    class Fields:
        tex: m.Texture2f
        scale: m.Float

    k = dr.arange(m.UInt32, 256)
    if form == "direct":
        f = dr.freeze(lambda t, k: read(t, k))
        call = lambda: f(tex, k)
    elif form == "struct":
        s = Struct(tex, m.Float(1))
        f = dr.freeze(lambda s, k: read(s.tex, k) * s.scale)
        call = lambda: f(s, k)
    elif form == "dataclass":
        s = Fields(tex, m.Float(1))
        f = dr.freeze(lambda s, k: read(s.tex, k) * s.scale)
        call = lambda: f(s, k)
    elif form == "state_fn":
        f = dr.freeze(lambda k: read(tex, k), state_fn=lambda k: (tex,))
        call = lambda: f(k)
    else:
        f = dr.freeze(lambda k: read(tex, k))
        call = lambda: f(k)
    expected = read(tex, k).numpy()
    same = True
    for _ in range(4):
        out = call()
        dr.eval(out)
        same &= bool(np.array_equal(out.numpy(), expected))
    return f"{'pass' if same and f.n_recordings == 1 else 'FAIL'} (recordings {f.n_recordings}, equal {same})"


def gridrt_frames(backend, scene_name, frozen, frames=20, save=None):
    import os
    import statistics
    import numpy as np
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    sys.path.insert(0, root)
    import gridrt
    from harness.scenes import load
    scene = load(scene_name)
    r = gridrt.Renderer(scene, "gpu-ii", backend=backend, freeze=frozen)
    first = r.render()
    walls, kernels, same = [], [], True
    for _ in range(frames):
        img = r.render()
        same &= bool(np.array_equal(img, first))
        walls.append(r.stats["frame_seconds"])
        kernels.append(r.stats["kernel_seconds"])
    if save:
        np.save(save, first)
    return (f"{'frozen' if frozen else 'traced'} gpu-ii {scene_name}: frame {1e3 * statistics.median(walls):.3f} ms, "
            f"kernels {1e3 * statistics.median(kernels):.3f} ms, recordings {r.recordings}, "
            f"frames equal the first: {same}")


def check_gridrt(backend, scene_name) -> int:
    import tempfile
    import numpy as np
    with tempfile.TemporaryDirectory() as tmp:
        traced, frozen = f"{tmp}/traced.npy", f"{tmp}/frozen.npy"
        print(gridrt_frames(backend, scene_name, False, save=traced), flush=True)
        p = subprocess.run([sys.executable, __file__, "--backend", backend, "--gridrt", scene_name,
                            "--child", "frozen", frozen], capture_output=True, text=True, timeout=300)
        if p.returncode != 0:
            err = [s for s in (p.stderr or "").strip().splitlines() if s.strip()]
            print(f"frozen gpu-ii {scene_name}: FAIL (status {p.returncode}: {err[-1][:300] if err else 'no message'})")
            return 1
        print(p.stdout.strip().splitlines()[-1])
        same = bool(np.array_equal(np.load(traced), np.load(frozen)))
        print(f"frozen frames equal the traced ones bit for bit: {same}")
        return 0 if same else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", choices=("cuda", "llvm"), default="cuda")
    ap.add_argument("--gridrt", metavar="SCENE", help="check gridrt's gpu-ii frames of this scene instead")
    ap.add_argument("--child", nargs=2, metavar=("FORM", "MIGRATE"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.gridrt and a.child:
        print(gridrt_frames(a.backend, a.gridrt, True, save=a.child[1]), flush=True)
        return 0
    if a.gridrt:
        return check_gridrt(a.backend, a.gridrt)
    if a.child:
        print(child(a.backend, a.child[0], a.child[1] == "1"), flush=True)
        return 0
    import drjit as dr
    print(f"Dr.Jit {dr.__version__}, backend {a.backend}")
    passed = 0
    for migrate in (True, False):
        for form in FORMS:
            p = subprocess.run([sys.executable, __file__, "--backend", a.backend, "--child", form,
                                str(int(migrate))], capture_output=True, text=True, timeout=120)
            if p.returncode == 0:
                line = p.stdout.strip().splitlines()[-1]
            else:
                err = [s for s in (p.stderr or "").strip().splitlines() if s.strip()]
                line = f"FAIL (status {p.returncode}: {err[-1][:160] if err else 'no message'})"
            passed += line.startswith("pass")
            print(f"migrate={str(migrate):5} {form:9} {line}", flush=True)
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
