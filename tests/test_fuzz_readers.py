"""Fuzzing the readers: whatever the bytes, the answer is a result or a SceneError, never another exception."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gridrt import Scene, SceneError
from gridrt.mesh import Mesh
from gridrt.sceneio import load_scene, read_mtl, read_obj

FUZZ = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

VALID_OBJ = b"""# cube corner\r
mtllib fuzz.mtl\r
o first \r
v 0 0 0\r
v 1 0 0\r
v 1 1 0\r
v 0 1 0\r
vn 0 0 1\r
vt 0 0\r
usemtl red\r
f 1//1 2//1 3//1\r
f 1 3 4\r
g second\r
o second\r
usemtl glass\r
f -4/1 -3/1 -2/1 -1/1\r
"""

VALID_MTL = b"""newmtl red
Ka 0.1
Kd 1 0 0
Ks 0.2 0.2 0.2
Ns 20
illum 2
newmtl glass
d 0.4
Ni 1.5
illum 7
map_Kd tex.png
"""

VALID_TOML = b"""name = "fuzz"
[render]
width = 16
height = 12
max_depth = 2
grid = { density = 2.0 }
spp = 1
ray_tree = "list"
background = [0.1, 0.1, 0.1]
ambient = 0.1
[camera]
eye = [0.5, 0.5, 3.0]
target = [0.5, 0.5, 0.0]
up = [0.0, 1.0, 0.0]
fov = 40.0
[[light]]
position = [1.0, 2.0, 3.0]
intensity = [2.0, 2.0, 2.0]
[[object]]
file = "fuzz.obj"
scale = 2.0
rotate = [0.0, 1.0, 0.0, 30.0]
translate = [0.0, 0.0, 0.0]
smooth = false
[[object]]
file = "fuzz.obj"
material = "clay"
transform = [[1, 0, 0, 1], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
[materials.clay]
kd = [0.7, 0.6, 0.5]
ns = 10.0
"""


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    for name, data in (("fuzz.obj", VALID_OBJ), ("fuzz.mtl", VALID_MTL), ("fuzz.toml", VALID_TOML)):
        (d / name).write_bytes(data)
    return d


def outcome(fn, kind):
    """Run a reader; it must return a kind or raise SceneError (naming a file). Returns either."""
    with warnings.catch_warnings():
        # an overflow warning in the readers would mean a value slipped through unchecked
        warnings.filterwarnings("error", module=r"gridrt\.(sceneio|obj|mtl|ply|mesh|meshio|textfile)")
        try:
            result = fn()
        except SceneError as e:
            assert e.path is not None, str(e)
            return e
    assert isinstance(result, kind), type(result)
    if isinstance(result, Scene):
        assert np.all(np.isfinite(result.vertices))
        for m in result.materials:
            assert all(np.all(np.isfinite(getattr(m, k))) for k in ("ka", "kd", "ks", "ns", "ior"))
    if isinstance(result, dict):
        for m in result.values():
            assert all(np.all(np.isfinite(getattr(m, k))) for k in ("ka", "kd", "ks", "ns", "ior"))
    return result


def test_valid_files_load(folder):
    s = load_scene(folder / "fuzz.toml")
    assert isinstance(s, Scene) and s.num_triangles == 8 and s.num_objects == 4
    assert s.normals is not None


# ---------------------------------------------------------------------------------------------
# random bytes

@FUZZ
@given(data=st.binary(max_size=400))
def test_random_bytes_obj(folder, data):
    path = folder / "rand.obj"
    path.write_bytes(data)
    outcome(lambda: read_obj(path), Mesh)


@FUZZ
@given(data=st.binary(max_size=400))
def test_random_bytes_mtl(folder, data):
    path = folder / "rand.mtl"
    path.write_bytes(data)
    outcome(lambda: read_mtl(path), dict)


@FUZZ
@given(data=st.binary(max_size=400))
def test_random_bytes_toml(folder, data):
    path = folder / "rand.toml"
    path.write_bytes(data)
    assert isinstance(outcome(lambda: load_scene(path), Scene), SceneError)


# ---------------------------------------------------------------------------------------------
# truncated and mutated valid files

def mutate(data: bytes, cut: int, pos: int, byte: int | None) -> bytes:
    data = data[:cut % (len(data) + 1)]
    if byte is not None and data:
        i = pos % len(data)
        data = data[:i] + bytes([byte]) + data[i + 1:]
    return data


edits = dict(cut=st.integers(0, 10_000), pos=st.integers(0, 10_000), byte=st.none() | st.integers(0, 255))


@FUZZ
@given(**edits)
def test_truncated_obj(folder, cut, pos, byte):
    path = folder / "cut.obj"
    path.write_bytes(mutate(VALID_OBJ, cut, pos, byte))
    outcome(lambda: read_obj(path), Mesh)


@FUZZ
@given(**edits)
def test_truncated_mtl(folder, cut, pos, byte):
    path = folder / "cut.mtl"
    path.write_bytes(mutate(VALID_MTL, cut, pos, byte))
    outcome(lambda: read_mtl(path), dict)


@FUZZ
@given(**edits)
def test_truncated_toml(folder, cut, pos, byte):
    path = folder / "cut.toml"
    path.write_bytes(mutate(VALID_TOML, cut, pos, byte))
    outcome(lambda: load_scene(path), Scene)


# ---------------------------------------------------------------------------------------------
# structured garbage: plausible statements with extreme values

numbers = st.sampled_from(["0", "1", "-1", "0.5", "1e308", "-1e308", "1e400", "-1e400", "1e-400", "nan",
                           "inf", "-inf", "3.4e38", "3.5e38", "x", "", "1,5", "0x10", "1_0", "+2", "--1"])
indices = st.sampled_from(["1", "2", "3", "-1", "-3", "0", "4", "-99", "99999999999999999999999",
                           "1/1", "1//1", "1/1/1", "1//", "//1", "1/2/3/4", "a", "1.5", "2//2", "3/x/1"])
obj_line = st.one_of(
    st.tuples(st.sampled_from(["v", "vn", "vt"]), st.lists(numbers, max_size=8)),
    st.tuples(st.just("f"), st.lists(indices, max_size=7)),
    st.tuples(st.sampled_from(["o", "g", "usemtl", "s", "l", "mtllib", "#", "bogus"]),
              st.lists(st.sampled_from(["a", "b", "fuzz.mtl", "none.mtl", "1"]), max_size=2)),
).map(lambda t: " ".join([t[0], *t[1]]))


@FUZZ
@given(lines=st.lists(obj_line, max_size=25), crlf=st.booleans())
def test_structured_obj(folder, lines, crlf):
    path = folder / "gen.obj"
    nl = "\r\n" if crlf else "\n"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n" + nl.join(lines) + nl)
    result = outcome(lambda: read_obj(path), Mesh)
    if isinstance(result, Mesh):
        assert result.faces.dtype == np.int32 and result.faces.shape[1] == 3
        assert len(result.faces) == 0 or 0 <= result.faces.min() <= result.faces.max() < len(result.vertices)
        assert np.all(np.isfinite(result.vertices))
        assert len(result.group_ids) == len(result.faces)
        if result.normals is not None:
            assert result.normals.shape == result.vertices.shape
            np.testing.assert_allclose(np.linalg.norm(result.normals, axis=1), 1, rtol=1e-5)


mtl_line = st.tuples(
    st.sampled_from(["newmtl", "Ka", "Kd", "Ks", "Ns", "Ni", "d", "Tr", "illum", "Kr", "refl", "map_Kd", "Pr"]),
    st.lists(numbers, max_size=4)).map(lambda t: " ".join([t[0], *t[1]]))


@FUZZ
@given(lines=st.lists(mtl_line, max_size=15))
def test_structured_mtl(folder, lines):
    path = folder / "gen.mtl"
    path.write_text("newmtl start\n" + "\n".join(lines) + "\n")
    outcome(lambda: read_mtl(path), dict)


toml_values = st.sampled_from([
    "0", "1", "-1", "16", "1.5", "1e308", "-1e308", "inf", "nan", "true", "\"auto\"", "\"tree\"", "\"x\"",
    "99999999999999999999999999999999", "[1, 2, 3]", "[0, 0, 0]", "[1e308, 1e308, 1e308]", "[1, 2]", "[]",
    "{ density = 1e308 }", "{ density = 0 }", "{ density = 99999999999999999999999999999999 }", "{ a = 1 }",
    "[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]",
    "[0, 1, 0, 1e308]", "\"fuzz.obj\"", "\"clay\"", "\"none.obj\"", "1979-05-27", "[1, \"a\", 3]",
])
toml_keys = st.sampled_from(["width", "height", "max_depth", "grid", "spp", "ray_tree", "background", "ambient",
                             "eye", "target", "up", "fov", "position", "intensity", "file", "name", "material",
                             "scale", "rotate", "translate", "transform", "smooth", "kd", "ns", "opacity",
                             "reflectivity", "ior", "bogus"])


@FUZZ
@given(edits=st.lists(st.tuples(toml_keys, toml_values), min_size=1, max_size=4))
def test_structured_toml(folder, edits):
    """The valid scene with some keys given extreme or wrong values (replaced where they are)."""
    lines = VALID_TOML.decode().split("\n")
    for key, value in edits:
        hits = [i for i, ln in enumerate(lines) if ln.split("=")[0].strip() == key]
        if hits:
            lines[hits[0]] = f"{key} = {value}"
        else:
            lines.insert(len(lines) - 4, f"{key} = {value}")  # into the last [[object]]
    path = folder / "gen.toml"
    path.write_text("\n".join(lines))
    outcome(lambda: load_scene(path), Scene)


@pytest.mark.parametrize("text", [
    "v 1e308 1e308 1e308\nv 0 0 0\nv 0 0 1\nf 1 2 3\n",
    "v 0 0 0\nv 0 0 0\nv 0 0 0\nf 1 2 3\n",
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nf " + " ".join(["1", "2", "3"] * 3000) + "\n",
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 " + "9" * 5000 + "\n",
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 0\nf 1//1 2//1 3//1\n",
])
def test_extreme_obj(tmp_path, text):
    path = tmp_path / "x.obj"
    path.write_text(text)
    outcome(lambda: read_obj(path), Mesh)
    scene = tmp_path / "x.toml"
    scene.write_text('[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n[[object]]\nfile = "x.obj"\n')
    outcome(lambda: load_scene(scene), Scene)
