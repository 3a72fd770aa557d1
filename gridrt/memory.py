"""The memory a frame or a query needs, estimated before anything big is allocated, and its budget.

An ``Estimate`` is a sum of named parts, in bytes, on the host and on the device (on the LLVM
backend the device is host memory: the two add up). Its parts:

* ``grid build``: the CSR arrays and the temporaries of the overlap test (``grid_build_bytes``),
  counted from the cells and the candidate (cell, triangle) pairs of the grid's plan;
* ``grid records``: the host temporaries that turn the grid into device records, the chessboard
  distance transform of ``Grid.empty_reach`` among them (``RECORD_BYTES_PER_CELL``);
* ``scene and grid``: the device arrays of ``gridrt.layout`` (triangles, normals, one (start or
  reach, end) pair per cell, references, materials), exact;
* ``rays``: per ray lane, the live state of a frame or query (``LANE_BYTES``) and its outputs;
* ``kernels``: compiling and launching them (``KERNEL_BYTES``), whatever the size.

The per-cell and per-lane constants were measured as peak resident memory on the LLVM backend
(``benchmarks/bench_memory.py`` prints estimate against measurement); the estimate is meant to be
at or above the truth, not below.

Budget: ``budget(backend)``. ``$GRIDRT_MEMORY_BUDGET`` (bytes, or a number with K, M, G or T) when
set; else ``BUDGET_FRACTION`` of the memory available now (``/proc/meminfo`` MemAvailable, within
a cgroup's limit) for the host, and of the card's memory for CUDA. ``Estimate.check`` raises
``MemoryBudgetError`` (a ValueError) naming the biggest parts when an estimate exceeds it.

    >>> est = frame_estimate(scene, grid="auto", spp=1, variant="gpu-ii", backend="llvm")
    >>> est.check()          # raises MemoryBudgetError when over budget; returns est otherwise
    >>> est.total()          # bytes
"""
from __future__ import annotations

import contextlib
import os
import re
from dataclasses import dataclass, field

BUDGET_FRACTION = 0.8
"""Share of the available memory a frame or query may plan to use (the rest: the process, the OS)."""

ENV = "GRIDRT_MEMORY_BUDGET"
"""Environment variable overriding the budget: bytes, or a number with K, M, G or T (powers of 1024)."""

# grid build (gridrt.grid.build_grid)
BYTES_PER_PAIR = 20              # kept pair while assembling: uint64 key twice (list + concatenation), uint32 index
BYTES_PER_TRIANGLE = 300         # per-triangle arrays: corners, boxes, candidate ranges
WORK_BYTES_PER_PAIR = 40 * 8     # live float64/int64 temporaries of one chunk of the overlap test, per pair
PAIR_CHUNK = 1 << 16             # candidate pairs tested at once (bounds those temporaries)

RECORD_BYTES_PER_CELL = 40
"""Host temporaries of the cell records (gridrt.layout): the copies of cell_start, start and end,
the empty mask, ``empty_reach``'s distance transform (an int64 and an int32 image of the grid, then
its uint32 result) and the stacked (C, 2) records; measured on an 800x800x60 grid (38.4M cells)."""

LANE_BYTES = {"list": 24, "tree": 128, "query": 28}
"""Live device bytes per ray lane: a ray-list frame (one path per lane: ray, weight, radiance),
a ray-tree frame (a level's rays, hits and weights, and every level's own terms and links to its
children; measured on tree_glass, the deepest tree shipped), a query (its rays and closest-hit
record). Fitted on frames of up to 4M rays (list: 12-30 bytes a lane) and rounded up, so that
frames a hundred times larger, which cannot be measured on a shared machine, stay under the
estimate."""

KERNEL_BYTES = {"list": 64 * 2**20, "tree": 96 * 2**20, "query": 64 * 2**20}
"""Host bytes of compiling and launching the kernels (LLVM's JIT, Dr.Jit's own state), whatever
the size: measured 46 MiB for Pri_I's frame, 92 MiB for tree_glass's (several kernels a level)."""

PIXEL_DEVICE_BYTES = 12
"""Per pixel on the device: the frame gathered into pixel order (RGB float32)."""
PIXEL_HOST_BYTES = 12
"""Per pixel on the host: the (H, W, 3) float32 image."""

_ITEMSIZE = {"fp16": 2, "fp32": 4, "fp64": 8}


class MemoryBudgetError(ValueError):
    """A frame or query that would need more memory than its budget (the message says how to fix it)."""


