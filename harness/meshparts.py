"""A scene's mesh files as Mitsuba loads them: one OBJ per material, for Mitsuba's ``obj`` plugin.

Mitsuba's ``obj`` plugin reads one mesh per file and ignores ``usemtl``, so the harness writes one
OBJ per (material, whether its faces give vertex normals) of a source file, each with the faces'
own vertices and normals, copied as the source writes them (the number text itself, so that
Mitsuba parses the very values). Mitsuba then does the rest: parsing, fan triangulation, vertex
splitting on (v, vn), normalising the normals, the ``to_world`` transform. A part without normals
is loaded with ``face_normals = true`` (shading by the geometric normal, docs/whitted.md), not with
the smooth normals Mitsuba would compute for it. PLY files (one object, no materials) go to the
``ply`` plugin as they are, gunzipped first where they are compressed.

The parts lie in a cache outside the repository (``$GRIDRT_MESH_CACHE``, default
``<system temp>/gridrt-meshparts``), in a folder named by a hash of the source file's bytes, and
are written once.

Typical use::

    mesh = split_mesh("scenes/Alexandra/Alexandra.obj")
    for part in mesh.parts:                       # MeshPart
        shape = mi.load_dict(part.mitsuba_dict())  # {'type': 'obj', 'filename': ..., 'face_normals': ...}
        part.material                              # the usemtl name (None: faces before any usemtl)
        part.triangles                             # (F,) int64: source triangle index of Mitsuba's face i
    mesh.mtllibs                                   # absolute paths of the MTL files it names

Source triangle indices count the file's faces in file order, a polygon of n corners giving
n - 2 fan triangles (0, k, k + 1): the order docs/scene-format.md gives a scene's triangles
(a scene numbers them across its ``[[object]]`` entries in turn).
"""
from __future__ import annotations

import dataclasses
import gzip
import hashlib
import json
import os
import shutil
import tempfile

import numpy as np

from .mtl import read_text_lines

__all__ = ["CACHE_ENV", "MeshFile", "MeshPart", "cache_dir", "split_mesh"]

CACHE_ENV = "GRIDRT_MESH_CACHE"
_FORMAT = 1  # bump when the parts written change, so that old cache entries are not reused


def cache_dir() -> str:
    """Where the parts are kept: ``$GRIDRT_MESH_CACHE``, else ``<system temp>/gridrt-meshparts``."""
    return os.environ.get(CACHE_ENV) or os.path.join(tempfile.gettempdir(), "gridrt-meshparts")


@dataclasses.dataclass(frozen=True)
class MeshPart:
    """One file for a Mitsuba shape plugin.

    path: the file; plugin: 'obj' | 'ply'; material: the ``usemtl`` name of its faces (None:
    before any ``usemtl``, and PLY); has_normals: its faces give vertex normals (else it is loaded
    with face normals); triangles (F,) int64: the source file's triangle index of each face Mitsuba
    makes of it, in Mitsuba's face order.
    """
    path: str
    plugin: str
    material: str | None
    has_normals: bool
    triangles: np.ndarray

    def mitsuba_dict(self, **extra) -> dict:
        """The ``mi.load_dict`` description of this part (``extra``: to_world, bsdf, ...)."""
        return {"type": self.plugin, "filename": self.path, "face_normals": not self.has_normals, **extra}


@dataclasses.dataclass(frozen=True)
class MeshFile:
    """A mesh file split into parts. source: the file; mtllibs: absolute paths of the MTL files its
    ``mtllib`` lines name, in order; num_triangles: its triangle count."""
    source: str
    parts: tuple[MeshPart, ...]
    mtllibs: tuple[str, ...]
    num_triangles: int


def _is_ply(path: str) -> bool:
    name = path.lower()
    return name.endswith(".ply") or name.endswith(".ply.gz")


def split_mesh(path: str | os.PathLike, cache: str | None = None) -> MeshFile:
    """The parts of a mesh file (OBJ, or PLY; plain or gzip), written to the cache on first use."""
    path = os.path.abspath(os.fspath(path))
    with open(path, "rb") as fh:
        data = fh.read()
    digest = hashlib.sha256(data + f"\0{_FORMAT}\0{_is_ply(path)}".encode()).hexdigest()[:24]
    folder = os.path.join(cache or cache_dir(), digest)
    if not os.path.isfile(os.path.join(folder, "parts.json")):
        _write_atomically(folder, lambda tmp: (_write_ply if _is_ply(path) else _write_obj)(path, data, tmp))
    with open(os.path.join(folder, "parts.json")) as fh:
        meta = json.load(fh)
    tris = np.load(os.path.join(folder, "triangles.npz"))
    parts = tuple(MeshPart(path=os.path.join(folder, p["file"]), plugin=p["plugin"], material=p["material"],
                           has_normals=p["has_normals"], triangles=tris[f"part{i}"])
                  for i, p in enumerate(meta["parts"]))
    return MeshFile(source=path, parts=parts, mtllibs=tuple(_mtllib_paths(path, meta["mtllib"])),
                    num_triangles=meta["num_triangles"])


