"""Mesh readers by extension (gridrt.meshio): PLY beside OBJ, one neutral Mesh, no fall-through."""
import gzip
import os
import re

import numpy as np
import pytest

from gridrt import Renderer, SceneError
from gridrt.meshio import MESH_READERS, mesh_format, read_mesh
from gridrt.obj import read_obj
from gridrt.ply import read_ply
from gridrt.sceneio import load_scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BUNNY_TOML = os.path.join(ROOT, "scenes", "Bunny.toml")
BUNNY_OBJ = os.path.join(ROOT, "scenes", "meshes", "stanford-bunny.obj.gz")


@pytest.fixture(scope="module")
def bunny_ply(tmp_path_factory):
    """The Bunny's OBJ written as binary PLY by trimesh, and a copy of Bunny.toml naming it."""
    trimesh = pytest.importorskip("trimesh")
    mesh = read_obj(BUNNY_OBJ)
    folder = tmp_path_factory.mktemp("ply")
    ply = folder / "stanford-bunny.ply"
    ply.write_bytes(trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(file_type="ply"))
    text = open(BUNNY_TOML).read()
    toml, count = re.subn(r'file = "meshes/stanford-bunny\.obj\.gz"', 'file = "stanford-bunny.ply"', text)
    assert count == 1
    (folder / "Bunny.toml").write_text(toml)
    return ply, folder / "Bunny.toml"


def test_bunny_from_ply_reads_as_from_obj(bunny_ply):
    obj, ply = read_mesh(BUNNY_OBJ), read_mesh(bunny_ply[0])
    assert np.array_equal(ply.vertices, obj.vertices) and ply.vertices.dtype == np.float32
    assert np.array_equal(ply.faces, obj.faces) and ply.faces.dtype == np.int32
    assert ply.normals is None and ply.face_material is None and ply.group_names == ["stanford-bunny"]


def test_bunny_renders_the_same_from_ply_and_obj(bunny_ply):
    """The scene file may name a .ply where it named an .obj: the same image, bit for bit."""
    size = dict(width=64, height=64)
    from_obj, from_ply = load_scene(BUNNY_TOML, **size), load_scene(bunny_ply[1], **size)
    images = [Renderer(s, "cpu-ii", backend="llvm").render() for s in (from_obj, from_ply)]
    assert images[0].std() > 0  # the bunny is in the picture
    assert np.array_equal(images[0], images[1])


def write(path, data: bytes | str):
    path.write_bytes(data if isinstance(data, bytes) else data.encode())
    return str(path)


ASCII_PLY = """ply
format ascii 1.0
element vertex 4
property float x
property float y
property float z
property float nx
property float ny
property float nz
element face 1
property list uchar int vertex_indices
end_header
0 0 0 0 0 2
1 0 0 0 0 2
1 1 0 0 0 2
0 1 0 0 0 2
4 0 1 2 3
"""


def test_ascii_ply_quads_split_and_normals_kept(tmp_path):
    m = read_ply(write(tmp_path / "quad.ply", ASCII_PLY))
    assert m.faces.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert np.array_equal(m.normals, np.tile(np.float32([0, 0, 1]), (4, 1)))  # unit length
    assert m.group_ids.tolist() == [0, 0] and m.group_names == ["quad"]
    packed = read_mesh(write(tmp_path / "quad.ply.gz", gzip.compress(ASCII_PLY.encode())))
    assert np.array_equal(packed.vertices, m.vertices) and np.array_equal(packed.faces, m.faces)


@pytest.mark.parametrize("text, words", [
    (ASCII_PLY.replace("4 0 1 2 3", "3 0 1 9"), "index 9 out of range"),
    (ASCII_PLY.replace("1 1 0 0 0 2", "1 nan 0 0 0 2"), "not finite"),
    ("ply\nformat ascii 1.0\nelement vertex oops\nend_header\n", "malformed PLY"),
])
def test_bad_ply_names_the_file(tmp_path, text, words):
    path = write(tmp_path / "bad.ply", text)
    with pytest.raises(SceneError, match=words) as e:
        read_ply(path)
    assert e.value.path == path


def test_registry_decides_the_reader_and_nothing_falls_through(tmp_path):
    assert set(MESH_READERS) == {".obj", ".ply"}
    assert mesh_format("a/B.OBJ.gz") == ".obj" and mesh_format("b.ply") == ".ply"
    assert mesh_format("c.stl") is None and mesh_format("obj") is None
    stl = write(tmp_path / "m.stl", "solid m\nendsolid m\n")
    with pytest.raises(SceneError, match=r"unknown mesh format of 'm.stl': gridrt reads \.obj, \.ply") as e:
        read_mesh(stl)
    assert e.value.path == stl
    scene = tmp_path / "s.toml"
    scene.write_text('[camera]\neye = [0, 0, 1]\ntarget = [0, 0, 0]\n\n[[object]]\nfile = "m.stl"\n')
    with pytest.raises(SceneError, match="unknown mesh format") as e:
        load_scene(scene)
    assert (e.value.path, e.value.line) == (str(scene), 6)
