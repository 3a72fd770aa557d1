"""Image encoding and files: sRGB transfer, PNG (8-bit sRGB) and EXR (linear float) via OpenImageIO."""
from __future__ import annotations

import os

import numpy as np


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """Linear RGB (..., 3) -> sRGB-encoded values in [0, 1] (clamped first), float32."""
    x = np.clip(np.nan_to_num(np.asarray(linear, np.float64), nan=0.0), 0.0, 1.0)
    out = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return out.astype(np.float32)


def write_image(path: str, image: np.ndarray) -> str:
    """Write (H, W, 3) linear RGB: ``.exr``/``.hdr`` as linear float, anything else 8-bit sRGB.

    Writes to a temporary file first and renames it, so an existing image is never left half
    written. Returns the path.
    """
    import OpenImageIO as oiio

    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"image must have shape (H, W, 3), got {img.shape}")
    ext = os.path.splitext(path)[1].lower()
    if ext in (".exr", ".hdr"):
        data, fmt = np.ascontiguousarray(img, np.float32), oiio.FLOAT
    elif img.dtype == np.uint8:
        data, fmt = np.ascontiguousarray(img), oiio.UINT8
    else:
        data, fmt = np.round(srgb_encode(img) * 255.0).astype(np.uint8), oiio.UINT8
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}{ext}"
    out = oiio.ImageOutput.create(tmp)
    if out is None:
        raise ValueError(f"cannot write {path!r}: {oiio.geterror()}")
    spec = oiio.ImageSpec(data.shape[1], data.shape[0], data.shape[2], fmt)
    if not (out.open(tmp, spec) and out.write_image(data)):
        err = out.geterror()
        out.close()
        raise OSError(f"cannot write {path!r}: {err}")
    out.close()
    os.replace(tmp, path)
    return path
