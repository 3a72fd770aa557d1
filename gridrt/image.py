"""Image encoding and files: sRGB transfer, PNG (8-bit sRGB) and EXR (linear float) via OpenImageIO."""
from __future__ import annotations

import os

import numpy as np


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """sRGB transfer function (IEC 61966-2-1) of linear values clamped to [0, 1]; same shape, float64.

    NaN stays NaN, so comparisons built on it still see a broken pixel.
    """
    x = np.clip(np.asarray(linear, np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def write_image(path: str, image: np.ndarray) -> str:
    """Write an image by extension: ``.exr`` linear float32, ``.png`` 8-bit sRGB-encoded.

    image: (H, W, 3) linear float, or (H, W, 3) uint8 already display-ready (PNG only). Writes to
    a temporary file first and renames it, so an existing image is never left half written (and
    nothing is left behind on failure). Creates the parent directory; returns the path.
    """
    import OpenImageIO as oiio

    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"image must have shape (H, W, 3), got {img.shape}")
    ext = os.path.splitext(path)[1].lower()
    if ext == ".exr":
        if img.dtype == np.uint8:
            raise ValueError("EXR files hold linear float images, got uint8")
        # contiguous and aligned: OpenImageIO refuses a misaligned buffer (as numpy arrays
        # received from another process can be)
        data, fmt = np.require(img, np.float32, "CA"), oiio.FLOAT
    elif ext == ".png":
        data = img if img.dtype == np.uint8 else \
            np.round(srgb_encode(np.nan_to_num(img, nan=0.0)) * 255.0).astype(np.uint8)
        data, fmt = np.require(data, None, "CA"), oiio.UINT8
    else:
        raise ValueError(f"unsupported image extension {ext!r}: use .png or .exr")
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}{ext}"
    out = oiio.ImageOutput.create(tmp)
    if out is None:
        raise OSError(f"cannot write {path}: {oiio.geterror()}")
    spec = oiio.ImageSpec(data.shape[1], data.shape[0], data.shape[2], fmt)
    if ext == ".png":
        spec.attribute("oiio:ColorSpace", "sRGB")
    try:
        ok = out.open(tmp, spec) and out.write_image(data)
        err = out.geterror()
        out.close()
        if not ok:
            raise OSError(f"cannot write {path}: {err}")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path
