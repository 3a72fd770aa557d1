"""Readers for OBJ meshes, MTL material libraries and TOML scene files (docs/scene-format.md).

Every problem with the input is raised as :class:`gridrt.SceneError` naming the file and, where
there is one, the line. Nothing here touches Dr.Jit.

OBJ parsing is vectorised: one cheap pass sorts the lines by statement, then all ``v`` lines are
converted at once and all ``f`` lines at once. A slower per-line path runs only for unusual lines
and to find which line is wrong.
"""
from __future__ import annotations

import dataclasses
import gzip
import math
import os
import re
import zlib
from dataclasses import dataclass, field

import numpy as np

from .scene import Camera, Light, Material, Scene, SceneError

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = ["ObjMesh", "read_obj", "read_mtl", "load_scene", "smooth_normals"]

_OLD_CHAR = not hasattr(np, "strings")  # numpy 1.x: np.char.partition returns one (N, 3) array


# --------------------------------------------------------------------------------------------
# shared helpers

def _read_text(path: str, what: str) -> str:
    """The file as str. gzip is recognised by its magic bytes; the text must be UTF-8."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except FileNotFoundError:
        raise SceneError(f"{what} file not found", path) from None
    except IsADirectoryError:
        raise SceneError(f"{what} file is a directory", path) from None
    except OSError as e:
        raise SceneError(f"cannot read {what} file: {e.strerror or e}", path) from None
    if data[:2] == b"\x1f\x8b":
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError, zlib.error) as e:
            raise SceneError(f"corrupt gzip data: {e}", path) from None
    nul = data.find(b"\0")
    if nul >= 0:
        raise SceneError(f"binary data (a NUL byte) in the {what} file", path, data.count(b"\n", 0, nul) + 1)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SceneError(f"not UTF-8 text (byte 0x{data[e.start]:02x})", path,
                         data.count(b"\n", 0, e.start) + 1) from None
    if "\r" in text:  # CRLF and old Mac CR-only line ends alike become "\n"
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    return text[1:] if text.startswith("\ufeff") else text


def _lines(text: str) -> list[str]:
    """The lines of an OBJ or MTL text, a line ending in a backslash joined with the next (the
    OBJ spec's continuation); the joined line keeps the first one's place, and the lines it took
    are left empty, so that line numbers stay those of the file."""
    lines = text.split("\n")
    if "\\\n" not in text:
        return lines
    i = 0
    while i < len(lines):
        j = i
        while lines[i].endswith("\\") and j + 1 < len(lines):
            j += 1
            lines[i] = lines[i][:-1] + " " + lines[j]
            lines[j] = ""
        i = j + 1
    return lines


def _stem(path: str) -> str:
    name = os.path.basename(path)
    if name.endswith(".gz"):
        name = name[:-3]
    return os.path.splitext(name)[0] or name


def _strip_comment(line: str) -> str:
    return line[:line.index("#")] if "#" in line else line


def _float(tok: str, path: str, line: int) -> float:
    try:
        return float(tok)
    except ValueError:
        raise SceneError(f"malformed number {tok!r}", path, line) from None


def _is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _normalize(n: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    """Rows of n (N,3) scaled to unit length, float64. Zero rows take the fallback row, else +z."""
    n = np.asarray(n, np.float64)
    length = np.linalg.norm(n, axis=1)
    zero = ~(length > 0)
    out = n / np.where(zero, 1.0, length)[:, None]
    if np.any(zero):
        out[zero] = (0.0, 0.0, 1.0) if fallback is None else _normalize(fallback[zero])
    return out


def _face_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Unnormalised face normals (F,3) float64: twice the area times the unit normal."""
    v = np.asarray(v, np.float64)
    return np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])


def _degenerate(v: np.ndarray, f: np.ndarray) -> int:
    """Zero-area triangles, counted as ``Scene`` counts them (float32 cross product)."""
    if len(f) == 0:
        return 0
    v = np.asarray(v, np.float32)
    with np.errstate(over="ignore", invalid="ignore"):  # huge triangles overflow; they are not degenerate
        area2 = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    return int(np.count_nonzero(area2 == 0))


