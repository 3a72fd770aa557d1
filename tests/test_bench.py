"""``python -m harness bench``: Mitsuba frozen beside traced, like for like with gridrt's frames."""
import numpy as np
import pytest

from harness import bench
from harness import mitsuba_ref as mr


@pytest.fixture(scope="module")
def scene():
    return bench.scaled_scene("Pri_I", 0.1)


def test_frozen_mitsuba_render_replays_the_traced_image_bit_for_bit(scene):
    ref = mr.Reference(scene, variant="llvm_ad_rgb")
    traced = ref.render()
    first, again = ref.render(frozen=True), ref.render(frozen=True)
    assert ref._frozen.n_recordings == 1  # recorded once, then replayed
    assert np.array_equal(first, traced) and np.array_equal(again, traced)


def test_mitsuba_casting_alone_gives_the_render(scene):
    ref = mr.Reference(scene, variant="llvm_ad_rgb")
    assert np.array_equal(bench.mitsuba_cast(ref)(), ref.render())


def test_bench_times_every_contender_in_one_run(scene):
    row = bench.frames(scene, "llvm", "cpu-ii", frames=1, warmup=1)
    assert row["gridrt_frozen"]
    for k in ("gridrt_frame_s", "mitsuba_frozen_s", "mitsuba_traced_s", "mitsuba_cast_s"):
        assert row[k] > 0, k
    assert row["mitsuba_cast_max_abs"] == 0.0
    assert row["psnr_srgb_vs_mitsuba"] > 40


def test_hit_rates_time_both_frozen_calls_at_every_size(scene):
    row = bench.hit_rates(scene, "llvm", frames=1, warmup=1, sizes=((16, 12), (32, 24)))
    for size, rays in (("16x12", 16 * 12), ("32x24", 32 * 24)):
        r = row[f"hits_{size}"]
        assert r["rays"] == rays
        for k in ("gridrt_mrays", "gridrt_kernel_mrays", "mitsuba_mrays"):
            assert r[k] > 0, (size, k)
    assert row["rays"] == 16 * 12 and row["gridrt_mrays"] == row["hits_16x12"]["gridrt_mrays"]


def test_bench_reports_a_render_that_does_not_freeze(scene, monkeypatch):
    traced = mr.Reference.render

    def no_freeze(self, frozen=False):
        if frozen:
            raise RuntimeError("cannot record")
        return traced(self)
    monkeypatch.setattr(mr.Reference, "render", no_freeze)
    row = bench.frames(scene, "llvm", "cpu-ii", frames=1, warmup=1)
    assert row["mitsuba_frozen_s"] is None and row["mitsuba_cast_s"] is None and row["mitsuba_traced_s"] > 0
    assert "cannot record" in row["mitsuba_frozen_error"]
