"""Writes gridrt's scene files: the paper's test cases, stress scenes and a full ray-tree scene.

    python scenes/generate.py                  # (re)write scenes/*.toml and scenes/<scene>/*
    python scenes/generate.py --out DIR        # the same into another directory
    python scenes/generate.py --only Pri_I tree_glass
    python scenes/generate.py --copy-meshes /path/to/stanford/meshes   # refresh scenes/meshes/*.obj.gz

The output is a pure function of this file: no clock, no random state, no environment. Files whose
content is unchanged are not rewritten. Geometry is procedural except for the three Stanford
meshes, which ship in scenes/meshes/ (see CREDITS.md there). Formats: docs/scene-format.md.

Counts follow the paper's Tables II-IV exactly (objects = OBJ `o` groups, lights = [[light]]
entries, triangles after fan triangulation); each builder asserts its totals.
"""
from __future__ import annotations

import argparse
import gzip
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
from harness.shapes import lattice_faces  # noqa: E402  (the mesh builders the tests and the stability suite share)

# Stanford meshes shipped in scenes/meshes/: file name -> bounding box (lo, hi) from SOURCES.md,
# used only to aim the cameras.
STANFORD = {
    "stanford-bunny.obj": ((-0.094690, 0.032987, -0.061874), (0.061009, 0.187321, 0.058800)),
    "dragon.obj": ((-7.0467, 0.0, -3.1513), (7.0467, 9.9399, 3.1513)),
    "buddha.obj": ((-0.460955, -1.002223, -0.323877), (0.352220, 0.977500, 0.490175)),
}


# ------------------------------------------------------------------------------------------------
# Materials
# ------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Mat:
    """A Whitted material; `kd` doubles as `ka` so the ambient term tints like the diffuse one."""
    kd: tuple
    ks: float = 0.0
    ns: float = 1.0
    kr: float = 0.0        # mirror weight (MTL Kr, with illum 3)
    d: float = 1.0         # opacity; 1 - d is the refraction weight and the shadow transmittance
    ni: float = 1.0        # index of refraction


def diffuse(r, g, b, ks=0.15, ns=20.0) -> Mat:
    return Mat((r, g, b), ks, ns)


# Reflective and transparent materials keep a small kd: the Whitted sum adds the local term to
# the mirrored or refracted radiance, so a bright kd would wash them out.
MIRROR = Mat((0.12, 0.12, 0.13), ks=0.8, ns=80.0, kr=0.7)
GLASS = Mat((0.10, 0.14, 0.14), ks=0.7, ns=80.0, d=0.35, ni=1.45)


# ------------------------------------------------------------------------------------------------
# Meshes: every builder returns outward-wound triangles (or quads), counter-clockwise seen from
# outside, so that refraction knows which side is inside.
# ------------------------------------------------------------------------------------------------

@dataclass
class Mesh:
    name: str
    v: np.ndarray                  # (N, 3) float64
    f: np.ndarray                  # (F, 3) or (F, 4) int, 0-based into v
    mat: list                      # material name per face
    n: np.ndarray | None = None    # (N, 3) vertex normals, or None for faceted shading

    @property
    def triangles(self) -> int:
        return len(self.f) * (self.f.shape[1] - 2)


def _unit(a: np.ndarray) -> np.ndarray:
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def sphere(name, mat, radius, n_lon, bands) -> Mesh:
    """UV sphere centred at the origin: 2 * n_lon * (bands - 1) triangles, smooth normals."""
    theta = np.pi * np.arange(1, bands) / bands                  # ring latitudes, pole excluded
    phi = 2 * np.pi * np.arange(n_lon) / n_lon
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(t) * np.cos(p), np.cos(t), -np.sin(t) * np.sin(p)], -1).reshape(-1, 3)
    n = np.vstack([ring, [[0, 1, 0], [0, -1, 0]]])
    top, bottom = len(ring), len(ring) + 1
    j = np.arange(n_lon)
    faces = [np.stack([np.full(n_lon, top), j, (j + 1) % n_lon], -1),
             lattice_faces(bands - 2, n_lon, wrap_cols=True)]
    last = (bands - 2) * n_lon
    faces.append(np.stack([np.full(n_lon, bottom), last + (j + 1) % n_lon, last + j], -1))
    f = np.vstack(faces)
    return Mesh(name, radius * n, f, [mat] * len(f), n.copy())


def torus(name, mat, major, minor, n_major, n_minor) -> Mesh:
    """Torus around the y axis: 2 * n_major * n_minor triangles, smooth normals."""
    u = 2 * np.pi * np.arange(n_major) / n_major
    w = 2 * np.pi * np.arange(n_minor) / n_minor
    uu, ww = np.meshgrid(u, w, indexing="ij")
    n = np.stack([np.cos(ww) * np.cos(uu), np.sin(ww), -np.cos(ww) * np.sin(uu)], -1).reshape(-1, 3)
    centre = np.stack([np.cos(uu), 0 * uu, -np.sin(uu)], -1).reshape(-1, 3) * major
    v = centre + minor * n
    # rows = major steps, columns = minor steps, both wrapping
    f = lattice_faces(n_major, n_minor, wrap_cols=True, wrap_rows=True)
    return Mesh(name, v, f, [mat] * len(f), n)


def _flat_quads(corners_list, k, mats):
    """k x k subdivided planar quads given as (origin, edge_u, edge_v), normal u x v:
    (vertices, faces, material per face, normals)."""
    vs, ns, fs, ms = [], [], [], []
    base = 0
    for (o, eu, ev), m in zip(corners_list, mats):
        o, eu, ev = (np.asarray(x, float) for x in (o, eu, ev))
        s = np.arange(k + 1) / k
        a, b = np.meshgrid(s, s, indexing="ij")
        vs.append((o + a[..., None] * eu + b[..., None] * ev).reshape(-1, 3))
        ns.append(np.broadcast_to(_unit(np.cross(eu, ev)), vs[-1].shape))
        # lattice rows run along eu; lattice_faces' (a, c, b) is counter-clockwise about eu x ev
        fs.append(lattice_faces(k, k, wrap_cols=False, offset=base))
        ms += [m] * (2 * k * k)
        base += len(vs[-1])
    return np.vstack(vs), np.vstack(fs), ms, np.vstack(ns)