def smooth_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (V,3) float32 for vertices (V,3), faces (F,3).

    Vertices at the same position share one normal, so meshes whose vertices were split (for
    texture seams or hard edges) come out smooth as well.
    """
    fn = _face_normals(vertices, faces)
    _, weld = np.unique(np.asarray(vertices), axis=0, return_inverse=True)
    weld = weld.reshape(-1)
    corner = weld[faces].reshape(-1)
    acc = np.stack([np.bincount(corner, np.repeat(fn[:, k], 3), minlength=len(vertices)) for k in range(3)], 1)
    return _normalize(acc[weld]).astype(np.float32)


# --------------------------------------------------------------------------------------------
# OBJ

@dataclass
class ObjMesh:
    """A triangulated OBJ file.

    vertices (V,3) float32; faces (F,3) int32 into vertices; normals (V,3) float32 unit vectors or
    None. When faces reference ``vn``, vertices are split on unique (v, vn) pairs, and faces of
    that file without ``vn`` get three vertices of their own carrying the flat face normal.
    face_material (F,) object array of ``usemtl`` names (None before the first ``usemtl``), or
    None when the file has no ``usemtl``. group_ids (F,) int32 into group_names: the objects
    (``o`` groups, else ``g`` groups, else the whole file; repeated names are one object).
    mtllibs: MTL paths resolved against the OBJ's folder. degenerate: zero-area faces.
    usemtl_lines: the first line naming each material.
    """
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None
    face_material: np.ndarray | None
    group_ids: np.ndarray
    group_names: list[str]
    mtllibs: list[str] = field(default_factory=list)
    degenerate: int = 0
    path: str | None = None
    usemtl_lines: dict[str, int] = field(default_factory=dict)

    @property
    def num_faces(self) -> int:
        return int(len(self.faces))


# Statements of the OBJ spec that carry nothing gridrt uses: texture coordinates, smoothing and
# merging groups, lines, points, free-form geometry, display and render attributes.
_OBJ_IGNORED = frozenset(
    "vt vp s l p mg cstype deg bmat step curv curv2 surf parm trim hole scrv sp end con bevel "
    "c_interp d_interp lod usemap maplib shadow_obj trace_obj ctech stech call csh".split())


def _obj_floats(lines: list[str], rows: list[int], key: str, counts: tuple[int, ...], path: str) -> np.ndarray:
    """The first three numbers of each ``key`` line, (N,3) float64; counts: numbers allowed per line."""
    n = len(rows)
    if n == 0:
        return np.zeros((0, 3), np.float64)
    joined = " ".join([lines[i] for i in rows])
    if "#" in joined:
        joined = " ".join([_strip_comment(lines[i]) for i in rows])
    toks = joined.split()
    for count in counts:
        width = count + 1
        # The keyword starts every line and a valid number never equals it, so n keywords at
        # every width-th token mean every line has the same count.
        if len(toks) == n * width and toks[::width].count(key) == n:
            del toks[::width]
            try:
                vals = np.fromiter(map(float, toks), np.float64, len(toks))
            except ValueError:
                break  # the per-line path says where
            return vals.reshape(n, count)[:, :3]
    out = np.empty((n, 3), np.float64)
    for j, i in enumerate(rows):
        toks = _strip_comment(lines[i]).split()[1:]
        if len(toks) not in counts:
            want = " or ".join(map(str, counts))
            raise SceneError(f"'{key}' needs {want} numbers, got {len(toks)}", path, i + 1)
        out[j] = [_float(t, path, i + 1) for t in toks[:3]]
    return out


def _check_finite(arr: np.ndarray, rows: list[int], what: str, path: str):
    with np.errstate(over="ignore"):
        bad = ~np.isfinite(arr.astype(np.float32)).all(axis=1)
    if np.any(bad):
        j = int(np.argmax(bad))
        raise SceneError(f"{what} {arr[j].tolist()} is not finite in float32", path, rows[j] + 1)


def _ints(toks: np.ndarray, what: str, corner_line: np.ndarray, path: str,
          shown: np.ndarray | None = None) -> np.ndarray:
    """The string tokens (C,) as int64; corner_line (C,): the 0-based line of each; shown: the
    text to quote in errors (default: the tokens)."""
    try:
        return np.asarray(toks).astype(np.int64)
    except (ValueError, OverflowError):
        pass
    shown = toks if shown is None else shown
    for j, t in enumerate(np.asarray(toks).tolist()):
        try:
            x = int(t)
        except ValueError:
            raise SceneError(f"malformed {what} {str(shown[j])!r}", path, int(corner_line[j]) + 1) from None
        if not -2**63 <= x < 2**63:
            raise SceneError(f"{what} {t} is out of range", path, int(corner_line[j]) + 1)
    raise AssertionError("unreachable")


_PLURAL = {"vertex": "vertices", "texture coordinate": "texture coordinates"}


def _resolve_index(raw: np.ndarray, defined: np.ndarray, total: int, what: str,
                   corner_line: np.ndarray, path: str) -> np.ndarray:
    """0-based indices from OBJ ones: 1-based, or negative counting back from the last one defined.

    defined (C,): how many were defined before each corner's line; total: how many in the file
    (forward references are accepted).
    """
    idx = np.where(raw < 0, defined + raw, raw - 1)
    bad = (raw == 0) | (idx < 0) | (idx >= total)
    if np.any(bad):
        j = int(np.argmax(bad))
        r, line = int(raw[j]), int(corner_line[j]) + 1
        if r == 0:
            raise SceneError(f"{what} index 0 is invalid: OBJ indices start at 1", path, line)
        if r < 0:
            raise SceneError(f"{what} index {r} reaches before the first {what} "
                             f"({int(defined[j])} defined so far)", path, line)
        raise SceneError(f"{what} index {r} is out of range: the file has {total} "
                         f"{what if total == 1 else _PLURAL.get(what, what + 's')}", path, line)
    return idx


def _obj_faces(lines: list[str], frows: list[int], path: str, trows: list[int] = ()):
    """Corners of all ``f`` lines: ncorner (L,), raw vertex indices (C,), raw normal indices (C,)
    with 0 for none, or None when no face names a normal. Texture coordinate indices are unused,
    but checked as the others are (trows: the 0-based lines of the ``vt`` statements)."""
    nl = len(frows)
    joined = " ".join([lines[i] for i in frows])
    if "#" in joined:
        joined = " ".join([_strip_comment(lines[i]) for i in frows])
    elif "/" not in joined:
        # the common shape: triangles, vertex indices only
        toks = joined.split()
        if len(toks) == 4 * nl and toks[::4].count("f") == nl:
            del toks[::4]
            try:
                return np.full(nl, 3, np.int64), np.fromiter(map(int, toks), np.int64, len(toks)), None
            except (ValueError, OverflowError):
                pass  # the general path says where
    toks = np.array(joined.split(), dtype=str)
    is_f = toks == "f"
    starts = np.flatnonzero(is_f)
    if len(starts) != nl:  # a corner written as "f"
        j = next(j for j, i in enumerate(frows) if "f" in lines[i].split()[1:])
        raise SceneError("malformed face index 'f'", path, frows[j] + 1)
    ncorner = np.diff(np.append(starts, len(toks))) - 1
    if nl and ncorner.min() < 3:
        j = int(np.argmax(ncorner < 3))
        raise SceneError(f"a face needs at least 3 vertices, got {ncorner[j]}", path, frows[j] + 1)
    corners = toks[~is_f]
    corner_line = np.repeat(np.asarray(frows, np.int64), ncorner)
    if "/" not in joined:
        return ncorner, _ints(corners, "face index", corner_line, path), None
    slashes = np.char.count(corners, "/")
    if slashes.max() > 2:
        j = int(np.argmax(slashes > 2))
        raise SceneError(f"malformed face corner {str(corners[j])!r}: expected v, v/vt, v//vn or v/vt/vn",
                         path, int(corner_line[j]) + 1)
    vtok, _, rest = np.char.partition(corners, "/").T if _OLD_CHAR else np.strings.partition(corners, "/")
    ttok, _, ntok = np.char.partition(rest, "/").T if _OLD_CHAR else np.strings.partition(rest, "/")
    vraw = _ints(vtok, "face index", corner_line, path, corners)
    has_t = ttok != ""
    if has_t.any():
        traw = _ints(ttok[has_t], "texture coordinate index", corner_line[has_t], path, corners[has_t])
        defined = np.repeat(np.searchsorted(np.asarray(trows, np.int64), frows), ncorner)[has_t]
        _resolve_index(traw, defined, len(trows), "texture coordinate", corner_line[has_t], path)
    has_n = ntok != ""
    if not has_n.any():
        return ncorner, vraw, None
    start = np.concatenate([[0], np.cumsum(ncorner)[:-1]])
    per_face = np.add.reduceat(has_n.astype(np.int64), start)
    mixed = (per_face != 0) & (per_face != ncorner)
    if np.any(mixed):
        raise SceneError("a face gives normals at some corners but not at others", path,
                         frows[int(np.argmax(mixed))] + 1)
    nraw = _ints(np.where(has_n, ntok, "0"), "normal index", corner_line, path, corners)
    return ncorner, vraw, nraw


def _groups(events: list[tuple[int, str]], frows: list[int], line_of_tri: np.ndarray, stem: str):
    """group_ids (F,) and group_names from (line, name) group statements; faces before the first
    statement form a group named after the file."""
    if len(line_of_tri) == 0:
        return np.zeros(0, np.int32), []
    if not events:
        return np.zeros(len(line_of_tri), np.int32), [stem]
    label = [stem] + [name for _, name in events]
    label_of_tri = np.searchsorted([row for row, _ in events], frows)[line_of_tri]  # 0: before the first
    present, first = np.unique(label_of_tri, return_index=True)
    names, slot = [], {}
    remap = np.zeros(len(label), np.int32)
    for li in present[np.argsort(first)]:  # numbered by first appearance
        remap[li] = slot.setdefault(label[li], len(slot))
        if len(names) < len(slot):
            names.append(label[li])
    return remap[label_of_tri], names


def read_obj(path: str | os.PathLike) -> ObjMesh:
    """Read an OBJ file (plain or gzip-compressed) into a triangulated :class:`ObjMesh`."""
    path = os.fspath(path)
    lines = _lines(_read_text(path, "OBJ"))
    vrows, nrows, frows, trows = [], [], [], []
    o_ev, g_ev, m_ev = [], [], []  # (0-based line, name)
    mtllibs, usemtl_lines = [], {}
    folder = os.path.dirname(path)
    for i, line in enumerate(lines):
        head = line[:2]
        if head == "v ":
            vrows.append(i)
        elif head == "f ":
            frows.append(i)
        elif head == "vt" and line[2:3] in (" ", "\t"):
            trows.append(i)
        elif head == "vn" and line[2:3] in (" ", "\t"):
            nrows.append(i)
        else:
            toks = _strip_comment(line).split()
            if not toks:
                continue
            key, rest = toks[0], " ".join(toks[1:])
            if key == "v":
                vrows.append(i)
            elif key == "f":
                frows.append(i)
            elif key == "vn":
                nrows.append(i)
            elif key == "vt":
                trows.append(i)
            elif key == "o":
                o_ev.append((i, rest or "default"))
            elif key == "g":
                g_ev.append((i, rest or "default"))
            elif key == "usemtl":
                if not rest:
                    raise SceneError("usemtl needs a material name", path, i + 1)
                m_ev.append((i, rest))
                usemtl_lines.setdefault(rest, i + 1)
            elif key == "mtllib":
                if not rest:
                    raise SceneError("mtllib needs a file name", path, i + 1)
                # A name with spaces is one file if that file exists, else several names.
                for name in [rest] if os.path.isfile(os.path.join(folder, rest)) else toks[1:]:
                    p = os.path.normpath(os.path.join(folder, name))
                    if not os.path.isfile(p):
                        raise SceneError(f"MTL file {name!r} not found (looked for {p})", path, i + 1)
                    if p not in mtllibs:
                        mtllibs.append(p)
            elif key not in _OBJ_IGNORED:
                raise SceneError(f"unknown OBJ statement {key!r}", path, i + 1)

    # v x y z [w] and v x y z r g b (vertex colours) are both in use
    vertices = _obj_floats(lines, vrows, "v", (3, 4, 6, 7), path)
    _check_finite(vertices, vrows, "vertex", path)
    vn = _obj_floats(lines, nrows, "vn", (3,), path)
    _check_finite(vn, nrows, "normal", path)

    ncorner, vraw, nraw = _obj_faces(lines, frows, path, trows)
    corner_line = np.repeat(np.asarray(frows, np.int64), ncorner)
    vidx = _resolve_index(vraw, np.repeat(np.searchsorted(vrows, frows), ncorner), len(vertices),
                          "vertex", corner_line, path)

    # fan triangulation: polygon corners (0, k, k+1) for k = 1 .. n-2
    ntri = ncorner - 2
    line_of_tri = np.repeat(np.arange(len(frows)), ntri)
    start = np.concatenate([[0], np.cumsum(ncorner)[:-1]]).astype(np.int64)
    first_tri = np.concatenate([[0], np.cumsum(ntri)[:-1]]).astype(np.int64)
    k = np.arange(len(line_of_tri)) - first_tri[line_of_tri] + 1
    c0 = start[line_of_tri]
    corner_of = np.stack([c0, c0 + k, c0 + k + 1], axis=1).reshape(-1, 3)  # (F,3) into the corners
    faces = vidx[corner_of]

    normals = None
    if nraw is not None:
        has_n = nraw != 0
        nidx = np.full(len(nraw), -1, np.int64)
        defined_n = np.repeat(np.searchsorted(nrows, frows), ncorner)
        nidx[has_n] = _resolve_index(nraw[has_n], defined_n[has_n], len(vn), "normal", corner_line[has_n], path)
        # Split vertices on unique (v, vn) pairs. A corner of a face without normals gets a key of
        # its own triangle, so that the triangle carries its flat normal.
        nt = len(faces)
        tri_n = nidx[corner_of]
        second = np.where(tri_n < 0, len(vn) + np.arange(nt)[:, None], tri_n)
        key = faces * (len(vn) + nt + 1) + second
        _, first, inverse = np.unique(key.reshape(-1), return_index=True, return_inverse=True)
        flat = _face_normals(vertices, faces)[first // 3]
        src = second.reshape(-1)[first]
        from_file = src < len(vn)
        chosen = flat.copy()
        chosen[from_file] = vn[src[from_file]]
        normals = _normalize(chosen, flat).astype(np.float32)
        vertices = vertices[faces.reshape(-1)[first]]
        faces = inverse.reshape(-1, 3)

    group_ids, group_names = _groups(o_ev or g_ev, frows, line_of_tri, _stem(path))
    face_material = None
    if m_ev:
        which = np.searchsorted([row for row, _ in m_ev], frows)  # 0: before the first usemtl
        names = np.array([None] + [name for _, name in m_ev], dtype=object)
        face_material = names[which[line_of_tri]]

    vertices = vertices.astype(np.float32)
    faces = faces.astype(np.int32).reshape(-1, 3)
    return ObjMesh(vertices=vertices, faces=faces, normals=normals, face_material=face_material,
                   group_ids=np.asarray(group_ids, np.int32), group_names=group_names, mtllibs=mtllibs,
                   degenerate=_degenerate(vertices, faces), path=path, usemtl_lines=usemtl_lines)


# --------------------------------------------------------------------------------------------
# MTL

_F32_MAX = float(np.finfo(np.float32).max)
_MTL_USED = frozenset("ka kd ks ns ni d tr illum kr refl".split())


def _mtl_numbers(toks: list[str], key: str, counts: tuple[int, ...], path: str, line: int) -> list[float]:
    if len(toks) not in counts:
        want = " or ".join(map(str, counts))
        raise SceneError(f"'{key}' needs {want} numbers, got {len(toks)}", path, line)
    vals = [_float(t, path, line) for t in toks]
    if not all(abs(x) <= _F32_MAX for x in vals):  # also catches NaN
        raise SceneError(f"'{key}' values must be finite float32 numbers, got {' '.join(toks)}", path, line)
    return vals


def _check_field(name: str, attr: str, value, path: str, line: int | None):
    """Validate one Material field on its own, so that the error points at the line that set it."""
    try:
        Material(name=name, **{attr: value})
    except SceneError as e:
        raise SceneError(e.reason, path, line) from None


@dataclass
class _MtlDraft:
    name: str
    line: int
    fields: dict = field(default_factory=dict)
    illum: tuple[int, int] | None = None  # (model, line)
    kr: tuple[float, int] | None = None   # (reflectivity, line)

    def finish(self, path: str) -> Material:
        fields, line = dict(self.fields), None
        if self.illum is not None and self.illum[0] in (4, 6, 7):
            fields["reflectivity"] = 0.0  # refractive models: the ray list follows refraction only
        elif self.kr is not None:
            fields["reflectivity"], line = self.kr
        elif self.illum is not None and self.illum[0] in (3, 5):
            fields["reflectivity"], line = float(np.max(fields.get("ks", 0.0))), self.illum[1]
        if line is not None:
            _check_field(self.name, "reflectivity", fields["reflectivity"], path, line)
        return Material(name=self.name, **fields)


def _parse_mtl(path: str) -> dict[str, tuple[Material, int]]:
    """name -> (Material, line of its newmtl). A later newmtl of the same name replaces it."""
    out: dict[str, tuple[Material, int]] = {}
    cur: _MtlDraft | None = None
    for i, raw in enumerate(_lines(_read_text(path, "MTL")), 1):
        toks = _strip_comment(raw).split()
        if not toks:
            continue
        key, args = toks[0].lower(), toks[1:]
        if key == "newmtl":
            if cur is not None:
                out[cur.name] = (cur.finish(path), cur.line)
            if not args:
                raise SceneError("newmtl needs a material name", path, i)
            cur = _MtlDraft(" ".join(args), i)
            continue
        if key not in _MTL_USED:
            continue  # maps, emission, PBR extensions: not part of the Whitted model
        if key == "refl" and not (len(args) == 1 and _is_number(args[0])):
            continue  # the spec's reflection-map statement, not the one-number extension
        if cur is None:
            raise SceneError(f"'{toks[0]}' before any newmtl", path, i)
        if key in ("ka", "kd", "ks"):
            vals = _mtl_numbers(args, toks[0], (1, 3), path, i)
            attr, value = key, np.array(vals * 3 if len(vals) == 1 else vals)
        elif key in ("ns", "ni", "d", "tr"):
            x = _mtl_numbers(args, toks[0], (1,), path, i)[0]
            attr, value = {"ns": ("ns", x), "ni": ("ior", x), "d": ("opacity", x), "tr": ("opacity", 1.0 - x)}[key]
        elif key == "illum":
            x = _mtl_numbers(args, toks[0], (1,), path, i)[0]
            if not (math.isfinite(x) and x == int(x) and 0 <= x <= 10):
                raise SceneError(f"illum must be an integer 0 to 10, got {args[0]!r}", path, i)
            cur.illum = (int(x), i)
            continue
        else:  # kr, refl
            x = max(_mtl_numbers(args, toks[0], (1, 3), path, i))
            _check_field(cur.name, "reflectivity", x, path, i)
            cur.kr = (x, i)
            continue
        _check_field(cur.name, attr, value, path, i)
        cur.fields[attr] = value
    if cur is not None:
        out[cur.name] = (cur.finish(path), cur.line)
    return out


def read_mtl(path: str | os.PathLike) -> dict[str, Material]:
    """Read an MTL library: name -> :class:`Material`, keys mapped as docs/scene-format.md says."""
    return {name: m for name, (m, _) in _parse_mtl(os.fspath(path)).items()}


# --------------------------------------------------------------------------------------------
# TOML scene files

_TOML_KEYS = {
    "": {"name", "render", "camera", "light", "object", "materials"},
    "render": {"width", "height", "max_depth", "grid", "spp", "ray_tree", "background", "ambient"},
    "camera": {"eye", "target", "up", "fov"},
    "light": {"position", "intensity"},
    "object": {"file", "name", "material", "scale", "rotate", "translate", "transform", "smooth"},
    "materials": {"ka", "kd", "ks", "ns", "reflectivity", "opacity", "ior"},
}
_OVERRIDES = ("width", "height", "max_depth", "grid", "spp", "ray_tree")
_DEFAULTS = {"width": 640, "height": 480, "max_depth": 5, "grid": "auto", "spp": 1, "ray_tree": "list"}

_HEADER = re.compile(r"\[\[?\s*([A-Za-z0-9_\-.\"' ]+?)\s*\]\]?\s*(#.*)?$")
_KEYVAL = re.compile(r"([A-Za-z0-9_\-.\"' ]+?)\s*=")
_STRINGS = re.compile(r"\"(?:[^\"\\]|\\.)*\"|'[^']*'")


def _dotted(key: str) -> tuple:
    return tuple(p.strip().strip("\"'") for p in key.split("."))


def _bracket_depth(s: str) -> int:
    s = _strip_comment(_STRINGS.sub("", s))
    return s.count("[") + s.count("{") - s.count("]") - s.count("}")


def _key_lines(text: str) -> dict[tuple, int]:
    """Line of each table header and key by path: ('render', 'width'), ('object', 0, 'file').

    A light scan of text that tomllib has accepted; it steps over multi-line arrays and strings
    so that their contents are not taken for keys.
    """
    out: dict[tuple, int] = {}
    prefix: tuple = ()
    counts: dict[tuple, int] = {}
    depth, in_string = 0, None
    for no, raw in enumerate(text.split("\n"), 1):
        s = raw.strip()
        if in_string:
            if s.count(in_string) % 2 == 1:
                in_string = None
            continue
        if depth > 0:
            depth += _bracket_depth(s)
            continue
        if not s or s.startswith("#"):
            continue
        if s.startswith("["):
            m = _HEADER.match(s)
            if m:
                prefix = _dotted(m.group(1))
                if s.startswith("[["):
                    out.setdefault(prefix, no)  # the array's first line, for errors about the array itself
                    k = counts.get(prefix, 0)
                    counts[prefix] = k + 1
                    prefix += (k,)
                out.setdefault(prefix, no)
            continue
        m = _KEYVAL.match(s)
        if m:
            out.setdefault(prefix + _dotted(m.group(1)), no)
            rest = s[m.end():]
            in_string = next((q for q in ('"""', "'''") if rest.count(q) % 2 == 1), None)
            if not in_string:
                depth = max(0, _bracket_depth(rest))
    return out