def parse_bytes(text: str) -> int:
    """Bytes from '17179869184', '16G', '512 MiB', '1.5T' (K, M, G, T: powers of 1024)."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([KMGT]?)i?B?\s*", text, flags=re.IGNORECASE)
    if not m:
        raise MemoryBudgetError(f"${ENV} must be bytes or a number with K, M, G or T, got {text!r}")
    return int(float(m.group(1)) * 1024 ** " KMGT".index(m.group(2).upper() or " "))


@contextlib.contextmanager
def budget_set(text: str | None):
    """``with budget_set("16G"):`` the budget is that (as ``$GRIDRT_MEMORY_BUDGET``) inside the
    block, and what it was after; None changes nothing."""
    old = os.environ.get(ENV)
    if text is not None:
        parse_bytes(text)
        os.environ[ENV] = text
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(ENV, None)
        else:
            os.environ[ENV] = old


def _cgroup_room() -> int | None:
    """What the process's cgroup (v2) still allows, or None where it sets no limit."""
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            limit = f.read().strip()
        with open("/sys/fs/cgroup/memory.current") as f:
            used = int(f.read())
    except (OSError, ValueError):
        return None
    return None if limit == "max" else max(0, int(limit) - used)


def available_host_bytes() -> int:
    """Host memory available now: MemAvailable (within a cgroup's limit); physical pages elsewhere."""
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    room = _cgroup_room()
    return avail if room is None else min(avail, room)


def cuda_device_bytes() -> int | None:
    """Total memory of CUDA device 0 from the driver (no context needed), or None when unknown."""
    import ctypes
    try:
        cuda = ctypes.CDLL("libcuda.so.1")
        dev, total = ctypes.c_int(), ctypes.c_size_t()
        if cuda.cuInit(0) or cuda.cuDeviceGet(ctypes.byref(dev), 0) \
                or cuda.cuDeviceTotalMem_v2(ctypes.byref(total), dev):
            return None
        return int(total.value)
    except (OSError, AttributeError):
        return None


@dataclass(frozen=True)
class Budget:
    """Bytes a frame or query may use: ``host``, and ``device`` on CUDA (None: shared with the host,
    or unknown); ``source`` says where the figure comes from."""
    host: int
    device: int | None
    source: str


def budget(backend: str) -> Budget:
    """The budget on ``backend`` ('cuda' | 'llvm'): ``$GRIDRT_MEMORY_BUDGET`` for host and device
    alike when set, else ``BUDGET_FRACTION`` of the available host memory and of the card's."""
    text = os.environ.get(ENV)
    if text:
        n = parse_bytes(text)
        return Budget(n, n if backend == "cuda" else None, f"${ENV}={text}")
    host = int(BUDGET_FRACTION * available_host_bytes())
    card = cuda_device_bytes() if backend == "cuda" else None
    return Budget(host, None if card is None else int(BUDGET_FRACTION * card),
                  f"{BUDGET_FRACTION:.0%} of the memory available; set ${ENV} to change it")


def _size(n: float) -> str:
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{int(n)} bytes"


@dataclass
class Estimate:
    """Bytes by part on the host and on the device of ``backend``; ``what`` names the work."""
    backend: str
    what: str
    host: dict[str, int] = field(default_factory=dict)
    device: dict[str, int] = field(default_factory=dict)

    def total(self) -> int:
        return sum(self.host.values()) + sum(self.device.values())

    def _over(self, parts: dict[str, int], needed: int, allowed: int, where: str, source: str):
        big = ", ".join(f"{k} {_size(v)}" for k, v in sorted(parts.items(), key=lambda kv: -kv[1])[:3] if v)
        return MemoryBudgetError(
            f"{self.what} needs about {_size(needed)} of {where} ({big}), more than its budget of "
            f"{_size(allowed)} ({source}); lower the resolution, the samples per pixel or the grid size")

    def check(self, limit: Budget | None = None) -> Estimate:
        """Self, or MemoryBudgetError when over ``limit`` (default: ``budget(self.backend)``)."""
        limit = budget(self.backend) if limit is None else limit
        if self.backend == "cuda":
            pools = [(self.host, limit.host, "host memory")]
            if limit.device is not None:
                pools.append((self.device, limit.device, "GPU memory"))
        else:  # the LLVM backend's device memory is host memory
            pools = [({**self.host, **{f"{k} (device)": v for k, v in self.device.items()}}, limit.host, "memory")]
        for parts, allowed, where in pools:
            needed = sum(parts.values())
            if needed > allowed:
                raise self._over(parts, needed, allowed, where, limit.source)
        return self