def box(name, mat, size, k=1) -> Mesh:
    """Axis-aligned box standing on y = 0, centred in x and z: 12 k^2 triangles, flat normals."""
    sx, sy, sz = (size, size, size) if np.isscalar(size) else size
    x0, x1, z0, z1 = -sx / 2, sx / 2, -sz / 2, sz / 2
    faces = [
        ((x0, 0, z1), (sx, 0, 0), (0, sy, 0)),      # +z
        ((x1, 0, z0), (-sx, 0, 0), (0, sy, 0)),     # -z
        ((x1, 0, z1), (0, 0, -sz), (0, sy, 0)),     # +x
        ((x0, 0, z0), (0, 0, sz), (0, sy, 0)),      # -x
        ((x0, sy, z1), (sx, 0, 0), (0, 0, -sz)),    # +y
        ((x0, 0, z0), (sx, 0, 0), (0, 0, sz)),      # -y
    ]
    v, f, m, n = _flat_quads(faces, k, [mat] * 6)
    return Mesh(name, v, f, m, n)


def plane(name, mats, x0, x1, z0, z1, nx, nz, y=0.0, up=True) -> Mesh:
    """Horizontal nx x nz quad grid (2 nx nz triangles); `mats` alternate as a checkerboard."""
    xs, zs = np.linspace(x0, x1, nx + 1), np.linspace(z0, z1, nz + 1)
    X, Z = np.meshgrid(xs, zs, indexing="ij")
    v = np.stack([X, np.full_like(X, y), Z], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nx), np.arange(nz), indexing="ij")
    a = i * (nz + 1) + j
    b, c, d = a + 1, a + (nz + 1), a + (nz + 1) + 1
    # (a, b, c) runs +z then +x, counter-clockwise seen from +y
    f = np.stack([np.stack([a, b, c], -1), np.stack([c, b, d], -1)], 2).reshape(-1, 3)
    if not up:
        f = f[:, ::-1]
    cell = ((i + j) % len(mats)).reshape(-1)
    m = [mats[c] for c in np.repeat(cell, 2)]
    n = np.broadcast_to(np.array([0.0, 1.0 if up else -1.0, 0.0]), v.shape).copy()
    return Mesh(name, v, f, m, n)


def quad(name, mat, origin, eu, ev) -> Mesh:
    """One flat quad (2 triangles) facing eu x ev."""
    v, f, m, n = _flat_quads([(origin, eu, ev)], 1, [mat])
    return Mesh(name, v, f, m, n)


def cylinder(name, mat, radius, height, n_seg) -> Mesh:
    """Capped cylinder on y = 0: 4 n_seg triangles; smooth sides, flat caps."""
    phi = 2 * np.pi * np.arange(n_seg) / n_seg
    rim = np.stack([np.cos(phi), np.zeros(n_seg), -np.sin(phi)], -1)
    j = np.arange(n_seg)
    jn = (j + 1) % n_seg
    side_v = np.vstack([radius * rim, radius * rim + [0, height, 0]])
    side_f = np.vstack([np.stack([j, jn, j + n_seg], -1), np.stack([jn, jn + n_seg, j + n_seg], -1)])
    o = 2 * n_seg
    cap_v = np.vstack([radius * rim + [0, height, 0], [[0, height, 0]], radius * rim, [[0, 0, 0]]])
    top_c, bot_c = o + n_seg, o + 2 * n_seg + 1
    top_f = np.stack([np.full(n_seg, top_c), o + j, o + jn], -1)
    bot_f = np.stack([np.full(n_seg, bot_c), o + n_seg + 1 + jn, o + n_seg + 1 + j], -1)
    v = np.vstack([side_v, cap_v])
    n = np.vstack([rim, rim, np.tile([0, 1, 0], (n_seg + 1, 1)), np.tile([0, -1, 0], (n_seg + 1, 1))])
    f = np.vstack([side_f, top_f, bot_f])
    return Mesh(name, v, f, [mat] * len(f), n.astype(float))


def cone(name, mat, radius, height, n_seg) -> Mesh:
    """Cone on y = 0 with its base: 2 n_seg triangles. Each side triangle has its own apex vertex
    so the apex normal can follow that triangle's direction instead of averaging to straight up."""
    phi = 2 * np.pi * np.arange(n_seg) / n_seg
    mid = phi + np.pi / n_seg
    slope = radius / height
    rim = np.stack([np.cos(phi), np.zeros(n_seg), -np.sin(phi)], -1)
    rim_n = _unit(np.stack([np.cos(phi), np.full(n_seg, slope), -np.sin(phi)], -1))
    apex_n = _unit(np.stack([np.cos(mid), np.full(n_seg, slope), -np.sin(mid)], -1))
    j = np.arange(n_seg)
    jn = (j + 1) % n_seg
    v = np.vstack([radius * rim, np.tile([0, height, 0], (n_seg, 1)), radius * rim, [[0, 0, 0]]])
    n = np.vstack([rim_n, apex_n, np.tile([0, -1, 0], (n_seg + 1, 1))])
    side = np.stack([j, jn, n_seg + j], -1)
    base = np.stack([np.full(n_seg, 3 * n_seg), 2 * n_seg + jn, 2 * n_seg + j], -1)
    f = np.vstack([side, base])
    return Mesh(name, v, f, [mat] * len(f), n)


def pyramid(name, mat, side, height) -> Mesh:
    """Square pyramid on y = 0: 6 triangles (4 sides, 2 for the base), flat normals."""
    h = side / 2
    b = np.array([[-h, 0, h], [h, 0, h], [h, 0, -h], [-h, 0, -h]])
    top = np.array([0, height, 0])
    vs, ns = [], []
    for k in range(4):
        tri = np.array([b[k], b[(k + 1) % 4], top])
        vs.append(tri)
        ns.append(np.tile(_unit(np.cross(tri[1] - tri[0], tri[2] - tri[0])), (3, 1)))
    vs.append(b)
    ns.append(np.tile([0, -1, 0], (4, 1)))
    f = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8], [9, 10, 11], [12, 14, 13], [12, 15, 14]])
    return Mesh(name, np.vstack(vs), f, [mat] * 6, np.vstack(ns).astype(float))


def torus_knot(name, mat, p, q, scale, tube, n_seg, n_tube) -> Mesh:
    """(p, q) torus knot tube: 2 n_seg n_tube triangles, smooth normals."""
    t = 2 * np.pi * np.arange(n_seg) / n_seg

    def curve(s):
        r = 2 + np.cos(q * s)
        return scale * np.stack([r * np.cos(p * s), r * np.sin(p * s), np.sin(q * s)], -1)

    c = curve(t)
    tangent = _unit(curve(t + 1e-4) - curve(t - 1e-4))
    # a frame from the knot's own centre direction: smooth and closes up without twist jumps
    radial = _unit(c * [1, 1, 0])
    normal = _unit(radial - np.sum(radial * tangent, -1, keepdims=True) * tangent)
    binormal = np.cross(tangent, normal)
    w = 2 * np.pi * np.arange(n_tube) / n_tube
    nrm = (np.cos(w)[None, :, None] * normal[:, None] + np.sin(w)[None, :, None] * binormal[:, None])
    v = (c[:, None] + tube * nrm).reshape(-1, 3)
    f = lattice_faces(n_seg, n_tube, wrap_cols=True, wrap_rows=True)
    mesh = Mesh(name, v, f, [mat] * len(f), nrm.reshape(-1, 3))
    if _signed_volume(mesh) < 0:          # the frame's handedness decides the winding
        mesh.f = mesh.f[:, ::-1].copy()
    return mesh


def _signed_volume(mesh: Mesh) -> float:
    tri = mesh.v[mesh.f[:, :3]]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6)


def place(mesh: Mesh, translate=(0, 0, 0), rotate_y=0.0, rotate_x=0.0, scale=1.0) -> Mesh:
    """Scale (uniformly), rotate about x, then about y (degrees), then translate."""
    ax, ay = math.radians(rotate_x), math.radians(rotate_y)
    rx = np.array([[1, 0, 0], [0, math.cos(ax), -math.sin(ax)], [0, math.sin(ax), math.cos(ax)]])
    ry = np.array([[math.cos(ay), 0, math.sin(ay)], [0, 1, 0], [-math.sin(ay), 0, math.cos(ay)]])
    r = ry @ rx
    v = scale * mesh.v @ r.T + np.asarray(translate, float)
    n = None if mesh.n is None else mesh.n @ r.T
    return Mesh(mesh.name, v, mesh.f, mesh.mat, n)


# ------------------------------------------------------------------------------------------------
# Writers. Floats get 6 significant digits: enough for these scenes and keeps the files small.
# ------------------------------------------------------------------------------------------------

def _num(x: float) -> str:
    x = float(x) + 0.0                    # no "-0"
    if abs(x) < 1e-9:
        return "0"
    return format(x, ".6g")


def _rows(prefix: str, a: np.ndarray) -> list[str]:
    a = np.where(np.abs(a) < 1e-9, 0.0, a) + 0.0
    return [prefix + " ".join(format(x, ".6g") for x in row) for row in a.tolist()]


def obj_text(meshes: list[Mesh], mtllib: str | None, header: str) -> str:
    """One OBJ with an `o` group per mesh. Every corner uses the same index for v and vn."""
    out = [f"# {header}", "# Written by scenes/generate.py; edit that file, not this one."]
    if mtllib:
        out.append(f"mtllib {mtllib}")
    base = 0
    for m in meshes:
        out.append(f"o {m.name}")
        out += _rows("v ", m.v)
        if m.n is not None:
            out += _rows("vn ", _unit(m.n))
        idx = (m.f + base + 1).tolist()
        rank = _first_use(m.mat)
        order = sorted(range(len(idx)), key=lambda k: rank[m.mat[k]])   # stable: groups by material
        current = None
        for k in order:
            if m.mat[k] != current:
                current = m.mat[k]
                out.append(f"usemtl {current}")
            if m.n is None:
                out.append("f " + " ".join(map(str, idx[k])))
            else:
                out.append("f " + " ".join(f"{i}//{i}" for i in idx[k]))
        base += len(m.v)
    return "\n".join(out) + "\n"


def _first_use(names: list) -> dict:
    first = {}
    for n in names:
        first.setdefault(n, len(first))
    return first


def mtl_text(materials: dict[str, Mat]) -> str:
    """MTL per docs/scene-format.md: illum 3 + Kr for mirrors, d + Ni for transparency."""
    out = ["# Written by scenes/generate.py; edit that file, not this one."]
    for name, m in materials.items():
        rgb = " ".join(_num(c) for c in m.kd)
        illum = 3 if m.kr > 0 else (4 if m.d < 1 else 2)
        out += ["", f"newmtl {name}", f"Ka {rgb}", f"Kd {rgb}", f"Ks {_num(m.ks)} {_num(m.ks)} {_num(m.ks)}",
                f"Ns {_num(m.ns)}", f"illum {illum}"]
        if m.kr > 0:
            out.append(f"Kr {_num(m.kr)} {_num(m.kr)} {_num(m.kr)}")
        if m.d < 1:
            out.append(f"d {_num(m.d)}")
        if m.ni != 1:
            out.append(f"Ni {_num(m.ni)}")
    return "\n".join(out) + "\n"


