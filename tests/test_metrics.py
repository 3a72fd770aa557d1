"""harness.metrics: figures with known answers, and image files that survive a round trip."""
from __future__ import annotations

import math

import numpy as np
import pytest

from harness import metrics as M


def _img(seed=0, h=24, w=32):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, 1.0, (h, w, 3)).astype(np.float32)


def test_srgb_transfer_points():
    x = np.array([0.0, 0.0031308, 0.5, 1.0, 2.0, -1.0])
    y = M.srgb(x)
    assert y[0] == 0 and abs(y[1] - 0.04045) < 1e-5
    assert abs(y[2] - 0.735357) < 1e-5
    assert y[3] == pytest.approx(1.0) and y[4] == pytest.approx(1.0) and y[5] == 0


def test_srgb_agrees_with_mitsuba_and_gridrt():
    """The gate's own sRGB curve is Mitsuba's ``linear_to_srgb`` (float32) and gridrt's encoder."""
    import gridrt  # noqa: F401  (before mitsuba)
    from gridrt.image import srgb_encode
    mi = pytest.importorskip("mitsuba")
    x = np.linspace(0.0, 1.0, 4097)
    variant = mi.variant()
    mi.set_variant("scalar_rgb")
    try:
        theirs = np.array([mi.math.linear_to_srgb(float(v)) for v in x])
    finally:
        if variant is not None:
            mi.set_variant(variant)
    assert np.abs(M.srgb(x) - theirs).max() < 1e-6
    assert np.array_equal(M.srgb(x), srgb_encode(x))


def test_identical_images():
    a = _img()
    assert M.ssim(a, a) == pytest.approx(1.0)
    assert M.psnr_srgb(a, a) == math.inf
    assert M.psnr_linear(a, a) == math.inf
    assert M.off_pixel_fraction(a, a) == 0.0
    assert not M.error_map(a, a).any()
    c = M.compare(a, a)
    assert c["ssim"] == pytest.approx(1.0) and c["psnr_srgb"] == math.inf and c["max_abs"] == 0


def test_known_noise_gives_known_psnr():
    # a constant sRGB offset of delta everywhere: PSNR = -20 log10(delta)
    rng = np.random.default_rng(1)
    enc = rng.uniform(0.2, 0.8, (40, 40, 3))
    delta = 0.01
    dec = lambda e: np.where(e <= 0.04045, e / 12.92, ((e + 0.055) / 1.055) ** 2.4)  # noqa: E731
    a, b = dec(enc + delta), dec(enc)
    assert M.psnr_srgb(a, b) == pytest.approx(-20 * math.log10(delta), abs=1e-6)
    # linear: +-sigma noise of known mse against a reference with peak 2
    b = np.full((50, 50, 3), 0.5)
    b[0, 0, 0] = 2.0
    signs = np.where(rng.uniform(size=b.shape) < 0.5, -1.0, 1.0)
    a = b + 0.02 * signs
    assert M.psnr_linear(a, b) == pytest.approx(10 * math.log10(4 / 0.02 ** 2), abs=1e-9)
    assert M.psnr_linear(a, b, peak=1.0) == pytest.approx(10 * math.log10(1 / 0.02 ** 2), abs=1e-9)


def test_ssim_drops_with_noise():
    a = _img(2)
    rng = np.random.default_rng(3)
    little = np.clip(a + rng.normal(0, 0.002, a.shape), 0, 1)
    much = np.clip(a + rng.normal(0, 0.1, a.shape), 0, 1)
    assert 0.99 < M.ssim(little, a) < 1.0
    assert M.ssim(much, a) < M.ssim(little, a)


def test_off_fraction_of_one_pixel():
    a = np.full((10, 20, 3), 0.25, np.float32)
    b = a.copy()
    b[3, 7, 1] = 0.5
    assert M.off_pixel_fraction(b, a) == pytest.approx(1 / 200)
    # below the 1/255 sRGB tolerance it does not count
    c = a.copy()
    c[3, 7, 1] = 0.2502
    assert M.off_pixel_fraction(c, a) == 0.0
    m = M.error_map(b, a)
    assert m.dtype == np.uint8 and m.shape == (10, 20, 3)
    assert m[3, 7].max() == 255 and np.count_nonzero(m.max(-1)) == 1