def _write_atomically(folder: str, write):
    """Run ``write(tmp)`` in a fresh folder and move it to ``folder`` (another process may win)."""
    os.makedirs(os.path.dirname(folder), exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=os.path.basename(folder) + ".", dir=os.path.dirname(folder))
    try:
        write(tmp)
        try:
            os.rename(tmp, folder)
        except OSError:  # written meanwhile by another process
            if not os.path.isfile(os.path.join(folder, "parts.json")):
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _mtllib_paths(source: str, lines: list[str]) -> list[str]:
    """MTL files of the ``mtllib`` lines (relative to the OBJ): the whole rest of a line when it
    names an existing file, else its space-separated names (docs/scene-format.md)."""
    folder, out = os.path.dirname(source), []
    for rest in lines:
        names = [rest] if os.path.isfile(os.path.join(folder, rest)) else rest.split()
        for name in names:
            p = os.path.normpath(os.path.join(folder, name))
            if p not in out:
                out.append(p)
    return out


def _index(tok: str, count: int) -> int:
    """0-based index of an OBJ index token: 1-based, or negative counting back from ``count``."""
    i = int(tok)
    return count + i if i < 0 else i - 1


def _write_obj(path: str, data: bytes, out: str):
    lines = read_text_lines(path)
    v_text, vn_text = [], []
    nvt = 0
    groups: dict[tuple, dict] = {}  # (material, has_normals) -> corners
    mtllib: list[str] = []
    material = None
    ntri = 0
    for no, raw in enumerate(lines, 1):
        line = raw.split("#", 1)[0] if "#" in raw else raw
        toks = line.split()
        if not toks:
            continue
        key = toks[0]
        if key == "v":
            v_text.append(" ".join(toks[1:4]))
        elif key == "vn":
            vn_text.append(" ".join(toks[1:4]))
        elif key == "vt":
            nvt += 1
        elif key == "f":
            corners = toks[1:]
            if len(corners) < 3:
                raise ValueError(f"{path}:{no}: a face needs at least 3 vertices")
            vi, ni = [], []
            for c in corners:
                parts = c.split("/")
                vi.append(_index(parts[0], len(v_text)))
                ni.append(_index(parts[2], len(vn_text)) if len(parts) > 2 and parts[2] else -1)
            has_n = ni[0] >= 0
            g = groups.setdefault((material, has_n), {"n": [], "v": [], "vn": [], "first": []})
            g["n"].append(len(corners))
            g["v"].extend(vi)
            g["vn"].extend(ni)
            g["first"].append(ntri)
            ntri += len(corners) - 2
        elif key == "usemtl":
            material = " ".join(toks[1:])
        elif key == "mtllib":
            mtllib.append(" ".join(toks[1:]))
    v_text, vn_text = np.array(v_text, dtype=object), np.array(vn_text, dtype=object)
    meta, tris = [], {}
    for k, ((mat, has_n), g) in enumerate(groups.items()):
        n = np.asarray(g["n"], np.int64)
        used_v, v_local = np.unique(np.asarray(g["v"], np.int64), return_inverse=True)
        body = ["v " + t for t in v_text[used_v]]
        idx = (v_local + 1).astype(str).astype(object)
        if has_n:
            used_n, n_local = np.unique(np.asarray(g["vn"], np.int64), return_inverse=True)
            body += ["vn " + t for t in vn_text[used_n]]
            idx = idx + "//" + (n_local + 1).astype(str).astype(object)
        ends = np.cumsum(n)
        body += ["f " + " ".join(idx[e - c:e]) for e, c in zip(ends, n)]
        name = f"part{k}.obj"
        with open(os.path.join(out, name), "w") as fh:
            fh.write("\n".join(body) + "\n")
        first = np.asarray(g["first"], np.int64)
        tris[f"part{k}"] = np.concatenate([f + np.arange(c - 2) for f, c in zip(first, n)])
        meta.append({"file": name, "plugin": "obj", "material": mat, "has_normals": has_n})
    _finish(out, meta, tris, mtllib, ntri)


def _write_ply(path: str, data: bytes, out: str):
    if data[:2] == b"\x1f\x8b":
        data = gzip.decompress(data)
    head = data[:data.find(b"end_header")].decode("ascii", "replace").split("\n")
    nface, has_n, element = 0, False, None
    for line in head:
        toks = line.split()
        if toks[:1] == ["element"]:
            element = toks[1]
            if element == "face":
                nface = int(toks[2])
        elif toks[:1] == ["property"] and element == "vertex" and toks[-1] == "nx":
            has_n = True
    with open(os.path.join(out, "part0.ply"), "wb") as fh:
        fh.write(data)
    meta = [{"file": "part0.ply", "plugin": "ply", "material": None, "has_normals": has_n}]
    # Mitsuba's ply plugin reads triangles only, in file order
    _finish(out, meta, {"part0": np.arange(nface, dtype=np.int64)}, [], nface)


def _finish(out: str, meta: list, tris: dict, mtllib: list, ntri: int):
    np.savez(os.path.join(out, "triangles.npz"), **tris)
    with open(os.path.join(out, "parts.json"), "w") as fh:
        json.dump({"parts": meta, "mtllib": mtllib, "num_triangles": ntri}, fh)
