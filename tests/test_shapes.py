"""The shared mesh builders (harness.shapes): closed where they say so, wound outward."""
import numpy as np
import pytest

from harness import shapes


def _edge_uses(f):
    """Directed edges of every triangle: a closed, consistently wound mesh uses each once."""
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    _, count = np.unique(e, axis=0, return_counts=True)
    return count, np.unique(np.sort(e, axis=1), axis=0, return_counts=True)[1]


def _outward(v, f, centre):
    p = v[f].astype(np.float64)
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return np.einsum("ij,ij->i", n, p.mean(axis=1) - centre) > 0


@pytest.mark.parametrize("lo, hi", [((0, 0, 0), (1, 2, 3)), ((1, 2, 3), (0, 0, 0)), ((-1, 5, -1), (1, 4, 1))])
def test_box_is_closed_and_faces_out(lo, hi):
    v, f = shapes.box(lo, hi)
    assert v.dtype == np.float32 and f.dtype == np.int32 and f.shape == (12, 3)
    directed, undirected = _edge_uses(f)
    assert (directed == 1).all() and (undirected == 2).all()
    assert _outward(v, f, 0.5 * (np.asarray(lo) + np.asarray(hi))).all()


def test_icosphere_is_closed_and_faces_out():
    v, f = shapes.icosphere(2, 2.0, (1.0, 2.0, 3.0))
    assert len(f) == 20 * 4 ** 2
    assert np.allclose(np.linalg.norm(v - [1, 2, 3], axis=1), 2.0, atol=1e-6)
    directed, undirected = _edge_uses(f)
    assert (directed == 1).all() and (undirected == 2).all()
    assert _outward(v, f, np.array([1.0, 2.0, 3.0])).all()


def test_wrapped_lattice_closes_a_torus():
    f = shapes.lattice_faces(6, 8, wrap_cols=True, wrap_rows=True)
    assert f.shape == (2 * 6 * 8, 3) and f.min() == 0 and f.max() == 6 * 8 - 1
    directed, undirected = _edge_uses(f)
    assert (directed == 1).all() and (undirected == 2).all()


def test_combine_offsets_faces_and_numbers_parts():
    a, b = shapes.quad([0, 0, 0], [1, 0, 0], [0, 1, 0]), shapes.plane(2)
    v, f, mats, objects = shapes.combine([(a[0], a[1], 3), (b[0], b[1], 5)])
    assert len(v) == 4 + 9 and f[2:].min() == 4 and f.max() == len(v) - 1
    assert mats.tolist() == [3] * 2 + [5] * 8 and objects.tolist() == [0] * 2 + [1] * 8
    mv, mf = shapes.merge(a, b)
    assert np.array_equal(mv, v) and np.array_equal(mf, f)