def _dotted_name(keypath: tuple) -> str:
    return ".".join(str(p) for p in keypath if not isinstance(p, int)) or "the top level"


class _Toml:
    """A parsed scene file that knows the line of each key, to raise errors at the right line."""

    def __init__(self, path: str):
        self.path = path
        self.folder = os.path.dirname(path)
        text = _read_text(path, "scene")
        self.nlines = max(1, text.count("\n") + (not text.endswith("\n")))  # as an editor counts them
        try:
            self.data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            msg = str(e)
            m = re.search(r"\s*\(at line (\d+), column (\d+)\)$", msg)
            if m:
                raise SceneError(f"TOML syntax: {msg[:m.start()]} (column {m.group(2)})", path,
                                 int(m.group(1))) from None
            m = re.search(r"\s*\(at end of document\)$", msg)
            raise SceneError(f"TOML syntax: {msg[:m.start()] if m else msg} at the end of the file", path,
                             self.nlines) from None
        self.lines = _key_lines(text)

    def line(self, *keypath) -> int | None:
        """Line of the key, else of the nearest enclosing table found."""
        while keypath:
            if keypath in self.lines:
                return self.lines[keypath]
            keypath = keypath[:-1]
        return None

    def error(self, msg: str, *keypath) -> SceneError:
        return SceneError(msg, self.path, self.line(*keypath))

    # -- typed access: each raises a SceneError that names the key --------------------------
    def table(self, value, *keypath) -> dict:
        if not isinstance(value, dict):
            raise self.error(f"{_dotted_name(keypath)} must be a table, written [{_dotted_name(keypath)}]", *keypath)
        return value

    def tables(self, value, *keypath) -> list[dict]:
        if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
            raise self.error(f"{_dotted_name(keypath)} must be an array of tables, written "
                             f"[[{_dotted_name(keypath)}]]", *keypath)
        return value

    def check_keys(self, table: dict, schema: str, *keypath):
        allowed = _TOML_KEYS[schema]
        for key in table:
            if key not in allowed:
                where = f"[{_dotted_name(keypath)}]" if keypath else "the top level"
                raise self.error(f"unknown key {key!r} in {where}; expected one of {', '.join(sorted(allowed))}",
                                 *keypath, key)

    def number(self, value, *keypath) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(f"{_dotted_name(keypath)} must be a number, got {value!r}", *keypath)
        # NaN, infinities and integers too large for a float all fail this comparison
        if not abs(value) <= _F32_MAX:
            raise self.error(f"{_dotted_name(keypath)} must be a finite float32 number, got {value!r}", *keypath)
        return float(value)

    def integer(self, value, *keypath) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(f"{_dotted_name(keypath)} must be an integer, got {value!r}", *keypath)
        return value

    def string(self, value, *keypath) -> str:
        if not isinstance(value, str):
            raise self.error(f"{_dotted_name(keypath)} must be a string, got {value!r}", *keypath)
        return value

    def vector(self, value, n: int, *keypath, scalar_ok=False) -> np.ndarray:
        """(n,) float64 from a list of n numbers, or from one number when scalar_ok."""
        if scalar_ok and isinstance(value, (int, float)) and not isinstance(value, bool):
            return np.full(n, self.number(value, *keypath))
        if not isinstance(value, list) or len(value) != n:
            one = " (or one number)" if scalar_ok else ""
            raise self.error(f"{_dotted_name(keypath)} must be a list of {n} numbers{one}, got {value!r}", *keypath)
        return np.array([self.number(x, *keypath) for x in value], np.float64)


