"""Device storage of the scene and its grid: the paper's memory variants.

``GatherStorage`` (RT(GPU)): every array lives in device memory and is read with ``dr.gather``;
triangles are packed as three float4 records so each vertex is one packet load.
``TextureStorage`` (RT(GPU-ml)): the same records in 2D ``dr.Texture`` objects read with nearest
filtering (hardware texture units on CUDA, emulated on LLVM). Textures hold floats only, so
32-bit indices travel as two exact 16-bit halves.

Both implement ``Storage`` (the fetches the traversal and the shader make) and both are Dr.Jit
PyTrees (``DRJIT_STRUCT``): a frozen function that takes a storage as an input records the arrays
and textures it reads as inputs, and replays against them.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

import drjit as dr
import numpy as np

from .grid import Grid
from .scene import Scene

TEX_WIDTH = 4096
"""Texture rows are this many texels wide (2D so that 100k+ records fit hardware limits)."""


@dataclass
class Types:
    """The Dr.Jit types of one backend and compute precision."""
    m: object            # drjit.cuda or drjit.llvm
    Float: type          # compute float
    Vec3: type
    Vec4: type
    StoreFloat: type     # storage float (Float16 for fp16)
    StoreVec4: type
    Texture2: type       # 2D texture type of the storage precision

    @staticmethod
    def of(m, precision: str) -> "Types":
        if precision not in _PRECISION_TYPES:
            raise ValueError(f"unknown precision {precision!r}; choose {', '.join(PRECISIONS)}")
        return _PRECISION_TYPES[precision](m)


# precision -> the Types of a backend module m; fp16 stores in half precision and computes in fp32
_PRECISION_TYPES = {
    "fp16": lambda m: Types(m, m.Float, m.Array3f, m.Array4f, m.Float16, m.Array4f16, m.Texture2f16),
    "fp32": lambda m: Types(m, m.Float, m.Array3f, m.Array4f, m.Float, m.Array4f, m.Texture2f),
    "fp64": lambda m: Types(m, m.Float64, m.Array3f64, m.Array4f64, m.Float64, m.Array4f64, m.Texture2f64),
}
PRECISIONS = tuple(_PRECISION_TYPES)


@dataclass
class MaterialRecord:
    ka: object
    kd: object
    ks: object
    ns: object
    kr: object
    opacity: object
    ior: object


MATERIAL_TEXELS = 4  # ka.rgb ns | kd.rgb kr | ks.rgb opacity | ior 0 0 0


def _material_table(scene: Scene) -> np.ndarray:
    rows = []
    for mt in scene.materials:
        rows.append([*mt.ka, mt.ns, *mt.kd, mt.reflectivity, *mt.ks, mt.opacity, mt.ior, 0, 0, 0])
    return np.asarray(rows, np.float64).reshape(-1, 4)


def check_storable(scene: Scene, store_dtype) -> None:
    """ValueError when the scene's vertices overflow the storage precision (half: |x| > 65504).

    Converting them anyway would store inf, and every ray would silently miss those triangles.
    """
    limit = float(np.finfo(store_dtype).max)
    used = scene.vertices[np.unique(scene.faces)]
    reach = float(np.abs(used).max())
    if reach > limit:
        name = np.dtype(store_dtype).name
        raise ValueError(f"vertex coordinates reach {reach:.6g}, beyond the {limit:g} that {name} storage "
                         "can hold; use precision fp32 or fp64, or move the scene nearer the origin")


def _records(scene: Scene, grid: Grid, store_dtype) -> dict[str, np.ndarray]:
    """Host-side record arrays shared by both storages, each (N, 4) or (N,) as noted.

    A triangle whose stored corners span zero area (exactly, as decided in double precision on the
    values the device will see) is stored as NaN, which every intersector rejects: rounding in
    their arithmetic would otherwise let rays passing near a collinear triangle hit it.
    """
    v = scene.vertices.astype(np.float64)
    tri = np.zeros((len(scene.faces), 3, 4))
    tri[:, :, :3] = v[scene.faces].astype(store_dtype).astype(np.float64)
    corners = tri[:, :, :3]
    flat = ~np.any(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]) != 0, axis=1)
    tri[flat, :, :3] = np.nan
    out = {"triangles": tri.reshape(-1, 4)}                     # (3F, 4): v0 | v1 | v2
    if scene.normals is not None:
        nrm = np.zeros((len(scene.faces), 3, 4))
        nrm[:, :, :3] = scene.normals.astype(np.float64)[scene.faces]
        out["normals"] = nrm.reshape(-1, 4)                     # (3F, 4): n0 | n1 | n2
    cs = grid.cell_start.astype(np.uint32)
    start, end = cs[:-1].copy(), cs[1:].copy()
    empty = start == end
    # An empty cell's record is (reach, 0): no triangle (start >= end), and how far a ray may jump.
    start[empty], end[empty] = grid.empty_reach()[empty], 0
    out["cells"] = np.stack([start, end], axis=1)               # (C, 2) uint32: start, end
    out["refs"] = grid.tri_index.astype(np.uint32)              # (R,)
    out["face_material"] = scene.material_ids.astype(np.uint32)  # (F,)
    out["materials"] = _material_table(scene)                   # (4M, 4)
    return out


class Storage(Protocol):
    """The fetches the traversal and the shader make, in the variant's compute precision.

    ``i`` is a triangle id, ``c`` a cell index, ``k`` a position in the reference list, ``mid`` a
    material id (UInt32 arrays); ``active`` masks the lanes that fetch. Implementations are Dr.Jit
    PyTrees whose members hold every device array they read, so that they can be passed into
    frozen functions; ``bytes`` is their device size; ``textures``: whether it reads ``dr.Texture``
    objects (hardware textures on CUDA, whose freezing ``gridrt.assembly.Assembly.freezes`` rules).
    """
    kind: ClassVar[str]
    textures: ClassVar[bool]
    t: Types
    bytes: int

    def triangle(self, i, active=True) -> tuple:
        """(v0, v1, v2): Vec3 each; a zero-area triangle's corners are NaN (never hit)."""

    def normals(self, i, active=True) -> tuple:
        """(n0, n1, n2): the vertex normals of triangle i, Vec3 each (scenes with normals only)."""

    def cell(self, c, active=True) -> tuple:
        """(start, end) into the reference list; an empty cell gives (reach, 0), where reach is its
        ``Grid.empty_reach``: start >= end says "no triangle", and reach how far a ray may jump."""

    def ref(self, k, active=True):
        """The triangle id at position k of the reference list (UInt32)."""

    def reference(self, k, active=True) -> tuple:
        """(tri, (v0, v1, v2)): the triangle id at position k of the reference list and its
        corners, what a traversal reads per triangle test."""

    def face_material(self, i, active=True):
        """The material id of triangle i (UInt32)."""

    def material(self, mid, active=True) -> MaterialRecord:
        """The material record of material mid."""


