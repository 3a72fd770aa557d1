"""What the tests of the harness's own scene-file readers (harness.meshparts, harness.scenefile)
share: the scenes they compare with gridrt's loader, and a fixture that gives each test a fresh
mesh-part cache and Mitsuba's LLVM variant. Import ``mesh_cache`` into a test module to apply it
to every test there (it is autouse)."""
from __future__ import annotations

import pytest

from harness import meshparts
from harness.scenes import scene_paths

PATHS = [p for p in scene_paths() if "million" not in p]
"""Every scene file but stress_million (1M triangles: slow to compare)."""


@pytest.fixture(autouse=True)
def mesh_cache(tmp_path, monkeypatch):
    import mitsuba as mi
    monkeypatch.setenv(meshparts.CACHE_ENV, str(tmp_path / "cache"))
    if mi.variant() != "llvm_ad_rgb":
        mi.set_variant("llvm_ad_rgb")