def _toml_value(x) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        s = _num(x)
        return s if any(ch in s for ch in ".en") else s + ".0"
    if isinstance(x, str):
        return '"' + x.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(x, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in x.items()) + " }"
    return "[" + ", ".join(_toml_value(v) for v in x) + "]"


def _toml_table(header: str, items: dict) -> list[str]:
    return [f"[{header}]"] + [f"{k} = {_toml_value(v)}" for k, v in items.items()] + [""]


@dataclass
class SceneSpec:
    name: str
    about: str
    render: dict
    camera: dict
    lights: list[dict]
    objects: list[dict]
    materials: dict[str, Mat] | None = None     # materials defined in the TOML itself

    def toml(self) -> str:
        out = [f"# {self.name}: {line}" if i == 0 else f"# {line}" for i, line in enumerate(self.about.split("\n"))]
        out += ["# Written by scenes/generate.py; edit that file, not this one.", "",
                f"name = {_toml_value(self.name)}", ""]
        out += _toml_table("render", self.render)
        out += _toml_table("camera", self.camera)
        for light in self.lights:
            out += _toml_table("[light]", light)
        for obj in self.objects:
            out += _toml_table("[object]", obj)
        for name, m in (self.materials or {}).items():
            out += _toml_table(f"materials.{name}", {
                "kd": [float(c) for c in m.kd], "ka": [float(c) for c in m.kd], "ks": [float(m.ks)] * 3,
                "ns": float(m.ns), "reflectivity": float(m.kr), "opacity": float(m.d), "ior": float(m.ni)})
        return "\n".join(out).rstrip("\n") + "\n"


def render(width=640, height=480, grid="auto", ray_tree="list", background=(0.06, 0.07, 0.1),
           ambient=(0.06, 0.06, 0.06), max_depth=5) -> dict:
    return {"width": width, "height": height, "max_depth": max_depth, "grid": grid, "spp": 1,
            "ray_tree": ray_tree, "background": list(background), "ambient": list(ambient)}


def camera(eye, target, fov, up=(0.0, 1.0, 0.0)) -> dict:
    return {"eye": [float(c) for c in eye], "target": [float(c) for c in target], "up": list(up),
            "fov": float(fov)}


def light(position, intensity) -> dict:
    i = [float(intensity)] * 3 if np.isscalar(intensity) else [float(c) for c in intensity]
    return {"position": [float(c) for c in position], "intensity": i}


def exposure(light_pos, point, normal=(0, 1, 0), kd=0.7, radiance=0.6) -> float:
    """Intensity that gives a lit diffuse point the wanted radiance under kd cos / r^2."""
    d = np.asarray(light_pos, float) - np.asarray(point, float)
    r2 = float(d @ d)
    cos = float(d @ np.asarray(normal, float)) / math.sqrt(r2)
    return float(format(radiance * r2 / (kd * cos), ".3g"))


def procedural(spec: SceneSpec, meshes: list[Mesh], materials: dict[str, Mat], *,
               gz: bool = False, triangles: int | None = None, objects: int | None = None) -> dict[str, bytes]:
    """Files of a scene whose geometry lives in scenes/<name>/<name>.obj(.gz) + .mtl."""
    total = sum(m.triangles for m in meshes)
    if triangles is not None and total != triangles:
        raise ValueError(f"{spec.name}: {total} triangles, the paper's count is {triangles}")
    if objects is not None and len(meshes) != objects:
        raise ValueError(f"{spec.name}: {len(meshes)} objects, the paper's count is {objects}")
    used = {m for mesh in meshes for m in mesh.mat}
    mats = {k: v for k, v in materials.items() if k in used}
    obj_name = f"{spec.name}.obj" + (".gz" if gz else "")
    text = obj_text(meshes, f"{spec.name}.mtl", f"{spec.name}: {len(meshes)} objects, {total} triangles")
    data = text.encode()
    if gz:
        # mtime 0: reproducible bytes. Level 6: on this regular text it is both smaller and
        # several times faster than 9.
        data = gzip.compress(data, compresslevel=6, mtime=0)
    spec.objects = [{"file": f"{spec.name}/{obj_name}"}]
    return {f"{spec.name}.toml": spec.toml().encode(),
            f"{spec.name}/{obj_name}": data,
            f"{spec.name}/{spec.name}.mtl": mtl_text(mats).encode()}


# ------------------------------------------------------------------------------------------------
# Paper scenes
# ------------------------------------------------------------------------------------------------

DIST_MATERIALS = {
    "mirror": MIRROR,
    "glass": GLASS,
    "copper": diffuse(0.75, 0.38, 0.18, ks=0.5, ns=40),
    "teal": diffuse(0.15, 0.55, 0.55, ks=0.4, ns=40),
    "red": diffuse(0.7, 0.15, 0.12),
    "blue": diffuse(0.15, 0.25, 0.7, ks=0.4, ns=30),
    "yellow": diffuse(0.75, 0.65, 0.15),
    "purple": diffuse(0.5, 0.25, 0.65, ks=0.3, ns=30),
    "floor_light": diffuse(0.7, 0.7, 0.68, ks=0.0),
    "floor_dark": diffuse(0.3, 0.3, 0.32, ks=0.0),
}
DIST_TRIANGLES = 10338
DIST_FLOOR = (-8.4, 8.4, -6.0, 6.0)       # 14 x 10 checker tiles of 1.2 units


DIST_SCALE = 1.35                         # object size relative to the dimensions below


