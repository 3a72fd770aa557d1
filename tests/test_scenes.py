"""The scene files in scenes/ against the paper's numbers, and the generator that writes them.

Counts are checked twice: by a small independent reading of the files here (objects = OBJ `o`
groups, triangles after fan triangulation, docs/scene-format.md), and through
gridrt.sceneio.load_scene, which is what the renderer sees.
"""
from __future__ import annotations

import functools
import gzip
import hashlib
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from harness import paper

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"
MESHES = SCENES / "meshes"
SOURCES = ROOT.parent / "shared" / "meshes" / "SOURCES.md"   # the originals, where present

PAPER_SCENES = paper.scene_names()
EXTRA_SCENES = ["stress_teapot_stadium", "stress_thin", "stress_million", "tree_glass"]
MILLION = "stress_million"


# -- an independent reading of the files ---------------------------------------------------------

def _lines(path: Path):
    opener = gzip.open if path.name.endswith(".gz") else open
    with opener(path, "rt", encoding="utf-8") as fh:
        yield from fh


def _read_mtl(path: Path) -> dict[str, dict]:
    """name -> {'kr', 'd'}: only what decides reflection and refraction (docs/scene-format.md)."""
    mats, cur = {}, None
    for line in _lines(path):
        t = line.split()
        if not t:
            continue
        if t[0] == "newmtl":
            cur = mats.setdefault(t[1], {"kr": None, "d": 1.0, "illum": 2, "ks": 0.0})
        elif cur is None:
            continue
        elif t[0] == "d":
            cur["d"] = float(t[1])
        elif t[0] == "Tr":
            cur["d"] = 1.0 - float(t[1])
        elif t[0] in ("Kr", "Pr", "refl"):
            cur["kr"] = max(map(float, t[1:]))
        elif t[0] == "Ks":
            cur["ks"] = max(map(float, t[1:]))
        elif t[0] == "illum":
            cur["illum"] = int(t[1])
    return {name: {"kr": _reflectivity(m), "d": m["d"]} for name, m in mats.items()}


def _reflectivity(m: dict) -> float:
    if m["illum"] in (4, 6, 7):          # refractive illumination models do not mirror
        return 0.0
    if m["kr"] is not None:
        return m["kr"]
    return m["ks"] if m["illum"] in (3, 5) else 0.0


def _read_obj(path: Path) -> dict:
    """Objects (groups with faces), triangles, and the MTL materials the faces use."""
    o_groups, g_groups, tris, used, libs = {}, {}, 0, set(), {}
    o_cur = g_cur = None
    mat = None
    for line in _lines(path):
        t = line.split()
        if not t:
            continue
        key = t[0]
        if key == "f":
            tris += len(t) - 3
            o_groups[o_cur] = True
            g_groups[g_cur] = True
            used.add(mat)
        elif key == "o":
            o_cur = (line, len(o_groups))      # every `o` line starts a new object
            o_groups.setdefault(o_cur, False)
        elif key == "g":
            g_cur = (line, len(g_groups))
            g_groups.setdefault(g_cur, False)
        elif key == "usemtl":
            mat = t[1]
        elif key == "mtllib":
            for lib in t[1:]:
                libs |= _read_mtl(path.parent / lib)
    has_o = any(k is not None for k in o_groups)
    groups = o_groups if has_o else g_groups
    objects = sum(1 for has_faces in groups.values() if has_faces)
    return {"objects": objects, "triangles": tris, "materials": {m: libs.get(m) for m in used if m}}


@functools.lru_cache(maxsize=None)       # the million scene is read once
def _read_scene(name: str) -> dict:
    path = SCENES / f"{name}.toml"
    with open(path, "rb") as fh:
        cfg = tomllib.load(fh)
    render = cfg["render"]
    out = {"objects": 0, "triangles": 0, "lights": len(cfg.get("light", [])),
           "width": render["width"], "height": render["height"], "grid": render.get("grid", "auto"),
           "ray_tree": render.get("ray_tree", "list"), "materials": {}}
    toml_mats = cfg.get("materials", {})
    for obj in cfg["object"]:
        got = _read_obj(path.parent / obj["file"])
        out["objects"] += got["objects"]
        out["triangles"] += got["triangles"]
        if "material" in obj:
            got["materials"] = {obj["material"]: None}
        for m, props in got["materials"].items():
            props = dict(props or {"kr": 0.0, "d": 1.0})
            over = toml_mats.get(m, {})
            props["kr"] = over.get("reflectivity", props["kr"])
            props["d"] = over.get("opacity", props["d"])
            out["materials"][m] = props
    return out


