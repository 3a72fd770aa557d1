"""Work counting in the traversal: it must not change the hits, and it must count what happened."""
import numpy as np

import gridrt

from . import analytic


def test_counting_work_leaves_hits_unchanged():
    v, f = analytic.icosphere(2)
    q = gridrt.HitQuery((v, f), "moller", grid=6, backend="llvm")
    rng = np.random.default_rng(3)
    o = rng.uniform(-3, 3, (2000, 3)).astype(np.float32)
    d = (-o + rng.normal(0, 0.3, o.shape)).astype(np.float32)
    t = q.types
    O = t.Vec3(*[t.Float(np.ascontiguousarray(o[:, i])) for i in range(3)])
    D = t.Vec3(*[t.Float(np.ascontiguousarray(d[:, i])) for i in range(3)])
    plain = q.traverser.closest(O, D)
    counted = q.traverser.closest(O, D, count=True)
    for a, b in zip(plain, counted[:5]):
        assert np.array_equal(a.numpy(), b.numpy())
    hit, tested, stepped = plain[0].numpy(), counted[5].numpy(), counted[6].numpy()
    assert hit.mean() > 0.5
    assert np.all(tested[hit] >= 1)                 # a hit needs a test
    assert tested.max() <= len(f) * 36              # at most every reference of every cell
    assert stepped.max() <= 3 * 6                   # a ray crosses at most nx + ny + nz cells
