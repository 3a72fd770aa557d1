"""Every harness command checks its flags before any work: a bad value is one line on stderr naming
the flag, exit status 2 (README, *Accuracy and robustness*), never a traceback or a polluted record."""
from __future__ import annotations

import pytest

from harness import contact_sheet
from harness.__main__ import main as harness


def _cases(tmp):
    f = tmp / "file"
    f.write_text("x")
    d = str(tmp)
    return {
        "tables unknown scene": (["tables", "--scenes", "Nonsense"], "--scenes"),
        "tables results is a file": (["tables", "--results", str(f)], "--results"),
        "tables results under a file": (["tables", "--results", str(f / "sub")], "--results"),
        "tables negative seconds": (["tables", "--max-seconds", "-1"], "--max-seconds"),
        "ablate unknown scene": (["ablate", "--scene", "Nonsense"], "--scene"),
        "ablate spp 0": (["ablate", "--spp", "0"], "--spp"),
        "ablate frames 0": (["ablate", "--frames", "0"], "--frames"),
        "ablate warmup 0": (["ablate", "--warmup", "0"], "--warmup"),
        "ablate scale 0": (["ablate", "--scale", "0"], "--scale"),
        "ablate negative depth": (["ablate", "--max-depth", "-1"], "--max-depth"),
        "ablate grid word": (["ablate", "--grid", "abc"], "--grid"),
        "ablate grid negative": (["ablate", "--grid", "-3"], "--grid"),
        "ablate variant": (["ablate", "--variant", "nope"], "--variant"),
        "ablate results is a file": (["ablate", "--results", str(f)], "--results"),
        "bench scale 0": (["bench", "--scale", "0"], "--scale"),
        "bench scale negative": (["bench", "--scale", "-0.5"], "--scale"),
        "bench scale nan": (["bench", "--scale", "nan"], "--scale"),
        "bench frames 0": (["bench", "--frames", "0"], "--frames"),
        "bench warmup negative": (["bench", "--warmup", "-1"], "--warmup"),
        "bench grid word": (["bench", "--grid", "abc"], "--grid"),
        "bench unknown scene": (["bench", "--scene", "Nonsense"], "--scene"),
        "bench variant": (["bench", "--variant", "nope"], "--variant"),
        "bench json is a directory": (["bench", "--json", d], "--json"),
        "hits negative width": (["hits", "--width", "-5"], "--width"),
        "hits negative count": (["hits", "--random-count", "-1"], "--random-count"),
        "hits repeats 0": (["hits", "--repeats", "0"], "--repeats"),
        "hits negative seed": (["hits", "--seed", "-1"], "--seed"),
        "hits unknown scene": (["hits", "--scene", "Nonsense"], "--scene"),
        "hits grid word": (["hits", "--grid", "x"], "--grid"),
        "validate negative width": (["validate", "--width", "-5"], "--width"),
        "validate unknown scene": (["validate", "--scene", "Nonsense"], "--scene"),
        "validate variant": (["validate", "--variant", "nope"], "--variant"),
        "validate spp zero": (["validate", "--spp", "0"], "--spp"),
        "defects variant": (["defects", "--variant", "nope"], "--variant"),
        "validate out is a file": (["validate", "--out", str(f)], "--out"),
        "backends negative width": (["backends", "save", "--width", "-1", "--out", d], "--width"),
        "backends out is a file": (["backends", "save", "--out", str(f)], "--out"),
        "backends variant": (["backends", "save", "--variant", "nope", "--out", d], "--variant"),
        "backends compare a file": (["backends", "compare", str(f)], "dir"),
        "backends compare nothing": (["backends", "compare", str(tmp / "missing")], "dir"),
        "stability ray scale 0": (["stability", "--ray-scale", "0"], "--ray-scale"),
        "stability ray scale word": (["stability", "--ray-scale", "many"], "--ray-scale"),
        "stability negative repeats": (["stability", "--repeats", "-1"], "--repeats"),
        "stability max bytes 0": (["stability", "--max-bytes", "0"], "--max-bytes"),
        "stability output is a directory": (["stability", "-o", d], "--output"),
        "stability rays is not a count": (["stability", "--rays", "1000"], "--rays"),
    }


def _names():
    import pathlib
    import tempfile
    with tempfile.TemporaryDirectory() as t:
        return list(_cases(pathlib.Path(t)))


@pytest.mark.parametrize("case", _names())
def test_bad_flag_is_one_line_and_status_2(tmp_path, capsys, case):
    argv, word = _cases(tmp_path)[case]
    with pytest.raises(SystemExit) as e:
        harness(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert word in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # nothing written


@pytest.mark.parametrize("argv, word", [(["--width", "0"], "--width"), (["--scenes", "missing.toml"], "--scenes")])
def test_contact_sheet_bad_flags(capsys, argv, word):
    with pytest.raises(SystemExit) as e:
        contact_sheet.main(argv)
    assert e.value.code == 2 and word in capsys.readouterr().err


@pytest.mark.parametrize("warmup, frames", [(0, 5), (2, 0), (-1, -1)])
def test_protocol_refuses_zero_frames(warmup, frames):
    from harness.timing import Protocol
    with pytest.raises(ValueError, match="at least 1"):
        Protocol(warmup, frames)


@pytest.mark.parametrize("signum, status", [("SIGINT", 130), ("SIGTERM", 143)])
def test_interrupt_is_one_line_and_its_status(monkeypatch, capsys, signum, status):
    import os
    import signal
    import time

    from harness import tables

    def interrupted(argv):
        os.kill(os.getpid(), getattr(signal, signum))
        time.sleep(5)
        pytest.fail("the signal did not interrupt")
    monkeypatch.setattr(tables, "main", interrupted)
    assert harness(["tables"]) == status
    assert capsys.readouterr().err.strip().splitlines() == [f"tables: interrupted ({signum})"]
