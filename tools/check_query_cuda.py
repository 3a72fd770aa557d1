"""CUDA arrays through ``HitQuery``: Dr.Jit CUDA tensors and 3-vectors, a DLPack-only view of one
and a ``__cuda_array_interface__``-only view of one go in, and the hits come back as Dr.Jit CUDA
arrays (no host copy) equal to those of the same rays given as numpy. Run on a GPU machine:

    python3 tools/check_query_cuda.py [--out PATH]

Prints one line per check and exits 1 on the first failure.
"""
from __future__ import annotations

import argparse
import ctypes
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


class DLPackOnly:
    def __init__(self, a):
        self.a, self.dtype, self.shape = a, "float32", tuple(a.shape)

    def __dlpack__(self, **kwargs):
        return self.a.__dlpack__(**kwargs)

    def __dlpack_device__(self):
        return self.a.__dlpack_device__()


class InterfaceOnly:
    """A __cuda_array_interface__ view of a Dr.Jit CUDA tensor (its device pointer via DLPack)."""

    def __init__(self, t):
        from gridrt.arrays import _DLManagedTensor
        self.t, cap = t, t.__dlpack__()
        get = ctypes.pythonapi.PyCapsule_GetPointer
        get.restype, get.argtypes = ctypes.c_void_p, (ctypes.py_object, ctypes.c_char_p)
        ptr = ctypes.cast(get(cap, b"dltensor"), ctypes.POINTER(_DLManagedTensor)).contents.dl_tensor.data
        self.__cuda_array_interface__ = {"shape": tuple(t.shape), "typestr": "<f4", "data": (ptr, False),
                                         "version": 3, "strides": None}
        self._cap = cap


def main(argv=None) -> int:
    import drjit as dr
    import numpy as np

    import gridrt
    from harness.rays import random_rays, random_soup

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out")
    ap.add_argument("--backend", default="cuda", choices=("cuda", "llvm"),
                    help="llvm: the same checks on the CPU (no __cuda_array_interface__ view), to try the script")
    a = ap.parse_args(argv)
    lines = []

    def say(s):
        print(s)
        lines.append(s)

    V, F = random_soup(300, seed=5, size=0.3)
    o, d = random_rays((V, F), 20_000, seed=6)
    q = gridrt.HitQuery((V, F), backend=a.backend)
    m = dr.cuda if a.backend == "cuda" else dr.llvm
    device = dr.JitBackend.CUDA if a.backend == "cuda" else dr.JitBackend.LLVM
    failures = 0
    for mode in ("first", "all"):
        ref = q.run(o, d, mode=mode, max_hits=4, normals=True, points=True)
        tensors = (m.TensorXf(o), m.TensorXf(d))
        inputs = {
            "Dr.Jit tensors": tensors,
            "Dr.Jit 3-vectors": tuple(m.Array3f(*[m.Float(np.ascontiguousarray(x[:, k])) for k in range(3)])
                                           for x in (o, d)),
            "DLPack-only views": tuple(DLPackOnly(t) for t in tensors),
        }
        if a.backend == "cuda":
            inputs["__cuda_array_interface__-only views"] = tuple(InterfaceOnly(t) for t in tensors)
        for name, (O, D) in inputs.items():
            h = q.run(O, D, tmin=m.Float(np.zeros(len(o), np.float32)), mode=mode, max_hits=4, normals=True,
                      points=True)
            on_device = all(dr.is_array_v(v) and dr.backend_v(v) == device
                            for v in vars(h).values() if v is not None)
            same = all(np.array_equal(np.asarray(getattr(ref, k)), getattr(h, k).numpy())
                       for k in ("hit", "t", "tri", "u", "v", "count", "normal", "point") if getattr(ref, k) is not None)
            ok = on_device and same
            failures += not ok
            say(f"{'ok  ' if ok else 'FAIL'} mode {mode:<5} {name:<36} results on the {a.backend} device: {on_device}; "
                f"equal to numpy rays' hits: {same}")
    try:
        q.run(m.TensorXf(o), m.TensorXf(d)[:, :2])
        failures += 1
        say("FAIL a wrong shape went through")
    except ValueError as e:
        say(f"ok   wrong shape: {e}")
    if a.out:
        with open(a.out, "w") as f:
            f.write("\n".join(lines) + "\n")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