def test_shape_mismatch_raises():
    with pytest.raises(ValueError, match="shape"):
        M.compare(_img(h=8), _img(h=9))


def test_round_trip_png_and_exr(tmp_path):
    pytest.importorskip("OpenImageIO")
    a = _img(4)
    a[0, 0] = [3.5, -0.25, 1e-4]  # HDR and negative values survive EXR
    exr = M.write_image(str(tmp_path / "sub" / "a.exr"), a)
    back = M.read_image(exr)
    assert back.dtype == np.float32 and np.array_equal(back, a)
    png = M.write_image(str(tmp_path / "a.png"), a)
    back = M.read_image(png)
    assert back.dtype == np.uint8 and back.shape == a.shape
    assert np.array_equal(back, np.round(M.srgb(a) * 255).astype(np.uint8))
    # a uint8 error map is written as is
    m = M.error_map(a, np.zeros_like(a))
    assert np.array_equal(M.read_image(M.write_image(str(tmp_path / "e.png"), m)), m)


# ---------------------------------------------------------------------------------------------
# FLIP
# ---------------------------------------------------------------------------------------------
def test_flip_is_zero_on_identical_images_and_grows_with_the_error():
    a = _img(3)
    assert M.mean_flip(a, a) == 0.0 and not M.flip(a, a).any()
    small, large = a.copy(), a.copy()
    small[:, :8] *= 0.9
    large[:, :8] *= 0.3
    f_small, f_large = M.flip(small, a), M.flip(large, a)
    assert f_small.shape == a.shape[:2] and f_small.dtype == np.float32
    assert 0 < f_small.mean() < f_large.mean() <= 1.0
    assert f_large[:, :6].mean() > 10 * f_large[:, 16:].mean()  # the error map is where the error is
    assert M.compare(large, a)["mean_flip"] == pytest.approx(float(f_large.mean()), rel=1e-6)


def test_flip_is_nvidias():
    # OpenImageIO's FLIP_diff against NVIDIA's own implementation (flip-evaluator), LDR, linear input
    flip_evaluator = pytest.importorskip("flip_evaluator")
    rng = np.random.default_rng(5)
    ref = rng.uniform(0, 1, (48, 64, 3)).astype(np.float32)
    test = np.clip(ref + rng.normal(0, 0.1, ref.shape), 0, 1).astype(np.float32)
    test[5:20, 5:20] = 0
    theirs, mean, _ = flip_evaluator.evaluate(ref, test, "LDR", inputsRGB=False, applyMagma=False)
    ours = M.flip(test, ref)
    assert np.max(np.abs(ours - np.squeeze(theirs))) < 1e-4
    assert M.mean_flip(test, ref) == pytest.approx(mean, abs=1e-5)


def test_flip_heatmap_is_magma():
    rgb = M.flip_heatmap(np.array([[0.0, 0.5, 1.0]]))
    assert rgb.shape == (1, 3, 3) and rgb.dtype == np.uint8
    assert rgb[0, 0].max() < 10 and tuple(rgb[0, 2]) == (252, 253, 191)  # magma's black and pale yellow ends


def test_flip_without_openimageio_uses_nvidias(monkeypatch):
    pytest.importorskip("flip_evaluator")
    a, b = _img(7), _img(8)
    with_oiio = M.flip(a, b)
    import sys
    monkeypatch.setitem(sys.modules, "OpenImageIO", None)  # import fails, as on a machine without it
    assert np.max(np.abs(M.flip(a, b) - with_oiio)) < 1e-4
    monkeypatch.setitem(sys.modules, "flip_evaluator", None)
    assert M.mean_flip(a, b) is None and M.compare(a, b)["mean_flip"] is None
    with pytest.raises(ImportError, match="flip-evaluator"):
        M.flip(a, b)