def dist_objects() -> list[Mesh]:
    """The eight objects standing on the Dist floor, centred on the y axis; triangles noted."""
    return [place(m, scale=DIST_SCALE) for m in [
        place(sphere("mirror_sphere", "mirror", 0.9, 48, 24), (0, 0.9, 0)),           # 2208
        place(sphere("glass_sphere", "glass", 0.7, 40, 20), (0, 0.7, 0)),             # 1520
        place(torus("flat_torus", "copper", 0.7, 0.22, 64, 24), (0, 0.22, 0)),        # 3072
        place(torus("ring", "teal", 0.45, 0.15, 48, 16), (0, 0.6, 0), rotate_x=90),   # 1536
        box("box", "red", 1.1, k=8),                                                  # 768
        cylinder("cylinder", "blue", 0.45, 1.3, 96),                                  # 384
        cone("cone", "yellow", 0.55, 1.3, 96),                                        # 192
        place(sphere("small_sphere", "purple", 0.5, 21, 10), (0, 0.5, 0)),           # 378
    ]]                                                                 # + floor 280 = 10,338


def dist_layout(kind: str) -> list[tuple[float, float]]:
    """(x, z) of the eight objects, in dist_objects() order."""
    if kind == "I":       # a 4 x 2 lattice over the whole floor
        xs, zs = (-6.0, -2.0, 2.0, 6.0), (-2.8, 2.8)
        slots = [(x, z) for z in zs for x in xs]
        return [slots[k] for k in (5, 2, 0, 7, 1, 3, 4, 6)]
    if kind == "II":      # staggered 3-2-3 rows over the whole floor
        slots = [(-5.6, -3.6), (0.0, -3.6), (5.6, -3.6), (-2.8, 0.0), (2.8, 0.0),
                 (-5.6, 3.6), (0.0, 3.6), (5.6, 3.6)]
        return [slots[k] for k in (6, 3, 1, 7, 0, 5, 2, 4)]
    # III: the mirror sphere in the middle and the rest on a tight ring around it; wide and narrow
    # footprints (flat torus 0.92, cylinder 0.45, glass 0.7, ring 0.6, box 0.78, small sphere 0.5,
    # cone 0.55, before scaling) alternate so that neighbours clear each other
    ring_order = ["flat_torus", "cylinder", "glass_sphere", "ring", "box", "small_sphere", "cone"]
    names = [m.name for m in dist_objects()]
    pos = {"mirror_sphere": (0.0, 0.0)}
    for k, name in enumerate(ring_order):
        a = math.radians(90 + 360 * k / 7)
        pos[name] = (1.9 * DIST_SCALE * math.cos(a), 1.9 * DIST_SCALE * math.sin(a))
    return [pos[n] for n in names]


def dist_scene(kind: str) -> dict[str, bytes]:
    name = f"Dist_{kind}"
    spin = {"box": 30.0, "flat_torus": 0.0, "ring": 25.0}
    meshes = [plane("floor", ["floor_light", "floor_dark"], *DIST_FLOOR, 14, 10)]
    for mesh, (x, z) in zip(dist_objects(), dist_layout(kind)):
        meshes.append(place(mesh, (x, 0, z), rotate_y=spin.get(mesh.name, 0.0)))
    lamp = (-5.0, 12.0, 7.0)
    about = {"I": "the nine objects of the Dist set spread over the floor on a 4 x 2 lattice.",
             "II": "the nine objects of the Dist set spread over the floor in staggered 3-2-3 rows.",
             "III": "the nine objects of the Dist set concentrated at the centre of the floor."}[kind]
    spec = SceneSpec(
        name, about + "\nPaper Table II / Figure 5; grid 50^3 from Table XII.",
        render(grid=50), camera((0, 9.0, 14.0), (0, 0.4, 0.8), 45),
        [light(lamp, exposure(lamp, (0, 0, 0), radiance=0.5))], [])
    return procedural(spec, meshes, DIST_MATERIALS, triangles=DIST_TRIANGLES, objects=9)


# (sphere longitudes, sphere bands, floor quads x, floor quads z) for 194, 274, 348, 482, 606 triangles
PRI_TESSELLATION = {
    "Pri_I": (12, 5, 7, 7), "Pri_II": (13, 6, 8, 9), "Pri_III": (14, 7, 9, 10),
    "Pri_IV": (15, 9, 11, 11), "Pri_V": (19, 10, 11, 12),
}
PRI_TRIANGLES = {"Pri_I": 194, "Pri_II": 274, "Pri_III": 348, "Pri_IV": 482, "Pri_V": 606}
PRI_MATERIALS = {
    "red_mirror": Mat((0.55, 0.1, 0.08), ks=0.6, ns=60, kr=0.4),
    "floor": diffuse(0.7, 0.7, 0.66, ks=0.0),
}


def pri_scene(name: str) -> dict[str, bytes]:
    """The same picture at five tessellations: both the sphere and the floor get finer."""
    n_lon, bands, fx, fz = PRI_TESSELLATION[name]
    meshes = [plane("floor", ["floor"], -4.0, 4.0, -4.0, 4.0, fx, fz),
              place(sphere("sphere", "red_mirror", 1.0, n_lon, bands), (0, 1.0, 0))]
    key, fill = (-4.0, 6.0, 4.0), (5.0, 5.0, 2.0)
    spec = SceneSpec(
        name, f"a reflective sphere ({n_lon} x {bands} UV) on a floor ({fx} x {fz} quads), two lights.\n"
              "Paper Table III / Figure 6; grid 2^3 from Tables VII and VIII.",
        render(grid=2), camera((0, 3.2, 7.0), (0, 0.8, 0), 40),
        [light(key, exposure(key, (0, 0, 0), radiance=0.35)), light(fill, exposure(fill, (0, 0, 0), radiance=0.25))], [])
    return procedural(spec, meshes, PRI_MATERIALS, triangles=PRI_TRIANGLES[name], objects=2)


