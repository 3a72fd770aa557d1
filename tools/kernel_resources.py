"""Registers, local memory and instruction mix of gridrt's CUDA kernels (run on the GPU machine).

    python tools/kernel_resources.py [--scene Bunny ...] [--variant gpu gpu-ii ...] [--ptx DIR]

Renders one frame of each scene x variant with Dr.Jit's kernel history on, takes the PTX of the
frame's longest kernel, and loads it with the CUDA driver (``cuModuleLoadData`` through ctypes)
to read what ptxas gave it: registers per thread and local (spill) bytes per thread, which bound
how many warps an SM keeps in flight. Also counts the PTX's global loads, texture fetches and
branches. ``--ptx DIR`` keeps each PTX file. Without Nsight Compute on the machine, this and the
work counters of ``benchmarks/count_work.py`` are the evidence of what limits the kernels.
"""
from __future__ import annotations

import argparse
import ctypes
import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

_ATTRIBUTES = {"registers": 4, "local_bytes": 3, "max_threads_per_block": 0}
"""CUfunction_attribute values (cuda.h): NUM_REGS, LOCAL_SIZE_BYTES, MAX_THREADS_PER_BLOCK."""


class Driver:
    """The few CUDA driver calls this needs, on the primary context Dr.Jit already uses."""

    def __init__(self):
        self.cu = ctypes.CDLL("libcuda.so.1")
        self._check(self.cu.cuInit(0), "cuInit")
        dev = ctypes.c_int()
        self._check(self.cu.cuDeviceGet(ctypes.byref(dev), 0), "cuDeviceGet")
        ctx = ctypes.c_void_p()
        self._check(self.cu.cuDevicePrimaryCtxRetain(ctypes.byref(ctx), dev), "cuDevicePrimaryCtxRetain")
        self._check(self.cu.cuCtxSetCurrent(ctx), "cuCtxSetCurrent")

    @staticmethod
    def _check(status, what):
        if status != 0:
            raise RuntimeError(f"{what} failed with CUDA error {status}")

    def resources(self, ptx: str) -> dict:
        entry = re.search(r"\.entry\s+([A-Za-z_0-9]+)", ptx)
        if entry is None:
            raise ValueError("no .entry in the PTX")
        module, func = ctypes.c_void_p(), ctypes.c_void_p()
        self._check(self.cu.cuModuleLoadData(ctypes.byref(module), ctypes.c_char_p(ptx.encode() + b"\0")),
                    "cuModuleLoadData")
        try:
            self._check(self.cu.cuModuleGetFunction(ctypes.byref(func), module, entry.group(1).encode()),
                        "cuModuleGetFunction")
            out = {}
            for name, attr in _ATTRIBUTES.items():
                v = ctypes.c_int()
                self._check(self.cu.cuFuncGetAttribute(ctypes.byref(v), attr, func), "cuFuncGetAttribute")
                out[name] = v.value
            return out
        finally:
            self.cu.cuModuleUnload(module)


def instruction_mix(ptx: str) -> dict:
    """Counts of PTX instructions by kind (static, not executed; predicated ones included)."""
    body = [ln.strip() for ln in ptx.splitlines()
            if ln.strip().endswith(";") and not ln.strip().startswith((".", "//"))]
    count = lambda pattern: sum(bool(re.search(pattern, ln)) for ln in body)  # noqa: E731
    return {"instructions": len(body), "global_loads": count(r"\bld\.global"),
            "texture_fetches": count(r"\btex\."), "branches": count(r"\bbra\b")}


def frame_kernels(scene_name: str, variant: str):
    """(kernel history entries of one traced frame, renderer)."""
    import drjit as dr
    import gridrt
    from harness.scenes import load
    scene = load(scene_name)
    r = gridrt.Renderer(scene, variant, backend="cuda", freeze=False)
    r.render()  # compiles
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
        dr.kernel_history()
        img = r._trace_frame(r._inputs)
        dr.eval(img)
        dr.sync_thread()
        return dr.kernel_history(), r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", nargs="+", default=["Pri_V", "Bunny", "Dragon"])
    ap.add_argument("--variant", nargs="+", default=["gpu", "gpu-ml", "gpu-ii"])
    ap.add_argument("--ptx", help="keep each frame's longest PTX kernel in this folder")
    a = ap.parse_args(argv)
    driver = Driver()
    print(f"{'scene':<10} {'variant':<8} {'kernel ms':>9} {'regs':>5} {'local B':>7} {'instr':>6} "
          f"{'ld.global':>9} {'tex':>5} {'branches':>8}")
    for s in a.scene:
        for v in a.variant:
            hist, _ = frame_kernels(s, v)
            longest = max(hist, key=lambda k: k.get("execution_time", 0.0))
            ptx = longest["ir"].getvalue() if hasattr(longest["ir"], "getvalue") else str(longest["ir"])
            res, mix = driver.resources(ptx), instruction_mix(ptx)
            if a.ptx:
                os.makedirs(a.ptx, exist_ok=True)
                with open(os.path.join(a.ptx, f"{s}-{v}.ptx"), "w") as f:
                    f.write(ptx)
            print(f"{s:<10} {v:<8} {longest['execution_time']:>9.3f} {res['registers']:>5} {res['local_bytes']:>7} "
                  f"{mix['instructions']:>6} {mix['global_loads']:>9} {mix['texture_fetches']:>5} "
                  f"{mix['branches']:>8}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
