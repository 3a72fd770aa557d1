"""gridrt.intersect / HitQuery as a user meets them: exact distances, per-ray bounds, the query's
precision, agreement of the three modes, memory budgets, arrays of other frameworks, frozen
replay, normals and hit points."""
from __future__ import annotations

import numpy as np
import pytest

import gridrt
from gridrt import arrays
from gridrt.intersectors import NAMES as INTERSECTORS
from harness.bruteforce import intersect_bruteforce
from harness.rays import random_rays, random_soup

BOX_V = np.array([[x, y, z] for x in (-2, 3) for y in (-2, 3) for z in (-2, 3)], np.float32)
BOX_F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], np.int32)


def _box_face_rays(n, seed):
    """Rays from outside the box [-2, 3]^3 to a point of one of its faces, at an integer distance
    times a direction whose length along the face's axis is a power of two (or 3): the distance
    to the face is a float32 number, so an exact t is expected. Half head-on, half oblique."""
    rng = np.random.default_rng(seed)
    axis = rng.integers(0, 3, n)
    side = rng.integers(0, 2, n)
    target = rng.uniform(-1.9, 2.9, (n, 3)).astype(np.float32)
    target[np.arange(n), axis] = np.where(side == 1, 3, -2)
    d = rng.uniform(-1, 1, (n, 3)).astype(np.float32) * (rng.random((n, 1)) < 0.5)
    along = rng.choice(np.float32([0.25, 0.5, 1, 2, 3]), n) * np.where(side == 1, -1, 1)
    d[np.arange(n), axis] = along
    dist = rng.integers(1, 2000, n).astype(np.float32)
    o = (target - dist[:, None] * d).astype(np.float32)
    face = np.where(side == 1, 3.0, -2.0)
    t_exact = (face - o[np.arange(n), axis].astype(np.float64)) / d[np.arange(n), axis]
    return o, d, t_exact


def test_watertight_t_is_exact_on_axis_aligned_planes():
    """A ray from z = -100 along +z to a face at z = 0 gets t = 100, not a neighbour: Woop's
    scaled sum missed this on a fifth of such rays; the plane's t in double does not."""
    o, d, t_exact = _box_face_rays(20_000, seed=1)
    representable = t_exact.astype(np.float32).astype(np.float64) == t_exact
    assert representable.mean() > 0.9
    h = gridrt.intersect((BOX_V, BOX_F), o, d, backend="llvm")
    assert h.hit.all()
    wrong = np.count_nonzero(h.t[representable] != t_exact[representable])
    assert wrong == 0, f"{wrong} of {representable.sum()} hits on axis-aligned faces have an inexact t"
    # the issue's own case
    one = gridrt.intersect((BOX_V, BOX_F), [[0.5, 0.25, -100]], [[0, 0, 1]], backend="llvm")
    assert one.t[0] == 98.0


@pytest.mark.parametrize("precision", ["fp32", "fp16"])
def test_watertight_t_within_two_ulp_of_float64(precision):
    """Elsewhere the single-precision watertight t is within 2 ulp of the float64 plane distance
    (the brute force's), grazing rays and slivers included."""
    V, F = random_soup(400, seed=11, size=0.25)
    if precision == "fp16":
        V = V.astype(np.float16).astype(np.float32)     # the vertices the half-precision storage holds
    o, d = random_rays((V, F), 30_000, seed=3)
    ref = intersect_bruteforce(V, F, o, d)
    h = gridrt.intersect((V, F), o, d, precision=precision, backend="llvm")
    both = ref.hit & h.hit & (h.tri == ref.tri_first)
    assert both.sum() > 8_000
    assert h.t.dtype == np.float32
    ulp = np.spacing(np.abs(ref.t_first[both]).astype(np.float32)).astype(np.float64)
    err = np.abs(h.t[both].astype(np.float64) - ref.t_first[both]) / ulp
    assert err.max() <= 2, f"t off by {err.max():.1f} ulp at worst"