def _setting(key: str, value):
    """A [render] setting checked and normalised; ValueError says what is wrong."""
    if key == "grid":
        if isinstance(value, str) and value.strip().lower() == "auto":
            return "auto"
        if isinstance(value, dict):
            d = value.get("density")
            if set(value) != {"density"} or isinstance(d, bool) or not isinstance(d, (int, float)):
                raise ValueError(f"a grid table takes one key, density = number; got {value!r}")
            if not 0 < d <= _F32_MAX:  # NaN and integers too large for a float fail too
                raise ValueError(f"grid density must be a positive number, got {d!r}")
            return {"density": float(d)}
        if isinstance(value, (list, tuple)):
            if len(value) != 3 or not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) for n in value):
                raise ValueError(f"grid resolution must be [nx, ny, nz] integers, got {value!r}")
            if min(value) < 1:
                raise ValueError(f"grid resolution must be positive, got {list(value)}")
            return tuple(int(n) for n in value)
        if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
            if value < 1:
                raise ValueError(f"grid size must be positive, got {value}")
            return int(value)
        raise ValueError(f"grid must be \"auto\", an integer, [nx, ny, nz] or {{ density = x }}, got {value!r}")
    if key == "ray_tree":
        if not isinstance(value, str) or value not in ("list", "tree"):
            raise ValueError(f"ray_tree must be \"list\" or \"tree\", got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{key} must be an integer, got {value!r}")
    low = 0 if key == "max_depth" else 1
    if value < low:
        raise ValueError(f"{key} must be {'>= 0' if low == 0 else 'positive'}, got {value}")
    return int(value)


