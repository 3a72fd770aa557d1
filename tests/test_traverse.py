"""Work counting in the traversal: it must not change the hits, and it must count what happened."""
import numpy as np

import gridrt
from harness import shapes


def test_counting_work_leaves_hits_unchanged():
    v, f = shapes.icosphere(2)
    q = gridrt.HitQuery((v, f), "moller", grid=6, backend="llvm")
    rng = np.random.default_rng(3)
    o = rng.uniform(-3, 3, (2000, 3)).astype(np.float32)
    d = (-o + rng.normal(0, 0.3, o.shape)).astype(np.float32)
    O, D = q.device_rays(o, d)
    plain = q.traverser.closest(O, D)
    counted, work = q.traverser.closest(O, D, count=True)
    for a, b in zip(plain, counted):
        assert np.array_equal(a.numpy(), b.numpy())
    hit, tested, stepped, iters = plain.valid.numpy(), work.tested.numpy(), work.stepped.numpy(), work.iterations.numpy()
    assert hit.mean() > 0.5
    assert np.all(tested[hit] >= 1)                 # a hit needs a test
    assert tested.max() <= len(f) * 36              # at most every reference of every cell
    assert stepped.max() <= 3 * 6                   # a ray crosses at most nx + ny + nz cells
    # an iteration tests up to per_iteration triangles, steps a cell, or both
    n = q.traverser.per_iteration
    assert np.all((iters >= np.maximum((tested + n - 1) // n, stepped)) & (iters <= tested + stepped))
    assert np.any(iters < tested + stepped)


def test_empty_reach_is_the_chessboard_distance_to_a_filled_cell():
    from gridrt.grid import build_grid
    from harness.rays import random_soup
    V, F = random_soup(6, seed=5, size=0.08)
    g = build_grid(V, F, (9, 6, 7))
    nx, ny, nz = (int(r) for r in g.res)
    filled = np.diff(g.cell_start) > 0
    ijk = np.stack(np.unravel_index(np.arange(g.stats.cells), (nz, ny, nx))[::-1], axis=1)
    cheb = np.abs(ijk[:, None, :] - ijk[None, filled, :]).max(axis=2).min(axis=1)
    reach = g.empty_reach()
    assert 0.3 < (~filled).mean() and reach.max() >= 3          # the case has room to jump
    assert np.array_equal(reach, np.maximum(cheb, 1))
    empty = build_grid(V, F, 4)
    empty.cell_start[:] = 0                                      # no triangle anywhere
    assert np.array_equal(empty.empty_reach(), np.ones(64, np.uint32))


def test_skipping_empty_cells_leaves_every_query_unchanged():
    """Jumps over empty blocks give the plain DDA's answers bit for bit, for every query kind,
    on a sparse soup (most cells empty, reach up to the grid's size) hit by rays from inside and
    outside the grid, axis-parallel ones included."""
    from harness.rays import axis_rays, random_rays, random_soup
    V, F = random_soup(40, seed=8, size=0.06)
    o1, d1 = random_rays((V, F), 6000, seed=2)
    o2, d2 = axis_rays((V, F), 2000, seed=3)
    o, d = np.concatenate([o1, o2]), np.concatenate([d1, d2])
    for grid in (24, (40, 7, 19)):
        plain = gridrt.HitQuery((V, F), "moller", grid=grid, backend="llvm", skip_empty=False)
        skip = gridrt.HitQuery((V, F), "moller", grid=grid, backend="llvm", skip_empty=True)
        assert skip.grid.empty_reach().max() >= 4
        for mode in ("first", "any", "all"):
            a, b = plain.run(o, d, mode=mode), skip.run(o, d, mode=mode)
            assert 0.05 < a.hit.mean() < 0.95
            for field in ("hit", "t", "tri", "u", "v"):
                assert np.array_equal(getattr(a, field), getattr(b, field)), (grid, mode, field)


def test_skipping_steps_fewer_cells():
    """A sphere in a box six times its size (two specks fix the corners): the plain DDA steps
    through the empty space cell by cell, skipping crosses it in a few jumps."""
    sphere = shapes.icosphere(2)
    specks = [(np.array([c, c + [0.01, 0, 0], c + [0, 0.01, 0]], np.float32), np.array([[0, 1, 2]]), 0)
              for c in (np.full(3, -3.0), np.full(3, 3.0))]
    v, f, _, _ = shapes.combine([(sphere[0], sphere[1], 0), *specks])
    o = np.tile([[0.0, 0.0, 5.0]], (64, 1)).astype(np.float32)
    d = np.tile([[0.0, 0.0, -1.0]], (64, 1)).astype(np.float32)
    o[:, 0] = np.linspace(-0.9, 0.9, 64)
    counts = {}
    for skip in (False, True):
        q = gridrt.HitQuery((v, f), "moller", grid=32, backend="llvm", skip_empty=skip)
        O, D = q.device_rays(o, d)
        _, work = q.traverser.closest(O, D, count=True)
        counts[skip] = (work.tested.numpy(), work.stepped.numpy())
    assert np.array_equal(counts[False][0], counts[True][0])     # the same triangles tested
    assert counts[True][1].sum() < 0.3 * counts[False][1].sum()


def test_triangle_records_are_read_with_packet_loads():
    """Dr.Jit reads a float4 record in one load only from a 64-byte aligned array; numpy memory
    it maps as it is would cost a gather per component (11-24% of the primary-ray rate,
    results/aligned.cpu-ii.amd-epyc-2c.txt)."""
    import re

    import drjit as dr
    from harness.rays import random_rays, random_soup
    V, F = random_soup(40, seed=8, size=0.06)
    o, d = random_rays((V, F), 1000, seed=1)
    q = gridrt.HitQuery((V, F), "moller", grid=8, backend="llvm")
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
        dr.kernel_history()
        q.run(o, d)
        ir = [k["ir"].getvalue() for k in dr.kernel_history() if k.get("ir") is not None][-1]
    assert re.search(r"load <4 x float>", ir)
    assert not re.search(r"masked\.gather\.v\d+f32", ir)   # no float gathers left in the loop
