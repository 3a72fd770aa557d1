"""OBJ / MTL / TOML readers: what they accept, and that every bad input is a SceneError at its line."""
from __future__ import annotations

import gzip
import os
import time

import numpy as np
import pytest

from gridrt import Material, SceneError
from gridrt.sceneio import load_scene, read_mtl, read_obj, smooth_normals

DRAGON = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scenes", "meshes", "dragon.obj.gz")


def write(folder, name: str, text: str | bytes) -> str:
    path = os.path.join(str(folder), name)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "wb") as fh:
        fh.write(text if isinstance(text, bytes) else text.encode())
    return path


def raises_at(fn, path: str, line: int | None, *words: str) -> SceneError:
    """fn() raises a SceneError naming the file, the line, and the given words."""
    with pytest.raises(SceneError) as info:
        fn()
    err, msg = info.value, str(info.value)
    assert os.path.basename(path) in msg, msg
    if line is not None:
        assert err.line == line, msg
        assert f"{os.path.basename(path)}:{line}:" in msg, msg
    for w in words:
        assert w in msg, msg
    return err


TRI = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
CAMERA = "[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n"


def scene_file(tmp_path, body: str, obj: str = TRI, name: str = "s.toml") -> str:
    write(tmp_path, "m.obj", obj)
    return write(tmp_path, name, body)


def minimal(extra: str = "", render: str = "", camera: str = CAMERA, obj_entry: str = 'file = "m.obj"\n') -> str:
    return f"[render]\nwidth = 8\nheight = 6\n{render}{camera}[[object]]\n{obj_entry}{extra}"


# ---------------------------------------------------------------------------------------------
# OBJ: accepted input

def test_obj_quads_negative_indices_crlf_and_trailing_spaces(tmp_path):
    text = ("# a comment \r\n\r\nv 0 0 0 \r\nv 1 0 0 \r\nv 1 1 0 \r\nv 0 1 0 \r\n"
            "vt 0 0\r\ns off\r\nf 1 2 3 4 \r\nf -4 -3 -1 # tail comment\r\nl 1 2\r\np 1\r\n")
    m = read_obj(write(tmp_path, "q.obj", text))
    assert m.vertices.shape == (4, 3) and m.vertices.dtype == np.float32
    assert m.faces.dtype == np.int32
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3], [0, 1, 3]])
    assert m.normals is None and m.face_material is None
    assert m.group_names == ["q"] and m.group_ids.tolist() == [0, 0, 0]
    assert m.degenerate == 0


def test_obj_pentagon_fan_and_slash_forms(tmp_path):
    text = "v 0 0 0\nv 1 0 0\nv 2 1 0\nv 1 2 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1 4/1 5/1\nf\t1\t2\t3\n"
    m = read_obj(write(tmp_path, "p.obj", text))
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 1, 2]])


def test_obj_vertex_extras_and_leading_whitespace(tmp_path):
    text = "  v 0 0 0 1\nv 1 0 0 0.5 0.5 0.5\nv 0 1 0\nf 1 2 3\n"
    m = read_obj(write(tmp_path, "x.obj", text))
    np.testing.assert_array_equal(m.vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])


