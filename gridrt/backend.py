"""Pick the Dr.Jit backend and make sure the LLVM backend has a libLLVM it can drive.

This module must be imported before ``drjit``: Dr.Jit reads ``DRJIT_LIBLLVM_PATH`` once, when its
LLVM backend first initialises. Known behaviour of Debian's libLLVM majors with Dr.Jit 1.5 and
Mitsuba 3.9 on x86-64, measured on Debian 12: 14 is refused by Dr.Jit; 15 and 16 abort the whole
process ("LLVM ERROR: Cannot select ... fminimum") on Mitsuba's kernels; 19 works (CI uses it);
17 and 18 are not packaged there and untested. We only ever point Dr.Jit at a major in
``GOOD_LLVM_MAJORS``.
"""
from __future__ import annotations

import contextlib
import functools
import glob
import os
import re
import shutil
import subprocess

GOOD_LLVM_MAJORS = (19, 20, 21)
"""libLLVM majors known to work with Dr.Jit 1.5 and Mitsuba 3.9, most preferred first."""

_SEARCH_DIRS = ("/usr/lib/x86_64-linux-gnu", "/usr/lib/aarch64-linux-gnu", "/usr/lib64", "/usr/lib",
                "/usr/local/lib", "/opt/homebrew/opt/llvm/lib", "/usr/local/opt/llvm/lib")


class BackendError(RuntimeError):
    """The requested backend cannot be used on this machine (message says what to do)."""


def _major_of(path: str) -> int | None:
    m = re.search(r"libLLVM[-.]?(\d+)", os.path.basename(path))
    if m:
        return int(m.group(1))
    m = re.search(r"llvm-(\d+)", path)
    return int(m.group(1)) if m else None


def find_libllvm() -> str | None:
    """Path of a libLLVM shared library of a major in ``GOOD_LLVM_MAJORS``, or None."""
    candidates: dict[int, str] = {}
    patterns = []
    for d in _SEARCH_DIRS:
        patterns += [f"{d}/libLLVM-*.so*", f"{d}/libLLVM.so.*", f"{d}/libLLVM*.dylib"]
    patterns += ["/usr/lib/llvm-*/lib/libLLVM*.so*"]
    for pat in patterns:
        for path in sorted(glob.glob(pat)):
            major = _major_of(path)
            if major in GOOD_LLVM_MAJORS and os.path.isfile(path):
                candidates.setdefault(major, path)
    for major in GOOD_LLVM_MAJORS:
        if major in candidates:
            return candidates[major]
    return None


def install_hint() -> str:
    return ("gridrt's CPU backend needs libLLVM 19 or newer (Dr.Jit refuses LLVM 14; LLVM 15 and 16 abort "
            "on Mitsuba's kernels). On Debian/Ubuntu: `apt-get install libllvm19`; elsewhere install "
            "LLVM 19 and set DRJIT_LIBLLVM_PATH to its libLLVM shared library.")


def configure_libllvm() -> str | None:
    """Point ``DRJIT_LIBLLVM_PATH`` at a good libLLVM unless the user already set it.

    Returns the path in use (None when none was found; the LLVM backend then fails with
    ``BackendError`` when asked for).
    """
    if os.environ.get("DRJIT_LIBLLVM_PATH"):
        return os.environ["DRJIT_LIBLLVM_PATH"]
    path = find_libllvm()
    if path:
        os.environ["DRJIT_LIBLLVM_PATH"] = path
    return path


def has_cuda() -> bool:
    """True when an NVIDIA driver and GPU are visible (without initialising Dr.Jit)."""
    if os.environ.get("CUDA_VISIBLE_DEVICES", None) in ("", "-1"):
        return False
    if shutil.which("nvidia-smi") is None and not glob.glob("/dev/nvidia[0-9]*"):
        return False
    try:
        out = subprocess.run(["nvidia-smi", "-L"], capture_output=True, text=True, timeout=10)
        return out.returncode == 0 and "GPU" in out.stdout
    except (OSError, subprocess.SubprocessError):
        return bool(glob.glob("/dev/nvidia[0-9]*"))


