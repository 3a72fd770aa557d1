"""Bad input everywhere a user can give it: a clear error naming what is wrong, never a traceback.

The command line exits with status 2 and one line on stderr; the API raises ValueError (or its
subclasses SceneError and GridError) or BackendError; random arrays of wrong shapes and dtypes
(hypothesis) never reach Dr.Jit. Writers must replace files whole. The scene file readers are
fuzzed in tests/test_fuzz_readers.py.
"""
from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as hs
from hypothesis.extra import numpy as hnp

import gridrt
from gridrt import BackendError, Camera, Material, Scene, SceneError
from gridrt.backend import has_cuda
from gridrt.cli import main as cli
from gridrt.grid import GridError

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(REPO, "scenes", "Pri_I.toml")
CLEAR = (ValueError, BackendError)   # SceneError and GridError are ValueErrors

V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
F = np.array([[0, 1, 2], [0, 1, 3]], np.int32)
O = np.array([[0.2, 0.2, 1.0]], np.float32)
D = np.array([[0.0, 0.0, -1.0]], np.float32)


def small_scene(**kw) -> Scene:
    return Scene(V, F, [Material()], 0, Camera([0.3, 0.3, 3], [0.3, 0.3, 0], width=8, height=6), **kw)


# -- command line ----------------------------------------------------------------------------------

def _run_cli(capsys, argv):
    rc = cli(argv)
    err = capsys.readouterr().err
    return rc, err


CLI_CASES = {
    "grid zero": (["--grid", "0"], "--grid"),
    "grid word": (["--grid", "abc"], "--grid"),
    "grid two sizes": (["--grid", "1,2"], "--grid"),
    "grid too fine": (["--grid", "100000"], "cells"),
    "spp zero": (["--spp", "0"], "--spp"),
    "spp word": (["--spp", "x"], "--spp"),
    "spp fraction": (["--spp", "1.5"], "--spp"),
    "spp too many rays": (["--spp", "70000"], "rays"),
    "variant": (["--variant", "nope"], "--variant"),
    "backend": (["--backend", "metal"], "--backend"),
    "width zero": (["--width", "0"], "--width"),
    "image too large": (["--width", "70000", "--height", "70000"], "rays"),
    "frames": (["--frames", "-1"], "--frames"),
}


def _one_line(err: str):
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("case", list(CLI_CASES))
def test_cli_bad_flags(capsys, tmp_path, case):
    flags, word = CLI_CASES[case]
    rc, err = _run_cli(capsys, ["render", SCENE, "-o", str(tmp_path / "x.png"), *flags])
    assert rc == 2
    assert word in _one_line(err)
    assert not (tmp_path / "x.png").exists()


def test_cli_bad_files(capsys, tmp_path):
    out = str(tmp_path / "x.png")
    for argv, word in (
            (["render", str(tmp_path / "missing.toml"), "-o", out], "not found"),
            (["render", str(tmp_path), "-o", out], "directory"),
            (["render", SCENE, "-o", str(tmp_path / "x.bmpx")], ".png"),
            (["render", SCENE], "--output"),
            (["info", str(tmp_path / "missing.toml")], "not found"),
            (["frobnicate"], "frobnicate"),
            ([], "command")):
        rc, err = _run_cli(capsys, argv)
        assert rc == 2, argv
        assert word in _one_line(err), argv


def test_cli_unwritable_output(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    rc, err = _run_cli(capsys, ["render", SCENE, "-o", str(blocker / "x.png"), "--width", "4", "--height", "3",
                                "--backend", "llvm"])
    assert rc == 2
    assert "x.png" in _one_line(err)
    assert blocker.read_text() == "not a directory"


@pytest.mark.skipif(has_cuda(), reason="a CUDA GPU is present")
def test_cli_cuda_without_gpu(capsys, tmp_path):
    rc, err = _run_cli(capsys, ["render", SCENE, "-o", str(tmp_path / "x.png"), "--backend", "cuda"])
    assert rc == 2
    assert "cuda" in _one_line(err)


# -- Renderer --------------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, error, word", [
    ({"variant": "nope"}, ValueError, "variant"),
    ({"variant": 3}, ValueError, "variant"),
    ({"spp": 0}, ValueError, "spp"),
    ({"spp": -1}, ValueError, "spp"),
    ({"spp": 1.5}, ValueError, "spp"),
    ({"spp": "2"}, ValueError, "spp"),
    ({"spp": True}, ValueError, "spp"),
    ({"spp": 100000}, ValueError, "rays"),
    ({"grid": 0}, GridError, "grid"),
    ({"grid": "fine"}, GridError, "grid"),
    ({"backend": "metal"}, BackendError, "metal"),
    ({"variant": "cpu-ii", "backend": "cuda"}, BackendError, "cpu-ii"),
])
def test_renderer_bad_arguments(kwargs, error, word):
    kwargs = {"backend": "llvm", **kwargs}
    with pytest.raises(error, match=word):
        gridrt.Renderer(small_scene(), **kwargs)


