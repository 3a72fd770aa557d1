"""The image-quality gate: a gridrt render passes when it matches Mitsuba's ``whitted`` render.

``check(gridrt_img, mitsuba_img, gridrt_hits, aov)`` compares a gridrt frame with the reference of
the same scene (harness.mitsuba_ref) and returns a ``GateResult``; ``keep_failure`` stores what a
person needs to look at a failure.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import re

import numpy as np

from . import metrics


@dataclasses.dataclass(frozen=True)
class Thresholds:
    ssim: float            # SSIM of the sRGB images, at least
    psnr_srgb: float       # PSNR of the sRGB images in dB, at least
    hit_agreement: float   # fraction of pixels whose primary hit is the triangle Mitsuba hits, at least
    off_pixels: float      # fraction of pixels off by more than 1/255 in sRGB, at most


# All thresholds live here.
#
# Measured at width 96 on llvm_ad_rgb (Mitsuba 3.9.1 / Embree) against gridrt on all 16 scenes of
# scenes/*.toml, every variant but fp16 (python -m harness validate --backend llvm --width 96):
#   SSIM 1.000000 and PSNR(sRGB) >= 84.6 dB, off pixels <= 0.014 %, hits >= 99.986 % everywhere,
#   except the classic intersector (gpu, gpu-ml) on stress_thin: SSIM 0.999602, PSNR 47.2 dB,
#   off 0.029 %, hits 99.971 %; and on stress_million: SSIM 0.999978, PSNR 62.7 dB.
# Deliberately broken renders (tests/test_gate.py), same setup:
#   shadows off:          SSIM 0.923 / 0.935, PSNR 26.2 / 23.5 dB, off 9.8 / 3.3 %  (Pri_III / Dist_I)
#   camera 1 px sideways: SSIM 0.846 / 0.771, PSNR 24.1 / 21.0 dB, hits 70.2 / 77.7 % (Bunny / Dist_I)
#   ior x 0.9:            SSIM 0.942, PSNR 28.5 dB, off 9.6 % (tree_glass); Dist_I see below.
#
# SSIM and PSNR average over the image and miss errors confined to a small region: with the
# glass of Dist_I (a few hundred pixels at width 96) given ior x 0.9, SSIM is 0.99915 and PSNR
# 48.2 dB (even 1/ior gives 0.9952 and 40.3 dB), all passing. The off-pixel fraction catches it
# (0.51 %; 0.28 % for ior x 1.1, 0.93 % for 1/ior) while correct renders stay <= 0.03 %.
THRESHOLDS = Thresholds(ssim=0.99, psnr_srgb=40.0, hit_agreement=0.999, off_pixels=0.002)

# fp16 stores vertices and normals in half precision (11-bit significand: positions move by up to
# 2^-11 of their magnitude), so silhouettes and shadow edges shift by a fraction of a pixel and
# some primary hits land on the neighbouring triangle. Measured (same setup): SSIM >= 0.9804
# (stress_thin; >= 0.9971 elsewhere), PSNR >= 28.6 dB (stress_thin; >= 40.1 elsewhere), hit
# agreement >= 99.056 % (Bunny), off pixels <= 11.0 % (Bunny). Its gate only catches gross errors.
VARIANT_THRESHOLDS = {
    "fp16": Thresholds(ssim=0.97, psnr_srgb=25.0, hit_agreement=0.985, off_pixels=0.2),
}


def thresholds_for(variant: str | None) -> Thresholds:
    """The thresholds a gridrt variant is held to."""
    return VARIANT_THRESHOLDS.get(variant, THRESHOLDS)


@dataclasses.dataclass
class GateResult:
    """Outcome of ``check``: ``passed``, the ``figures`` measured and, when failed, the ``reasons``."""
    passed: bool
    figures: dict
    reasons: list[str]
    thresholds: Thresholds

    def __bool__(self) -> bool:
        return self.passed

    def summary(self) -> str:
        f = self.figures
        parts = [f"SSIM {f['ssim']:.6f}", f"PSNR {f['psnr_srgb']:.2f} dB", f"off {100 * f['off_pixels']:.3f}%"]
        if "hit_agreement" in f:
            parts.append(f"hits {100 * f['hit_agreement']:.3f}%")
        verdict = "PASS" if self.passed else "FAIL: " + "; ".join(self.reasons)
        return ", ".join(parts) + " -> " + verdict

    def as_dict(self) -> dict:
        def clean(x):  # JSON has no inf
            return x if not (isinstance(x, float) and math.isinf(x)) else ("inf" if x > 0 else "-inf")
        return {"passed": self.passed, "reasons": list(self.reasons),
                "figures": {k: clean(v) for k, v in self.figures.items()},
                "thresholds": dataclasses.asdict(self.thresholds)}


def pixel_hit_agreement(gridrt_tri: np.ndarray, aov_tri: np.ndarray) -> float:
    """Fraction of pixels where both name the same triangle (misses, -1, agree with misses)."""
    a, b = np.asarray(gridrt_tri), np.asarray(aov_tri)
    if a.shape != b.shape:
        raise ValueError(f"hit maps differ in shape: {a.shape} vs {b.shape}")
    return float(np.mean(a.astype(np.int64) == b.astype(np.int64)))


def check(gridrt_img, mitsuba_img, gridrt_hits=None, aov=None, variant: str | None = None,
          thresholds: Thresholds | None = None) -> GateResult:
    """Gate a gridrt frame against the Mitsuba reference of the same scene.

    gridrt_img, mitsuba_img: (H, W, 3) linear RGB. gridrt_hits: ``Renderer.primary_hits()``, i.e.
    (t (H, W), tri (H, W) int32, -1 on a miss); aov: ``mitsuba_ref.render_aov()``, i.e.
    {'t', 'tri'}; the hit check runs when both are given. ``thresholds`` default to the
    variant's (``thresholds_for``).
    """
    th = thresholds or thresholds_for(variant)
    a, b = np.asarray(gridrt_img), np.asarray(mitsuba_img)
    reasons = []
    if a.shape != b.shape:
        raise ValueError(f"images differ in shape: gridrt {a.shape} vs Mitsuba {b.shape}")
    bad = int(np.count_nonzero(~np.isfinite(a)))
    figures = metrics.compare(np.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0), b)
    figures["nonfinite_pixels"] = bad
    if bad:
        reasons.append(f"{bad} non-finite values in the gridrt image")
    if not figures["ssim"] >= th.ssim:
        reasons.append(f"SSIM {figures['ssim']:.6f} < {th.ssim}")
    if not figures["psnr_srgb"] >= th.psnr_srgb:
        reasons.append(f"PSNR(sRGB) {figures['psnr_srgb']:.2f} dB < {th.psnr_srgb} dB")
    if not figures["off_pixels"] <= th.off_pixels:
        reasons.append(f"{100 * figures['off_pixels']:.3f}% of pixels off by > 1/255 (sRGB) > {100 * th.off_pixels:.1f}%")
    if gridrt_hits is not None and aov is not None:
        t, tri = gridrt_hits
        agree = pixel_hit_agreement(tri, aov["tri"])
        figures["hit_agreement"] = agree
        same = (np.asarray(tri) == aov["tri"]) & (aov["tri"] >= 0)
        if same.any():
            ta, tb = np.asarray(t, np.float64)[same], np.asarray(aov["t"], np.float64)[same]
            figures["t_max_rel"] = float(np.max(np.abs(ta - tb) / np.maximum(np.abs(tb), 1e-30)))
        if not agree >= th.hit_agreement:
            reasons.append(f"primary hits agree on {100 * agree:.3f}% of pixels < {100 * th.hit_agreement:.1f}%")
    return GateResult(passed=not reasons, figures=figures, reasons=reasons, thresholds=th)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]+", "_", str(name)) or "scene"


def keep_failure(scene: str, variant: str, gridrt_img, mitsuba_img, result: GateResult | None = None,
                 root: str = "results/gate-failures") -> dict[str, str]:
    """Write both images, the error map and the figures under ``root/<scene>-<variant>/``.

    Files: gridrt.{png,exr}, mitsuba.{png,exr}, error.png (``metrics.error_map``), gate.json, and
    ``root/index.html``, the report page of every failure kept there (``harness.report``).
    Without OpenImageIO the images are saved as .npy instead. Returns {what: path}.
    """
    out = os.path.join(root, f"{_safe(scene)}-{_safe(variant)}")
    os.makedirs(out, exist_ok=True)
    a = np.nan_to_num(np.asarray(gridrt_img, np.float32))
    b = np.asarray(mitsuba_img, np.float32)
    images = {"gridrt": a, "mitsuba": b, "error": metrics.error_map(a, b)}
    paths: dict[str, str] = {}
    try:
        import OpenImageIO  # noqa: F401
        for key, img in images.items():
            paths[key] = metrics.write_image(os.path.join(out, f"{key}.png"), img)
            if key != "error":
                paths[key + "_exr"] = metrics.write_image(os.path.join(out, f"{key}.exr"), img)
    except ImportError:
        for key, img in images.items():
            paths[key] = os.path.join(out, f"{key}.npy")
            np.save(paths[key], img)
    if result is not None:
        paths["figures"] = os.path.join(out, "gate.json")
        from harness.files import replacing
        with replacing(paths["figures"]) as fh:
            json.dump({"scene": scene, "variant": variant, **result.as_dict()}, fh, indent=2)
        from .report import gate_failures_page
        paths["page"] = gate_failures_page(root)
    return paths