def resolve(backend: str | None = None) -> str:
    """The backend to use: the argument, else ``$GRIDRT_BACKEND``, else cuda when a GPU is there.

    Returns 'cuda' or 'llvm'; raises BackendError when the choice is unknown or unusable.
    """
    choice = backend or os.environ.get("GRIDRT_BACKEND") or ("cuda" if has_cuda() else "llvm")
    choice = choice.lower()
    if choice not in ("cuda", "llvm"):
        raise BackendError(f"unknown backend {choice!r}: use 'cuda' or 'llvm' (argument backend= or $GRIDRT_BACKEND)")
    _check_usable(choice)
    return choice


_checked: dict[str, bool] = {}


def _check_usable(choice: str) -> None:
    if _checked.get(choice):
        return
    import drjit as dr
    if choice == "cuda":
        if not dr.has_backend(dr.JitBackend.CUDA):
            raise BackendError("backend 'cuda' requested but no CUDA GPU/driver is available here; "
                               "use backend='llvm' (or GRIDRT_BACKEND=llvm)")
    else:
        if not os.environ.get("DRJIT_LIBLLVM_PATH") or not dr.has_backend(dr.JitBackend.LLVM):
            raise BackendError(install_hint())
    _checked[choice] = True


def array_module(backend: str):
    """The Dr.Jit array namespace for a resolved backend name (``drjit.cuda`` or ``drjit.llvm``)."""
    if backend == "cuda":
        import drjit.cuda as m
    else:
        import drjit.llvm as m
    return m


configure_libllvm()


def device_name(backend: str) -> str:
    """The GPU's name (nvidia-smi) for 'cuda', else the CPU model and core count."""
    if backend == "cuda":
        try:
            out = subprocess.run(["nvidia-smi", "--query-gpu=name,driver_version", "--format=csv,noheader"],
                                 capture_output=True, text=True, timeout=10)
            if out.returncode == 0 and out.stdout.strip():
                return out.stdout.strip().splitlines()[0]
        except (OSError, subprocess.SubprocessError):
            pass
        return "CUDA GPU"
    model = "CPU"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores"


LLVM_BLOCK_SIZE = 4096
"""Lanes per task of Dr.Jit's LLVM thread pool while gridrt's frames run (None: Dr.Jit's default,
16384). A frame of a few hundred thousand lanes makes only a handful of default blocks, which two
cores share unevenly: 4096 measured frames 0.99-1.25x and primary rays 1.03-1.27x at half the
paper's resolutions (``benchmarks/bench_traversal.py --knob block``, docs/performance.md)."""


@contextlib.contextmanager
def llvm_block_size(size: int | None):
    """Dr.Jit's LLVM block size set to ``size`` inside the context and restored after it.

    The setting is process-wide and read at each kernel launch (replays of frozen functions
    included), so it is set around gridrt's own launches only: other Dr.Jit users in the process
    (Mitsuba) keep theirs. Dr.Jit 1.5's Python API has no setter; drjit-core exports one
    (``jit_llvm_set_block_size``), called through ctypes. A no-op for size None or a drjit-core
    without it.
    """
    fns = _block_size_functions() if size else None
    if fns is None:
        yield
        return
    get, put = fns
    old = get()
    put(int(size))
    try:
        yield
    finally:
        put(old)


@functools.cache
def _block_size_functions():
    import ctypes

    import drjit as dr
    try:
        lib = ctypes.CDLL(os.path.join(os.path.dirname(dr.__file__), "libdrjit-core.so"))
        get, put = lib._Z19jit_llvm_block_sizev, lib._Z23jit_llvm_set_block_sizej  # C++ names
    except (OSError, AttributeError):
        return None
    get.restype, get.argtypes = ctypes.c_uint32, []
    put.restype, put.argtypes = None, [ctypes.c_uint32]
    return get, put