ALEXANDRA_MATERIALS = {
    "floor": diffuse(0.65, 0.62, 0.58, ks=0.0),
    "wall_back": diffuse(0.55, 0.6, 0.7, ks=0.0),
    "wall_left": diffuse(0.7, 0.3, 0.25, ks=0.0),
    "wall_right": diffuse(0.3, 0.6, 0.35, ks=0.0),
    "chrome": Mat((0.1, 0.1, 0.1), ks=0.9, ns=120, kr=0.75),
    "red": diffuse(0.75, 0.18, 0.15, ks=0.3, ns=30),
    "blue": diffuse(0.2, 0.3, 0.75, ks=0.3, ns=30),
    "yellow": diffuse(0.8, 0.7, 0.2, ks=0.3, ns=30),
    "green": diffuse(0.25, 0.65, 0.3, ks=0.3, ns=30),
    "white": diffuse(0.8, 0.8, 0.8, ks=0.3, ns=30),
    "orange": diffuse(0.85, 0.45, 0.15, ks=0.3, ns=30),
    "purple": diffuse(0.55, 0.3, 0.7, ks=0.3, ns=30),
    "cyan": diffuse(0.2, 0.65, 0.7, ks=0.3, ns=30),
    "pink": diffuse(0.85, 0.45, 0.6, ks=0.3, ns=30),
}


def alexandra_scene() -> dict[str, bytes]:
    """An open-fronted room (floor and three walls) with a mirror sphere among boxes and pyramids,
    after the Alexandra Institute demo scene of the paper's Figure 8."""
    w, h = 4.0, 5.0
    meshes = [
        quad("floor", "floor", (-w, 0, w), (2 * w, 0, 0), (0, 0, -2 * w)),
        quad("back_wall", "wall_back", (-w, 0, -w), (2 * w, 0, 0), (0, h, 0)),
        quad("left_wall", "wall_left", (-w, 0, w), (0, 0, -2 * w), (0, h, 0)),
        quad("right_wall", "wall_right", (w, 0, -w), (0, 0, 2 * w), (0, h, 0)),
        place(sphere("mirror_sphere", "chrome", 1.1, 12, 7), (0.3, 1.1, -0.6)),           # 144
        place(box("box_red", "red", 1.2), (-2.2, 0, -1.8), rotate_y=20),
        place(box("box_tall", "blue", (0.8, 1.8, 0.8)), (2.3, 0, -2.5), rotate_y=-15),
        place(box("box_flat", "yellow", (1.0, 0.6, 1.4)), (2.0, 0, 1.0), rotate_y=35),
        place(box("box_small", "green", 0.6), (-1.5, 0, 1.4), rotate_y=10),
        place(box("box_top", "white", 0.6), (-2.2, 1.2, -1.8), rotate_y=45),
        place(pyramid("pyramid_orange", "orange", 0.8, 1.0), (-0.6, 0, 2.2), rotate_y=15),
        place(pyramid("pyramid_purple", "purple", 0.6, 0.8), (0.9, 0, 2.4), rotate_y=-20),
        place(pyramid("pyramid_cyan", "cyan", 0.9, 1.2), (-3.0, 0, 0.4), rotate_y=30),
        place(pyramid("pyramid_top", "pink", 0.6, 0.6), (2.3, 1.8, -2.5), rotate_y=-15),
    ]
    lamp = (0.0, 4.6, 1.5)
    spec = SceneSpec(
        "Alexandra", "a room with a mirror sphere among boxes and pyramids (14 objects, 236 triangles).\n"
                     "Paper Table IV / Figures 7(a) and 8; 800 x 600; grid 6^3 from Tables IX-XI.",
        render(800, 600, grid=6, background=(0.12, 0.14, 0.2)), camera((0, 2.6, 9.5), (0, 1.4, 0), 40),
        [light(lamp, exposure(lamp, (0, 0, 0), kd=0.65, radiance=0.65))], [])
    return procedural(spec, meshes, ALEXANDRA_MATERIALS, triangles=236, objects=14)


def fit_distance(lo, hi, view, fov, aspect, fill=0.9) -> float:
    """Distance along `view` (from the box centre towards the eye) at which the box's corners
    just fill `fill` of the frame's half-width and half-height."""
    centre = (np.asarray(lo) + np.asarray(hi)) / 2
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    f = -view
    r = _unit(np.cross(f, [0.0, 1.0, 0.0]))
    u = np.cross(r, f)
    th = math.tan(math.radians(fov) / 2)

    def extent(d):
        rel = corners - (centre + d * view)
        z = rel @ f
        return max(np.max(np.abs(rel @ r) / (z * th * aspect)), np.max(np.abs(rel @ u) / (z * th)))

    near, far = np.linalg.norm(hi - np.asarray(lo)), 100 * np.linalg.norm(hi - np.asarray(lo))
    for _ in range(60):                  # extent falls as the camera backs off
        mid = (near + far) / 2
        near, far = (mid, far) if extent(mid) > fill else (near, mid)
    return far


def stanford_scene(name: str, mesh_file: str, mat: Mat, width: int, height: int, grid, view, fov, about) -> dict[str, bytes]:
    """A Stanford mesh alone against the background, framed from its bounding box.
    `view` is the direction from the model's centre towards the eye."""
    lo, hi = (np.array(c) for c in STANFORD[mesh_file])
    centre = (lo + hi) / 2
    view = _unit(np.asarray(view, float))
    dist = fit_distance(lo, hi, view, fov, width / height)
    eye = centre + dist * view
    # the light sits above and to the side of the camera so the shading shows the relief
    lamp = centre + dist * _unit(view + np.array([0.6, 0.9, 0.2]))
    mat_name = {"Bunny": "clay", "Dragon": "jade", "Buddha": "gold"}[name]
    spec = SceneSpec(
        name, about, render(width, height, grid=grid, background=(0.1, 0.11, 0.14), ambient=(0.05, 0.05, 0.05)),
        camera(np.round(eye, 6), np.round(centre, 6), fov),
        [light(np.round(lamp, 6), exposure(lamp, centre, normal=_unit(lamp - centre), kd=max(mat.kd), radiance=0.75))],
        [{"file": f"meshes/{mesh_file}.gz", "name": name.lower(), "material": mat_name}], {mat_name: mat})
    return {f"{name}.toml": spec.toml().encode()}


