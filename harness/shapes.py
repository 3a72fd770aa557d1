"""Mesh builders shared by the tests, the stability suite and the scene generator.

Each returns vertices (V,3) float32 and faces (F,3) int32 with outward-wound triangles
(counter-clockwise seen from outside), except ``lattice_faces``, which gives the faces of a vertex
lattice for builders that place the vertices themselves (``scenes/generate.py``).
"""
from __future__ import annotations

import numpy as np

__all__ = ["box", "combine", "icosphere", "lattice_faces", "merge", "plane", "quad"]


def icosphere(level: int = 3, radius: float = 1.0, centre=(0.0, 0.0, 0.0)):
    """A closed subdivided icosahedron: vertices (V,3) on the sphere, faces (20 * 4^level, 3)."""
    import trimesh
    m = trimesh.creation.icosphere(subdivisions=level, radius=radius)
    return (m.vertices + np.asarray(centre, np.float64)).astype(np.float32), m.faces.astype(np.int32)


def quad(corner, edge_a, edge_b):
    """Two triangles spanning corner + s*edge_a + t*edge_b, s,t in [0,1]: (4,3) vertices, (2,3) faces."""
    c, a, b = (np.asarray(x, np.float64) for x in (corner, edge_a, edge_b))
    v = np.array([c, c + a, c + a + b, c + b], np.float32)
    return v, np.array([[0, 1, 2], [0, 2, 3]], np.int32)


def box(lo, hi):
    """A closed axis-aligned box: (8,3) vertices, (12,3) faces facing away from its centre."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    v = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    # The list is outward for lo < hi; a box given hi < lo on some axis is turned the right way.
    c = 0.5 * (lo + hi)
    p = v[f]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    inward = np.einsum("ij,ij->i", n, p.mean(axis=1) - c) < 0
    f[inward] = f[inward][:, ::-1]
    return v.astype(np.float32), f.astype(np.int32)


def plane(n: int = 12, x: float = 0.0, size: float = 12.0):
    """An n x n grid of quads (2 triangles each) in the plane x = const, y and z in [0, size]."""
    k = np.arange(n + 1) * (size / n)
    yy, zz = np.meshgrid(k, k, indexing="ij")
    v = np.stack([np.full(yy.size, x), yy.ravel(), zz.ravel()], axis=1)
    i = np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]
    a, b, c, d = i.ravel(), i.ravel() + n + 1, i.ravel() + n + 2, i.ravel() + 1
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v.astype(np.float32), f.astype(np.int32)


def lattice_faces(rows: int, cols: int, wrap_cols: bool, offset: int = 0, wrap_rows: bool = False) -> np.ndarray:
    """(2 * rows * cols, 3) faces: two triangles per cell of a (rows(+1)) x cols(+1) vertex lattice,
    row-major; a wrapped axis has no extra lattice line and its last cells close onto the first
    line. (a, c, b) is counter-clockwise about row direction x column direction."""
    width = cols if wrap_cols else cols + 1
    i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    i_next = (i + 1) % rows if wrap_rows else i + 1
    j_next = (j + 1) % width if wrap_cols else j + 1
    a, b = i * width + j, i * width + j_next
    c, d = i_next * width + j, i_next * width + j_next
    tris = np.stack([np.stack([a, c, b], -1), np.stack([b, c, d], -1)], 2)
    return tris.reshape(-1, 3) + offset


def merge(*parts):
    """(vertices, faces) pairs concatenated into one mesh: vertices (V,3) float32, faces (F,3) int32."""
    return combine([(v, f, 0) for v, f in parts])[:2]


def combine(parts):
    """[(vertices, faces, material id), ...] -> vertices (V,3) float32, faces (F,3) int32, material
    ids (F,) int32 and object ids (F,) int32 (one object per part)."""
    vs, fs, ms, objects = [], [], [], []
    base = 0
    for i, (v, f, mat) in enumerate(parts):
        vs.append(np.asarray(v, np.float32))
        fs.append(np.asarray(f, np.int64) + base)
        ms.append(np.full(len(f), mat, np.int32))
        objects.append(np.full(len(f), i, np.int32))
        base += len(v)
    return (np.concatenate(vs), np.concatenate(fs).astype(np.int32), np.concatenate(ms),
            np.concatenate(objects))