def _rotation(axis_angle: np.ndarray) -> np.ndarray:
    """(3,3) rotation by axis_angle[3] degrees about axis_angle[:3] (Rodrigues)."""
    axis, angle = axis_angle[:3] / np.linalg.norm(axis_angle[:3]), math.radians(axis_angle[3])
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def _object_transform(doc: _Toml, obj: dict, kp: tuple) -> tuple[np.ndarray, np.ndarray] | None:
    """(A (3,3), t (3,)) with p' = A p + t, or None when the entry has no transform."""
    if "transform" in obj:
        for key in ("scale", "rotate", "translate"):
            if key in obj:
                raise doc.error(f"give either transform or scale/rotate/translate, not both ({key})", *kp, key)
        m = obj["transform"]
        if not isinstance(m, list) or len(m) != 4 or not all(isinstance(r, list) and len(r) == 4 for r in m):
            raise doc.error("transform must be 4 rows of 4 numbers", *kp, "transform")
        m = np.array([[doc.number(x, *kp, "transform") for x in r] for r in m])
        if not np.array_equal(m[3], [0, 0, 0, 1]):
            raise doc.error(f"the last row of transform must be [0, 0, 0, 1], got {m[3].tolist()}", *kp, "transform")
        a, t, key = m[:3, :3], m[:3, 3], "transform"
    elif any(k in obj for k in ("scale", "rotate", "translate")):
        a, t = np.eye(3), np.zeros(3)
        if "scale" in obj:
            a = np.diag(doc.vector(obj["scale"], 3, *kp, "scale", scalar_ok=True))
        if "rotate" in obj:
            r = doc.vector(obj["rotate"], 4, *kp, "rotate")
            if not np.linalg.norm(r[:3]) > 0:
                raise doc.error("the rotate axis must not be zero", *kp, "rotate")
            a = _rotation(r) @ a
        if "translate" in obj:
            t = doc.vector(obj["translate"], 3, *kp, "translate")
        key = next(k for k in ("scale", "rotate", "translate") if k in obj)
    else:
        return None
    det = np.linalg.det(a)
    if not (np.isfinite(det) and abs(det) > 1e-300):
        raise doc.error("the transform is singular (a zero scale flattens the object)", *kp, key)
    return a, t


