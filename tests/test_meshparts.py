"""The harness's own scene-file readers (harness.mtl, harness.meshparts) against gridrt's and Mitsuba's.

Each scene's mesh file, split into per-material OBJs and loaded by Mitsuba's ``obj`` plugin, must
give gridrt's triangles (corners bit for bit, normals to float rounding) with gridrt's materials;
the MTL reader must give gridrt's materials for every library of scenes/ and for the key mapping
rules of docs/scene-format.md.
"""
from __future__ import annotations

import os
import tomllib

import numpy as np
import pytest

import gridrt  # noqa: F401  (before mitsuba)
from gridrt.mtl import read_mtl as gridrt_read_mtl
from gridrt.obj import read_obj
from gridrt.sceneio import load_scene
from harness import meshparts
from harness.mtl import DEFAULT_MATERIAL, MtlMaterial, read_mtl
from harness.scenes import SCENES

mi = pytest.importorskip("mitsuba")
from tests.mitsuba_files import PATHS, mesh_cache  # noqa: E402,F401  (mesh_cache: autouse)


def _mitsuba_triangles(part):
    """(corners (F, 3, 3), corner normals (F, 3, 3) or None) of a part as Mitsuba loads it."""
    params = mi.traverse(mi.load_dict(part.mitsuba_dict()))
    v = np.array(params["vertex_positions"]).reshape(-1, 3)
    f = np.array(params["faces"]).reshape(-1, 3)
    n = np.array(params["vertex_normals"]).reshape(-1, 3)[f] if part.has_normals else None
    return v[f], n


def _assert_part_is(part, mesh, normal_tol: float):
    """The part as Mitsuba loads it has ``mesh``'s triangles ``part.triangles`` (a gridrt Scene or
    Mesh): corners bit for bit, normals to ``normal_tol``; a part without normals loads with face
    normals."""
    corners, normals = _mitsuba_triangles(part)
    assert np.array_equal(corners, mesh.vertices[mesh.faces[part.triangles]])
    if part.has_normals:
        assert np.abs(normals - mesh.normals[mesh.faces[part.triangles]]).max() < normal_tol
    else:
        assert part.mitsuba_dict()["face_normals"] is True


def _same_material(a: MtlMaterial, g) -> bool:
    return (all(np.array_equal(np.float32(getattr(a, k)), getattr(g, k).astype(np.float32)) for k in ("ka", "kd", "ks"))
            and all(np.float32(getattr(a, k)) == np.float32(getattr(g, k))
                    for k in ("ns", "reflectivity", "opacity", "ior")))


@pytest.mark.parametrize("path", PATHS, ids=lambda p: os.path.basename(p)[:-5])
def test_parts_give_gridrts_triangles_normals_and_materials(path):
    scene = load_scene(path)
    with open(path, "rb") as fh:
        objects = tomllib.load(fh)["object"]
    assert len(objects) == 1  # the scenes of scenes/ have one mesh file each
    mesh = meshparts.split_mesh(os.path.join(SCENES, objects[0]["file"]))
    assert mesh.num_triangles == scene.num_triangles
    seen = np.concatenate([p.triangles for p in mesh.parts])
    assert np.array_equal(np.sort(seen), np.arange(scene.num_triangles))  # each triangle once
    for part in mesh.parts:
        _assert_part_is(part, scene, 2e-7)
        assert part.has_normals or scene.normals is None
        names = {scene.materials[k].name for k in np.unique(scene.material_ids[part.triangles])}
        assert names == {objects[0].get("material", part.material)}


