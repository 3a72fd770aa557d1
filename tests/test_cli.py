"""`gridrt render | info` as a user meets it: every image format it names, interrupts, temporaries,
--max-depth, --grid AUTO, and errors alone on their line."""
from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

import gridrt
from gridrt import image
from gridrt.cli import grid_arg
from gridrt.cli import main as cli
from tests.test_bad_input import _FailingOutput

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(REPO, "scenes", "Pri_I.toml")
SMALL = ["--width", "8", "--height", "6", "--backend", "llvm"]


@pytest.mark.parametrize("ext, fmt", [(".png", "png"), (".jpg", "jpeg"), (".jpeg", "jpeg"), (".exr", "openexr"),
                                      (".hdr", "hdr"), (".tif", "tiff"), (".TIFF", "tiff")])
def test_render_writes_every_format_it_names(tmp_path, capsys, ext, fmt):
    import OpenImageIO as oiio
    out = tmp_path / f"x{ext}"
    assert cli(["render", SCENE, "-o", str(out), *SMALL]) == 0, capsys.readouterr().err
    inp = oiio.ImageInput.open(str(out))
    assert inp is not None and inp.format_name() == fmt
    spec = inp.spec()
    assert (spec.width, spec.height, spec.nchannels) == (8, 6, 3)
    assert (spec.format == oiio.UINT8) == image.FORMATS[ext.lower()].srgb8
    inp.close()
    assert [p.name for p in tmp_path.iterdir()] == [out.name]


def test_unknown_extension_is_refused_before_anything_loads(tmp_path, capsys, monkeypatch):
    import gridrt.sceneio
    monkeypatch.setattr(gridrt.sceneio, "load_scene", lambda *a, **k: pytest.fail("loaded the scene"))
    assert cli(["render", SCENE, "-o", str(tmp_path / "x.bmpx"), *SMALL]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ".hdr" in err[0] and ".tif" in err[0]


def test_temporary_names_match_no_glob_of_the_extension(tmp_path):
    import fnmatch
    tmp = os.path.basename(image.temporary_name(str(tmp_path / "out.exr")))
    assert not fnmatch.fnmatch(tmp, "*.exr") and not fnmatch.fnmatch(tmp, "out*") and tmp.endswith(".tmp")


def _signal_during(monkeypatch, obj, name, signum):
    """Make obj.name send ``signum`` to this process, then wait for it to land."""
    def fire(*args, **kwargs):
        os.kill(os.getpid(), signum)
        time.sleep(5)
        pytest.fail("the signal did not interrupt")
    monkeypatch.setattr(obj, name, fire)


@pytest.fixture
def sigint_as_in_a_terminal():
    """SIGINT's disposition as a foreground process meets it (Python's KeyboardInterrupt), put
    back afterwards: a background job of a non-interactive shell inherits SIG_IGN instead, and
    the test must not depend on how pytest was started."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def test_ctrl_c_while_rendering_is_one_line_and_status_130(tmp_path, capsys, monkeypatch, sigint_as_in_a_terminal):
    import gridrt.render
    _signal_during(monkeypatch, gridrt.render.Renderer, "render", signal.SIGINT)
    assert cli(["render", SCENE, "-o", str(tmp_path / "x.png"), *SMALL]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["gridrt render: interrupted (SIGINT)"]
    assert list(tmp_path.iterdir()) == []
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # put back


class _SignalOnWrite(_FailingOutput):
    """An OpenImageIO output that opens its file, then receives SIGTERM while writing the pixels."""

    def write_image(self, data):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)
        return False


@pytest.mark.parametrize("ext", [".exr", ".png"])
def test_sigterm_while_writing_leaves_no_temporary(tmp_path, capsys, monkeypatch, ext):
    import OpenImageIO as oiio
    create = oiio.ImageOutput.create
    monkeypatch.setattr(oiio.ImageOutput, "create", staticmethod(lambda fmt: _SignalOnWrite(create(fmt))))
    out = tmp_path / f"out{ext}"
    out.write_bytes(b"the previous image")
    assert cli(["render", SCENE, "-o", str(out), *SMALL]) == 143
    assert capsys.readouterr().err.strip().splitlines() == ["gridrt render: interrupted (SIGTERM)"]
    assert [p.name for p in tmp_path.iterdir()] == [out.name] and out.read_bytes() == b"the previous image"


def test_render_max_depth(tmp_path, capsys, monkeypatch):
    import gridrt.render
    seen = []
    real = gridrt.render.Renderer

    class Spy(real):
        def __init__(self, scene, *args, **kwargs):
            seen.append(scene.max_depth)
            super().__init__(scene, *args, **kwargs)
    monkeypatch.setattr(gridrt.render, "Renderer", Spy)
    for depth in ("0", "3"):
        assert cli(["render", SCENE, "-o", str(tmp_path / "x.png"), "--max-depth", depth, *SMALL]) == 0
    assert seen == [0, 3]
    assert cli(["render", SCENE, "-o", str(tmp_path / "x.png"), "--max-depth", "-1", *SMALL]) == 2
    assert "--max-depth" in capsys.readouterr().err


def test_info_of_a_directory_prints_only_its_error(tmp_path, capsys):
    assert cli(["info", str(tmp_path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.strip().splitlines()) == 1 and str(tmp_path) in err


def test_info_prints_its_header_once(capsys):
    assert cli(["info", SCENE, SCENE]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 3 and lines[0].startswith("scene") and lines[1].split()[:4] == lines[2].split()[:4]


@pytest.mark.parametrize("text", ["AUTO", "Auto", " auto"])
def test_grid_auto_in_any_case_on_the_command_line_and_in_the_api(tmp_path, capsys, text):
    assert grid_arg(text) == "auto"
    assert cli(["render", SCENE, "-o", str(tmp_path / "x.png"), "--grid", text, *SMALL]) == 0
    from gridrt.sceneio import load_scene
    r = gridrt.Renderer(load_scene(SCENE, width=8, height=6), backend="llvm", grid=text)
    auto = gridrt.Renderer(load_scene(SCENE, width=8, height=6), backend="llvm", grid="auto")
    assert r.grid.stats.resolution == auto.grid.stats.resolution
    assert np.array_equal(r.render(), auto.render())


def test_srgb8_in_bands_equals_all_at_once():
    img = np.random.default_rng(1).uniform(-0.5, 1.5, (37, 11, 3)).astype(np.float32)
    img[3, 4, 1] = np.nan
    whole = np.round(image.srgb_encode(np.nan_to_num(img, nan=0.0)) * 255.0).astype(np.uint8)
    assert np.array_equal(image._srgb8(img, pixels_at_once=50), whole)