def _toml_material(doc: _Toml, name: str, table) -> dict:
    """Checked fields of a [materials.NAME] table."""
    kp = ("materials", name)
    doc.check_keys(doc.table(table, *kp), "materials", *kp)
    fields = {}
    for key, value in table.items():
        if key in ("ka", "kd", "ks"):
            value = doc.vector(value, 3, *kp, key, scalar_ok=True)
        else:
            value = doc.number(value, *kp, key)
        try:
            Material(name=name, **{key: value})
        except SceneError as e:
            raise doc.error(e.reason, *kp, key) from None
        fields[key] = value
    return fields


def _line_of_message(doc: _Toml, msg: str, keypaths: list[tuple]) -> int | None:
    """Line of the first key whose name appears as a word in the message."""
    for kp in keypaths:
        if re.search(rf"\b{re.escape(kp[-1])}\b", msg):
            return doc.line(*kp)
    return None


class _Materials:
    """The scene's material list, built as faces ask for names.

    Names resolve against the MTL files of the face's OBJ, then against [materials]; a
    [materials] table of the same name as an MTL material overrides its keys. Faces without
    usemtl get "default" (Material(), or [materials.default]).
    """

    def __init__(self, doc: _Toml, tables: dict[str, dict]):
        self.doc, self.tables = doc, tables
        self.list: list[Material] = []
        self.origin: list[tuple[str, int | None]] = []  # (file, line) where each was defined
        self.index: dict[tuple, int] = {}

    def id(self, name: str | None, lib: dict[str, tuple[Material, int, str]]) -> int | None:
        """Index into self.list, or None when nothing defines the name."""
        toml_line = self.doc.line("materials", name or "default")
        if name is None and "default" not in self.tables:
            key, make, origin = ("default",), Material, (self.doc.path, None)
        elif name is not None and name in lib:
            base, line, mtl = lib[name]
            key = (mtl, name)
            make = lambda: dataclasses.replace(base, **self.tables.get(name, {}))  # noqa: E731
            origin = (self.doc.path, toml_line) if name in self.tables else (mtl, line)
        elif (name or "default") in self.tables:
            name = name or "default"
            key, origin = ("[materials]", name), (self.doc.path, toml_line)
            make = lambda: Material(name=name, **self.tables[name])  # noqa: E731
        else:
            return None
        if key not in self.index:
            self.index[key] = len(self.list)
            self.list.append(make())
            self.origin.append(origin)
        return self.index[key]


