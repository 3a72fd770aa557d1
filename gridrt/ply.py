"""The PLY mesh reader (the Stanford meshes' own format): a file into a :class:`~gridrt.mesh.Mesh`.

trimesh parses the file (ASCII or binary, plain or gzip-compressed); it is imported only when a
PLY is read, so gridrt needs it only for PLY files. A PLY file is one object named after the file,
with no materials; vertex normals (``nx ny nz``) are kept, quads split into two triangles.
Problems are raised as :class:`gridrt.SceneError` naming the file.
"""
from __future__ import annotations

import io
import os

import numpy as np

from .mesh import Mesh, count_degenerate, normalize
from .scene import SceneError
from .textfile import file_stem, read_bytes

__all__ = ["read_ply"]


def _triangles(faces, path: str) -> np.ndarray:
    """(F,3) int64 from trimesh's faces: triangles as they are, quads split (0,1,2), (0,2,3)."""
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] not in (3, 4) or faces.dtype.kind not in "iu":
        raise SceneError(f"PLY faces must be triangles or quads of vertex indices, got an array of shape "
                         f"{faces.shape} and type {faces.dtype}", path)
    faces = faces.astype(np.int64)
    if faces.shape[1] == 4:
        faces = np.stack([faces[:, [0, 1, 2]], faces[:, [0, 2, 3]]], axis=1).reshape(-1, 3)
    return faces


def read_ply(path: str | os.PathLike) -> Mesh:
    """Read a PLY file into a triangulated :class:`~gridrt.mesh.Mesh` (one object, no materials)."""
    path = os.fspath(path)
    data = read_bytes(path, "PLY")
    try:
        from trimesh.exchange.ply import load_ply
    except ImportError:
        raise SceneError("reading PLY files needs trimesh (pip install trimesh)", path) from None
    try:
        fields = load_ply(io.BytesIO(data), skip_materials=True)
    except Exception as e:  # trimesh raises many kinds on malformed files; each is this file's fault
        raise SceneError(f"malformed PLY: {e}", path) from None
    if "vertices" not in fields:
        raise SceneError("the PLY file has no vertices", path)
    with np.errstate(over="ignore"):
        vertices = np.asarray(fields["vertices"], np.float64).astype(np.float32)
    if not np.isfinite(vertices).all():
        j = int(np.argmax(~np.isfinite(vertices).all(axis=1)))
        raise SceneError(f"vertex {j} {np.asarray(fields['vertices'])[j].tolist()} is not finite in float32", path)
    faces = _triangles(fields.get("faces", np.zeros((0, 3), np.int64)), path)
    bad = (faces < 0) | (faces >= len(vertices))
    if bad.any():
        f = int(np.argmax(bad.any(axis=1)))
        raise SceneError(f"face {f} has vertex index {int(faces[bad][0])} out of range: the file has "
                         f"{len(vertices)} vertices", path)
    faces = faces.astype(np.int32)
    normals = fields.get("vertex_normals")
    if normals is not None:
        normals = normalize(np.asarray(normals, np.float64)).astype(np.float32)
    return Mesh(vertices=vertices, faces=faces, normals=normals, face_material=None,
                group_ids=np.zeros(len(faces), np.int32), group_names=[file_stem(path)] if len(faces) else [],
                degenerate=count_degenerate(vertices, faces), path=path)