# -- the paper's numbers -------------------------------------------------------------------------

def test_paper_tables_agree_with_each_other():
    vii = {r["scene"]: r for r in paper.table("VII")}
    for row in paper.table("VIII"):
        assert row["rt_gpu_ii_fps"] == vii[row["scene"]]["2x2x2"]
        assert row["optimal_grid"] == 2
    for row in vii.values():        # Table VII's best column is 2x2x2 for every Pri scene
        fps = {k: v for k, v in row.items() if k != "scene"}
        assert max(fps, key=fps.get) == "2x2x2"
    for row in paper.table("XII"):
        assert row["acceleration"] == pytest.approx(row["gpu_fps"] / row["cpu_fps"], abs=0.005)
    for name in ("IX", "X", "XI"):  # "the optimal grid size ... is the same regardless of the platform"
        rows = paper.table(name)
        for model, best in (("dragon", 92), ("buddha", 92), ("alexandra", 6)):
            top = max(rows, key=lambda r: r[f"{model}_fps"])
            assert top[f"{model}_grid"] == best, (name, model)


def test_paper_loader_names_and_best_grids():
    assert paper.table("Table XII") == paper.table("xii") == paper.table(12)
    assert len(paper.table("XI")) == 6 and "caption" in paper.load()["tables"]["XI"]
    data = paper.load()
    assert {r["scene"]: r["grid"] for r in paper.table("XII")} == \
        {k: data["best_grid"][k] for k in ("Dist_I", "Dist_II", "Dist_III", "Bunny")}
    bunny = paper.scene("Bunny")
    assert (bunny["triangles"], bunny["shipped_triangles"]) == (69698, 69451)
    with pytest.raises(KeyError):
        paper.table("XIII")


# -- the scene files -----------------------------------------------------------------------------

@pytest.mark.parametrize("name", PAPER_SCENES)
def test_paper_scene_files_have_the_paper_counts(name):
    want = paper.scene(name)
    got = _read_scene(name)
    assert (got["objects"], got["lights"], got["triangles"]) == \
        (want["objects"], want["lights"], want["shipped_triangles"])
    assert (got["width"], got["height"]) == (want["width"], want["height"])
    assert got["grid"] == want["grid"]


def _load(name):
    sceneio = pytest.importorskip("gridrt.sceneio", reason="gridrt.sceneio (the scene reader) is not there yet")
    return sceneio.load_scene(SCENES / f"{name}.toml")


@pytest.mark.parametrize("name", PAPER_SCENES)
def test_paper_scenes_load_with_the_paper_counts(name):
    want = paper.scene(name)
    s = _load(name)
    assert (s.num_objects, s.num_lights, s.num_triangles) == \
        (want["objects"], want["lights"], want["shipped_triangles"])
    assert (s.camera.width, s.camera.height) == (want["width"], want["height"])
    assert s.grid == want["grid"]
    assert s.max_depth == 5 and s.ray_tree == "list"
    assert s.degenerate_faces == 0


@pytest.mark.parametrize("name", [n for n in EXTRA_SCENES if n != MILLION])
def test_extra_scenes_load(name):
    s = _load(name)
    assert (s.camera.width, s.camera.height) == (640, 480)
    assert s.degenerate_faces == 0
    raw = _read_scene(name)
    assert (s.num_objects, s.num_lights, s.num_triangles) == (raw["objects"], raw["lights"], raw["triangles"])


def test_stress_teapot_stadium_is_a_small_dense_object_in_a_huge_enclosure():
    s = _load("stress_teapot_stadium")
    lo, hi = s.bounds()
    knot = s.object_names.index("knot")
    kv = s.vertices[s.faces[s.object_ids == knot]].reshape(-1, 3)
    ratio = (hi - lo).max() / (kv.max(0) - kv.min(0)).max()
    assert 800 < ratio < 1200
    assert 4000 <= int((s.object_ids == knot).sum()) <= 6000


def test_stress_million_has_about_a_million_triangles():
    got = _read_scene(MILLION)
    assert got["triangles"] == 2 * 708 * 708
    assert (got["objects"], got["lights"]) == (1, 1)
    assert (SCENES / MILLION / f"{MILLION}.obj.gz").stat().st_size < 12 * 2**20


