"""The uniform grid of ``gridrt.grid``, built on the device with Dr.Jit (CUDA or LLVM).

The result is exactly ``gridrt.grid.build_grid``'s: the same box, resolution and CSR arrays,
triangles ascending within each cell. The steps, all on the device:

1. per triangle (F): its corners in grid coordinates ``g = (p - lo) / cell_size`` (float64, as the
   numpy build), the candidate cell box ``[ceil(g_lo) - 1, floor(g_hi)]`` clamped to the grid, and
   the number of candidates;
2. an exclusive prefix sum of the counts gives each triangle's first pair; a triangle id scattered
   at each start and an inclusive prefix sum give each pair (P) its triangle;
3. per pair: its cell, decoded from the pair's rank within its triangle (cells ascending), and the
   separating axis test of ``gridrt.grid._overlap`` (same operations in the same order);
4. ``dr.compress`` keeps the overlapping pairs (R); it is a prefix-sum compaction, so they stay in
   pair order: triangle-major;
5. per-cell counts (``dr.scatter_add``) and their exclusive prefix sum give ``cell_start``;
6. a stable LSD radix sort of the kept pairs by cell gives ``tri_index``. Stability keeps the
   triangle-major order within a cell, so every cell lists its triangles ascending, with no
   segmented sort and no atomics in the placement (atomic slots would make the order depend on
   thread scheduling).

Exactness. Every decision (candidate range, each separating axis) is taken on float64 values
computed by the same IEEE operations as the numpy build, so the verdicts are identical. Two things
the JIT would otherwise change are prevented: Dr.Jit turns a division by a literal into a
multiplication by its reciprocal, so the box corner and the cell size enter as opaque (device)
values; and PTX ``mul.f64`` followed by ``add.f64`` may be contracted into an FMA by ptxas, so every
product in the overlap test is written as ``fma(a, b, -0.0)`` with an opaque ``-0.0``, which rounds
exactly like the lone product and cannot be fused further.

Host traffic. The sizes of the pair and reference arrays depend on the data, so the build reads
back three scalars: the mesh bounds (6 floats, skipped when ``bounds`` is given), the candidate
count, and the kept count (inside ``dr.compress``). ``build_grid_device_arrays`` moves nothing
else; ``build_grid_device`` adds one transfer of ``cell_start`` and ``tri_index`` at the end.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import backend as _backend
from . import grid as _grid
from .grid import Grid, GridError, GridStats, check_mesh, resolve_resolution

import drjit as dr  # noqa: E402  (after gridrt.backend, which points Dr.Jit at a usable libLLVM)

__all__ = ["DeviceMesh", "DeviceGridArrays", "upload_mesh", "build_grid_device_arrays",
           "build_grid_device"]

_UINT32_MAX = 2**32 - 1

# Device memory of the build, for the max_bytes check (bytes, rounded up).
_DEV_BYTES_PER_TRI = 128    # 9 float64 corners, base cell, spans, count, offset, flag
_DEV_BYTES_PER_PAIR = 13    # marker and its prefix sum, overlap flag, compressed index
_DEV_BYTES_PER_REF = 24     # keys and values of the sort, twice (ping-pong), plus slot scratch
_DEV_BYTES_PER_CELL = 8     # counts and cell_start

RADIX_BITS = 4
"""Largest digit of the radix sort: 2**RADIX_BITS buckets per pass. A pass costs one prefix sum
over ``2**bits * R`` flags, so wider digits mean fewer passes (fewer launches) but more memory;
the build narrows the digit when max_bytes asks for it."""


# -- mesh on the device -----------------------------------------------------------------------------

@dataclass
class DeviceMesh:
    """A validated triangle mesh on the device.

    coords: three Float64 (V,) arrays, x, y, z of the vertices (float32 input is widened, exactly);
    faces: three UInt32 (F,) arrays, the corner indices. ``backend`` is 'cuda' or 'llvm'.
    """
    backend: str
    coords: tuple
    faces: tuple
    num_vertices: int
    num_triangles: int


def _validate(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """(V,3) float64 and (F,3) uint32 host copies, with ``gridrt.grid``'s checks and messages."""
    v, f = check_mesh(vertices, faces)
    return v, f.astype(np.uint32)