def test_obj_normals_split_on_vertex_normal_pairs(tmp_path):
    # two triangles sharing an edge with different normals on the shared vertices (a crease)
    text = ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 1\n"
            "vn 0 0 2\nvn 0 1 0\n"
            "f 1//1 2//1 3//1\nf 2/1/2 4/1/2 3/1/2\n")
    m = read_obj(write(tmp_path, "n.obj", "vt 0 0\n" + text))
    assert m.vertices.shape == (6, 3)  # vertices 2 and 3 are split: 4 + 2
    assert m.normals.shape == (6, 3) and m.normals.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1, rtol=1e-6)
    for f, want in zip(m.faces, [(0, 0, 1), (0, 1, 0)]):
        np.testing.assert_allclose(m.normals[f], [want] * 3)
    # positions are the ones the face named, corner by corner
    np.testing.assert_array_equal(m.vertices[m.faces[0]], [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(m.vertices[m.faces[1]], [[1, 0, 0], [1, 1, 1], [0, 1, 0]])


def test_obj_faces_without_normals_in_a_file_with_normals_get_flat_ones(tmp_path):
    text = ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvn 1 0 0\n"
            "f 1//1 2//1 3//1\nf 1 3 4\n")
    m = read_obj(write(tmp_path, "mix.obj", text))
    np.testing.assert_allclose(m.normals[m.faces[0]], [[1, 0, 0]] * 3)
    np.testing.assert_allclose(m.normals[m.faces[1]], [[1, 0, 0]] * 3)  # (0,1,0)x(0,0,1) = +x
    assert len(set(m.faces[1].tolist()) & set(m.faces[0].tolist())) == 0


def test_obj_negative_normal_indices(tmp_path):
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvn 0 0 -1\nf -3//-1 -2//-1 -1//-1\n"
    m = read_obj(write(tmp_path, "nn.obj", text))
    np.testing.assert_allclose(m.normals, [[0, 0, -1]] * 3)


def test_obj_object_rules(tmp_path):
    # o groups win over g groups; repeated names are one object; faces before the first o
    # form an object named after the file
    text = TRI + "o a\ng x\nf 1 2 3\ng y\nf 1 2 3\no b\nf 1 2 3\no a\nf 1 2 3\n"
    m = read_obj(write(tmp_path, "obs.obj", text))
    assert m.group_names == ["obs", "a", "b"]
    assert m.group_ids.tolist() == [0, 1, 1, 2, 1]
    # g groups when there is no o
    m = read_obj(write(tmp_path, "gs.obj", "g one two\n" + TRI + "g\nf 1 2 3\n"))
    assert m.group_names == ["one two", "default"] and m.group_ids.tolist() == [0, 1]
    # neither: one object
    m = read_obj(write(tmp_path, "none.obj", TRI + "f 3 2 1\n"))
    assert m.group_names == ["none"] and m.group_ids.tolist() == [0, 0]


def test_obj_usemtl_and_mtllib(tmp_path):
    write(tmp_path, "lib/a.mtl", "newmtl red\nKd 1 0 0\n")
    write(tmp_path, "lib/b.mtl", "newmtl blue\nKd 0 0 1\n")
    write(tmp_path, "lib/with space.mtl", "newmtl green\nKd 0 1 0\n")
    text = ("mtllib lib/a.mtl lib/b.mtl\nmtllib lib/with space.mtl\n" + TRI
            + "usemtl red\nf 1 2 3\nusemtl blue\nf 1 2 3\n")
    m = read_obj(write(tmp_path, "u.obj", text))
    assert [os.path.basename(p) for p in m.mtllibs] == ["a.mtl", "b.mtl", "with space.mtl"]
    assert all(os.path.isabs(p) or os.path.exists(p) for p in m.mtllibs)
    assert m.face_material.tolist() == [None, "red", "blue"]
    assert m.material_lines == {"red": 7, "blue": 9}


def test_obj_gzip(tmp_path):
    text = TRI + "v 0 0 1\nf 1 2 4\n"
    plain = read_obj(write(tmp_path, "z.obj", text))
    packed = read_obj(write(tmp_path, "z.obj.gz", gzip.compress(text.encode())))
    np.testing.assert_array_equal(plain.vertices, packed.vertices)
    np.testing.assert_array_equal(plain.faces, packed.faces)
    assert packed.group_names == ["z"]


def test_obj_degenerate_faces_kept_and_counted(tmp_path):
    m = read_obj(write(tmp_path, "d.obj", TRI + "f 1 1 2\nv 2 0 0\nf 1 2 4\n"))
    assert len(m.faces) == 3 and m.degenerate == 2


def test_obj_empty_file_is_an_empty_mesh(tmp_path):
    m = read_obj(write(tmp_path, "e.obj", "# nothing\n"))
    assert m.faces.shape == (0, 3) and m.group_names == []


def test_dragon_loads_fast():
    t0 = time.perf_counter()
    m = read_obj(DRAGON)
    elapsed = time.perf_counter() - t0
    assert m.faces.shape == (100_000, 3) and m.vertices.shape == (50_000, 3)
    np.testing.assert_allclose(m.vertices.min(axis=0), [-7.0467, 0.0, -3.1513], atol=1e-4)
    np.testing.assert_allclose(m.vertices.max(axis=0), [7.0467, 9.9399, 3.1513], atol=1e-4)
    assert elapsed < 2.0, f"dragon took {elapsed:.2f} s"


def test_obj_with_normals_and_uvs_loads_fast(tmp_path):
    # a 250 x 200 grid of quads split into 100k triangles, written with v/vt/vn corners
    nx, ny = 251, 201
    x, y = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float))
    v = np.stack([x.ravel(), y.ravel(), np.sin(x.ravel() / 7)], 1)
    i = (np.arange(ny - 1)[:, None] * nx + np.arange(nx - 1)[None, :]).ravel() + 1
    tris = np.concatenate([np.stack([i, i + 1, i + nx], 1), np.stack([i + 1, i + nx + 1, i + nx], 1)])
    corner = np.char.add(np.char.add(tris.astype(str), "/1/"), tris.astype(str))
    text = "\n".join(["vt 0 0"] + [f"v {a} {b} {c:.6f}\nvn 0 0 1" for a, b, c in v]
                     + [" ".join(["f", *row]) for row in corner]) + "\n"
    path = write(tmp_path, "uv.obj", text)
    t0 = time.perf_counter()
    m = read_obj(path)
    elapsed = time.perf_counter() - t0
    assert m.faces.shape == (100_000, 3) and m.vertices.shape == (nx * ny, 3)
    np.testing.assert_allclose(m.normals, np.broadcast_to([0, 0, 1], m.normals.shape))
    assert elapsed < 2.0, f"took {elapsed:.2f} s"


# ---------------------------------------------------------------------------------------------
# OBJ: errors