@pytest.mark.parametrize("scene", [None, "scene.toml", 3])
def test_renderer_needs_a_scene(scene):
    with pytest.raises(ValueError, match="Scene"):
        gridrt.Renderer(scene, backend="llvm")


# -- gridrt.intersect ------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, word", [
    ({"mode": "closest"}, "mode"),
    ({"mode": None}, "mode"),
    ({"intersector": "embree"}, "intersector"),
    ({"intersector": ["moller"]}, "intersector"),
    ({"precision": "fp8"}, "precision"),
    ({"mode": "all", "max_hits": 0}, "max_hits"),
    ({"mode": "all", "max_hits": -3}, "max_hits"),
    ({"mode": "all", "max_hits": 2.5}, "max_hits"),
    ({"mode": "all", "max_hits": "4"}, "max_hits"),
    ({"mode": "all", "max_hits": True}, "max_hits"),
    ({"mode": "all", "max_hits": 10**12}, "max_hits"),
    ({"tmin": None}, "tmin"),
    ({"tmin": "0"}, "tmin"),
    ({"tmin": np.zeros(2)}, "tmin"),        # per-ray bounds are (R,): here R = 1
    ({"tmin": np.zeros((1, 1))}, "tmin"),
    ({"tmin": np.array(["0"])}, "tmin"),
    ({"tmax": [1.0, 2.0]}, "tmax"),
    ({"normals": 1}, "normals"),
    ({"mode": "any", "points": True}, "points"),
    ({"grid": "fine"}, "grid"),
    ({"grid": 0}, "grid"),
    ({"grid": (2, 2)}, "grid"),
])
def test_intersect_bad_arguments(kwargs, word):
    kwargs = {"backend": "llvm", **kwargs}
    with pytest.raises(ValueError, match=word):
        gridrt.intersect((V, F), O, D, **kwargs)


def test_intersect_bad_backend_and_storage():
    with pytest.raises(BackendError, match="metal"):
        gridrt.intersect((V, F), O, D, backend="metal")
    with pytest.raises(ValueError, match="storage"):
        gridrt.HitQuery((V, F), backend="llvm", storage="tex")


@pytest.mark.parametrize("geometry, word", [
    (None, "Scene"),
    ("mesh.obj", "Scene"),
    ((V, F, F), "Scene"),
    ((V[:, :2], F), "vertices"),
    ((V.astype(str), F), "vertices"),
    ((V * np.nan, F), "finite"),
    ((V.astype(np.float64) * 1e300, F), "float32"),
    ((V, F.astype(float)), "faces"),
    ((V, F + 10), "faces"),
    ((V, F[:0]), "faces"),
    (([[0, 0, 0], [1, 0]], F), "vertices"),
])
def test_intersect_bad_geometry(geometry, word):
    with pytest.raises(ValueError, match=word):
        gridrt.intersect(geometry, O, D, backend="llvm")


def test_intersect_empty_and_invalid_rays_are_fine():
    h = gridrt.intersect((V, F), np.zeros((0, 3)), np.zeros((0, 3)), mode="all", max_hits=3, backend="llvm")
    assert h.t.shape == (0, 3) and h.count.shape == (0,)
    o = np.array([[np.nan, 0, 1], [0.2, 0.2, 1], [0.2, 0.2, 1]], np.float32)
    d = np.array([[0, 0, -1], [np.inf, 0, -1], [0, 0, 0]], np.float32)
    h = gridrt.intersect((V, F), o, d, backend="llvm")
    assert not h.hit.any()
    h = gridrt.intersect((V, F), O, D, tmin=2.0, tmax=1.0, backend="llvm")
    assert not h.hit.any()


# -- random arrays (hypothesis) --------------------------------------------------------------------

DTYPES = [np.float16, np.float32, np.float64, np.int8, np.int32, np.uint64, np.bool_, np.complex64,
          np.dtype("U2"), np.dtype("datetime64[s]")]


def arrays(max_dims=3):
    shapes = hs.one_of(hnp.array_shapes(min_dims=0, max_dims=max_dims, min_side=0, max_side=4),
                       hs.tuples(hs.integers(0, 4), hs.integers(2, 4)))
    return hs.builds(lambda dt, shape, data: data.draw(hnp.arrays(dt, shape)), hs.sampled_from(DTYPES), shapes,
                     hs.data())