def upload_mesh(vertices, faces, backend: str | None = None) -> DeviceMesh:
    """Validate ``vertices`` (V,3) and ``faces`` (F,3) int on the host and copy them to the device.

    backend: 'cuda', 'llvm' or None (``gridrt.backend.resolve``: $GRIDRT_BACKEND, else cuda when
    there is a GPU). Raises GridError for a bad mesh, BackendError for an unusable backend.
    """
    name = _backend.resolve(backend)
    m = _backend.array_module(name)
    v, f = _validate(vertices, faces)
    coords = tuple(m.Float64(np.ascontiguousarray(v[:, a])) for a in range(3))
    corners = tuple(m.UInt32(np.ascontiguousarray(f[:, k])) for k in range(3))
    dr.eval(coords, corners)
    return DeviceMesh(backend=name, coords=coords, faces=corners,
                      num_vertices=len(v), num_triangles=len(f))


# -- the build --------------------------------------------------------------------------------------

@dataclass
class DeviceGridArrays:
    """A grid on the device: ``cell_start`` UInt32 (nx*ny*nz + 1,) and ``tri_index`` UInt32 (R,),
    the CSR arrays of ``gridrt.grid.Grid``; ``lo``/``hi`` (3,) float64 and ``res`` (nx, ny, nz) on
    the host. ``candidates`` is the number of (cell, triangle) pairs tested, ``references`` R."""
    backend: str
    lo: np.ndarray
    hi: np.ndarray
    res: tuple
    cell_start: object
    tri_index: object
    candidates: int
    references: int


def _device_needed(cells: int, num_triangles: int, candidates: int, refs: int, bits: int) -> int:
    return (_DEV_BYTES_PER_CELL * (cells + 1) + _DEV_BYTES_PER_TRI * num_triangles
            + _DEV_BYTES_PER_PAIR * candidates + (_DEV_BYTES_PER_REF + 8 * (1 << bits)) * refs)


class _Ops:
    """Array types of one backend and the opaque scalars the kernels read.

    Per-build numbers (box, cell size, resolution, array lengths) enter the kernels as opaque
    device values rather than literals: the kernels then do not change between builds, so they
    are compiled once, and no division by a literal is rewritten as a product with its reciprocal.
    """

    def __init__(self, backend: str):
        self.m = _backend.array_module(backend)
        # fma(a, b, -0.0) is a*b rounded once, the sign of a zero product included
        self.neg_zero = dr.opaque(self.m.Float64, -0.0)

    def f64(self, x: float):
        return dr.opaque(self.m.Float64, float(x))

    def u32(self, x: int):
        return dr.opaque(self.m.UInt32, int(x))

    def mul(self, a, b):
        """a * b rounded once, never contracted with a following addition."""
        return dr.fma(a, b, self.neg_zero)


def _corners(ops: _Ops, mesh: DeviceMesh):
    """c[k][a]: Float64 (F,) coordinate a of corner k of every triangle."""
    F64 = ops.m.Float64
    return [[dr.gather(F64, mesh.coords[a], mesh.faces[k]) for a in range(3)] for k in range(3)]


def _mesh_bounds(ops: _Ops, c) -> tuple[np.ndarray, np.ndarray]:
    """The padded box of ``gridrt.grid.grid_bounds``, from device reductions (one readback)."""
    F64 = ops.m.Float64
    tmin = [dr.minimum(dr.minimum(c[0][a], c[1][a]), c[2][a]) for a in range(3)]
    tmax = [dr.maximum(dr.maximum(c[0][a], c[1][a]), c[2][a]) for a in range(3)]
    dr.eval(tmin, tmax)     # one kernel, then six reductions
    packed = dr.zeros(F64, 6)
    for i, e in enumerate([dr.min(x) for x in tmin] + [dr.max(x) for x in tmax]):
        dr.scatter(packed, e, i)
    box = packed.numpy()
    # the padding is the host function's own, applied to the exact per-axis extremes
    return _grid._padded_box(box[None, :3], box[None, 3:])


@dataclass
class _Candidates:
    """Items whose candidate cells are tested (triangles of a grid, references of a leaf level),
    all (N,): w[k][a] Float64 corner k, axis a, in the cell coordinates of the item's grid less
    its first candidate cell; first, span: three UInt32 (span 0 where the box misses the grid);
    single: Bool, keep the item's cells untested; count: UInt32, candidate cells."""
    w: list
    first: list
    span: list
    single: object
    count: object