def test_per_ray_bounds():
    """tmin / tmax as (R,) arrays give each ray its own interval: the same answers as tracing
    each ray with its own scalar bounds, and a bound exactly at a hit includes it."""
    o, d, t_exact = _box_face_rays(500, seed=2)
    q = gridrt.HitQuery((BOX_V, BOX_F), backend="llvm")
    exact = t_exact.astype(np.float32)
    h = q.run(o, d, tmax=exact)
    assert h.hit.all() and np.array_equal(h.t, exact)      # tmax exactly at the hit includes it
    below = np.nextafter(exact, np.float32(0))
    assert not q.run(o, d, tmax=below).hit.any()
    rng = np.random.default_rng(0)
    lo = (rng.random(500) * exact * 2).astype(np.float32)
    hi = lo + rng.random(500).astype(np.float32) * 3000
    for mode in ("first", "any", "all"):
        batch = q.run(o, d, tmin=lo, tmax=hi, mode=mode, max_hits=4)
        for i in range(0, 500, 61):
            one = q.run(o[i:i + 1], d[i:i + 1], tmin=float(lo[i]), tmax=float(hi[i]), mode=mode, max_hits=4)
            assert batch.hit[i] == one.hit[0] and np.array_equal(batch.t[i], one.t[0]), (mode, i)
    with pytest.raises(ValueError, match="tmin"):
        q.run(o, d, tmin=lo[:-1])


def test_fp64_queries_return_fp64_distances():
    V = np.float32([[-1, -1, 0], [1, -1, 0], [0, 1, 0]])
    F = np.int32([[0, 1, 2]])
    o = np.array([[0, 0, -1.0], [0, 0, -1.000000001]])
    d = np.array([[0, 0, 1e-39], [0, 0, 1.0]])
    h = gridrt.intersect((V, F), o, d, precision="fp64", backend="llvm")
    assert h.t.dtype == np.float64 and h.u.dtype == np.float64
    assert h.t[0] == pytest.approx(1e39, rel=1e-15) and h.t[1] == 1.000000001
    all_hits = gridrt.intersect((V, F), o, d, mode="all", precision="fp64", backend="llvm")
    assert np.array_equal(all_hits.t[:, 0], h.t)
    h32 = gridrt.intersect((V, F), o, d, backend="llvm")
    assert h32.t.dtype == np.float32