def test_polygons_negative_indices_and_faces_without_normals(tmp_path):
    (tmp_path / "m.mtl").write_text("newmtl a\nKd 1 0 0\nnewmtl b\nKd 0 1 0\n")
    (tmp_path / "m.obj").write_text(
        "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 1\nvn 0 0.6 0.8\n"
        "f 1 2 3\n"                       # no usemtl, no normals
        "usemtl a\nf 1//1 2//1 3//2 4//2\n"  # a quad with normals
        "usemtl b\nf -4 -3 -2 -1 # a comment\n"
        "usemtl a\nf 4 3 1\n"             # material a again, without normals
        "f -4//-2 -2//-1 -1//-1\n")
    mesh = meshparts.split_mesh(tmp_path / "m.obj")
    assert mesh.mtllibs == (str(tmp_path / "m.mtl"),)
    assert [(p.material, p.has_normals) for p in mesh.parts] == [(None, False), ("a", True), ("b", False),
                                                                  ("a", False)]
    assert [p.triangles.tolist() for p in mesh.parts] == [[0], [1, 2, 6], [3, 4], [5]]
    ref = read_obj(tmp_path / "m.obj")
    for part in mesh.parts:
        _assert_part_is(part, ref, 1e-7)


def test_parts_are_cached_by_the_source_bytes(tmp_path):
    src = tmp_path / "t.obj"
    src.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    first = meshparts.split_mesh(src)
    stamp = os.stat(first.parts[0].path).st_mtime_ns
    again = meshparts.split_mesh(src)
    assert again.parts[0].path == first.parts[0].path and os.stat(again.parts[0].path).st_mtime_ns == stamp
    assert os.path.commonpath([first.parts[0].path, meshparts.cache_dir()]) == meshparts.cache_dir()
    src.write_text("v 0 0 0\nv 2 0 0\nv 0 1 0\nf 1 2 3\n")
    changed = meshparts.split_mesh(src)
    assert os.path.dirname(changed.parts[0].path) != os.path.dirname(first.parts[0].path)
    corners, _ = _mitsuba_triangles(changed.parts[0])
    assert corners[0, 1, 0] == 2.0


def test_mtl_reader_agrees_with_gridrts_on_every_scene_library():
    libs = sorted({os.path.join(r, f) for r, _, fs in os.walk(SCENES) for f in fs if f.endswith(".mtl")})
    assert libs
    for lib in libs:
        ours, theirs = read_mtl(lib), gridrt_read_mtl(lib)
        assert list(ours) == list(theirs), lib
        for name in ours:
            assert _same_material(ours[name], theirs[name]), (lib, name)


def test_mtl_key_mapping(tmp_path):
    p = tmp_path / "k.mtl"
    p.write_text(
        "# comment\nnewmtl mirror\nillum 3\nKS 0.2 0.5 0.3\n"          # reflectivity max(Ks), Ks after illum
        "newmtl glass\nKr 0.9 0.9 0.9\nillum 4\nd 0.2\nTr 0.3\nNi 1.5\n"  # illum 4: no mirror; Tr later wins
        "newmtl kr\nillum 3\nKs 1\nKr 0.1 0.4 0.2\nrefl -type sphere map.png\n"
        "newmtl grey\nkd 0.5\nNs 30 \\\n\n"                             # continuation line
        "newmtl grey\nKa 0.25\n")                                       # a later newmtl replaces
    lib = read_mtl(p)
    assert lib["mirror"].reflectivity == 0.5 and lib["mirror"].ks == (0.2, 0.5, 0.3)
    assert lib["glass"].reflectivity == 0.0 and lib["glass"].opacity == pytest.approx(0.7) and lib["glass"].ior == 1.5
    assert lib["kr"].reflectivity == 0.4
    assert lib["grey"] == MtlMaterial(name="grey", ka=(0.25,) * 3)
    theirs = gridrt_read_mtl(p)
    assert all(_same_material(lib[n], theirs[n]) for n in lib)
    assert DEFAULT_MATERIAL.kd == (0.8, 0.8, 0.8) and DEFAULT_MATERIAL.ns == 1.0
    with pytest.raises(ValueError, match=r"bad\.mtl:2: 'Kd' before any newmtl"):
        (tmp_path / "bad.mtl").write_text("\nKd 1 1 1\n")
        read_mtl(tmp_path / "bad.mtl")