_DEVICE_FIELDS = ("tri", "nrm", "cells", "refs", "fmat", "mat")
"""The members of a storage that hold device data: what a frozen function records as inputs.
Their types depend on the backend and the precision, so ``DRJIT_STRUCT`` declares them as
``object``; Dr.Jit traverses the values."""


class GatherStorage:
    """Scene and grid as flat device arrays read with ``dr.gather`` (RT(GPU))."""
    kind = "gather"
    textures = False
    DRJIT_STRUCT = dict.fromkeys(_DEVICE_FIELDS, object)

    def __init__(self, scene: Scene, grid: Grid, types: Types):
        self.t = t = types
        m = t.m
        store = _np_dtype(t.StoreFloat)
        check_storable(scene, store)
        rec = _records(scene, grid, store)
        self.tri = t.StoreFloat(_aligned(rec["triangles"], store))
        self.nrm = t.StoreFloat(_aligned(rec["normals"], store)) if "normals" in rec else None
        self.cells = m.UInt32(_aligned(rec["cells"], np.uint32))
        self.refs = m.UInt32(_aligned(rec["refs"] if len(rec["refs"]) else np.zeros(1), np.uint32))
        self.fmat = m.UInt32(_aligned(rec["face_material"], np.uint32))
        self.mat = t.Float(_aligned(rec["materials"], _np_dtype(t.Float)))
        arrays = [getattr(self, k) for k in _DEVICE_FIELDS]
        self.bytes = sum(dr.width(a) * _itemsize(a) for a in arrays if a is not None)

    def _vec(self, buf, k, active):
        r = dr.gather(self.t.StoreVec4, buf, k, active)
        return self.t.Vec3(self.t.Float(r.x), self.t.Float(r.y), self.t.Float(r.z))

    def triangle(self, i, active=True):
        return tuple(self._vec(self.tri, 3 * i + j, active) for j in range(3))

    def normals(self, i, active=True):
        return tuple(self._vec(self.nrm, 3 * i + j, active) for j in range(3))

    def cell(self, c, active=True):
        r = dr.gather(self.t.m.Array2u, self.cells, c, active)
        return r.x, r.y

    def ref(self, k, active=True):
        return dr.gather(self.t.m.UInt32, self.refs, k, active)

    def reference(self, k, active=True):
        tri = self.ref(k, active)
        return tri, self.triangle(tri, active)

    def face_material(self, i, active=True):
        return dr.gather(self.t.m.UInt32, self.fmat, i, active)

    def material(self, mid, active=True):
        g = [dr.gather(self.t.Vec4, self.mat, MATERIAL_TEXELS * mid + j, active) for j in range(4)]
        V = self.t.Vec3
        return MaterialRecord(V(g[0].x, g[0].y, g[0].z), V(g[1].x, g[1].y, g[1].z),
                              V(g[2].x, g[2].y, g[2].z), g[0].w, g[1].w, g[2].w, g[3].x)