@pytest.mark.parametrize("text, line, words", [
    ("v 0 0 0\nv 1 x 0\n", 2, ["malformed number", "'x'"]),
    ("v 0 0 0\n\nv 1 0\n", 3, ["'v' needs", "got 2"]),
    ("v 0 0 0\nv 1 0 0 0 0\n", 2, ["'v' needs"]),
    ("vn 0 0\n", 1, ["'vn' needs"]),
    ("v 0 0 0\nv nan 0 0\n", 2, ["not finite"]),
    ("v 0 0 0\nv 1e400 0 0\n", 2, ["not finite"]),
    ("v 0 0 0\nv 1e308 0 0\n", 2, ["not finite in float32"]),
    (TRI + "f 1 2 4\n", 5, ["vertex index 4 is out of range", "3 vertices"]),
    (TRI + "f 0 1 2\n", 5, ["index 0 is invalid"]),
    (TRI + "f -1 -2 -4\n", 5, ["-4 reaches before the first vertex"]),
    ("v 0 0 0\nf -1 -2 -3\nv 1 0 0\nv 0 1 0\n", 2, ["reaches before"]),
    (TRI + "f 1 2 99999999999999999999999\n", 5, ["out of range"]),
    (TRI + "f 1 2 x\n", 5, ["malformed face index 'x'"]),
    (TRI + "f 1 2 3.5\n", 5, ["malformed face index"]),
    (TRI + "f 1 2\n", 5, ["at least 3 vertices"]),
    (TRI + "f 1 2 3\nf 1 f 2 3\n", 6, ["malformed face index 'f'"]),
    (TRI + "f 1/1 2/1 //1\n", 5, ["malformed face index '//1'"]),
    (TRI + "f 1 2 3 # fine\nf 1 2 x # not\n", 6, ["malformed face index 'x'"]),
    (TRI + "f 1/1/1/1 2 3\n", 5, ["malformed face corner"]),
    (TRI + "f 1// 2//1 3//1\nvn 0 0 1\n", 5, ["some corners"]),
    (TRI + "vn 0 0 1\nf 1//1 2//1 3//2\n", 6, ["normal index 2 is out of range"]),
    (TRI + "vn 0 0 1\nf 1//x 2//1 3//1\n", 6, ["malformed normal index"]),
    (TRI + "vn inf 0 1\n", 5, ["normal", "not finite"]),
    ("# header\nply\nformat ascii 1.0\n", 2, ["unknown OBJ statement 'ply'"]),
    (TRI + "usemtl\n", 5, ["usemtl needs"]),
    (TRI + "mtllib\n", 5, ["mtllib needs"]),
])
def test_obj_errors(tmp_path, text, line, words):
    path = write(tmp_path, "bad.obj", text)
    raises_at(lambda: read_obj(path), path, line, *words)


def test_obj_missing_file(tmp_path):
    path = os.path.join(str(tmp_path), "nowhere.obj")
    raises_at(lambda: read_obj(path), path, None, "not found")


def test_obj_missing_mtl(tmp_path):
    path = write(tmp_path, "m.obj", TRI + "mtllib here.mtl gone.mtl\n")
    write(tmp_path, "here.mtl", "newmtl a\n")
    raises_at(lambda: read_obj(path), path, 5, "'gone.mtl' not found")


@pytest.mark.parametrize("data, line", [
    (b"v 0 0 0\nv \xff\xfe 0 0\n", 2),
    (b"v 0 0 0\n\n\x00\x01\x02\n", 3),
    (b"\x1f\x8b\x08\x00garbage", None),
])
def test_obj_binary_garbage(tmp_path, data, line):
    path = write(tmp_path, "bin.obj", data)
    raises_at(lambda: read_obj(path), path, line)


# ---------------------------------------------------------------------------------------------
# MTL

