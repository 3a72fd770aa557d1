"""Mesh readers registered by file extension, each returning the neutral :class:`~gridrt.mesh.Mesh`.

A new format is one function ``read_x(path) -> Mesh`` and one entry in :data:`MESH_READERS`; scene
files (``gridrt.sceneio``) then accept it. A ``.gz`` after the extension is allowed for every
format (the readers recognise gzip by its magic bytes). An extension not in the registry is an
error, never a guess.
"""
from __future__ import annotations

import os
from typing import Callable

from .mesh import Mesh
from .obj import read_obj
from .ply import read_ply
from .scene import SceneError

__all__ = ["MESH_READERS", "mesh_format", "read_mesh"]

MESH_READERS: dict[str, Callable[[str], Mesh]] = {".obj": read_obj, ".ply": read_ply}


def mesh_format(path: str | os.PathLike) -> str | None:
    """The registered extension of a mesh file name (``.obj`` for ``x.obj.gz``), or None."""
    name = os.path.basename(os.fspath(path)).lower()
    if name.endswith(".gz"):
        name = name[:-3]
    ext = os.path.splitext(name)[1]
    return ext if ext in MESH_READERS else None


def unknown_format(path: str | os.PathLike) -> str:
    """The message for a file name no reader is registered for."""
    known = ", ".join(MESH_READERS)
    return f"unknown mesh format of {os.path.basename(os.fspath(path))!r}: gridrt reads {known} (each also .gz)"


def read_mesh(path: str | os.PathLike) -> Mesh:
    """Read a mesh file with the reader registered for its extension."""
    path = os.fspath(path)
    ext = mesh_format(path)
    if ext is None:
        raise SceneError(unknown_format(path), path)
    return MESH_READERS[ext](path)