def stanford_scenes() -> dict[str, bytes]:
    files = {}
    files |= stanford_scene(
        "Bunny", "stanford-bunny.obj", diffuse(0.8, 0.7, 0.58, ks=0.2, ns=25), 1024, 1024, 80,
        (0.25, 0.3, 1.0), 28, "the Stanford Bunny (69,451 triangles; the paper's Table IV says 69,698).\n"
                              "Paper Figures 7(d) and 9; 1024 x 1024 after Popov et al.; grid 80^3 from Table XII.")
    files |= stanford_scene(
        "Dragon", "dragon.obj", diffuse(0.3, 0.62, 0.38, ks=0.4, ns=40), 640, 480, 92,
        (0.55, 0.35, 1.0), 32, "the Stanford Dragon, 100,000 triangles.\n"
                               "Paper Figure 7(c); grid 92^3 from Tables IX-XI.")
    files |= stanford_scene(
        "Buddha", "buddha.obj", diffuse(0.85, 0.72, 0.45, ks=0.5, ns=40), 640, 480, 92,
        (0.3, 0.15, 1.0), 30, "the Happy Buddha, 100,000 triangles.\n"
                              "Paper Figure 7(b); grid 92^3 from Tables IX-XI.")
    return files


# ------------------------------------------------------------------------------------------------
# Beyond the paper
# ------------------------------------------------------------------------------------------------

def _r2(k: int) -> tuple[float, float]:
    """The k-th point of the R2 low-discrepancy sequence in [0,1)^2: even spread, no RNG state."""
    g = 1.32471795724474602596
    return (0.5 + k / g) % 1.0, (0.5 + k / (g * g)) % 1.0


def stress_teapot_stadium() -> dict[str, bytes]:
    """A dense 5k-triangle knot in the middle of an enclosure a thousand times its size: the grid's
    bounding box is almost all empty space."""
    mats = {"copper": Mat((0.6, 0.3, 0.15), ks=0.6, ns=60, kr=0.3), "hall": diffuse(0.6, 0.6, 0.62, ks=0.0)}
    knot = place(torus_knot("knot", "copper", 2, 3, 0.4, 0.12, 256, 10), (0, 1.6, 0))
    s, top = 1300.0, 2600.0              # about 1000 times the knot's 2.6 units
    hall = box("stadium", "hall", (2 * s, top, 2 * s))
    hall.f = hall.f[:, ::-1].copy()          # faces point inwards
    hall.n = -hall.n
    lamp = (2.0, 5.0, 3.0)
    spec = SceneSpec(
        "stress_teapot_stadium", "a 5,120-triangle torus knot inside a 2600 x 2600 x 2600 hall (12 triangles).",
        render(), camera((0, 2.3, 6.0), (0, 1.3, 0), 40), [light(lamp, exposure(lamp, (0, 0, 0)))], [])
    return procedural(spec, [knot, hall], mats)


def stress_thin() -> dict[str, bytes]:
    """Slivers that cross many grid cells each: a fan of long thin triangles over the floor and
    needles across the whole scene, with a few ordinary objects."""
    mats = {"floor": diffuse(0.65, 0.65, 0.62, ks=0.0), "brass": diffuse(0.8, 0.6, 0.2, ks=0.4, ns=40),
            "steel": diffuse(0.55, 0.6, 0.7, ks=0.5, ns=60), "red": diffuse(0.7, 0.15, 0.12),
            "mirror": MIRROR}
    hub = np.array([-9.0, 0.05, -9.0])
    fan_v, fan_f = [], []
    for k in range(120):                   # apex at the hub, a 0.12-wide tip 26 units away
        a = math.radians(2 + 86 * k / 119)
        dirn = np.array([math.cos(a), 0.0, math.sin(a)])
        side = np.array([-dirn[2], 0.0, dirn[0]]) * 0.06
        tip = hub + 26 * dirn + [0, 0.3 + 3.5 * abs(math.sin(3 * a)), 0]
        fan_v += [hub, tip - side, tip + side]
        fan_f.append([3 * k, 3 * k + 2, 3 * k + 1])
    needle_v, needle_f = [], []
    for k in range(64):                    # from the back wall region to the front one
        u, w = _r2(k)
        u2, w2 = _r2(k + 101)
        p0 = np.array([-10 + 20 * u, 0.2 + 5 * w, -10.0])
        p1 = np.array([-10 + 20 * u2, 0.2 + 5 * w2, 10.0])
        needle_v += [p0, p1, p1 + [0.0, 0.05, 0.0]]
        needle_f.append([3 * k, 3 * k + 1, 3 * k + 2])
    meshes = [
        plane("floor", ["floor"], -11, 11, -11, 11, 1, 1),
        Mesh("sliver_fan", np.array(fan_v), np.array(fan_f), ["brass"] * len(fan_f)),
        Mesh("needles", np.array(needle_v), np.array(needle_f), ["steel"] * len(needle_f)),
        place(sphere("sphere", "mirror", 1.5, 32, 16), (2.5, 1.5, 1.0)),
        place(box("box", "red", 2.0), (-3.0, 0, 3.0), rotate_y=25),
    ]
    for m in meshes[1:3]:                  # flat normals, so every object in the file has vn
        t = m.v[m.f]
        m.n = np.repeat(_unit(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])), 3, axis=0)
    lamp = (3.0, 14.0, 5.0)
    spec = SceneSpec(
        "stress_thin", "120 slivers fanning 26 units over a floor and 64 needles crossing the scene,\n"
                       "with a mirror sphere and a box.",
        render(), camera((0, 13, 19), (0, 0.5, 0), 45), [light(lamp, exposure(lamp, (0, 0, 0), radiance=0.5))], [])
    return procedural(spec, meshes, mats)