def grid_build_bytes(cells: int, candidates: int, num_triangles: int) -> int:
    """Peak host bytes of ``gridrt.grid.build_grid``: CSR offsets, the kept pairs, one chunk of the
    overlap test, the per-triangle arrays."""
    return (4 * (cells + 1) + BYTES_PER_PAIR * candidates + WORK_BYTES_PER_PAIR * min(candidates, PAIR_CHUNK)
            + BYTES_PER_TRIANGLE * num_triangles)


STORAGE_BYTES = {"gather": {"cell": 8, "ref": 4, "face": 4}, "texture": {"cell": 16, "ref": 8, "face": 4},
                 "reference": {"cell": 8, "ref": 4 + 48, "face": 4}}
"""Device bytes per cell, reference and face material of each storage of ``gridrt.layout``: a
(start or reach, end) uint32 pair per cell, a uint32 per reference and face; textures hold them as
float32 texels of 16-bit halves; the reference storage adds three float4 per reference."""


def storage_bytes(num_triangles: int, cells: int, refs: int, *, storage: str = "gather", precision: str = "fp32",
                  normals: bool = False, materials: int = 1) -> int:
    """Device bytes of a storage (``gridrt.layout``): triangles and normals as 3 float4 each,
    ``STORAGE_BYTES`` per cell, reference and face, 4 float4 per material."""
    item, per = _ITEMSIZE[precision], STORAGE_BYTES[storage]
    per_face = 3 * 4 * item * (2 if normals else 1) + per["face"]
    return int(num_triangles * per_face + per["cell"] * cells + per["ref"] * max(refs, 1)
               + 16 * materials * (8 if precision == "fp64" else 4))


def estimate(vertices, faces, grid, backend: str, *, storage: str = "gather", precision: str = "fp32",
             normals: bool = False, materials: int = 1, lanes: int = 0, lane_bytes: int = LANE_BYTES["query"],
             device_bytes: int = 0, host_bytes: int = 0, kernel_bytes: int = KERNEL_BYTES["query"],
             what: str = "this query") -> Estimate:
    """The estimate of tracing ``lanes`` rays through the grid of a mesh.

    vertices (V, 3), faces (F, 3); grid: a grid spec (``gridrt.grid.resolve_resolution``);
    lanes x lane_bytes of device state, plus device_bytes and host_bytes more (outputs, say), and
    kernel_bytes of host memory for the kernels.
    Plans the grid (its resolution and candidate pairs, an O(F) pass; GridError on a bad spec or
    mesh) without building it; the candidates bound the references from above.
    """
    from .grid import plan_grid
    plan = plan_grid(vertices, faces, grid)
    cells, refs, tris = plan.cells, plan.candidates, plan.num_triangles
    est = Estimate(backend, what)
    est.host["grid build"] = grid_build_bytes(cells, refs, tris)
    est.host["grid records"] = RECORD_BYTES_PER_CELL * cells
    est.device["scene and grid"] = storage_bytes(tris, cells, refs, storage=storage, precision=precision,
                                                 normals=normals, materials=materials)
    est.device["rays"] = int(lanes) * int(lane_bytes) + int(device_bytes)
    est.host["outputs"] = int(host_bytes)
    est.host["kernels"] = int(kernel_bytes)
    return est


def frame_estimate(scene, grid, spp: int, variant, backend: str) -> Estimate:
    """The estimate of building a Renderer of ``scene`` and rendering one frame.

    grid: the grid spec in use; spp: samples per pixel axis; variant: a ``gridrt.variants`` entry
    or name; backend: 'cuda' | 'llvm'.
    """
    from . import variants
    v = variants.get(variant) if isinstance(variant, str) else variant
    cam = scene.camera
    pixels = cam.width * cam.height
    lanes = pixels * spp * spp
    return estimate(scene.vertices, scene.faces, grid, backend, storage=v.storage, precision=v.precision,
                    normals=scene.normals is not None, materials=len(scene.materials), lanes=lanes,
                    lane_bytes=LANE_BYTES[scene.ray_tree], kernel_bytes=KERNEL_BYTES[scene.ray_tree],
                    device_bytes=PIXEL_DEVICE_BYTES * pixels, host_bytes=PIXEL_HOST_BYTES * pixels,
                    what=f"a {cam.width}x{cam.height} frame at spp {spp} ({lanes:,} rays)")


def check_frame(scene, grid, spp: int, variant, backend: str) -> Estimate:
    """``frame_estimate(...).check()``: the one call a Renderer makes before it allocates."""
    return frame_estimate(scene, grid, spp, variant, backend).check()