class ReferenceStorage(GatherStorage):
    """``GatherStorage`` with, beside it, a copy of each reference's triangle in reference order:
    three float4 records per reference, (v0, id) | v1 | v2, the triangle id's bits in the first
    record's w. A triangle test then reads three packet loads at k instead of the reference and,
    through it, the vertices (a dependent fetch less), at 48 bytes per reference. The corners are
    the stored ones, so every intersector computes what it computes over ``GatherStorage``.
    fp32 only (a half cannot hold the id's bits)."""
    kind = "reference"
    DRJIT_STRUCT = dict.fromkeys(_DEVICE_FIELDS + ("rtri",), object)

    def __init__(self, scene: Scene, grid: Grid, types: Types):
        super().__init__(scene, grid, types)
        if types.StoreFloat is not types.m.Float:
            raise ValueError("reference storage holds fp32 records only; use storage 'gather' for fp16 and fp64")
        refs = grid.tri_index.astype(np.uint32)
        corners = _records(scene, grid, np.float32)["triangles"].astype(np.float32).reshape(-1, 3, 4)
        rec = corners[refs] if len(refs) else np.zeros((1, 3, 4), np.float32)
        rec[:len(refs), 0, 3] = refs.view(np.float32)
        self.rtri = types.Float(_aligned(rec, np.float32))
        self.bytes += rec.nbytes

    def reference(self, k, active=True):
        t = self.t
        r = [dr.gather(t.Vec4, self.rtri, 3 * k + j, active) for j in range(3)]
        tri = dr.reinterpret_array(t.m.UInt32, r[0].w)
        return tri, tuple(t.Vec3(x.x, x.y, x.z) for x in r)


class TexRecords:
    """Records in a 2D texture: record k sits at texel (k % width, k // width)."""
    DRJIT_STRUCT = {"tex": object, "width": int, "height": int}

    def __init__(self, tex=None, width=0, height=0):
        self.tex, self.width, self.height = tex, width, height


MIGRATE_TEXTURES = False
"""Whether CUDA textures keep their data only in the CUDA array (Dr.Jit's default, ``migrate=True``)
or also keep the tensor they were built from. A frozen function traverses a texture's tensor, and a
migrated texture's is released; ``tools/probe_texture_freeze.py`` checks both on the GPU."""