def heightfield(n: int) -> Mesh:
    """n x n quads (2 n^2 triangles) over integer x, z in [-n/2, n/2]; rolling hills with ridges.
    Quads keep the file small; the reader fan-triangulates them."""
    c = np.arange(n + 1, dtype=float) - n / 2
    X, Z = np.meshgrid(c, c, indexing="ij")
    Y = (28 * np.sin(X / 61) * np.cos(Z / 47) + 14 * np.sin((X + 0.6 * Z) / 23)
         + 5 * np.cos(X / 7.3) * np.sin(Z / 9.1) + 1.2 * np.sin(X / 4.7) * np.sin(Z / 5.3))
    v = np.stack([X, Y, Z], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = i * (n + 1) + j
    f = np.stack([a, a + 1, a + n + 2, a + n + 1], -1).reshape(-1, 4)   # counter-clockwise from +y
    return Mesh("terrain", v, f, ["ground"] * len(f))


def stress_million() -> dict[str, bytes]:
    terrain = heightfield(708)
    lamp = (-500.0, 700.0, 400.0)
    spec = SceneSpec(
        "stress_million", "a 708 x 708-quad heightfield: 1,002,528 triangles in one object.\n"
                          "grid: about 2 cells per triangle; 'auto' (3 cbrt(N) cells on the short y axis)\n"
                          "would ask for 2307 x 300 x 2307 cells.",
        render(grid={"density": 2.0}), camera((0, 170, 470), (0, 0, -60), 45),
        [light(lamp, exposure(lamp, (0, 0, 0), kd=0.6, radiance=0.45))], [])
    return procedural(spec, [terrain], {"ground": diffuse(0.55, 0.6, 0.42, ks=0.0)}, gz=True,
                      triangles=1002528)


def tree_glass() -> dict[str, bytes]:
    """Glass that both reflects and refracts, which needs the full ray tree."""
    mats = {"crystal": Mat((0.02, 0.02, 0.02), ks=0.8, ns=120, kr=0.15, d=0.1, ni=1.5),
            "tile_light": diffuse(0.75, 0.75, 0.72, ks=0.0), "tile_dark": diffuse(0.15, 0.2, 0.3, ks=0.0),
            "red": diffuse(0.75, 0.18, 0.15, ks=0.3, ns=30), "blue": diffuse(0.2, 0.3, 0.75, ks=0.3, ns=30),
            "yellow": diffuse(0.8, 0.7, 0.2, ks=0.3, ns=30)}
    meshes = [
        plane("floor", ["tile_light", "tile_dark"], -5, 5, -5, 5, 10, 10),
        place(sphere("crystal_ball", "crystal", 1.0, 64, 32), (0, 1.0, 0.5)),
        place(torus("crystal_ring", "crystal", 0.55, 0.18, 48, 16), (1.9, 0.18, 1.6)),
        place(box("box", "red", 1.2), (-1.6, 0, -1.5), rotate_y=30),
        place(cylinder("column", "blue", 0.4, 2.2, 48), (1.6, 0, -1.8)),
        place(cone("cone", "yellow", 0.5, 1.2, 48), (-2.0, 0, 1.8)),
    ]
    lamp = (-3.0, 7.0, 5.0)
    spec = SceneSpec(
        "tree_glass", "glass that reflects (0.15) and refracts (0.9) at once, on a checkerboard;\n"
                      "beyond the paper's ray list, so ray_tree = \"tree\".",
        render(ray_tree="tree"), camera((0, 3.0, 7.5), (0, 0.8, 0), 40),
        [light(lamp, exposure(lamp, (0, 0, 0), radiance=0.45))], [])
    return procedural(spec, meshes, mats)


# ------------------------------------------------------------------------------------------------
# Driver
# ------------------------------------------------------------------------------------------------

SCENES = {
    "Dist_I": lambda: dist_scene("I"), "Dist_II": lambda: dist_scene("II"), "Dist_III": lambda: dist_scene("III"),
    **{name: (lambda name=name: pri_scene(name)) for name in PRI_TESSELLATION},
    "Alexandra": alexandra_scene,
    "Stanford": stanford_scenes,          # Bunny, Dragon, Buddha
    "stress_teapot_stadium": stress_teapot_stadium,
    "stress_thin": stress_thin,
    "stress_million": stress_million,
    "tree_glass": tree_glass,
}
ALIASES = {"Bunny": "Stanford", "Dragon": "Stanford", "Buddha": "Stanford"}


def build(names=None) -> dict[str, bytes]:
    """All files (path relative to the scenes directory -> bytes) of the named scenes."""
    keys = list(SCENES) if not names else list(dict.fromkeys(ALIASES.get(n, n) for n in names))
    files = {}
    for key in keys:
        if key not in SCENES:
            raise SystemExit(f"unknown scene {key!r}; known: {', '.join(list(SCENES) + list(ALIASES))}")
        files |= SCENES[key]()
    return files


def write(files: dict[str, bytes], out: Path) -> list[str]:
    """Write the files that differ; returns the paths written."""
    changed = []
    for rel, data in sorted(files.items()):
        path = out / rel
        if path.exists() and path.read_bytes() == data:
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        changed.append(rel)
    return changed


def copy_meshes(src: Path, out: Path) -> None:
    """gzip -9 of the Stanford OBJ files, bytes unchanged; header without name or time."""
    for name in STANFORD:
        data = gzip.compress((src / name).read_bytes(), compresslevel=9, mtime=0)
        write({f"meshes/{name}.gz": data}, out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=HERE, help="output directory (default: scenes/)")
    ap.add_argument("--only", nargs="+", metavar="SCENE", help="only these scenes")
    ap.add_argument("--copy-meshes", type=Path, metavar="DIR",
                    help="also refresh meshes/*.obj.gz from the Stanford OBJ files in DIR")
    args = ap.parse_args(argv)
    changed = write(build(args.only), args.out)
    if args.copy_meshes:
        copy_meshes(args.copy_meshes, args.out)
    print(f"{len(changed)} file(s) written to {args.out}" + (": " + ", ".join(changed) if changed else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
