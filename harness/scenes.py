"""The repository's scenes/ folder, looked up through ``gridrt.sceneio`` (names, files, settings)."""
from __future__ import annotations

import dataclasses
import functools
import os

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(REPO, "scenes")


def find_scene(name_or_path: str) -> str:
    """A scene file: the path itself if it exists, else scenes/NAME.toml (case-insensitive).
    FileNotFoundError lists the scenes there are."""
    from gridrt.sceneio import find_scene as find
    return find(name_or_path, SCENES)


def scene_paths(names: list[str] | None = None) -> list[str]:
    """The files of the named scenes (names or paths), or of every scene in scenes/ when None."""
    from gridrt.sceneio import scene_files
    return [find_scene(n) for n in names] if names else scene_files(SCENES)


def load(name_or_path: str, **overrides):
    """Load a scene by name (scenes/NAME.toml) or path with ``gridrt.sceneio.load_scene``."""
    from gridrt.sceneio import load_scene
    return load_scene(find_scene(name_or_path), **overrides)


@functools.lru_cache(maxsize=None)
def scene_settings(name: str) -> dict:
    """A scene file's [render] settings (width, height, spp, max_depth, grid, ray_tree), name and
    path, without loading its meshes."""
    from gridrt.sceneio import read_settings
    return dataclasses.asdict(read_settings(find_scene(name)))


def size_at_width(path: str, width: int | None) -> tuple[int | None, int | None]:
    """(width, height) keeping the file's aspect ratio; (None, None) keeps the file's size."""
    if width is None:
        return None, None
    from gridrt.sceneio import read_settings
    s = read_settings(path)
    return width, max(1, round(width * s.height / s.width))
