"""Image encoding and files: sRGB transfer; PNG and JPEG (8-bit sRGB), EXR, HDR and TIFF (linear float)
via OpenImageIO."""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """sRGB transfer function (IEC 61966-2-1) of linear values clamped to [0, 1]; same shape, float64.

    NaN stays NaN, so comparisons built on it still see a broken pixel.
    """
    x = np.clip(np.asarray(linear, np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def _srgb8(linear: np.ndarray, pixels_at_once: int = 1 << 20) -> np.ndarray:
    """(H, W, C) uint8 sRGB of a linear image (NaN as 0), encoded a band of rows at a time: the
    float64 temporaries of ``srgb_encode`` stay small however big the image (20000 x 20000 would
    need about 40 GB of them at once)."""
    out = np.empty(linear.shape, np.uint8)
    rows = max(1, pixels_at_once // max(1, linear.shape[1]))
    for r in range(0, linear.shape[0], rows):
        out[r:r + rows] = np.round(srgb_encode(np.nan_to_num(linear[r:r + rows], nan=0.0)) * 255.0)
    return out


@dataclass(frozen=True)
class ImageFormat:
    """How an extension is written: OpenImageIO's format name, and whether pixels are stored as
    8-bit sRGB (display images) or as linear float32 (radiance)."""
    oiio_format: str
    srgb8: bool


FORMATS = {".png": ImageFormat("png", True), ".jpg": ImageFormat("jpeg", True), ".jpeg": ImageFormat("jpeg", True),
           ".exr": ImageFormat("openexr", False), ".hdr": ImageFormat("hdr", False),
           ".tif": ImageFormat("tiff", False), ".tiff": ImageFormat("tiff", False)}
"""Extensions ``write_image`` writes (case-insensitive)."""


def image_format(path: str) -> ImageFormat:
    """The format of an output name by its extension; ValueError naming the ones there are."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in FORMATS:
        raise ValueError(f"cannot write {path!r}: unsupported image extension {ext or '(none)'!r}; use "
                         f"{', '.join(FORMATS)} (8-bit sRGB: .png, .jpg; linear float: .exr, .hdr, .tif)")
    return FORMATS[ext]


def temporary_name(path: str) -> str:
    """Where ``path`` is written before it is renamed into place: hidden, beside it, ending in
    ``.tmp``, so that no glob of the real extension (``*.exr``) matches it."""
    folder, name = os.path.split(os.path.abspath(path))
    return os.path.join(folder, f".{name}.{os.getpid()}.tmp")


def write_image(path: str, image: np.ndarray) -> str:
    """Write an image by extension (``FORMATS``): .png and .jpg 8-bit sRGB-encoded; .exr, .hdr and
    .tif linear float32.

    image: (H, W, 3) linear float, or (H, W, 3) uint8 already display-ready (8-bit formats only).
    Writes ``temporary_name(path)`` first and renames it, so an existing image is never left half
    written (and nothing is left behind on failure or an interrupt). Creates the parent
    directory; returns the path.
    """
    import OpenImageIO as oiio

    fmt = image_format(path)
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"image must have shape (H, W, 3), got {img.shape}")
    # contiguous and aligned: OpenImageIO refuses a misaligned buffer (as numpy arrays received
    # from another process can be)
    if fmt.srgb8:
        data, pixel = (np.require(img, None, "CA") if img.dtype == np.uint8 else _srgb8(img)), oiio.UINT8
    else:
        if img.dtype == np.uint8:
            raise ValueError(f"{os.path.splitext(path)[1]} files hold linear float images, got uint8")
        data, pixel = np.require(img, np.float32, "CA"), oiio.FLOAT
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = temporary_name(path)
    out = oiio.ImageOutput.create(fmt.oiio_format)
    if out is None:
        raise OSError(f"cannot write {path}: {oiio.geterror()}")
    spec = oiio.ImageSpec(data.shape[1], data.shape[0], data.shape[2], pixel)
    if fmt.srgb8:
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