def test_mtl_key_mapping(tmp_path):
    text = """# materials
newmtl grey
Ka 0.25
Kd 0.1 0.2 0.3
Ks 0.4 0.5 0.6
Ns 32
Ni 1.33
map_Kd tex.png
Ke 1 1 1
Tf 1 1 1
bump -bm 2 b.png
sharpness 60
Pm 0.5
Ps 0.2
Pr 0.7
refl -type sphere env.png
refl env2.png

newmtl mirror
Ks 0.3 0.9 0.6
illum 3

newmtl mirror_kr
Ks 0.9 0.9 0.9
Kr 0.2 0.5 0.1
illum 5

newmtl glass
d 0.2
Tr 0.25
Ni 1.5
illum 7
Kr 0.5

newmtl dlater
Tr 0.9
d 0.6

newmtl refl_ext
refl 0.4
illum 2

newmtl  spaced name
kd 0.5 0.5 0.5
"""
    mats = read_mtl(write(tmp_path, "k.mtl", text))
    assert list(mats) == ["grey", "mirror", "mirror_kr", "glass", "dlater", "refl_ext", "spaced name"]
    g = mats["grey"]
    np.testing.assert_allclose(g.ka, [0.25] * 3)
    np.testing.assert_allclose(g.kd, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(g.ks, [0.4, 0.5, 0.6])
    assert (g.ns, g.ior, g.opacity, g.reflectivity) == (32.0, pytest.approx(1.33), 1.0, 0.0)
    assert mats["mirror"].reflectivity == pytest.approx(0.9)      # illum 3: max(Ks)
    assert mats["mirror_kr"].reflectivity == pytest.approx(0.5)   # Kr wins over Ks
    glass = mats["glass"]
    assert glass.opacity == pytest.approx(0.75) and glass.reflectivity == 0.0 and glass.ior == 1.5
    assert glass.refracts and not glass.reflects
    assert mats["dlater"].opacity == pytest.approx(0.6)           # the later of d / Tr
    assert mats["refl_ext"].reflectivity == pytest.approx(0.4)
    np.testing.assert_allclose(mats["spaced name"].kd, [0.5] * 3)
    assert mats["spaced name"].name == "spaced name"


@pytest.mark.parametrize("text, line, words", [
    ("newmtl a\nKd 1 x 0\n", 2, ["malformed number 'x'"]),
    ("newmtl a\nKd 1 0\n", 2, ["'Kd' needs 1 or 3 numbers, got 2"]),
    ("newmtl a\n\nNs\n", 3, ["'Ns' needs 1"]),
    ("Kd 1 1 1\nnewmtl a\n", 1, ["before any newmtl"]),
    ("newmtl\n", 1, ["newmtl needs"]),
    ("newmtl a\nd 1.5\n", 2, ["opacity"]),
    ("newmtl a\nTr -0.5\n", 2, ["opacity"]),
    ("newmtl a\nNi 0\n", 2, ["refraction"]),
    ("newmtl a\nNs -1\n", 2, ["ns"]),
    ("newmtl a\nKd nan 0 0\n", 2, ["finite"]),
    ("newmtl a\nKa 1e308\n", 2, ["finite float32"]),
    ("newmtl a\nKs 2 2 2\nillum 3\n", 3, ["reflectivity"]),
    ("newmtl a\nKr 1.5\n", 2, ["reflectivity"]),
    ("newmtl a\nillum 2.5\n", 2, ["illum must be an integer"]),
])
def test_mtl_errors(tmp_path, text, line, words):
    path = write(tmp_path, "bad.mtl", text)
    raises_at(lambda: read_mtl(path), path, line, *words)


def test_mtl_binary_garbage_and_missing(tmp_path):
    path = write(tmp_path, "bin.mtl", b"newmtl a\n\xc3\x28\n")
    raises_at(lambda: read_mtl(path), path, 2, "UTF-8")
    missing = os.path.join(str(tmp_path), "none.mtl")
    raises_at(lambda: read_mtl(missing), missing, None, "not found")


# ---------------------------------------------------------------------------------------------
# TOML scenes: accepted input

SCENE_OBJ = """mtllib a.mtl b.mtl\r
o box \r
v 0 0 0 \r
v 1 0 0 \r
v 1 1 0 \r
v 0 1 0 \r
usemtl red\r
f 1 2 3 4 \r
o tri\r
usemtl glass\r
f -3 -2 -1\r
"""


def test_scene_round_trip(tmp_path):
    write(tmp_path, "meshes/a.mtl", "newmtl red\nKd 1 0 0\nKa 0.5\nNs 10\n")
    write(tmp_path, "meshes/b.mtl", "newmtl glass\nKs 0.5 0.5 0.5\nd 0.3\nillum 7\nNi 1.5\n")
    write(tmp_path, "meshes/m.obj", SCENE_OBJ)
    write(tmp_path, "meshes/g.obj", "g left\n" + TRI + "g right\nf 1 3 2\n")
    write(tmp_path, "meshes/plain.obj.gz", gzip.compress(TRI.encode()))
    path = write(tmp_path, "scene.toml", """
name = "Test scene"
[render]
width = 32
height = 24
max_depth = 3
grid = [4, 5, 6]
spp = 2
ray_tree = "list"
background = [0.1, 0.2, 0.3]
ambient = 0.1

[camera]
eye = [0.0, 0.0, 5.0]
target = [0.0, 0.0, 0.0]
up = [0.0, 1.0, 0.0]
fov = 30.0

[[light]]
position = [1.0, 2.0, 3.0]
intensity = [3.0, 2.0, 1.0]

[[light]]
position = [0, 5, 0]
intensity = 4

[[object]]
file = "meshes/m.obj"
scale = 2.0
rotate = [0, 0, 1, 90]
translate = [10, 0, 0]

[[object]]
file = "meshes/g.obj"
name = "pair"
material = "clay"
transform = [[1, 0, 0, 0], [0, 1, 0, 7], [0, 0, 1, 0], [0, 0, 0, 1]]

[[object]]
file = "meshes/plain.obj.gz"

[materials.red]
ks = 0.25

[materials.clay]
kd = [0.7, 0.6, 0.5]
ns = 20
""")
    s = load_scene(path)
    assert s.name == "Test scene" and s.source == path
    assert (s.camera.width, s.camera.height, s.camera.fov) == (32, 24, 30.0)
    assert (s.max_depth, s.grid, s.spp, s.ray_tree) == (3, (4, 5, 6), 2, "list")
    np.testing.assert_allclose(s.background, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(s.ambient, [0.1] * 3)
    assert s.num_lights == 2
    np.testing.assert_allclose(s.lights[1].intensity, [4, 4, 4])

    # quad triangulated: 2 + 1 triangles, 2 from g.obj, 1 from the gz file
    assert s.num_triangles == 6
    assert s.object_names == ["box", "tri", "pair/left", "pair/right", "plain"]
    assert s.object_ids.tolist() == [0, 0, 1, 2, 3, 4]
    assert s.num_objects == 5

    # materials: MTL red with the [materials] override, the refractive glass, clay, default
    names = [m.name for m in s.materials]
    assert [names[i] for i in s.material_ids] == ["red", "red", "glass", "clay", "clay", "default"]
    red = s.materials[names.index("red")]
    np.testing.assert_allclose(red.kd, [1, 0, 0])
    np.testing.assert_allclose(red.ka, [0.5] * 3)
    np.testing.assert_allclose(red.ks, [0.25] * 3)
    assert red.ns == 10
    glass = s.materials[names.index("glass")]
    assert glass.opacity == pytest.approx(0.3) and glass.ior == 1.5 and glass.reflectivity == 0
    clay = s.materials[names.index("clay")]
    np.testing.assert_allclose(clay.kd, [0.7, 0.6, 0.5])
    assert clay.ns == 20
    np.testing.assert_allclose(s.materials[names.index("default")].kd, [0.8] * 3)

    # transforms: scale 2, then 90 degrees about z, then +10 in x
    tri = s.vertices[s.faces[0]]
    np.testing.assert_allclose(tri, [[10, 0, 0], [10, 2, 0], [8, 2, 0]], atol=1e-5)
    np.testing.assert_allclose(s.vertices[s.faces[3]], [[0, 7, 0], [1, 7, 0], [0, 8, 0]])
    assert s.normals is None and s.degenerate_faces == 0


def test_scene_normals_mixed_objects_get_flat_normals(tmp_path):
    write(tmp_path, "n.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n")
    write(tmp_path, "f.obj", "v 0 0 0\nv 0 1 0\nv 0 0 1\nv 0 1 1\nf 1 2 4 3\n")
    path = write(tmp_path, "s.toml", CAMERA + """
[[object]]
file = "n.obj"
rotate = [1, 0, 0, 90]
[[object]]
file = "f.obj"
scale = [2, 1, 1]
""")
    s = load_scene(path)
    assert s.normals is not None and s.normals.shape == s.vertices.shape
    # the vn was rotated with the object: +z about x by 90 degrees is -y
    np.testing.assert_allclose(s.normals[s.faces[0]], [[0, -1, 0]] * 3, atol=1e-6)
    # the quad of f.obj is flat, each triangle with its own 3 vertices: 3 + 6
    assert len(s.vertices) == 9
    np.testing.assert_allclose(np.abs(s.normals[s.faces[1:]].reshape(-1, 3)), [[1, 0, 0]] * 6)
    assert len(np.unique(s.faces[1:])) == 6


def test_scene_no_normals_anywhere(tmp_path):
    path = scene_file(tmp_path, minimal())
    s = load_scene(path)
    assert s.normals is None and s.name == "s"
    assert s.max_depth == 5 and s.grid == "auto" and s.spp == 1 and s.ray_tree == "list"


def test_scene_smooth(tmp_path):
    # a tent: two faces meeting at a ridge; smooth normals on the ridge point straight up
    obj = "v 0 0 0\nv 1 1 0\nv 2 0 0\nv 0 0 1\nv 1 1 1\nv 2 0 1\nf 1 4 2\nf 2 4 5\nf 2 6 3\nf 2 5 6\n"
    path = scene_file(tmp_path, minimal("smooth = true\n"), obj)
    s = load_scene(path)
    ridge = np.all(s.vertices == [1, 1, 0], axis=1) | np.all(s.vertices == [1, 1, 1], axis=1)
    np.testing.assert_allclose(s.normals[ridge], [[0, 1, 0]] * 2, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(s.normals, axis=1), 1, rtol=1e-6)
    n = smooth_normals(s.vertices, s.faces)
    np.testing.assert_allclose(n, s.normals)


def test_scene_overrides(tmp_path):
    path = scene_file(tmp_path, minimal(render="grid = 3\n"))
    s = load_scene(path, width=4, height=2, max_depth=0, grid=[2, 2, 2], spp=3, ray_tree="tree")
    assert (s.camera.width, s.camera.height, s.max_depth, s.grid, s.spp, s.ray_tree) == (4, 2, 0, (2, 2, 2), 3, "tree")
    s = load_scene(path, width=None)
    assert s.camera.width == 8 and s.grid == 3
    raises_at(lambda: load_scene(path, width=0), path, None, "width override")
    with pytest.raises(TypeError):
        load_scene(path, fov=10)


def test_scene_degenerate_faces_counted(tmp_path):
    path = scene_file(tmp_path, minimal(), TRI + "f 1 1 2\n")
    s = load_scene(path)
    assert s.num_triangles == 2 and s.degenerate_faces == 1


def test_scene_material_default_override_and_tree(tmp_path):
    write(tmp_path, "both.mtl", "newmtl both\nKs 0.5 0.5 0.5\nd 0.5\nillum 3\n")
    obj = "mtllib both.mtl\n" + TRI + "usemtl both\nf 1 2 3\n"
    body = minimal(render='ray_tree = "tree"\n') + "[materials.default]\nkd = 0.2\n"
    s = load_scene(scene_file(tmp_path, body, obj))
    byname = {m.name: m for m in s.materials}
    assert byname["both"].reflects and byname["both"].refracts
    np.testing.assert_allclose(byname["default"].kd, [0.2] * 3)


# ---------------------------------------------------------------------------------------------
# TOML scenes: errors

def test_scene_missing_toml(tmp_path):
    path = os.path.join(str(tmp_path), "absent.toml")
    raises_at(lambda: load_scene(path), path, None, "not found")


def test_scene_missing_obj(tmp_path):
    path = scene_file(tmp_path, minimal(obj_entry='file = "gone.obj"\n'))
    raises_at(lambda: load_scene(path), path, 8, "'gone.obj' not found")


def test_scene_missing_mtl(tmp_path):
    path = scene_file(tmp_path, minimal(), "# x\nmtllib gone.mtl\n" + TRI)
    raises_at(lambda: load_scene(path), os.path.join(str(tmp_path), "m.obj"), 2, "gone.mtl")


def test_scene_bad_mtl_reports_the_mtl_line(tmp_path):
    write(tmp_path, "bad.mtl", "newmtl a\nKd 1 1\n")
    path = scene_file(tmp_path, minimal(), "mtllib bad.mtl\n" + TRI)
    raises_at(lambda: load_scene(path), os.path.join(str(tmp_path), "bad.mtl"), 2, "'Kd' needs")


def test_scene_bad_obj_reports_the_obj_line(tmp_path):
    path = scene_file(tmp_path, minimal(), TRI + "f 1 2 9\n")
    raises_at(lambda: load_scene(path), os.path.join(str(tmp_path), "m.obj"), 5, "out of range")


def test_scene_unknown_usemtl(tmp_path):
    write(tmp_path, "a.mtl", "newmtl red\n")
    path = scene_file(tmp_path, minimal(), "mtllib a.mtl\n" + TRI + "usemtl red\nf 1 2 3\nusemtl blue\nf 1 2 3\n")
    raises_at(lambda: load_scene(path), os.path.join(str(tmp_path), "m.obj"), 8, "unknown material 'blue'")


def test_scene_usemtl_without_any_library(tmp_path):
    path = scene_file(tmp_path, minimal(), "usemtl stone\n" + TRI)
    raises_at(lambda: load_scene(path), os.path.join(str(tmp_path), "m.obj"), 1, "'stone'")


def test_scene_unknown_object_material(tmp_path):
    path = scene_file(tmp_path, minimal('material = "nope"\n'))
    raises_at(lambda: load_scene(path), path, 9, "unknown material 'nope'")


def test_scene_object_material_hides_unknown_usemtl(tmp_path):
    path = scene_file(tmp_path, minimal('material = "m"\n') + "[materials.m]\nkd = 0.5\n", "usemtl stone\n" + TRI)
    assert [m.name for m in load_scene(path).materials] == ["m"]


def test_scene_obj_without_faces(tmp_path):
    path = scene_file(tmp_path, minimal(), "v 0 0 0\n")
    raises_at(lambda: load_scene(path), path, 8, "no faces")


def test_scene_without_objects(tmp_path):
    path = scene_file(tmp_path, "[render]\nwidth = 8\n" + CAMERA)
    raises_at(lambda: load_scene(path), path, 5, "no [[object]]")


def test_scene_without_camera(tmp_path):
    path = scene_file(tmp_path, '[[object]]\nfile = "m.obj"\n')
    raises_at(lambda: load_scene(path), path, 2, "no [camera]")


@pytest.mark.parametrize("text, line, words", [
    ("[render]\nwidth = 8\nheight = \n", 3, ["TOML syntax", "Invalid value"]),
    ("[render]\nwidth = [1, 2\n", 2, ["TOML syntax", "end of the file"]),
    ("[render]\nwidth = 8\n[render]\n", 3, ["TOML syntax"]),
    ("a = 'unterminated\n", 1, ["TOML syntax"]),
])
def test_scene_toml_syntax(tmp_path, text, line, words):
    path = scene_file(tmp_path, text)
    raises_at(lambda: load_scene(path), path, line, *words)


@pytest.mark.parametrize("render, camera, extra, line, words", [
    ("widht = 3\n", CAMERA, "", 4, ["unknown key 'widht' in [render]"]),
    ("", CAMERA + "fovy = 3\n", "", 7, ["unknown key 'fovy' in [camera]"]),
    ("", CAMERA, "scal = 2\n", 9, ["unknown key 'scal' in [object]"]),
    ("", CAMERA, "[[light]]\nposition = [0, 0, 0]\npower = 1\n", 11, ["unknown key 'power'"]),
    ("", CAMERA, "[materials.m]\nkdd = 1\n", 10, ["unknown key 'kdd' in [materials.m]"]),
    ("spp = 2.0\n", CAMERA, "", 4, ["spp must be an integer"]),
    ("max_depth = true\n", CAMERA, "", 4, ["max_depth must be an integer"]),
    ("ray_tree = \"bush\"\n", CAMERA, "", 4, ["ray_tree"]),
    ("background = \"black\"\n", CAMERA, "", 4, ["render.background must be a list of 3"]),
    ("", "[camera]\neye = [0, 0]\ntarget = [0, 0, 0]\n", "", 5, ["camera.eye must be a list of 3"]),
    ("", "[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 'x']\n", "", 6, ["camera.target must be a number"]),
    ("", "[camera]\neye = [0, 0, 5]\n", "", 4, ["[camera] needs target"]),
    ("", CAMERA, "scale = [1, 2]\n", 9, ["object.scale must be a list of 3"]),
    ("", CAMERA, "rotate = [0, 0, 0, 30]\n", 9, ["rotate axis"]),
    ("", CAMERA, "scale = 0\n", 9, ["singular"]),
    ("", CAMERA, "scale = 3e38\ntranslate = [3e38, 0, 0]\n", 9, ["overflow"]),
    ("", CAMERA, "transform = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n", 9, ["4 rows of 4"]),
    ("", CAMERA, "transform = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]\n", 9, ["last row"]),
    ("", CAMERA, "translate = [1, 0, 0]\ntransform = [\n  [1, 0, 0, 0],\n]\n", 9, ["not both"]),
    ("", CAMERA, "smooth = 1\n", 9, ["smooth must be true or false"]),
    ("", CAMERA, "name = 3\n", 9, ["object.name must be a string"]),
    ("", CAMERA, "[materials.m]\nopacity = 2\n", 10, ["opacity must lie in [0, 1]"]),
    ("", CAMERA, "[materials.m]\nkd = [1, 2]\n", 10, ["materials.m.kd must be a list of 3"]),
    ("", CAMERA, "[materials]\nm = 3\n", 10, ["materials.m must be a table"]),
    ("", CAMERA, "[[light]]\nposition = [0, 0, 0]\nintensity = -1\n", 11, ["intensity must be >= 0"]),
    ("", CAMERA, "[[light]]\nposition = [0, 0, 0]\n", 9, ["[[light]] needs intensity"]),
])
def test_scene_keys_and_types(tmp_path, render, camera, extra, line, words):
    path = scene_file(tmp_path, minimal(extra, render=render, camera=camera))
    raises_at(lambda: load_scene(path), path, line, *words)


def test_scene_table_kinds(tmp_path):
    path = scene_file(tmp_path, CAMERA + "[object]\nfile = 'm.obj'\n")
    raises_at(lambda: load_scene(path), path, 4, "array of tables", "[[object]]")
    path = scene_file(tmp_path, "render = 3\n" + CAMERA)
    raises_at(lambda: load_scene(path), path, 1, "render must be a table")
    path = scene_file(tmp_path, "colour = 3\n" + CAMERA)
    raises_at(lambda: load_scene(path), path, 1, "unknown key 'colour' in the top level")


@pytest.mark.parametrize("camera, line, words", [
    ("[camera]\neye = [1, 2, 3]\ntarget = [1, 2, 3]\n", 5, ["eye equals target"]),
    ("[camera]\neye = [0, 5, 0]\ntarget = [0, 0, 0]\n", 4, ["parallel"]),
    ("[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\nup = [0, 0, 2]\n", 7, ["parallel"]),
    ("[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\nfov = 180\n", 7, ["fov"]),
])
def test_scene_bad_camera(tmp_path, camera, line, words):
    path = scene_file(tmp_path, minimal(camera=camera))
    raises_at(lambda: load_scene(path), path, line, *words)


@pytest.mark.parametrize("render, line, words", [
    ("width = 0\n", 2, ["width must be positive"]),
    ("height = -3\n", 2, ["height must be positive"]),
    ("spp = 0\n", 2, ["spp must be positive"]),
    ("max_depth = -1\n", 2, ["max_depth must be >= 0"]),
    ("grid = 0\n", 2, ["grid size must be positive"]),
    ("grid = [4, 0, 4]\n", 2, ["grid resolution must be positive"]),
    ("grid = [4, 4]\n", 2, ["[nx, ny, nz]"]),
    ("grid = { density = -1.0 }\n", 2, ["density must be a positive"]),
    ("grid = { cells = 3 }\n", 2, ["density"]),
    ("grid = \"fine\"\n", 2, ["grid must be"]),
])
def test_scene_bad_resolution_and_grid(tmp_path, render, line, words):
    path = scene_file(tmp_path, f"[render]\n{render}" + CAMERA + '[[object]]\nfile = "m.obj"\n')
    raises_at(lambda: load_scene(path), path, line, *words)


def test_scene_reflects_and_refracts_in_list_mode(tmp_path):
    mtl = write(tmp_path, "both.mtl", "# glass mirror\nnewmtl both\nKs 0.5 0.5 0.5\nd 0.5\nillum 3\n")
    path = scene_file(tmp_path, minimal(), "mtllib both.mtl\n" + TRI + "usemtl both\nf 1 2 3\n")
    raises_at(lambda: load_scene(path), mtl, 2, "both reflects and refracts", "ray_tree")
    path = scene_file(tmp_path, minimal('material = "m"\n') + "[materials.m]\nreflectivity = 0.5\nopacity = 0.5\n")
    raises_at(lambda: load_scene(path), path, 10, "both reflects and refracts")


@pytest.mark.parametrize("data, line", [
    (b"[render]\nwidth = 8\n\xff\xfe\n", 3),
    (b"\x00\x01binary", 1),
    (bytes(range(256)), 1),
])
def test_scene_binary_garbage(tmp_path, data, line):
    path = write(tmp_path, "bin.toml", data)
    raises_at(lambda: load_scene(path), path, line)


# ---------------------------------------------------------------------------------------------
# line ends, continuations, texture coordinate indices, messages

def test_obj_and_mtl_with_cr_only_line_ends(tmp_path):
    write(tmp_path, "m.mtl", "newmtl red\rKd 1 0 0\r")
    path = write(tmp_path, "cr.obj", "mtllib m.mtl\rusemtl red\rv 0 0 0\rv 1 0 0\rv 0 1 0\rf 1 2 3\r")
    m = read_obj(path)
    assert m.num_faces == 1 and m.face_material.tolist() == ["red"]
    np.testing.assert_array_equal(read_mtl(os.path.join(str(tmp_path), "m.mtl"))["red"].kd, [1, 0, 0])
    bad = write(tmp_path, "bad.obj", "v 0 0 0\rv 1 0 0\rv 0 1 0\rf 1 2 x\r")
    raises_at(lambda: read_obj(bad), bad, 4, "malformed face index 'x'")


def test_obj_backslash_continuations(tmp_path):
    path = write(tmp_path, "c.obj", "v 0 0 0\nv 1 \\\n  0 0\nv 0 1 0\nf 1 \\\n2 \\\n3\nf 1 2 x\n")
    # line numbers stay the file's: the bad face is on line 8
    raises_at(lambda: read_obj(path), path, 8, "malformed face index 'x'")
    ok = read_obj(write(tmp_path, "ok.obj", "v 0 0 0\nv 1 \\\n  0 0\nv 0 1 0\nf 1 \\\n2 \\\n3\n"))
    np.testing.assert_array_equal(ok.vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    assert ok.faces.tolist() == [[0, 1, 2]]
    mtl = write(tmp_path, "c.mtl", "newmtl a\nKd 1 \\\n 0.5 0\n")
    np.testing.assert_allclose(read_mtl(mtl)["a"].kd, [1, 0.5, 0])


@pytest.mark.parametrize("text, line, words", [
    (TRI.replace("f 1 2 3", "vt 0 0\nf 1/a 2/b 3/c"), 5, ["malformed texture coordinate index '1/a'"]),
    (TRI.replace("f 1 2 3", "vt 0 0\nf 1/1 2/2 3/1"), 5, ["texture coordinate index 2 is out of range",
                                                         "1 texture coordinate"]),
    (TRI.replace("f 1 2 3", "f 1/1/1/1 2 3"), 4, ["malformed face corner '1/1/1/1'"]),
    (TRI + "f 1 2 9\n", 5, ["the file has 3 vertices"]),
    ("v 0 0 0\nf 1 1 2\n", 2, ["the file has 1 vertex"]),
])
def test_obj_index_messages(tmp_path, text, line, words):
    path = write(tmp_path, "bad.obj", text)
    err = raises_at(lambda: read_obj(path), path, line, *words)
    assert "np." not in str(err)


def test_obj_texture_coordinates_accepted(tmp_path):
    path = write(tmp_path, "t.obj", TRI.replace("f 1 2 3", "vt 0 0\nvt 1 0\n  vt 0 1\nf 1/1 2/2 3/-1"))
    assert read_obj(path).faces.tolist() == [[0, 1, 2]]


def test_scene_camera_as_array_of_tables_names_its_line(tmp_path):
    path = scene_file(tmp_path, "[render]\nwidth = 8\n\n[[camera]]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n"
                                '[[object]]\nfile = "m.obj"\n')
    raises_at(lambda: load_scene(path), path, 4, "camera must be a table")


def test_scene_grid_auto_in_any_case(tmp_path):
    path = scene_file(tmp_path, minimal(render='grid = "AUTO"\n'))
    assert load_scene(path).grid == "auto"


# ---------------------------------------------------------------------------------------------
# colours: one rule everywhere, none negative

@pytest.mark.parametrize("text, line, key", [
    ("newmtl a\nKd -0.1 0 0\n", 2, "kd"),
    ("newmtl a\nKa 0 0 -1\n", 2, "ka"),
    ("newmtl a\n\nKs -0.5\n", 3, "ks"),
])
def test_mtl_negative_colours_refused(tmp_path, text, line, key):
    path = write(tmp_path, "neg.mtl", text)
    raises_at(lambda: read_mtl(path), path, line, key, ">= 0")


@pytest.mark.parametrize("render, extra, line, words", [
    ("background = [0, -1, 0]\n", "", 4, ["render.background must be >= 0"]),
    ("ambient = -0.2\n", "", 4, ["render.ambient must be >= 0"]),
    ("", "[materials.m]\nkd = [0.5, -0.5, 0.5]\n", 10, ["kd", ">= 0"]),
    ("", "[materials.m]\nks = -1\n", 10, ["ks", ">= 0"]),
    ("", "[materials.m]\nka = [0, 0, -0.1]\n", 10, ["ka", ">= 0"]),
])
def test_scene_negative_colours_refused(tmp_path, render, extra, line, words):
    path = scene_file(tmp_path, minimal(extra, render=render))
    raises_at(lambda: load_scene(path), path, line, *words)


@pytest.mark.parametrize("field", ["ka", "kd", "ks"])
def test_api_negative_colours_refused(field):
    from gridrt import Material
    with pytest.raises(SceneError, match=f"{field} must be >= 0"):
        Material(**{field: [0.1, -0.1, 0.1]})


@pytest.mark.parametrize("field", ["background", "ambient"])
def test_api_negative_scene_colours_refused(field):
    from gridrt import Camera, Scene
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    with pytest.raises(SceneError, match=f"{field} must be >= 0"):
        Scene(v, np.array([[0, 1, 2]]), [Material()], 0, Camera([0, 0, 3], [0, 0, 0]), **{field: -0.5})


def test_scene_lookup_and_settings_agree_with_load_scene():
    """find_scene takes a name in any case, with or without .toml; read_settings gives what
    load_scene would use, for every scene of the repository, without reading meshes."""
    from gridrt.sceneio import find_scene, read_settings, scene_files
    folder = os.path.join(os.path.dirname(DRAGON), os.pardir)
    assert find_scene("bunny", folder) == find_scene("Bunny.toml", folder) == os.path.join(folder, "Bunny.toml")
    with pytest.raises(FileNotFoundError, match=r"no scene 'Bunnie'.*\(have: .*Bunny"):
        find_scene("Bunnie", folder)
    paths = scene_files(folder)
    assert paths and all(p.endswith(".toml") for p in paths)
    for path in paths:
        s, scene = read_settings(path), load_scene(path)
        assert (s.name, s.width, s.height, s.max_depth, s.spp, s.ray_tree) == (
            scene.name, scene.camera.width, scene.camera.height, scene.max_depth, scene.spp, scene.ray_tree)
        assert s.grid == scene.grid
