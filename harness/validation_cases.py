"""The validation runs the report shows: ``harness validate`` folders, the summaries kept in git, and
the cases the gate kept (``harness.gate.keep_failure``), read into ``ValidationSet``s of ``Case``s."""
from __future__ import annotations

import csv
import glob
import json
import os
from dataclasses import dataclass, field

from .htmlpage import slug


@dataclass(frozen=True)
class Metric:
    """A figure of a validation row: the key in the records, the column title, how to print it."""
    key: str
    title: str
    fmt: str          # 'ssim', 'db', 'flip', 'percent'
    better: str       # 'high' or 'low': which way is good (the sort starts there)


METRICS = (
    Metric("ssim", "SSIM", "ssim", "high"),
    Metric("psnr_srgb", "PSNR (dB)", "db", "high"),
    Metric("mean_flip", "mean FLIP", "flip", "low"),
    Metric("off_pixels", "off pixels", "percent", "low"),
    Metric("hit_agreement", "hit agreement", "percent", "high"),
)


@dataclass
class Case:
    """One scene x variant of a validation run: figures, verdict and the paths of its images."""
    scene: str
    variant: str
    passed: bool
    figures: dict
    reasons: list[str] = field(default_factory=list)
    images: dict[str, str] = field(default_factory=dict)   # kind -> full-size PNG path
    size: str | None = None
    error: bool = False     # the case could not run (no figures, no gate)

    @property
    def verdict(self) -> str:
        return "PASS" if self.passed else "ERROR" if self.error else "FAIL"

    @classmethod
    def from_result(cls, r: dict, images: dict[str, str]) -> "Case":
        """From one entry of ``harness validate``'s summary.json (or a gate.json)."""
        reasons = list(r.get("reasons") or ([r["error"]] if r.get("error") else []))
        size = f"{r['width']}x{r['height']}" if r.get("width") else None
        return cls(r["scene"], r["variant"], bool(r["passed"]), _numbers(r.get("figures", {})), reasons,
                   {k: p for k, p in images.items() if p and os.path.isfile(p)}, size, "error" in r)


@dataclass
class ValidationSet:
    """The cases of one validation run and what it ran on."""
    key: str               # short, unique: used in the page's filter and the image folder
    label: str
    source: str            # the file the cases were read from
    cases: list[Case]
    platform: dict | None = None


def _numbers(figures: dict) -> dict:
    """Figures with the 'inf' strings of the JSON records turned back into floats."""
    out = {}
    for k, v in figures.items():
        if isinstance(v, str) and v in ("inf", "-inf", "nan"):
            v = float(v)
        out[k] = v
    return out


def _platform_label(info: dict | None) -> str | None:
    if not info:
        return None
    from .runs import platform_name
    return platform_name(info)


def read_validation_run(summary: str) -> ValidationSet:
    """A ``harness validate`` output folder's summary.json and the images beside it."""
    with open(summary) as f:
        doc = json.load(f)
    folder = os.path.dirname(summary)
    cases = []
    for r in doc["results"]:
        d = os.path.join(folder, r["scene"])
        v = r["variant"]
        cases.append(Case.from_result(r, {"gridrt": os.path.join(d, f"{v}.png"),
                                          "mitsuba": os.path.join(d, "mitsuba.png"),
                                          "flip": os.path.join(d, f"{v}-flip.png"),
                                          "diff": os.path.join(d, f"{v}-error.png")}))
    info = doc.get("platform")
    backend = doc.get("backend", os.path.basename(folder))
    name = _platform_label(info) or "platform not recorded"
    return ValidationSet(f"run-{slug(os.path.basename(folder))}", f"{backend} on {name}",
                         summary, cases, info)


def read_validation_summary(path: str) -> ValidationSet:
    """A summary kept in git (results/validation-summary/<backend>.<machine>.{json,csv}): figures only."""
    stem = os.path.splitext(os.path.basename(path))[0]
    if path.endswith(".json"):
        with open(path) as f:
            doc = json.load(f)
        cases = [Case.from_result(r, {}) for r in doc["results"]]
        info = doc.get("platform")
    else:
        cases, info = [], None
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                figures = {m.key: _float(row.get(m.key)) for m in METRICS}
                figures["psnr_linear"] = _float(row.get("psnr_linear"))
                figures = {k: v for k, v in figures.items() if v is not None}
                cases.append(Case(row["scene"], row["variant"], row["gate"] == "PASS", figures,
                                  [x for x in (row.get("reasons") or "").split("; ") if x],
                                  error=row["gate"] != "PASS" and "ssim" not in figures))
    backend, _, machine = stem.partition(".")
    label = f"{backend} on {_platform_label(info) or machine} (kept summary, no images)"
    return ValidationSet(f"kept-{slug(stem)}", label, path, cases, info)


def _float(text) -> float | None:
    if text in (None, ""):
        return None
    try:
        return float(text)
    except ValueError:
        return None


def find_validation(results: str) -> list[ValidationSet]:
    """Every validation run under ``results/validation/*/`` and every summary kept in
    ``results/validation-summary/`` (a JSON and a CSV of the same stem count once)."""
    sets = [read_validation_run(p) for p in sorted(glob.glob(os.path.join(results, "validation", "*", "summary.json")))]
    kept = {}
    for p in sorted(glob.glob(os.path.join(results, "validation-summary", "*"))):
        stem, ext = os.path.splitext(os.path.basename(p))
        if ext == ".json" or (ext == ".csv" and stem not in kept):
            kept[stem] = p
    sets += [read_validation_summary(p) for _, p in sorted(kept.items())]
    return sets


def read_gate_failures(root: str) -> ValidationSet:
    """The cases ``gate.keep_failure`` kept under root/<scene>-<variant>/ (gate.json and images).

    A FLIP map (flip.png) is made from the kept EXR images where it is missing and OpenImageIO can.
    """
    cases = []
    for path in sorted(glob.glob(os.path.join(root, "*", "gate.json"))):
        folder = os.path.dirname(path)
        with open(path) as f:
            r = json.load(f)
        flip = os.path.join(folder, "flip.png")
        if not os.path.isfile(flip):
            _flip_png(os.path.join(folder, "gridrt.exr"), os.path.join(folder, "mitsuba.exr"), flip)
        cases.append(Case.from_result(r, {"gridrt": os.path.join(folder, "gridrt.png"),
                                          "mitsuba": os.path.join(folder, "mitsuba.png"), "flip": flip,
                                          "diff": os.path.join(folder, "error.png")}))
    return ValidationSet("gate-failures", "gate failures", root, cases)


def _flip_png(test_exr: str, ref_exr: str, out: str) -> None:
    from . import metrics
    try:
        a, b = metrics.read_image(test_exr)[..., :3], metrics.read_image(ref_exr)[..., :3]
        metrics.write_image(out, metrics.flip_heatmap(metrics.flip(a, b)))
    except (ImportError, OSError, ValueError):  # no OpenImageIO, no EXR kept, or unequal sizes: no FLIP map
        pass
