"""Image comparison metrics for linear-RGB renders, and image files.

All functions take (H, W, 3) float arrays of linear RGB (any float dtype) unless said otherwise.
Perceptual figures (SSIM, PSNR on sRGB, off-pixel fraction, error maps) are computed on the
sRGB-encoded image clamped to [0, 1], i.e. on what a display shows; ``psnr_linear`` compares the
radiometric values directly.

FLIP (``flip``, ``mean_flip``) is NVIDIA's LDR-FLIP (Andersson et al. 2020) as OpenImageIO's
``ImageBufAlgo.FLIP_diff`` computes it (or NVIDIA's ``flip_evaluator`` where OpenImageIO is
missing), on the linear image clamped to [0, 1] (what a display shows, as for SSIM), viewed at 67
pixels per degree. OpenImageIO is imported only by ``flip``, ``write_image`` and ``read_image``:
machines with neither still compute the other figures (``compare`` then gives ``mean_flip`` None).
"""
from __future__ import annotations

import math

import numpy as np

from gridrt.image import write_image  # noqa: F401  (part of this module's API)


def srgb(linear) -> np.ndarray:
    """sRGB transfer function (IEC 61966-2-1) of linear values clamped to [0, 1]; same shape, float64.

    Written here rather than taken from gridrt, so that the gate's metrics share no code with the
    renderer they judge (tests/test_metrics.py checks it against Mitsuba's ``linear_to_srgb``).
    NaN stays NaN, so comparisons built on it still see a broken pixel.
    """
    x = np.clip(np.asarray(linear, np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def _pair(a, b) -> tuple[np.ndarray, np.ndarray]:
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape:
        raise ValueError(f"images differ in shape: {a.shape} vs {b.shape}")
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"expected (H, W, 3) images, got {a.shape}")
    return a, b


def ssim(a, b) -> float:
    """Structural similarity of the sRGB-encoded images (skimage, 7x7 window, per channel, mean).

    Images smaller than the 7-pixel window use the largest odd window that fits.
    """
    from skimage.metrics import structural_similarity
    a, b = _pair(a, b)
    m = min(a.shape[:2])
    win = 7 if m >= 7 else (m if m % 2 else m - 1)
    if win < 3:
        raise ValueError(f"image too small for SSIM: {a.shape}")
    return float(structural_similarity(srgb(a), srgb(b), channel_axis=-1, data_range=1.0, win_size=win))


def _psnr(mse: float, peak: float) -> float:
    if mse == 0:
        return math.inf
    if peak <= 0:
        return -math.inf
    return float(10.0 * math.log10(peak * peak / mse))


def psnr_srgb(a, b) -> float:
    """PSNR in dB of the sRGB-encoded images, peak 1 (inf when identical)."""
    a, b = _pair(a, b)
    return _psnr(float(np.mean((srgb(a) - srgb(b)) ** 2)), 1.0)


def psnr_linear(a, b, peak: float | None = None) -> float:
    """PSNR in dB of the linear values, unclamped.

    ``peak`` defaults to the maximum of ``b``, the reference: HDR renders have no fixed white, so
    the figure is relative to the brightest value the reference holds.
    """
    a, b = _pair(a, b)
    a, b = a.astype(np.float64), b.astype(np.float64)
    if peak is None:
        peak = float(np.max(b))
    return _psnr(float(np.mean((a - b) ** 2)), float(peak))


def off_pixel_fraction(a, b, tol: float = 1 / 255) -> float:
    """Fraction of pixels whose sRGB value differs by more than ``tol`` in any channel."""
    a, b = _pair(a, b)
    return float(np.mean(np.max(np.abs(srgb(a) - srgb(b)), axis=2) > tol))


def error_map(a, b, gain: float = 8.0) -> np.ndarray:
    """Heat map of the sRGB difference: (H, W, 3) uint8, black = equal, through red and yellow to white.

    The per-pixel error is the maximum channel difference of the sRGB images, times ``gain``
    (so 1/8 of full scale saturates at the default gain).
    """
    a, b = _pair(a, b)
    e = np.clip(np.max(np.abs(srgb(a) - srgb(b)), axis=2) * gain, 0.0, 1.0)
    rgb = np.stack([np.clip(3 * e, 0, 1), np.clip(3 * e - 1, 0, 1), np.clip(3 * e - 2, 0, 1)], axis=-1)
    return np.round(rgb * 255).astype(np.uint8)


def flip(a, b) -> np.ndarray:
    """LDR-FLIP error of ``a`` (test) against ``b`` (reference): (H, W) float32 in [0, 1], 0 = equal.

    Computed by OpenImageIO 3.2+ (``ImageBufAlgo.FLIP_diff``), else by NVIDIA's ``flip_evaluator``
    (the two agree to 1e-4 per pixel: tests/test_metrics.py); raises ImportError without either.
    """
    a, b = _pair(a, b)
    ref, test = (np.ascontiguousarray(np.clip(np.nan_to_num(x), 0.0, 1.0), np.float32) for x in (b, a))
    try:
        import OpenImageIO as oiio
    except ImportError:
        oiio = None
    if oiio is not None and hasattr(oiio.ImageBufAlgo, "FLIP_diff"):
        out = oiio.ImageBufAlgo.FLIP_diff(oiio.ImageBuf(ref), oiio.ImageBuf(test), hdr=0)
        if out.has_error:
            raise ValueError(f"FLIP_diff: {out.geterror()}")
        return np.asarray(out.get_pixels(oiio.FLOAT)).reshape(a.shape[:2])
    try:
        import flip_evaluator
    except ImportError:
        raise ImportError("FLIP needs OpenImageIO 3.2 or later (ImageBufAlgo.FLIP_diff) or the flip-evaluator "
                          "package") from None
    err, _, _ = flip_evaluator.evaluate(ref, test, "LDR", inputsRGB=False, applyMagma=False, computeMeanError=False)
    return np.asarray(err, np.float32).reshape(a.shape[:2])


def mean_flip(a, b) -> float | None:
    """Mean of ``flip(a, b)`` over the image; None where neither OpenImageIO nor flip_evaluator is."""
    try:
        return float(np.mean(flip(a, b), dtype=np.float64))
    except ImportError:
        return None


def flip_heatmap(error: np.ndarray) -> np.ndarray:
    """A FLIP error map (H, W) in [0, 1] as NVIDIA's tool shows it: (H, W, 3) uint8 in magma."""
    from matplotlib import colormaps
    rgb = colormaps["magma"](np.clip(np.asarray(error, np.float64), 0.0, 1.0))[..., :3]
    return np.round(rgb * 255).astype(np.uint8)


def compare(a, b) -> dict:
    """All figures of ``a`` (test) against ``b`` (reference).

    Keys: ssim, psnr_srgb, psnr_linear (peak = max of b), off_pixels (fraction, tol 1/255 on sRGB),
    mean_flip (``mean_flip``; None where FLIP cannot be computed), max_abs (linear), mean_abs (linear).
    """
    a, b = _pair(a, b)
    diff = np.abs(a.astype(np.float64) - b.astype(np.float64))
    return {
        "ssim": ssim(a, b),
        "psnr_srgb": psnr_srgb(a, b),
        "psnr_linear": psnr_linear(a, b),
        "off_pixels": off_pixel_fraction(a, b),
        "mean_flip": mean_flip(a, b),
        "max_abs": float(diff.max()),
        "mean_abs": float(diff.mean()),
    }


# ---------------------------------------------------------------------------------------------
# files
# ---------------------------------------------------------------------------------------------
def read_image(path: str) -> np.ndarray:
    """Read back what ``write_image`` wrote: EXR as float32 linear, PNG as uint8 (H, W, C)."""
    import OpenImageIO as oiio
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise OSError(f"cannot open {path}: {oiio.geterror()}")
    spec = inp.spec()
    fmt = oiio.FLOAT if spec.format == oiio.FLOAT or path.lower().endswith(".exr") else oiio.UINT8
    data = inp.read_image(fmt)
    inp.close()
    return np.asarray(data).reshape(spec.height, spec.width, spec.nchannels)