def _triangle_cells(ops: _Ops, c, lo, size, res) -> _Candidates:
    """Per triangle: grid-coordinate corners relative to its first candidate cell, and its
    candidate box (span 0 where the box misses the grid; single: the box is one cell inside it)."""
    m = ops.m
    lo_d = [ops.f64(x) for x in lo]
    size_d = [ops.f64(x) for x in size]
    top = [ops.f64(int(r) - 1) for r in res]
    g = [[(c[k][a] - lo_d[a]) / size_d[a] for a in range(3)] for k in range(3)]
    first, span, w = [], [], [[None] * 3 for _ in range(3)]
    single = m.Bool(True)
    count = m.UInt32(1)
    for a in range(3):
        # the rounding of g is monotone, so the corners' extremes map to the box's extremes
        g_lo = dr.minimum(dr.minimum(g[0][a], g[1][a]), g[2][a])
        g_hi = dr.maximum(dr.maximum(g[0][a], g[1][a]), g[2][a])
        # closed cells: [ceil(g_lo) - 1, floor(g_hi)] are exactly the cells whose slab meets the box
        lo_cell, hi_cell = dr.ceil(g_lo) - 1.0, dr.floor(g_hi)
        inside = (hi_cell >= 0.0) & (lo_cell <= top[a])
        single &= (lo_cell == hi_cell) & inside
        f_a = dr.clip(lo_cell, 0.0, top[a])
        first_a = m.UInt32(f_a)
        span_a = dr.select(inside, m.UInt32(dr.clip(hi_cell, 0.0, top[a])) - first_a + 1, 0)
        for k in range(3):
            w[k][a] = g[k][a] - f_a     # an integer subtrahend, as in the numpy build
        first.append(first_a)
        span.append(span_a)
        count *= span_a
    return _Candidates(w, first, span, single, count)


def _pair_owners(ops: _Ops, offsets, candidates: int):
    """UInt32 (P,): the item (triangle, reference) of each of P = ``candidates`` pairs, where item
    i's pairs start at ``offsets[i]`` (an exclusive prefix sum of the items' pair counts).

    A 1 scattered at the start of every item but the first, then an inclusive prefix sum: at a
    pair it counts the later items that start at or before it, which is its item's index. Items
    with no pairs share the next one's start (or lie past the end), so scatter_add."""
    U32 = ops.m.UInt32
    starts = dr.zeros(U32, candidates)
    first = dr.arange(U32, dr.width(offsets)) == 0
    dr.scatter_add(starts, U32(1), offsets, (offsets < ops.u32(candidates)) & ~first)
    return dr.prefix_reduce(dr.ReduceOp.Add, starts, exclusive=False)


def _pair_offsets(ops: _Ops, pair, owner, offsets, span):
    """Three UInt32: each pair's cell offsets from its item's first candidate cell.

    An item's candidates are numbered x fastest, so its cells come in ascending linear order."""
    U32 = ops.m.UInt32
    local = pair - dr.gather(U32, offsets, owner)
    # every pair's item has spans >= 1, but masked-off SIMD lanes of the LLVM backend read 0,
    # and an integer division by zero traps on the CPU
    sx = dr.maximum(dr.gather(U32, span[0], owner), 1)
    sy = dr.maximum(dr.gather(U32, span[1], owner), 1)
    di = local % sx
    rest = local // sx
    return di, rest % sy, rest // sy


