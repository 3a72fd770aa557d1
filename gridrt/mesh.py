"""The neutral mesh every mesh reader returns (``gridrt.meshio``), and the normals computed from one.

Nothing here touches Dr.Jit.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Mesh", "count_degenerate", "face_normals", "normalize", "smooth_normals"]


@dataclass
class Mesh:
    """A triangulated mesh file, whatever its format.

    vertices (V,3) float32; faces (F,3) int32 into vertices; normals (V,3) float32 unit vectors or
    None. group_ids (F,) int32 into group_names: the file's objects (a file without any is one
    object named after the file). face_material (F,) object array of material names (None where a
    face names none), or None when the file names no materials; material_lines: the first line
    naming each material, for errors. mtllibs: material library paths resolved against the mesh's
    folder. degenerate: zero-area faces. path: the file read.

    OBJ (``gridrt.obj``): when faces reference ``vn``, vertices are split on unique (v, vn) pairs,
    and faces of that file without ``vn`` get three vertices of their own carrying the flat face
    normal; objects are ``o`` groups, else ``g`` groups (repeated names are one object); materials
    come from ``usemtl`` and ``mtllib``. PLY (``gridrt.ply``): one object, no materials.
    """
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None
    face_material: np.ndarray | None
    group_ids: np.ndarray
    group_names: list[str]
    mtllibs: list[str] = field(default_factory=list)
    degenerate: int = 0
    path: str | None = None
    material_lines: dict[str, int] = field(default_factory=dict)

    @property
    def num_faces(self) -> int:
        return int(len(self.faces))


def normalize(n: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    """Rows of n (N,3) scaled to unit length, float64. Zero rows take the fallback row, else +z."""
    n = np.asarray(n, np.float64)
    length = np.linalg.norm(n, axis=1)
    zero = ~(length > 0)
    out = n / np.where(zero, 1.0, length)[:, None]
    if np.any(zero):
        out[zero] = (0.0, 0.0, 1.0) if fallback is None else normalize(fallback[zero])
    return out


def face_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Unnormalised face normals (F,3) float64: twice the area times the unit normal."""
    v = np.asarray(v, np.float64)
    return np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])


def count_degenerate(v: np.ndarray, f: np.ndarray) -> int:
    """Zero-area triangles, counted as ``Scene`` counts them (float32 cross product)."""
    if len(f) == 0:
        return 0
    v = np.asarray(v, np.float32)
    with np.errstate(over="ignore", invalid="ignore"):  # huge triangles overflow; they are not degenerate
        area2 = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    return int(np.count_nonzero(area2 == 0))


def smooth_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (V,3) float32 for vertices (V,3), faces (F,3).

    Vertices at the same position share one normal, so meshes whose vertices were split (for
    texture seams or hard edges) come out smooth as well.
    """
    fn = face_normals(vertices, faces)
    _, weld = np.unique(np.asarray(vertices), axis=0, return_inverse=True)
    weld = weld.reshape(-1)
    corner = weld[faces].reshape(-1)
    acc = np.stack([np.bincount(corner, np.repeat(fn[:, k], 3), minlength=len(vertices)) for k in range(3)], 1)
    return normalize(acc[weld]).astype(np.float32)