class TextureStorage:
    """Scene and grid in 2D textures with nearest filtering (RT(GPU-ml))."""
    kind = "texture"
    textures = True
    DRJIT_STRUCT = dict.fromkeys(_DEVICE_FIELDS, object)

    def __init__(self, scene: Scene, grid: Grid, types: Types, use_accel: bool = True):
        self.t = t = types
        self.use_accel = use_accel
        store = _np_dtype(t.StoreFloat)
        check_storable(scene, store)
        rec = _records(scene, grid, store)
        self.bytes = 0
        self.tri = self._texture(rec["triangles"], store, t.Texture2)
        self.nrm = self._texture(rec["normals"], store, t.Texture2) if "normals" in rec else None
        c = rec["cells"]
        self.cells = self._texture(np.stack([c[:, 0] & 0xFFFF, c[:, 0] >> 16, c[:, 1] & 0xFFFF, c[:, 1] >> 16],
                                            axis=1), np.float32, t.m.Texture2f)
        r = rec["refs"] if len(rec["refs"]) else np.zeros(1, np.uint32)
        self.refs = self._texture(np.stack([r & 0xFFFF, r >> 16], axis=1), np.float32, t.m.Texture2f)
        self.fmat = self._texture(rec["face_material"][:, None], np.float32, t.m.Texture2f)
        self.mat = self._texture(rec["materials"], _np_dtype(t.Float), _texture_of(t.Float, t.m))

    def _texture(self, rows: np.ndarray, dtype, Texture) -> TexRecords:
        """(N, C) rows -> TexRecords, row k at texel (k % W, k // W)."""
        n, ch = rows.shape
        width = int(min(TEX_WIDTH, 1 << max(0, int(np.ceil(np.log2(max(n, 1)))))))
        height = (n + width - 1) // width
        data = np.zeros((height * width, ch), dtype)
        data[:n] = rows
        self.bytes += data.nbytes
        tensor = _tensor_of(Texture, self.t.m)(_aligned(data, dtype).reshape(height, width, ch))
        tex = Texture(tensor, use_accel=self.use_accel, migrate=MIGRATE_TEXTURES,
                      filter_mode=dr.FilterMode.Nearest, wrap_mode=dr.WrapMode.Clamp)
        return TexRecords(tex, width, height)

    def _fetch(self, rec: TexRecords, k, active, Float):
        m = self.t.m
        k = m.UInt32(k)
        x = Float(k % rec.width) + 0.5
        y = Float(k // rec.width) + 0.5
        pos = (m.Array2f64 if Float is m.Float64 else m.Array2f16 if Float is m.Float16 else m.Array2f)(
            x * (1.0 / rec.width), y * (1.0 / rec.height))
        return rec.tex.eval(pos, active)

    def _vec(self, rec, k, active):
        Fs = self.t.StoreFloat
        r = self._fetch(rec, k, active, self.t.m.Float64 if Fs is self.t.m.Float64 else self.t.m.Float)
        F = self.t.Float
        return self.t.Vec3(F(r[0]), F(r[1]), F(r[2]))

    def triangle(self, i, active=True):
        return tuple(self._vec(self.tri, 3 * i + j, active) for j in range(3))

    def normals(self, i, active=True):
        return tuple(self._vec(self.nrm, 3 * i + j, active) for j in range(3))

    def _u32(self, lo, hi):
        U = self.t.m.UInt32
        return U(lo) | (U(hi) << 16)

    def cell(self, c, active=True):
        r = self._fetch(self.cells, c, active, self.t.m.Float)
        return self._u32(r[0], r[1]), self._u32(r[2], r[3])

    def ref(self, k, active=True):
        r = self._fetch(self.refs, k, active, self.t.m.Float)
        return self._u32(r[0], r[1])

    def reference(self, k, active=True):
        tri = self.ref(k, active)
        return tri, self.triangle(tri, active)

    def face_material(self, i, active=True):
        return self.t.m.UInt32(self._fetch(self.fmat, i, active, self.t.m.Float)[0])

    def material(self, mid, active=True):
        F = self.t.Float
        g = [self._fetch(self.mat, MATERIAL_TEXELS * mid + j, active, self.t.m.Float64 if F is self.t.m.Float64
                         else self.t.m.Float) for j in range(4)]
        V = self.t.Vec3
        return MaterialRecord(V(g[0][0], g[0][1], g[0][2]), V(g[1][0], g[1][1], g[1][2]),
                              V(g[2][0], g[2][1], g[2][2]), g[0][3], g[1][3], g[2][3], g[3][0])


def _aligned(a: np.ndarray, dtype, align: int = 64) -> np.ndarray:
    """``a`` flattened into a fresh ``dtype`` array whose data starts on an ``align``-byte boundary.

    The LLVM backend maps numpy memory as it is, and Dr.Jit reads a float4 or uint2 record with one
    packet load only from an aligned array; from any other it issues a gather per component.
    """
    a = np.asarray(a).reshape(-1)
    raw = np.empty(a.size * np.dtype(dtype).itemsize + align, np.uint8)
    start = (-raw.ctypes.data) % align
    out = raw[start:start + a.size * np.dtype(dtype).itemsize].view(dtype)
    out[:] = a
    return out


def _np_dtype(Float):
    vt = dr.type_v(Float)
    return {dr.VarType.Float16: np.float16, dr.VarType.Float32: np.float32, dr.VarType.Float64: np.float64}[vt]


def _itemsize(a):
    return {dr.VarType.Float16: 2, dr.VarType.Float32: 4, dr.VarType.Float64: 8, dr.VarType.UInt32: 4}[dr.type_v(a)]


def _texture_of(Float, m):
    return m.Texture2f64 if Float is m.Float64 else m.Texture2f


def _tensor_of(Texture, m):
    return {m.Texture2f: m.TensorXf, m.Texture2f16: m.TensorXf16, m.Texture2f64: m.TensorXf64}[Texture]


STORAGES: dict[str, type] = {cls.kind: cls for cls in (GatherStorage, TextureStorage, ReferenceStorage)}
"""The storages by name (a variant's ``storage``)."""