def _overlaps(ops: _Ops, w, d):
    """Separating axis test of ``gridrt.grid._overlap``, per pair: Bool, True where no axis
    separates the triangle from its closed unit cell.

    w[k][a]: Float64 corners relative to the triangle's first candidate cell; d: the cell's three
    UInt32 offsets. The box normals are not tested (the candidate ranges are their verdict). A zero
    axis projects everything to 0 and never separates. Operation order follows the numpy code, so
    every projection and radius rounds the same way.
    """
    F64 = ops.m.Float64
    mul = ops.mul
    centre = [F64(d[a]) + 0.5 for a in range(3)]
    v = [[w[k][a] - centre[a] for a in range(3)] for k in range(3)]
    edges = [[w[(j + 1) % 3][a] - w[j][a] for a in range(3)] for j in range(3)]

    def separated(comps, dims):
        radius = mul(0.5, abs(comps[0]))
        for a in comps[1:]:
            radius = radius + mul(0.5, abs(a))
        proj = []
        for k in range(3):
            p = mul(comps[0], v[k][dims[0]])
            for a_m, mm in zip(comps[1:], dims[1:]):
                p = p + mul(a_m, v[k][mm])
            proj.append(p)
        p_min = dr.minimum(dr.minimum(proj[0], proj[1]), proj[2])
        p_max = dr.maximum(dr.maximum(proj[0], proj[1]), proj[2])
        return (p_min > radius) | (p_max < -radius)

    e0, e1 = edges[0], edges[1]
    # np.cross: a1*b2 - a2*b1, a2*b0 - a0*b2, a0*b1 - a1*b0
    n = [mul(e0[1], e1[2]) - mul(e0[2], e1[1]),
         mul(e0[2], e1[0]) - mul(e0[0], e1[2]),
         mul(e0[0], e1[1]) - mul(e0[1], e1[0])]
    ok = ~separated(n, (0, 1, 2))
    for m in range(3):
        p, q = (m + 1) % 3, (m + 2) % 3
        for e in edges:  # u_m x e has components -e_q on axis p and e_p on axis q
            ok &= ~separated([-e[q], e[p]], (p, q))
    return ok


def _count_pairs(ops: _Ops, items: _Candidates) -> tuple[object, int]:
    """(offsets UInt32 (N,): exclusive prefix sum of the counts, candidates: their total, read back).
    The total is summed in 64 bits: the uint32 offsets may overflow (the caller checks)."""
    dr.eval(items.w, items.first, items.span, items.single, items.count)  # one kernel for the item pass
    offsets = dr.prefix_sum(items.count)
    return offsets, int(dr.sum(ops.m.UInt64(items.count))[0])


def _kept_pairs(ops: _Ops, items: _Candidates, offsets, candidates: int):
    """Steps 2-4 of the module docstring: the candidate pairs that overlap their cell.

    Returns (kept UInt32 (K,) pair indices, ascending; owner UInt32 (K,) each one's item;
    d three UInt32 (K,) its cell offsets from the item's first candidate cell)."""
    m = ops.m
    pair = dr.arange(m.UInt32, candidates)
    owner = _pair_owners(ops, offsets, candidates)
    d = _pair_offsets(ops, pair, owner, offsets, items.span)
    # an item inside one cell needs no test
    is_single = dr.gather(m.Bool, items.single, owner)
    test = ~is_single
    wp = [[dr.gather(m.Float64, items.w[k][a], owner, test) for a in range(3)] for k in range(3)]
    kept = dr.compress(is_single | _overlaps(ops, wp, d))
    del d, wp, is_single, test
    owner_k = dr.gather(m.UInt32, owner, kept)
    d_k = _pair_offsets(ops, kept, owner_k, offsets, items.span)
    return kept, owner_k, d_k


def _place(ops: _Ops, cell, value, cells: int, bits: int):
    """Steps 5-6: CSR arrays of R (cell, value) pairs, ``cell`` and ``value`` UInt32 (R,), R > 0.

    Returns (cell_start UInt32 (cells + 1,), index UInt32 (R,)): the values stably sorted by cell,
    so each cell keeps the pairs' order. ``bits``: the radix sort's digit width."""
    U32 = ops.m.UInt32
    # cell_start: per-cell counts, exclusive prefix sum over cells + 1 (the last is R)
    counts = dr.zeros(U32, cells + 1)
    dr.scatter_add(counts, U32(1), cell)
    cell_start = dr.prefix_sum(counts)
    del counts
    return cell_start, _stable_sort_by_key(ops, cell, value, max(cells - 1, 0).bit_length(), bits)


def _concat(array_type, arrays):
    """The device ``arrays`` (of ``array_type``) one after another in one new array."""
    sizes = [dr.width(a) for a in arrays]
    out = dr.empty(array_type, max(sum(sizes), 1))
    at = 0
    for a, n in zip(arrays, sizes):
        if n:
            dr.scatter(out, a, dr.arange(dr.uint32_array_t(array_type), at, at + n))
        at += n
    return out if sum(sizes) else array_type()


