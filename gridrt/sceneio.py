"""TOML scene files (docs/scene-format.md): a file with its meshes and materials into a :class:`Scene`.

Every problem with the input is raised as :class:`gridrt.SceneError` naming the file and, where
there is one, the line. Meshes are read by the reader registered for their extension
(``gridrt.meshio``), MTL libraries by ``gridrt.mtl``. Nothing here touches Dr.Jit.
"""
from __future__ import annotations

import dataclasses
import math
import os
import re

import numpy as np

from .mesh import Mesh, face_normals, normalize, smooth_normals
from .meshio import mesh_format, read_mesh, unknown_format
from .mtl import parse_mtl, read_mtl
from .obj import read_obj
from .scene import Camera, Light, Material, Scene, SceneError
from .textfile import F32_MAX, file_stem, read_text, strip_comment

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

# read_obj, read_mtl and smooth_normals are re-exported: the readers a scene file uses, in one place
__all__ = ["SCENE_SUFFIX", "SceneSettings", "find_scene", "load_scene", "read_mesh", "read_mtl", "read_obj",
           "read_settings", "scene_files", "smooth_normals"]

SCENE_SUFFIX = ".toml"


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
    s = strip_comment(_STRINGS.sub("", s))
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
        text = read_text(path, "scene")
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
        if not abs(value) <= F32_MAX:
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
            if not 0 < d <= F32_MAX:  # NaN and integers too large for a float fail too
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


def _file_settings(doc: _Toml, render: dict) -> dict:
    """The file's [render] settings of ``_OVERRIDES``, checked, defaults filled in."""
    out = {}
    for key in _OVERRIDES:
        try:
            out[key] = _setting(key, render.get(key, _DEFAULTS[key]))
        except ValueError as e:
            raise doc.error(str(e), "render", key) from None
    return out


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

    Names resolve against the MTL files of the face's mesh, then against [materials]; a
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
    """Read a TOML scene file (docs/scene-format.md) with its mesh and MTL files into a :class:`Scene`.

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
    name = doc.string(data.get("name", file_stem(path)), "name")

    # -- render settings and camera ----------------------------------------------------------
    settings = _file_settings(doc, render)
    for key in _OVERRIDES:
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
    meshes: dict[str, Mesh] = {}
    libraries: dict[str, dict[str, tuple[Material, int]]] = {}
    parts = []  # per entry: vertices (V,3) f64, faces (F,3), normals (V,3) or None, material ids, group ids, names
    for i, obj in enumerate(objects):
        kp = ("object", i)
        if "file" not in obj:
            raise doc.error("[[object]] needs file", *kp)
        fname = doc.string(obj["file"], *kp, "file")
        fpath = os.path.normpath(os.path.join(doc.folder, fname))
        if mesh_format(fpath) is None:
            raise doc.error(unknown_format(fpath), *kp, "file")
        if not os.path.isfile(fpath):
            raise doc.error(f"mesh file {fname!r} not found (looked for {fpath})", *kp, "file")
        if fpath not in meshes:
            meshes[fpath] = read_mesh(fpath)
        mesh = meshes[fpath]
        if mesh.num_faces == 0:
            raise doc.error(f"mesh file {fname!r} has no faces", *kp, "file")
        lib: dict[str, tuple[Material, int, str]] = {}
        for mp in mesh.mtllibs:
            if mp not in libraries:
                libraries[mp] = parse_mtl(mp)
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
                                     f"of {os.path.basename(path)} define it", mesh.path, mesh.material_lines[mname])
            mat_ids = np.fromiter(map(ids.__getitem__, used), np.int32, len(used))
            mat_ids = np.broadcast_to(mat_ids, (mesh.num_faces,))

        v, n = mesh.vertices.astype(np.float64), mesh.normals
        xf = _object_transform(doc, obj, kp)
        if xf is not None:
            a, t = xf
            with np.errstate(all="ignore"):
                v = v @ a.T + t
                if n is not None:  # normals go by the inverse transpose
                    n = normalize(n.astype(np.float64) @ np.linalg.inv(a)).astype(np.float32)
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
            fn = normalize(face_normals(v, f))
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


# --------------------------------------------------------------------------------------------
# scene files by name, and their settings without their meshes

def scene_files(folder: str | os.PathLike) -> list[str]:
    """The scene files of a folder (``*.toml``), sorted by name."""
    folder = os.fspath(folder)
    return sorted(os.path.join(folder, e) for e in os.listdir(folder) if e.endswith(SCENE_SUFFIX))


def find_scene(name_or_path: str | os.PathLike, folder: str | os.PathLike) -> str:
    """A scene file: the path itself if it is a file, else the scene of ``folder`` with that name
    (``Bunny``, ``bunny`` and ``Bunny.toml`` all name ``folder/Bunny.toml``).

    Raises FileNotFoundError naming the folder's scenes when there is none."""
    name_or_path, folder = os.fspath(name_or_path), os.fspath(folder)
    if os.path.isfile(name_or_path):
        return name_or_path
    stem = os.path.basename(name_or_path)
    if stem.lower().endswith(SCENE_SUFFIX):
        stem = stem[:-len(SCENE_SUFFIX)]
    known = scene_files(folder) if os.path.isdir(folder) else []
    for path in known:
        if os.path.basename(path).lower() == stem.lower() + SCENE_SUFFIX:
            return path
    have = ", ".join(os.path.basename(p)[:-len(SCENE_SUFFIX)] for p in known)
    raise FileNotFoundError(f"no scene {name_or_path!r}: not a file, and no {stem}{SCENE_SUFFIX} in {folder}"
                            + (f" (have: {have})" if have else ""))


@dataclasses.dataclass(frozen=True)
class SceneSettings:
    """A scene file's name and [render] settings, defaults filled in as ``load_scene`` fills them."""
    path: str
    name: str
    width: int
    height: int
    max_depth: int
    grid: str | int | list | dict
    spp: int
    ray_tree: str


def read_settings(path: str | os.PathLike) -> SceneSettings:
    """The name and render settings of a scene file, checked as ``load_scene`` checks them, without
    reading its meshes."""
    path = os.fspath(path)
    doc = _Toml(path)
    values = _file_settings(doc, doc.table(doc.data.get("render", {}), "render"))
    if isinstance(values["grid"], tuple):
        values["grid"] = list(values["grid"])  # as the file writes it
    return SceneSettings(path=path, name=doc.string(doc.data.get("name", file_stem(path)), "name"), **values)