def load_scene(path: str | os.PathLike, **overrides) -> Scene:
    """Read a TOML scene file (docs/scene-format.md) with its OBJ and MTL files into a :class:`Scene`.

    overrides: width, height, max_depth, grid, spp, ray_tree replace the file's values; None
    keeps the file's value.
    """
    unknown = set(overrides) - set(_OVERRIDES)
    if unknown:
        raise TypeError(f"load_scene() got unknown overrides {sorted(unknown)}; allowed: {', '.join(_OVERRIDES)}")
    path = os.fspath(path)
    doc = _Toml(path)
    data = doc.data
    doc.check_keys(data, "")
    render = doc.table(data.get("render", {}), "render")
    doc.check_keys(render, "render", "render")
    if "camera" not in data:
        raise SceneError("the scene has no [camera] table (eye and target are required)", path, doc.nlines)
    camera = doc.table(data["camera"], "camera")
    doc.check_keys(camera, "camera", "camera")
    lights = doc.tables(data.get("light", []), "light")
    objects = doc.tables(data.get("object", []), "object")
    for i, t in enumerate(lights):
        doc.check_keys(t, "light", "light", i)
    for i, t in enumerate(objects):
        doc.check_keys(t, "object", "object", i)
    if not objects:
        raise SceneError("the scene has no [[object]] entries, so no triangles", path, doc.nlines)
    tables = doc.table(data.get("materials", {}), "materials")
    mats = _Materials(doc, {name: _toml_material(doc, name, t) for name, t in tables.items()})
    name = doc.string(data.get("name", _stem(path)), "name")

    # -- render settings and camera ----------------------------------------------------------
    settings = {}
    for key in _OVERRIDES:
        try:
            settings[key] = _setting(key, render.get(key, _DEFAULTS[key]))
        except ValueError as e:
            raise doc.error(str(e), "render", key) from None
        if overrides.get(key) is not None:
            try:
                settings[key] = _setting(key, overrides[key])
            except ValueError as e:
                raise SceneError(f"the {key} override: {e}", path) from None
    background = doc.vector(render.get("background", 0.0), 3, "render", "background", scalar_ok=True)
    ambient = doc.vector(render.get("ambient", 0.0), 3, "render", "ambient", scalar_ok=True)
    for key, colour in (("background", background), ("ambient", ambient)):
        if np.any(colour < 0):  # the rule of gridrt.scene: no colour is negative
            raise doc.error(f"render.{key} must be >= 0 (a colour), got {render[key]!r}", "render", key)
    for key in ("eye", "target"):
        if key not in camera:
            raise doc.error(f"[camera] needs {key}", "camera")
    cam_kw = {key: doc.vector(camera[key], 3, "camera", key) for key in ("eye", "target", "up") if key in camera}
    if "fov" in camera:
        cam_kw["fov"] = doc.number(camera["fov"], "camera", "fov")
    try:
        cam = Camera(width=settings["width"], height=settings["height"], **cam_kw)
    except SceneError as e:
        line = _line_of_message(doc, e.reason, [("camera", "fov"), ("camera", "up"), ("camera", "eye"),
                                                ("camera", "target")])
        raise SceneError(e.reason, path, line or doc.line("camera")) from None

    light_list = []
    for i, t in enumerate(lights):
        for key in ("position", "intensity"):
            if key not in t:
                raise doc.error(f"[[light]] needs {key}", "light", i)
        position = doc.vector(t["position"], 3, "light", i, "position")
        intensity = doc.vector(t["intensity"], 3, "light", i, "intensity", scalar_ok=True)
        if np.any(intensity < 0):
            raise doc.error(f"light intensity must be >= 0, got {t['intensity']!r}", "light", i, "intensity")
        light_list.append(Light(position=position, intensity=intensity))

    # -- geometry ----------------------------------------------------------------------------
    meshes: dict[str, ObjMesh] = {}
    libraries: dict[str, dict[str, tuple[Material, int]]] = {}
    parts = []  # per entry: vertices (V,3) f64, faces (F,3), normals (V,3) or None, material ids, group ids, names
    for i, obj in enumerate(objects):
        kp = ("object", i)
        if "file" not in obj:
            raise doc.error("[[object]] needs file", *kp)
        fname = doc.string(obj["file"], *kp, "file")
        fpath = os.path.normpath(os.path.join(doc.folder, fname))
        if not os.path.isfile(fpath):
            raise doc.error(f"OBJ file {fname!r} not found (looked for {fpath})", *kp, "file")
        if fpath not in meshes:
            meshes[fpath] = read_obj(fpath)
        mesh = meshes[fpath]
        if mesh.num_faces == 0:
            raise doc.error(f"OBJ file {fname!r} has no faces", *kp, "file")
        lib: dict[str, tuple[Material, int, str]] = {}
        for mp in mesh.mtllibs:
            if mp not in libraries:
                libraries[mp] = _parse_mtl(mp)
            lib.update({n: (m, ln, mp) for n, (m, ln) in libraries[mp].items()})

        if "material" in obj:
            mname = doc.string(obj["material"], *kp, "material")
            mid = mats.id(mname, lib)
            if mid is None:
                raise doc.error(f"unknown material {mname!r}: neither the MTL files of {fname!r} nor "
                                "[materials] define it", *kp, "material")
            mat_ids = np.full(mesh.num_faces, mid, np.int32)
        else:
            used = [None] if mesh.face_material is None else mesh.face_material.tolist()
            ids = {}
            for mname in dict.fromkeys(used):  # unique, in order of first use
                ids[mname] = mats.id(mname, lib)
                if ids[mname] is None:
                    raise SceneError(f"unknown material {mname!r}: neither the MTL files nor the [materials] "
                                     f"of {os.path.basename(path)} define it", mesh.path, mesh.usemtl_lines[mname])
            mat_ids = np.fromiter(map(ids.__getitem__, used), np.int32, len(used))
            mat_ids = np.broadcast_to(mat_ids, (mesh.num_faces,))

        v, n = mesh.vertices.astype(np.float64), mesh.normals
        xf = _object_transform(doc, obj, kp)
        if xf is not None:
            a, t = xf
            with np.errstate(all="ignore"):
                v = v @ a.T + t
                if n is not None:  # normals go by the inverse transpose
                    n = _normalize(n.astype(np.float64) @ np.linalg.inv(a)).astype(np.float32)
                if not np.all(np.isfinite(v.astype(np.float32))):
                    raise doc.error("the transformed vertices overflow float32", *kp, "transform" if "transform"
                                    in obj else "scale" if "scale" in obj else "translate")
        smooth = obj.get("smooth", False)
        if not isinstance(smooth, bool):
            raise doc.error(f"object.smooth must be true or false, got {smooth!r}", *kp, "smooth")
        if smooth:
            n = smooth_normals(v, mesh.faces)

        label = doc.string(obj["name"], *kp, "name") if "name" in obj else None
        names = (mesh.group_names if label is None else [label] if len(mesh.group_names) == 1
                 else [f"{label}/{g}" for g in mesh.group_names])
        parts.append((v, mesh.faces, n, mat_ids, mesh.group_ids, names))

    if settings["ray_tree"] == "list":
        for m, (where, line) in zip(mats.list, mats.origin):
            if m.reflects and m.refracts:
                raise SceneError(f"material {m.name!r} both reflects and refracts, which the paper's ray list "
                                 "cannot follow; set ray_tree = \"tree\" in [render]", where, line)

    # one set of arrays for the scene; with normals anywhere, faces without get flat ones
    any_normals = any(p[2] is not None for p in parts)
    verts, faces, norms, mids, oids, onames, nv = [], [], [], [], [], [], 0
    for v, f, n, m, g, names in parts:
        if any_normals and n is None:
            fn = _normalize(_face_normals(v, f))
            v, f, n = v[f.reshape(-1)], np.arange(3 * len(f)).reshape(-1, 3), np.repeat(fn, 3, axis=0)
        verts.append(v)
        faces.append(f + nv)
        norms.append(n)
        mids.append(m)
        oids.append(g + len(onames))
        onames.extend(names)
        nv += len(v)
    try:
        return Scene(vertices=np.concatenate(verts).astype(np.float32), faces=np.concatenate(faces).astype(np.int32),
                     normals=np.concatenate(norms).astype(np.float32) if any_normals else None,
                     materials=mats.list, material_ids=np.concatenate(mids), camera=cam, lights=light_list,
                     object_ids=np.concatenate(oids), object_names=onames, background=background, ambient=ambient,
                     max_depth=settings["max_depth"], grid=settings["grid"], spp=settings["spp"],
                     ray_tree=settings["ray_tree"], name=name, source=path)
    except SceneError as e:
        line = _line_of_message(doc, e.reason, [("render", k) for k in _OVERRIDES + ("background", "ambient")])
        raise SceneError(e.reason, path, line) from None