def _to_host(backend: str, arrays) -> list[np.ndarray]:
    """numpy uint32 copies of UInt32 device ``arrays``, in one transfer (one array, one copy)."""
    sizes = [dr.width(a) for a in arrays]
    host = _concat(_backend.array_module(backend).UInt32, arrays).numpy()
    bounds = np.cumsum([0] + sizes)
    return [np.ascontiguousarray(host[i:j], dtype=np.uint32) for i, j in zip(bounds[:-1], bounds[1:])]


def _mesh_of(vertices, faces, backend) -> DeviceMesh:
    """``vertices`` itself where it is a DeviceMesh (faces must be None), else their upload."""
    if isinstance(vertices, DeviceMesh):
        if faces is not None:
            raise GridError("pass faces=None with a DeviceMesh: its faces are already on the device")
        return vertices
    return upload_mesh(vertices, faces, backend)


def _radix_bits(nbits: int, refs: int, cells: int, num_triangles: int, candidates: int,
                max_bytes: int, widest: int) -> int:
    """Digit width of the sort: the widest up to ``widest`` within max_bytes and uint32 sizes."""
    for bits in range(min(widest, max(nbits, 1)), 0, -1):
        if (refs << bits) <= _UINT32_MAX and \
                _device_needed(cells, num_triangles, candidates, refs, bits) <= max_bytes:
            return bits
    return 0


def _stable_sort_by_key(ops: _Ops, key, value, nbits: int, bits: int):
    """``value`` (R,) UInt32 reordered by ``key`` (R,) UInt32 < 2**nbits, ties in input order.

    LSD radix sort with ``bits``-bit digits. A pass is a stable counting sort: one flag per
    (digit, element), laid out digit-major, so the exclusive prefix sum at an element's flag is
    the number of elements with a smaller digit plus those with its digit that come before it,
    i.e. its destination.
    """
    U32 = ops.m.UInt32
    refs = dr.width(key)
    idx = dr.arange(U32, refs)
    n = ops.u32(refs)
    shift = 0
    while shift < nbits:
        b = min(bits, nbits - shift)
        digit = (key >> ops.u32(shift)) & ops.u32((1 << b) - 1)
        slot = digit * n + idx
        flags = dr.zeros(U32, refs << b)
        dr.scatter(flags, U32(1), slot)
        dest = dr.gather(U32, dr.prefix_sum(flags), slot)
        shift += b
        new_value = dr.empty(U32, refs)
        dr.scatter(new_value, value, dest)
        if shift < nbits:
            new_key = dr.empty(U32, refs)
            dr.scatter(new_key, key, dest)
            key = new_key
        value = new_value
        dr.eval(key, value)
    return value