@pytest.mark.parametrize("precision", ["fp32", "fp64"])
@pytest.mark.parametrize("distance", [1e2, 1e30, 1e38])
def test_first_any_and_all_agree(precision, distance):
    """The three modes say hit or miss alike on every ray, for origins from 1e2 to 1e38 away
    (a hit at t = inf counted for 'any' and 'all' but not 'first' was the disagreement)."""
    V, F = random_soup(200, seed=3, size=0.3)
    rng = np.random.default_rng(1)
    n = 4000
    target = rng.uniform(V.min(0), V.max(0), (n, 3))
    dirs = rng.normal(size=(n, 3))
    dirs[: n // 4, 1:] = 0             # axis-parallel
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    o = (target - distance * dirs).astype(np.float32)
    d = dirs.astype(np.float32)
    for name in INTERSECTORS:
        q = gridrt.HitQuery((V, F), name, precision=precision, backend="llvm")
        first, any_, all_ = (q.run(o, d, mode=m) for m in ("first", "any", "all"))
        assert np.array_equal(first.hit, any_.hit) and np.array_equal(first.hit, all_.hit), \
            f"{name} {precision} at {distance:g}: first {first.hit.sum()}, any {any_.hit.sum()}, all {all_.hit.sum()} hits"
        assert np.array_equal(first.t, all_.t[:, 0])
        if distance == 1e2:
            assert first.hit.mean() > 0.3


def test_all_hits_past_the_memory_budget_is_an_error():
    """1000 rays with max_hits = 10**6 need about 30 GiB: refused before anything is allocated
    (it used to end in a segmentation fault); a smaller budget refuses a smaller query too."""
    V, F = random_soup(50, seed=1, size=0.3)
    o, d = random_rays((V, F), 1000, seed=1)
    with pytest.raises(gridrt.query.QueryMemoryError, match="max_hits=1,000,000 for 1,000 rays"):
        gridrt.intersect((V, F), o, d, mode="all", max_hits=10**6, backend="llvm")
    need = gridrt.query.query_bytes(1000, "all", 16, "fp32")
    with pytest.raises(ValueError, match="max_bytes"):
        gridrt.intersect((V, F), o, d, mode="all", max_bytes=need - 1, backend="llvm")
    assert gridrt.intersect((V, F), o, d, mode="all", max_bytes=need, backend="llvm").t.shape == (1000, 16)


# -- arrays of other frameworks ----------------------------------------------------------------------

class DLPackOnly:
    """An array known only by its DLPack protocol (numpy's own underneath)."""

    def __init__(self, a, device=None):
        self.a = np.ascontiguousarray(a)
        self.dtype, self.shape, self.device = self.a.dtype, self.a.shape, device

    def __dlpack__(self, **kwargs):
        return self.a.__dlpack__(**kwargs)

    def __dlpack_device__(self):
        return self.device or self.a.__dlpack_device__()


@pytest.fixture(scope="module")
def soup():
    V, F = random_soup(300, seed=5, size=0.3)
    o, d = random_rays((V, F), 3000, seed=6)
    return gridrt.HitQuery((V, F), backend="llvm", grid=8), o, d


def _same(a, b):
    for field in ("hit", "t", "tri", "u", "v", "count", "normal", "point"):
        x, y = getattr(a, field), getattr(b, field)
        if x is None:
            assert y is None
            continue
        assert np.array_equal(np.asarray(x), np.asarray(y)), field


def test_dlpack_arrays_in_and_out(soup):
    q, o, d = soup
    for mode in ("first", "all"):
        ref = q.run(o, d, tmax=0.5, mode=mode, max_hits=4, normals=True, points=True)
        assert isinstance(ref.t, np.ndarray)                       # numpy in, numpy out
        h = q.run(DLPackOnly(o), DLPackOnly(d), tmax=DLPackOnly(np.full(len(o), 0.5, np.float32)), mode=mode,
                  max_hits=4, normals=True, points=True)
        import drjit as dr
        # a framework with no from_dlpack of its own gets Dr.Jit arrays (which speak DLPack)
        assert dr.is_array_v(h.t) and dr.backend_v(h.t) == dr.JitBackend.LLVM
        _same(ref, type(ref)(**{k: None if v is None else np.from_dlpack(v) for k, v in vars(h).items()}))
    with pytest.raises(ValueError, match="origins is a .* array on cuda"):
        q.run(DLPackOnly(o, device=(2, 0)), DLPackOnly(d, device=(2, 0)))
    with pytest.raises(ValueError, match="directions must hold numbers"):
        q.run(DLPackOnly(o), DLPackOnly(d.astype(np.complex64)))


def test_drjit_arrays_stay_on_the_device(soup):
    import drjit as dr
    q, o, d = soup
    m = dr.llvm
    ref = q.run(o, d, mode="first", normals=True, points=True)
    for O, D in ((m.TensorXf(o), m.TensorXf(d)),
                 (m.Array3f(*[m.Float(np.ascontiguousarray(o[:, k])) for k in range(3)]),
                  m.Array3f(*[m.Float(np.ascontiguousarray(d[:, k])) for k in range(3)]))):
        h = q.run(O, D, tmin=m.Float(np.zeros(len(o), np.float32)), normals=True, points=True)
        assert type(h.t) is m.Float and type(h.hit) is m.Bool and type(h.tri) is m.Int32
        assert type(h.normal) is m.TensorXf and h.normal.shape == (len(o), 3)
        _same(ref, type(ref)(**{k: None if v is None else v.numpy() for k, v in vars(h).items()}))
    with pytest.raises(ValueError, match="origins must have shape"):
        q.run(m.TensorXf(o[:, :2]), m.TensorXf(d[:, :2]))
    with pytest.raises(ValueError, match="same framework"):
        q.run(m.TensorXf(o), d)


def test_arrays_offering_only_an_array_interface():
    """The DLPack view gridrt makes of ``__cuda_array_interface__`` objects, over CPU memory here."""
    import drjit as dr

    class Interface:
        def __init__(self, a):
            self.a = a

        @property
        def __array_interface__(self):
            return self.a.__array_interface__

    a = np.arange(12, dtype=np.float32).reshape(4, 3)
    t = dr.llvm.TensorXf(arrays.InterfaceView(Interface(a), "__array_interface__"))
    assert t.shape == (4, 3) and np.array_equal(t.numpy(), a)
    with pytest.raises(ValueError, match="C-contiguous"):
        arrays.InterfaceView(Interface(np.asfortranarray(np.zeros((4, 3), np.float32))), "__array_interface__")


def test_torch_tensors_come_back_as_torch(soup):
    torch = pytest.importorskip("torch", reason="torch is not installed here: the torch round trip is untested")
    q, o, d = soup
    ref = q.run(o, d, normals=True)
    h = q.run(torch.from_numpy(o), torch.from_numpy(d), normals=True)
    assert isinstance(h.t, torch.Tensor) and h.t.device.type == "cpu" and h.tri.dtype == torch.int32
    _same(ref, type(ref)(**{k: None if v is None else v.numpy() for k, v in vars(h).items()}))


# -- frozen replay, normals and points -----------------------------------------------------------------

def test_repeated_calls_replay_one_recording(soup):
    q, o, d = soup
    traced = gridrt.HitQuery(random_soup(300, seed=5, size=0.3), backend="llvm", grid=8, freeze=False)
    kernel = q._kernel
    before = kernel.n_recordings
    for _ in range(3):
        h = q.run(o[:1000], d[:1000], mode="first")
    assert kernel.n_recordings == before + 1          # recorded once, replayed twice
    _same(h, traced.run(o[:1000], d[:1000]))
    q.run(o[:999], d[:999])
    assert kernel.n_recordings == before + 2          # another ray count: recorded anew
    h = q.run(o[:1000], d[:1000], tmin=np.zeros(1000, np.float32))
    _same(h, traced.run(o[:1000], d[:1000]))


def test_normals_and_points(soup):
    q, o, d = soup
    h = q.run(o, d, normals=True, points=True)
    V, F = random_soup(300, seed=5, size=0.3)
    hit = h.hit
    tri = F[h.tri[hit]]
    v0, v1, v2 = (V[tri[:, k]].astype(np.float64) for k in range(3))
    n = np.cross(v1 - v0, v2 - v0)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert np.allclose(h.normal[hit], n, atol=1e-6)
    assert np.all(h.normal[~hit] == 0) and np.all(h.point[~hit] == 0)
    p = o[hit].astype(np.float64) + h.t[hit, None].astype(np.float64) * d[hit]
    scale = np.abs(p).max(axis=1) + 1
    assert np.all(np.linalg.norm(h.point[hit] - p, axis=1) <= 1e-5 * scale)
    # the point lies on the triangle: in its plane to the precision of the coordinates
    assert np.all(np.abs(np.einsum("ij,ij->i", h.point[hit] - v0, n)) <= 1e-6)
    a = q.run(o, d, mode="all", max_hits=3, normals=True, points=True)
    assert a.normal.shape == (len(o), 3, 3) and np.array_equal(a.normal[:, 0], h.normal)
    assert np.array_equal(a.point[:, 0], h.point)


def test_a_small_box_seen_through_its_face_diagonal():
    """A 1 mm box from 10 m, through the centre of a face: the ray runs along the diagonal edge
    the face's two triangles share, which the classic test let through."""
    import trimesh
    box = trimesh.creation.box(extents=(1e-3, 1e-3, 1e-3))
    V, F = np.asarray(box.vertices, np.float32), np.asarray(box.faces, np.int32)
    o, d = np.float32([[0, 0, -10], [0, 0, 10], [-10, 0, 0]]), np.float32([[0, 0, 1], [0, 0, -1], [1, 0, 0]])
    h = gridrt.intersect((V, F), o, d, backend="llvm")
    assert h.hit.all()
    assert np.array_equal(h.t, np.float32(10 - 0.5 * np.float64(np.float32(1e-3))) * np.ones(3, np.float32))


@pytest.mark.parametrize("structure", ["uniform", "kdtree"])
@pytest.mark.parametrize("intersector", INTERSECTORS)
def test_reference_records_give_the_same_hits(structure, intersector):
    """One triangle record per reference (storage 'reference') holds the stored corners in
    reference order with the triangle id: every mode's hits equal the reference list's bit for
    bit (the soup has degenerate triangles and rays through edges and vertices)."""
    V, F = random_soup(300, seed=7, size=0.3)
    o, d = random_rays((V, F), 2000, seed=8)
    q = {s: gridrt.HitQuery((V, F), intersector, backend="llvm", grid="auto", storage=s, structure=structure)
         for s in ("gather", "reference")}
    for mode in ("first", "any", "all"):
        _same(q["gather"].run(o, d, mode=mode, max_hits=4), q["reference"].run(o, d, mode=mode, max_hits=4))


def test_reference_records_are_fp32_only():
    V, F = random_soup(10, seed=1)
    with pytest.raises(ValueError, match="fp32 records only"):
        gridrt.HitQuery((V, F), backend="llvm", precision="fp16", storage="reference")
