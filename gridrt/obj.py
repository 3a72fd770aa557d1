"""The OBJ mesh reader (docs/scene-format.md): a file into a triangulated :class:`~gridrt.mesh.Mesh`.

Every problem with the input is raised as :class:`gridrt.SceneError` naming the file and line.
Parsing is vectorised: one cheap pass sorts the lines by statement, then all ``v`` lines are
converted at once and all ``f`` lines at once. A slower per-line path runs only for unusual lines
and to find which line is wrong.
"""
from __future__ import annotations

import os

import numpy as np

from .mesh import Mesh, count_degenerate, face_normals, normalize
from .scene import SceneError
from .textfile import file_stem, logical_lines, parse_float, read_text, strip_comment

__all__ = ["read_obj"]

_OLD_CHAR = not hasattr(np, "strings")  # numpy 1.x: np.char.partition returns one (N, 3) array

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
        joined = " ".join([strip_comment(lines[i]) for i in rows])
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
        toks = strip_comment(lines[i]).split()[1:]
        if len(toks) not in counts:
            want = " or ".join(map(str, counts))
            raise SceneError(f"'{key}' needs {want} numbers, got {len(toks)}", path, i + 1)
        out[j] = [parse_float(t, path, i + 1) for t in toks[:3]]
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
        joined = " ".join([strip_comment(lines[i]) for i in frows])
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


def read_obj(path: str | os.PathLike) -> Mesh:
    """Read an OBJ file (plain or gzip-compressed) into a triangulated :class:`~gridrt.mesh.Mesh`."""
    path = os.fspath(path)
    lines = logical_lines(read_text(path, "OBJ"))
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
            toks = strip_comment(line).split()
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
        flat = face_normals(vertices, faces)[first // 3]
        src = second.reshape(-1)[first]
        from_file = src < len(vn)
        chosen = flat.copy()
        chosen[from_file] = vn[src[from_file]]
        normals = normalize(chosen, flat).astype(np.float32)
        vertices = vertices[faces.reshape(-1)[first]]
        faces = inverse.reshape(-1, 3)

    group_ids, group_names = _groups(o_ev or g_ev, frows, line_of_tri, file_stem(path))
    face_material = None
    if m_ev:
        which = np.searchsorted([row for row, _ in m_ev], frows)  # 0: before the first usemtl
        names = np.array([None] + [name for _, name in m_ev], dtype=object)
        face_material = names[which[line_of_tri]]

    vertices = vertices.astype(np.float32)
    faces = faces.astype(np.int32).reshape(-1, 3)
    return Mesh(vertices=vertices, faces=faces, normals=normals, face_material=face_material,
                   group_ids=np.asarray(group_ids, np.int32), group_names=group_names, mtllibs=mtllibs,
                   degenerate=count_degenerate(vertices, faces), path=path, material_lines=usemtl_lines)