def rays():
    """Well-formed (R, 3) rays half the time (NaN and Inf included), anything otherwise."""
    good = hnp.arrays(hs.sampled_from([np.float16, np.float32, np.float64, np.int32]),
                      hs.tuples(hs.integers(0, 5), hs.just(3)))
    return hs.one_of(good, arrays())


def vertices():
    good = hnp.arrays(np.float32, hs.tuples(hs.integers(3, 6), hs.just(3)),
                      elements=hs.floats(-10, 10, width=32))
    return hs.one_of(good, arrays())


def faces():
    good = hnp.arrays(hs.sampled_from([np.int32, np.int64, np.uint8]), hs.tuples(hs.integers(1, 4), hs.just(3)),
                      elements=hs.integers(0, 2))
    return hs.one_of(good, arrays())


def _valid_rays(a) -> bool:
    return (a.ndim == 2 and a.shape[1] == 3 and a.dtype.kind in "fiu")


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(o=rays(), d=rays())
def test_intersect_random_ray_arrays(query, o, d):
    try:
        h = query.run(o, d)
    except ValueError as e:
        assert not (_valid_rays(o) and _valid_rays(d) and o.shape == d.shape), e
        assert "origins" in str(e) or "directions" in str(e)
        return
    assert _valid_rays(o) and o.shape == d.shape
    assert h.hit.shape == (len(o),)
    event("traced")


@pytest.fixture(scope="module")
def query():
    return gridrt.HitQuery((V, F), backend="llvm")


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(v=vertices(), f=faces())
def test_intersect_random_geometry(v, f):
    try:
        h = gridrt.intersect((v, f), O, D, backend="llvm")
    except CLEAR:
        return
    assert h.hit.shape == (1,)
    event("traced")


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(v=vertices(), f=faces(), ids=hs.one_of(hs.integers(0, 1), hs.integers(-2, 3), arrays(2)),
       normals=hs.one_of(hs.none(), hs.none(), vertices()))
def test_scene_random_arrays(v, f, ids, normals):
    try:
        Scene(v, f, [Material(), Material("b")], ids, Camera([0, 0, 3], [0, 0, 0]), normals=normals)
    except SceneError:
        return
    event("built")


@pytest.mark.parametrize("kwargs, word", [
    ({"materials": ["plastic"]}, "materials"),
    ({"lights": [(0, 1, 0)]}, "lights"),
    ({"camera": None}, "camera"),
    ({"material_ids": [0, 0, 0]}, "material_ids"),
    ({"material_ids": 0.5}, "material_ids"),
    ({"object_ids": np.zeros((2, 2), int)}, "object_ids"),
    ({"vertices": V.astype(np.complex64)}, "vertices"),
    ({"normals": np.full((4, 3), "x")}, "normals"),
])
def test_scene_bad_fields(kwargs, word):
    base = dict(vertices=V, faces=F, materials=[Material()], material_ids=0,
                camera=Camera([0, 0, 3], [0, 0, 0]))
    with pytest.raises(SceneError, match=word):
        Scene(**{**base, **kwargs})


# -- writers ---------------------------------------------------------------------------------------

class _FailingOutput:
    """An OpenImageIO output that opens its file, then fails to write the pixels (a full disk)."""

    def __init__(self, real):
        self.real = real

    def open(self, path, spec):
        return self.real.open(path, spec)

    def write_image(self, data):
        return False

    def geterror(self):
        return "simulated write failure"

    def close(self):
        return self.real.close()


def _break_oiio(monkeypatch):
    import OpenImageIO as oiio
    create = oiio.ImageOutput.create
    monkeypatch.setattr(oiio.ImageOutput, "create", staticmethod(lambda path: _FailingOutput(create(path))))


def test_write_image_replaces_files_whole(tmp_path, monkeypatch):
    from gridrt.image import write_image
    path = str(tmp_path / "img.png")
    write_image(path, np.full((4, 5, 3), 0.5, np.float32))
    before = open(path, "rb").read()
    _break_oiio(monkeypatch)
    with pytest.raises(OSError, match="img.png"):
        write_image(path, np.zeros((4, 5, 3), np.float32))
    assert open(path, "rb").read() == before


def test_harness_metrics_write_image_replaces_files_whole(tmp_path, monkeypatch):
    from harness.metrics import write_image
    path = str(tmp_path / "img.png")
    write_image(path, np.full((4, 5, 3), 0.5, np.float32))
    before = open(path, "rb").read()
    _break_oiio(monkeypatch)
    with pytest.raises(OSError):
        write_image(path, np.zeros((4, 5, 3), np.float32))
    assert open(path, "rb").read() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["img.png"]  # no temporary left behind