@pytest.mark.parametrize("name", PAPER_SCENES + EXTRA_SCENES)
def test_list_mode_materials_do_not_both_reflect_and_refract(name):
    got = _read_scene(name)
    both = [m for m, p in got["materials"].items() if p["kr"] > 0 and p["d"] < 1]
    if got["ray_tree"] == "list":
        assert not both, f"{name}: {both} reflect and refract; the paper's ray list cannot follow both"
    else:
        assert both, f"{name} asks for the ray tree but no material needs it"


def test_tree_glass_needs_the_ray_tree():
    s = _load("tree_glass")
    assert s.ray_tree == "tree"
    assert any(m.reflects and m.refracts for m in s.used_materials())
    assert s.features()["reflection"] and s.features()["refraction"]


def test_paper_scenes_use_the_papers_materials():
    """Reflective and transparent objects as in the paper's figures, on diffuse surfaces."""
    for name in ("Dist_I", "Dist_II", "Dist_III"):
        s = _load(name)
        used = s.used_materials()
        assert any(0.5 <= m.reflectivity <= 0.8 for m in used)
        assert any(0.3 <= m.opacity <= 0.5 and 1.3 <= m.ior <= 1.5 for m in used)
        floor = s.object_names.index("floor")
        assert all(not s.materials[i].reflects and not s.materials[i].refracts
                   for i in set(s.material_ids[s.object_ids == floor].tolist()))


# -- the generator -------------------------------------------------------------------------------

def _generated_files(out: Path) -> set[str]:
    return {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}


def _committed_files() -> set[str]:
    skip = {"generate.py"}
    return {p.relative_to(SCENES).as_posix() for p in SCENES.rglob("*")
            if p.is_file() and p.name not in skip and "meshes" not in p.relative_to(SCENES).parts
            and "__pycache__" not in p.parts}


def _same(a: Path, b: Path) -> bool:
    # gzip streams are compared by content: zlib builds may encode the same text differently
    if a.name.endswith(".gz"):
        return gzip.decompress(a.read_bytes()) == gzip.decompress(b.read_bytes())
    return a.read_bytes() == b.read_bytes()


def _generator():
    """scenes/generate.py as a module (scenes/ is not a package)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("scenes_generate", SCENES / "generate.py")
    gen = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = gen          # dataclasses look their module up while it runs
    try:
        spec.loader.exec_module(gen)
    finally:
        del sys.modules[spec.name]
    return gen


def _generate(out: Path, *only: str):
    cmd = [sys.executable, str(SCENES / "generate.py"), "--out", str(out)]
    if only:
        cmd += ["--only", *only]
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)


def test_generator_reproduces_the_committed_files(tmp_path):
    names = [k for k in _generator().SCENES if k != MILLION]
    _generate(tmp_path, *names)
    made = _generated_files(tmp_path)
    committed = {f for f in _committed_files() if not f.startswith(f"{MILLION}")}
    assert made == committed, "generated and committed scene files differ in name"
    for rel in sorted(made):
        assert _same(tmp_path / rel, SCENES / rel), f"{rel} differs from the generator's output"
    _generate(tmp_path, *names)                          # a second run leaves everything as it was
    assert all(_same(tmp_path / rel, SCENES / rel) for rel in made)


@pytest.mark.slow
def test_generator_reproduces_the_million_scene(tmp_path):
    _generate(tmp_path, MILLION)
    made = _generated_files(tmp_path)
    assert made == {f for f in _committed_files() if f.startswith(MILLION)}
    for rel in made:
        assert _same(tmp_path / rel, SCENES / rel), rel


# -- the shipped Stanford meshes -----------------------------------------------------------------

def _sha256_by_file(md: Path) -> dict[str, str]:
    """'## name' headings followed by a 'sha256 `hex`' line, as in CREDITS.md and SOURCES.md."""
    out, name = {}, None
    for line in md.read_text(encoding="utf-8").splitlines():
        if line.startswith("## "):
            name = line[3:].strip().removesuffix(".gz")
        m = re.search(r"sha256 `([0-9a-f]{64})`", line)
        if m and name:
            out[name] = m.group(1)
    return out


def test_shipped_meshes_decompress_to_the_recorded_originals():
    credits = _sha256_by_file(MESHES / "CREDITS.md")
    assert set(credits) == {"stanford-bunny.obj", "dragon.obj", "buddha.obj"}
    if SOURCES.exists():
        assert _sha256_by_file(SOURCES) == credits
    for name, digest in credits.items():
        data = gzip.decompress((MESHES / f"{name}.gz").read_bytes())
        assert hashlib.sha256(data).hexdigest() == digest, name
