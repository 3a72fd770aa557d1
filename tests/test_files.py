"""harness.files.replacing: files replaced whole, with the permissions of an ordinary write."""
from __future__ import annotations

import os
import stat

import pytest

from harness.files import replacing


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_replacing_honours_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        with replacing(str(tmp_path / "t.md")) as f:
            f.write("x")
        with open(tmp_path / "plain.md", "w") as f:
            f.write("x")
    finally:
        os.umask(old)
    mode = stat.S_IMODE(os.stat(tmp_path / "t.md").st_mode)
    assert mode == 0o666 & ~umask == stat.S_IMODE(os.stat(tmp_path / "plain.md").st_mode)


def test_replacing_leaves_nothing_a_glob_of_the_extension_finds(tmp_path):
    with pytest.raises(RuntimeError):
        with replacing(str(tmp_path / "t.csv")) as f:
            f.write("half")
            assert not list(tmp_path.glob("*.csv"))  # the temporary, while it is written
            raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []
