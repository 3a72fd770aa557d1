"""The image-quality gate: a gridrt render passes when it matches Mitsuba's ``whitted`` render.

``check(gridrt_img, mitsuba_img, gridrt_hits, aov, variant, scene, setting)`` compares a gridrt
frame with the reference of the same scene (harness.mitsuba_ref) and returns a ``GateResult``;
``keep_failure`` stores what a person needs to look at a failure. The thresholds depend on the
``Setting`` (size and sampling) they were measured at: ``CI`` (96 px, spp 1, every scene x
variant in ``make test``), ``BOUNCE`` (160 px, spp 2: enough pixels to see one bounce more or
less) and ``ANY`` (every other size, looser).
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
    off_pixels: float      # fraction of pixels off by more than 1/255 in sRGB, at most
    hit_agreement: float | None = None  # fraction of pixels whose primary hit is the triangle Mitsuba hits, at least


@dataclasses.dataclass(frozen=True)
class Allowance:
    """Looser thresholds for some variants on one scene of a setting, with what they measured."""
    scene: str
    variants: tuple[str, ...] | None  # None: every variant
    thresholds: Thresholds
    measured: str


@dataclasses.dataclass(frozen=True)
class Setting:
    """A size and sampling the gate runs at, with the thresholds correct renders meet there.

    width: image width (the height keeps the scene's aspect ratio), spp: samples per pixel axis;
    None: any. ``allowances`` are the documented exceptions, case by case.
    """
    name: str
    width: int | None
    spp: int | None
    thresholds: Thresholds
    allowances: tuple[Allowance, ...] = ()

    def thresholds_for(self, scene: str | None = None, variant: str | None = None) -> Thresholds:
        for a in self.allowances:
            if a.scene == scene and (a.variants is None or variant in a.variants):
                return a.thresholds
        return self.thresholds


# All thresholds live here, each beside the measurement that justifies it. fp16 is held to the
# thresholds of the other variants: its reference is rendered from the scene rounded to half
# precision as fp16 stores it (``STORED_AS``), so the rounding is no error of its own.
#
# Correct renders, measured on llvm_ad_rgb (Mitsuba 3.9.1 / Embree) against gridrt on all 16 scenes
# of scenes/*.toml with every variant, on a 2-core Intel Xeon:
#   CI (python -m harness validate --backend llvm --width 96): SSIM >= 0.9999997, PSNR(sRGB) >=
#     84.64 dB (stress_million, Moller-Trumbore), off pixels <= 0.014 %, hits >= 99.986 %; fp16
#     against its rounded scene >= 105.1 dB (stress_teapot_stadium); except the classic intersector
#     (gpu, gpu-ml) on stress_thin (SSIM 0.999594, PSNR 47.23 dB, off 0.029 %, hits 99.971 %) and
#     on stress_million (SSIM 0.999978, PSNR 62.73 dB).
#   BOUNCE (python -m harness validate --backend llvm --width 160 --spp 2): SSIM >= 0.999837,
#     PSNR >= 61.66 dB (Bunny, Moller-Trumbore; stress_million 62.54 dB, Dragon 64.14 dB, Dist_I
#     64.30 dB, fp16 61.82 dB: a few samples on a silhouette or shadow edge land on the other
#     side), off pixels <= 0.016 %, hits >= 99.984 %; except stress_thin (SSIM >= 0.999699, PSNR
#     51.46 dB with Moller-Trumbore, 53.57 dB fp16, 55.57 dB classic; off <= 0.057 %).
# Defects injected into gridrt alone (harness.defects; python -m harness defects, cpu-ii, on the
# same CPU: results/gate-defects.intel-xeon-2c.txt), on Dist_I, Alexandra and Pri_III:
#   CI:     SSIM <= 0.999847 and PSNR <= 51.52 dB (max_depth 1 on Pri_III; Phong exponent x 2
#           48.50-50.24 dB, lights 3% dimmer 42.58-45.10 dB, no specular 42.16-43.08 dB).
#   BOUNCE: SSIM <= 0.999812 and PSNR <= 56.35 dB (max_depth 1 on Pri_III).
# At CI the PSNR threshold sits 9.6 dB under the worst correct render and 23 dB over the best
# defect; at BOUNCE 3.7 dB under and 1.6 dB over: a thin margin, but the BOUNCE setting sees the
# extra bounce's pixels (max_depth 1 on Alexandra: 43.67 dB at CI, 45.66 dB at BOUNCE). The old
# thresholds (SSIM 0.99, 40 dB) let no-specular, ns x 2 and max_depth 1 through on SSIM and PSNR.
# Broken renders of tests/test_gate.py, measured at CI against the earlier reference:
#   shadows off:          SSIM 0.923 / 0.935, PSNR 26.2 / 23.5 dB, off 9.8 / 3.3 %  (Pri_III / Dist_I)
#   camera 1 px sideways: SSIM 0.846 / 0.771, PSNR 24.1 / 21.0 dB, hits 70.2 / 77.7 % (Bunny / Dist_I)
#   ior x 0.9:            SSIM 0.942, PSNR 28.5 dB, off 9.6 % (tree_glass); Dist_I see below.
#
# SSIM and PSNR average over the image and miss errors confined to a small region: with the
# glass of Dist_I (a few hundred pixels at width 96) given ior x 0.9, SSIM is 0.99915 and PSNR
# 48.2 dB (under CI's 75 dB now). The off-pixel fraction catches it too (0.51 %; 0.28 % for
# ior x 1.1, 0.93 % for 1/ior) while correct renders stay <= 0.06 %.
CI = Setting(
    "ci", 96, 1, Thresholds(ssim=0.99995, psnr_srgb=75.0, off_pixels=0.002, hit_agreement=0.999),
    allowances=(
        Allowance("stress_thin", ("gpu", "gpu-ml"), Thresholds(ssim=0.999, psnr_srgb=44.0, off_pixels=0.002,
                                                               hit_agreement=0.999),
                  "SSIM 0.999594, PSNR 47.23 dB, off 0.029 %, hits 99.971 %: the classic test lets rays "
                  "slip between the slivers' shared edges"),
        Allowance("stress_million", ("gpu", "gpu-ml"), Thresholds(ssim=0.9999, psnr_srgb=58.0, off_pixels=0.002,
                                                                  hit_agreement=0.999),
                  "SSIM 0.999978, PSNR 62.73 dB, off 0.014 %, hits 99.986 %"),
    ))
BOUNCE = Setting(
    "bounce", 160, 2, Thresholds(ssim=0.9995, psnr_srgb=58.0, off_pixels=0.002, hit_agreement=0.999),
    allowances=(
        Allowance("stress_thin", None, Thresholds(ssim=0.999, psnr_srgb=48.0, off_pixels=0.002, hit_agreement=0.999),
                  "SSIM >= 0.999699, PSNR 51.46 dB (Moller-Trumbore) / 55.57 dB (classic), off <= 0.057 %"),
    ))
# Any other size or sampling (python -m harness validate's default 256 px): the figures measured
# there (results/validation-summary/: llvm.amd-epyc-2c.csv, cuda.h100.csv, cuda.h200.csv, 256 px)
# reach SSIM 0.998938 and PSNR 41.72 dB (stress_thin, gpu-ii, CUDA), hits 99.99 %; with the
# reference reading the file (python -m harness validate --backend llvm --width 256 --variant
# gpu-ii --variant fp16, 2-core Intel Xeon) gpu-ii >= 43.27 dB and fp16 against its rounded scene
# >= 45.06 dB, SSIM >= 0.999309 (stress_thin both), hits >= 99.994 %.
ANY = Setting("any", None, None, Thresholds(ssim=0.998, psnr_srgb=40.0, off_pixels=0.002, hit_agreement=0.999))

SETTINGS = {s.name: s for s in (CI, BOUNCE, ANY)}

# Against Mitsuba's stock integrators on the ground-truth copies (harness.groundtruth), every fp32
# and fp64 variant: measured (python -m harness groundtruth --backend llvm, 96 px, Dist_I and
# Alexandra, 2-core Intel Xeon) SSIM 1.000000, PSNR >= 122.2 dB (diffuse copies), >= 97.2 dB
# (mirror copies), off pixels 0; the thresholds leave a wide margin under those, for other sizes
# and backends.
GROUND_TRUTH = Thresholds(ssim=0.9999, psnr_srgb=60.0, off_pixels=0.002)


def setting_for(width: int | None, spp: int | None) -> Setting:
    """The setting measured at this width and sampling, else ``ANY``."""
    for s in SETTINGS.values():
        if s.width == width and s.spp == spp:
            return s
    return ANY


def thresholds_for(variant: str | None = None, scene: str | None = None, setting: Setting = ANY) -> Thresholds:
    """The thresholds a gridrt variant is held to on a scene (its name) at a setting."""
    return setting.thresholds_for(scene, variant)


STORED_AS = {"fp16": np.float16}
"""gridrt variant -> the float type it stores vertices and normals in, where not float32: its
reference is rendered from them rounded so (``mitsuba_ref``'s ``stored_as``)."""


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
          scene: str | None = None, setting: Setting = ANY, thresholds: Thresholds | None = None) -> GateResult:
    """Gate a gridrt frame against the Mitsuba reference of the same scene.

    gridrt_img, mitsuba_img: (H, W, 3) linear RGB. gridrt_hits: ``Renderer.primary_hits()``, i.e.
    (t (H, W), tri (H, W) int32, -1 on a miss); aov: ``mitsuba_ref.render_aov()``, i.e.
    {'t', 'tri'}; the hit check runs when both are given. ``thresholds`` default to the
    variant's on the scene (its name) at ``setting`` (``thresholds_for``).
    """
    th = thresholds or thresholds_for(variant, scene, setting)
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
        if th.hit_agreement is not None and not agree >= th.hit_agreement:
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