def build_grid_device_arrays(vertices, faces=None, spec="auto", *, backend: str | None = None,
                             max_bytes: int = 2**31, bounds=None, radix_bits: int = RADIX_BITS,
                             over_budget=_grid._over_budget) -> DeviceGridArrays:
    """Build the grid of ``gridrt.grid.build_grid`` on the device; the CSR arrays stay there.

    vertices (V,3) float32/64 and faces (F,3) int (validated and uploaded), or a ``DeviceMesh``
    from ``upload_mesh`` with faces=None (nothing is uploaded). spec: see
    ``gridrt.grid.resolve_resolution``. backend: 'cuda' | 'llvm' | None (ignored for a DeviceMesh).
    max_bytes: the most device memory the build may use, estimated from the cell, triangle,
    candidate and reference counts before the arrays they size are made; when over, the build
    raises ``over_budget(res, cells, candidates, needed, max_bytes)`` (default: the GridError of
    ``gridrt.grid``). bounds: optional (lo, hi) grid box, default the padded box of
    ``gridrt.grid.grid_bounds``. radix_bits: the widest digit of the radix sort (``RADIX_BITS``);
    the grid is the same.

    Returns ``DeviceGridArrays``; its arrays may still be queued: ``dr.eval`` them to run the build.
    The host reads back only sizes (see the module docstring).
    """
    radix_bits = _grid._positive_int(radix_bits, "radix_bits")
    mesh = _mesh_of(vertices, faces, backend)
    ops = _Ops(mesh.backend)
    U32 = ops.m.UInt32
    n_tri = mesh.num_triangles

    c = _corners(ops, mesh)
    if bounds is None:
        lo, hi = _mesh_bounds(ops, c)
    else:
        lo = np.asarray(bounds[0], dtype=np.float64).reshape(-1)
        hi = np.asarray(bounds[1], dtype=np.float64).reshape(-1)
        _grid._extent(lo, hi)
    res = tuple(resolve_resolution(spec, lo, hi, n_tri))
    cells = int(np.prod(np.array(res, dtype=np.int64)))
    if cells > _UINT32_MAX - 1:
        raise GridError(f"grid {'x'.join(map(str, res))} has {cells:,} cells, more than uint32 cell "
                        "indices allow; choose a coarser grid")
    needed = _device_needed(cells, n_tri, 0, 0, 1)
    if needed > max_bytes:
        raise over_budget(res, cells, 0, needed, max_bytes)
    size = (hi - lo) / np.array(res, dtype=np.int64)

    # -- 1. per triangle: candidate box and count
    items = _triangle_cells(ops, c, lo, size, res)
    del c
    offsets, candidates = _count_pairs(ops, items)
    needed = _device_needed(cells, n_tri, candidates, 0, 1)
    if needed > max_bytes:
        raise over_budget(res, cells, candidates, needed, max_bytes)
    if candidates > _UINT32_MAX:
        raise GridError(f"grid {'x'.join(map(str, res))} could hold up to {candidates:,} triangle "
                        "references, more than uint32 offsets allow; choose a coarser grid")

    refs = 0
    if candidates:
        # -- 2.-4. the overlapping pairs, triangle-major, and their cells
        kept, tri_k, d = _kept_pairs(ops, items, offsets, candidates)
        refs = dr.width(kept)
    if refs:
        bits = _radix_bits(max(cells - 1, 0).bit_length(), refs, cells, n_tri, candidates, max_bytes,
                           radix_bits)
        if bits == 0:
            raise over_budget(res, cells, candidates, _device_needed(cells, n_tri, candidates, refs, 1),
                              max_bytes)
        nx, ny = ops.u32(res[0]), ops.u32(res[1])
        f = [dr.gather(U32, items.first[a], tri_k) + d[a] for a in range(3)]
        cell_k = f[0] + nx * (f[1] + ny * f[2])
        dr.eval(tri_k, cell_k)
        del kept, d, f, items, offsets
        # -- 5.-6. cell_start and tri_index
        cell_start, tri_index = _place(ops, cell_k, tri_k, cells, bits)
    else:
        cell_start = dr.zeros(U32, cells + 1)
        tri_index = U32()
    return DeviceGridArrays(backend=mesh.backend, lo=lo, hi=hi, res=res, cell_start=cell_start,
                            tri_index=tri_index, candidates=candidates, references=refs)


def build_grid_device(vertices, faces=None, spec="auto", *, backend: str | None = None,
                      max_bytes: int = 2**31, bounds=None, radix_bits: int = RADIX_BITS) -> Grid:
    """``gridrt.grid.build_grid`` on the device: the same ``Grid``, CSR arrays copied to numpy.

    Arguments as ``build_grid_device_arrays``. ``cell_start`` and ``tri_index`` come back in one
    transfer; the stats are computed on the host from them. ``stats.build_seconds`` covers the
    whole call, upload and transfer included.
    """
    t_start = time.perf_counter()
    g = build_grid_device_arrays(vertices, faces, spec, backend=backend, max_bytes=max_bytes,
                                 bounds=bounds, radix_bits=radix_bits)
    cells = int(np.prod(np.array(g.res, dtype=np.int64)))
    cell_start, tri_index = _to_host(g.backend, [g.cell_start, g.tri_index])
    refs = g.references
    per_cell = np.diff(cell_start)
    nonempty = int(np.count_nonzero(per_cell))
    stats = GridStats(
        cells=cells,
        empty_fraction=1.0 - nonempty / cells,
        references=refs,
        mean_per_nonempty=refs / nonempty if nonempty else 0.0,
        max_per_cell=int(per_cell.max()) if refs else 0,
        bytes=int(cell_start.nbytes + tri_index.nbytes),
        build_seconds=time.perf_counter() - t_start,
        resolution=tuple(int(r) for r in g.res),
    )
    return Grid(lo=g.lo, hi=g.hi, res=np.array(g.res, dtype=np.int64), cell_start=cell_start,
                tri_index=tri_index, stats=stats)
