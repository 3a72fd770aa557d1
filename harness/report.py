"""``python -m harness report``: one static HTML page of everything the harness stored.

    python -m harness report [--results DIR] [--out DIR] [--profile default] [--thumb-width W] [--no-check]

writes ``DIR/report/index.html`` (default ``results/report/``), then opens it in headless Chromium
(``check_page``: every image loads, no script fails, the counters agree with the rows) and saves
``screenshot.png`` and ``row.png`` beside it (exit status 1 on a problem). The page is opened from disk: no
server, no framework, nothing fetched from the network (one inline style sheet and one inline
script). Its sections:

* **Validation**: one row per scene x variant of every validation run found (``harness validate``
  folders ``results/validation/<backend>/summary.json`` with their images, and the summaries kept
  in git under ``results/validation-summary/*.json|csv``, figures only): gridrt's image, Mitsuba's,
  the FLIP map (magma) and the absolute-difference map (``metrics.error_map``), then SSIM, PSNR,
  mean FLIP, off pixels, hit agreement and the gate's verdict. Rows filter by run, scene, variant
  and verdict and sort by any column (the inline script).
* **The paper's tables** II-XII beside ours, one set per platform and backend of
  ``results/runs/`` (``harness.tables`` builds them from the records, as ``tables`` does), each
  naming its CPU and card and the commit its records were measured at (or stored in).
* **Plots**: fps against grid size per scene with the paper's curves, the variants' speed against
  SSIM, and the ablation's speed-accuracy Pareto fronts (``results/ablation/``).
* **Stability**: ``results/stability.md`` (miss and error rates per intersector and precision).
* **Platform and protocol**: the machines, library versions, image sizes and what fps means.

Images are copied into ``report/img/`` downscaled to ``--thumb-width`` pixels (these go into git);
each links to its full-size original, which stays where the harness wrote it (outside git).

``gate_failures_page(root)`` writes the Validation section alone for the failing cases the gate
keeps under ``results/gate-failures/`` (``harness.gate.keep_failure``), beside their images.
"""
from __future__ import annotations

import argparse
import csv
import datetime
import glob
import html
import json
import math
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field

from .files import replacing

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
THUMB_WIDTH = 160

IMAGE_KINDS = ("gridrt", "mitsuba", "flip", "diff")
"""The pictures of a validation row, in column order."""
IMAGE_TITLES = {"gridrt": "gridrt", "mitsuba": "Mitsuba", "flip": "FLIP", "diff": "|difference| x8"}


# ---------------------------------------------------------------------------------------------
# validation cases and where they come from
# ---------------------------------------------------------------------------------------------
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
    return ValidationSet(f"run-{_slug(os.path.basename(folder))}", f"{backend} on {name}",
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
    return ValidationSet(f"kept-{_slug(stem)}", label, path, cases, info)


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


# ---------------------------------------------------------------------------------------------
# HTML pieces
# ---------------------------------------------------------------------------------------------
def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", str(text)).strip("-") or "x"


def esc(x) -> str:
    return html.escape(str(x), quote=True)


def fmt_metric(m: Metric, v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    if isinstance(v, float) and math.isinf(v):
        return "∞" if v > 0 else "−∞"
    if m.fmt == "ssim":
        return f"{v:.6f}"
    if m.fmt == "db":
        return f"{v:.2f}"
    if m.fmt == "flip":
        return f"{v:.5f}"
    return f"{100 * v:.3f}%"


def _sort_value(v) -> str:
    """A number for the inline script's sort (empty: missing, sorts last)."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    return "1e308" if v == math.inf else "-1e308" if v == -math.inf else repr(float(v))


def _md(text: str) -> str:
    import markdown
    return markdown.markdown(text, extensions=["tables"], output_format="html")


def _md_inline(text: str) -> str:
    out = _md(text)
    return out[3:-4] if out.startswith("<p>") and out.endswith("</p>") and out.count("<p>") == 1 else out


class Images:
    """Puts a row's pictures on the page: downscaled copies under ``folder`` (``width`` pixels
    wide) linking to the originals, or the originals themselves when ``width`` is None."""

    def __init__(self, page_dir: str, folder: str | None, width: int | None):
        self.page_dir, self.folder, self.width = page_dir, folder, width

    def rel(self, path: str) -> str:
        return os.path.relpath(path, self.page_dir).replace(os.sep, "/")

    def tag(self, path: str | None, dest: str, alt: str) -> str:
        if not path:
            return '<span class="noimg">—</span>'
        src = path
        if self.width is not None:
            src = os.path.join(self.folder, dest)
            thumbnail(path, src, self.width)
        return (f'<a href="{esc(self.rel(path))}"><img src="{esc(self.rel(src))}" alt="{esc(alt)}"></a>')


def thumbnail(src: str, dst: str, width: int) -> str:
    """``src`` (a PNG) scaled down to ``width`` pixels wide (kept as is when narrower), as PNG."""
    import OpenImageIO as oiio
    buf = oiio.ImageBuf(src)
    spec = buf.spec()
    if spec.width > width:
        height = max(1, round(spec.height * width / spec.width))
        buf = oiio.ImageBufAlgo.resize(buf, roi=oiio.ROI(0, width, 0, height, 0, 1, 0, spec.nchannels))
    os.makedirs(os.path.dirname(dst), exist_ok=True)
    tmp = dst + ".tmp.png"
    buf.set_write_format(oiio.UINT8)
    if not buf.write(tmp):
        raise OSError(f"cannot write {dst}: {buf.geterror()}")
    os.replace(tmp, dst)
    return dst


def validation_section(sets: list[ValidationSet], images: Images, title: str = "Validation") -> str:
    """The Validation section: the filters, and one row per case of every set."""
    cases = [(s, c) for s in sets for c in s.cases]
    failing = sum(c.verdict == "FAIL" for _, c in cases)
    errors = sum(c.verdict == "ERROR" for _, c in cases)

    def options(name, values):
        return (f'<label>{name} <select data-filter="{name}"><option value="">all</option>'
                + "".join(f'<option value="{esc(v)}">{esc(v)}</option>' for v in values) + "</select></label>")

    scenes = sorted({c.scene for _, c in cases})
    variants = list(dict.fromkeys(c.variant for _, c in cases))
    controls = ('<div class="filters">' + options("run", [s.key for s in sets]) + options("scene", scenes)
                + options("variant", variants) + options("verdict", ["PASS", "FAIL", "ERROR"])
                + f' <span class="count"><b id="shown">{len(cases)}</b> of <b id="total">{len(cases)}</b> '
                f'rows shown: <b id="failing">{failing}</b> failing the gate, <b id="errors">{errors}</b> '
                "that could not run</span></div>")
    head = ("<tr><th data-sort=\"text\">run</th><th data-sort=\"text\">scene</th><th data-sort=\"text\">variant"
            "</th>" + "".join(f"<th>{IMAGE_TITLES[k]}</th>" for k in IMAGE_KINDS)
            + "".join(f'<th data-sort="num" data-better="{m.better}" title="click to sort">{m.title}</th>'
                      for m in METRICS) + '<th data-sort="text">gate</th></tr>')
    # the row a picture of the page shows (README): the largest mean FLIP among rows with images
    pictured = max((c for _, c in cases if len(c.images) == len(IMAGE_KINDS)),
                   key=lambda c: c.figures.get("mean_flip") or 0.0, default=None)
    rows = []
    for s, c in cases:
        key = f"{s.key}/{_slug(c.scene)}/{_slug(c.variant)}"
        pics = "".join(
            f"<td class=\"pic\">{images.tag(c.images.get(k), f'{key}-{k}.png', f'{IMAGE_TITLES[k]}: {c.scene} {c.variant}')}</td>"
            for k in IMAGE_KINDS)
        figs = "".join(f'<td class="num" data-v="{_sort_value(c.figures.get(m.key))}">'
                       f"{fmt_metric(m, c.figures.get(m.key))}</td>" for m in METRICS)
        verdict = c.verdict
        why = "; ".join(c.reasons)
        rows.append(f'<tr class="case {verdict.lower()}" data-run="{esc(s.key)}" data-scene="{esc(c.scene)}" '
                    f'data-variant="{esc(c.variant)}" data-verdict="{verdict}"'
                    + (' id="pictured"' if c is pictured else "") + ">"
                    f'<td title="{esc(s.label)}">{esc(s.key)}</td><td>{esc(c.scene)}'
                    + (f'<br><small>{esc(c.size)}</small>' if c.size else "") + f"</td><td>{esc(c.variant)}</td>"
                    + pics + figs + f'<td class="verdict" title="{esc(why)}">{verdict}'
                    + (f'<br><small>{esc(why)}</small>' if why else "") + "</td></tr>")
    runs = "".join(f"<li><code>{esc(s.key)}</code>: {esc(s.label)}, {len(s.cases)} cases, "
                   f"{sum(c.verdict == 'FAIL' for c in s.cases)} failing, "
                   f"{sum(c.verdict == 'ERROR' for c in s.cases)} could not run "
                   f"(<code>{esc(_display_path(s.source))}</code>)</li>" for s in sets)
    intro = ("<p>gridrt against Mitsuba 3's <code>whitted</code> integrator on the same scene, camera and "
             "settings (<code>python -m harness validate</code>). SSIM and PSNR on the sRGB images clamped to "
             "[0, 1]; mean FLIP: NVIDIA's LDR-FLIP (OpenImageIO's <code>ImageBufAlgo.FLIP_diff</code>, 67 pixels "
             "per degree; 0 = identical, 1 = as different as can be), shown as a magma map; the difference map "
             "is the largest sRGB channel difference times 8; off pixels: differing by more than 1/255; hit "
             "agreement: primary hits on the triangle Mitsuba hits. The gate (<code>harness/gate.py</code>) "
             "judges SSIM, PSNR, off pixels and hits. Click an image for the full-size file, a column title to "
             "sort. A figure the run could not compute is shown as —.</p>")
    return (f'<section id="validation"><h2>{esc(title)}</h2>{intro}<ul class="runs">{runs}</ul>{controls}'
            f'<table id="cases" class="cases"><thead>{head}</thead><tbody>{"".join(rows)}</tbody></table></section>')


def _display_path(path: str) -> str:
    try:
        rel = os.path.relpath(path, REPO)
    except ValueError:
        return path
    return path if rel.startswith("..") else rel


def table_html(t) -> str:
    """A ``harness.tablefile.Table`` as HTML: the paper's columns shaded beside ours."""
    from .tablefile import md_value
    head = "".join(f'<th class="{_side(c)}">{esc(c)}</th>' for c in t.columns)
    body = "".join("<tr>" + "".join(f'<td class="{_side(c)}">{esc(md_value(c, v))}</td>' for c, v in zip(t.columns, r))
                   + "</tr>" for r in t.rows)
    notes = "".join(f"<p class=\"note\">{_md_inline(n)}</p>" for n in t.notes)
    return (f'<div class="table" id="t-{esc(_slug(t.stem))}"><h4>{esc(t.title)}</h4>{notes}<div class="scroll">'
            f'<table class="data"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div></div>')


def _side(column: str) -> str:
    return "paper" if column.startswith("paper") else "ours" if column.startswith("ours") else ""


# ---------------------------------------------------------------------------------------------
# the platforms of results/runs
# ---------------------------------------------------------------------------------------------
@dataclass
class Platform:
    """One platform x backend of the stored records, with the tables ``harness tables`` makes."""
    store: object
    backend: str
    name: str
    info: dict
    commits: list[str]
    dates: tuple[str, str]
    records: int


def _git(*args) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else None


def platforms_of(p, results: str) -> list[Platform]:
    """Every (platform, backend) of ``results/runs`` with records of profile ``p``."""
    from .runs import platform_name
    from .tables import groups
    out = []
    for store, backend in groups(p, os.path.join(results, "runs")):
        recs = [r for r in store.records() if r.get("config", {}).get("backend") == backend]
        info = (recs or store.records() or [{}])[0].get("platform") or {}
        commits = sorted({r["platform"]["commit"] for r in recs if r.get("platform", {}).get("commit")})
        if not commits:  # records made before they named their commit: the commit that stored them
            stored = _git("log", "-1", "--format=%h %cs", "--", os.path.relpath(store.folder, REPO))
            commits = [f"stored in {stored}"] if stored else []
        dates = sorted(r.get("date", "") for r in recs)
        out.append(Platform(store, backend, platform_name(info) if info else store.slug, info, commits,
                            (dates[0][:10], dates[-1][:10]) if dates else ("", ""), len(recs)))
    return out


def tables_section(p, plats: list[Platform]) -> str:
    from . import tables as T
    parts = ['<section id="tables"><h2>The paper\'s tables beside ours</h2>',
             f"<p>{_md_inline(p.describe())} Columns <code>paper_X</code> (shaded) hold the paper's figures "
             "(<code>harness/paper_numbers.toml</code>), <code>ours_X</code> ours, from the records under "
             "<code>results/runs/</code> (<code>python -m harness tables</code>).</p>",
             table_html(T.table_scenes())]
    for pl in plats:
        parts.append(f'<h3 id="p-{esc(_slug(pl.store.slug + "." + pl.backend))}">{esc(pl.name)} — '
                     f"{esc(pl.backend.upper())}</h3><p class=\"meta\">{_platform_line(pl)}</p>")
        for make in (T.table_vii, T.table_viii, T.table_ix_xi, T.table_xii, T.table_best_grid, T.table_quality,
                     T.table_hits, T.table_speed):
            parts.append(table_html(make(p, pl.store, pl.name, pl.backend)))
    parts.append("</section>")
    return "".join(parts)


def _platform_line(pl: Platform) -> str:
    gpu = ", ".join(f"{g['name']} (driver {g['driver']}, {g.get('memory') or '?'})" for g in pl.info.get("gpus") or [])
    return (f"CPU {esc(pl.info.get('cpu', '?'))}, {esc(pl.info.get('cores', '?'))} cores; "
            f"card: {esc(gpu or 'none (Dr.Jit LLVM backend)')}; Dr.Jit {esc(pl.info.get('drjit'))}, Mitsuba "
            f"{esc(pl.info.get('mitsuba'))}; {pl.records} records, measured {esc(pl.dates[0])} to {esc(pl.dates[1])}; "
            f"commit: {esc(', '.join(pl.commits) or 'not recorded')}.")


def plots_section(p, plats: list[Platform], results: str, img_dir: str, images: Images) -> str:
    from . import tables as T
    parts = ['<section id="plots"><h2>Plots</h2>',
             "<p>fps against grid size per scene, ours beside the paper's curves, each curve divided by its best "
             "(so shapes compare across machines); the variants' speed against SSIM to Mitsuba with the Pareto "
             "front; the ablation's speed-accuracy fronts.</p>"]
    for pl in plats:
        parts.append(f"<h3>{esc(pl.name)} — {esc(pl.backend.upper())}</h3><div class=\"plots\">")
        for plot in (T.plot_fps_vs_grid, T.plot_speed_accuracy):
            path = plot(p, pl.store, pl.name, pl.backend, img_dir)
            if path:
                parts.append(f'<figure><img src="{esc(images.rel(path))}" alt="{esc(os.path.basename(path))}">'
                             f"<figcaption>{esc(os.path.basename(path))}</figcaption></figure>")
        parts.append("</div>")
    ablation = os.path.join(results, "ablation")
    pngs = sorted(glob.glob(os.path.join(ablation, "*.png")))
    if pngs:
        parts.append("<h3>Ablation: the speed-accuracy trade</h3><div class=\"plots\">")
        for src in pngs:
            dst = os.path.join(img_dir, "ablation-" + os.path.basename(src))
            shutil.copyfile(src, dst)
            parts.append(f'<figure><img src="{esc(images.rel(dst))}" alt="{esc(os.path.basename(src))}">'
                         f"<figcaption>{esc(os.path.basename(src))}</figcaption></figure>")
        parts.append("</div>")
        for md in sorted(glob.glob(os.path.join(ablation, "summary.*.md"))):
            with open(md) as f:
                parts.append(f'<div class="md">{_md(_demote(f.read()))}</div>')
    parts.append("</section>")
    return "".join(parts)


def _demote(text: str, by: int = 2) -> str:
    """Markdown headings moved ``by`` levels down, to sit under the page's own."""
    return re.sub(r"^(#+)", lambda m: "#" * min(6, len(m.group(1)) + by), text, flags=re.MULTILINE)


def stability_section(results: str) -> str:
    path = os.path.join(results, "stability.md")
    if not os.path.isfile(path):
        return ('<section id="stability"><h2>Stability</h2><p>No <code>results/stability.md</code>: run '
                "<code>python -m harness stability</code>.</p></section>")
    with open(path) as f:
        text = f.read()
    text = re.sub(r"\A# [^\n]*\n", "", text)  # the page gives the title
    return f'<section id="stability"><h2>Stability</h2><div class="md">{_md(_demote(text, 1))}</div></section>'


def platform_section(p, plats: list[Platform], sets: list[ValidationSet]) -> str:
    from . import measure
    proto = measure.__doc__.split("\n\n")[1].replace("\n", " ")
    rows = "".join(f"<tr><td>{esc(pl.store.slug)}</td><td>{esc(pl.backend)}</td><td>{_platform_line(pl)}</td></tr>"
                   for pl in plats)
    sizes = sorted({c.size for s in sets for c in s.cases if c.size})
    return ('<section id="platform"><h2>Platform and protocol</h2>'
            f"<p>{_md_inline(p.describe())}</p><p>{_md_inline(proto)}</p>"
            f"<p>Validation image sizes: {esc(', '.join(sizes) or 'not recorded')}; runs: "
            + "; ".join(f"<code>{esc(s.key)}</code> {esc(s.label)}" for s in sets) + ".</p>"
            f'<table class="data"><thead><tr><th>records</th><th>backend</th><th>machine</th></tr></thead>'
            f"<tbody>{rows}</tbody></table></section>")


# ---------------------------------------------------------------------------------------------
# the page
# ---------------------------------------------------------------------------------------------
STYLE = """
body{font:14px/1.4 system-ui,sans-serif;margin:0 1.5em 3em;color:#1d1d1f;background:#fff}
header{position:sticky;top:0;background:#fff;border-bottom:1px solid #ddd;padding:.5em 0;z-index:2}
header h1{font-size:1.3em;margin:.2em 0}header nav a{margin-right:1em}
h2{margin-top:1.6em;border-bottom:2px solid #444}h3{margin-top:1.4em}h4{margin:1em 0 .3em}
table{border-collapse:collapse}td,th{border:1px solid #ddd;padding:2px 5px;vertical-align:middle}
th{background:#f3f3f3;position:sticky;top:0}
.cases th[data-sort]{cursor:pointer}.cases th.asc:after{content:" ▲"}.cases th.desc:after{content:" ▼"}
.cases td.pic{padding:1px}.cases img{display:block;width:var(--thumb);height:auto;image-rendering:pixelated}
.cases td.num{text-align:right;font-variant-numeric:tabular-nums}
tr.fail td.verdict{background:#f8d0d0;color:#900;font-weight:bold}tr.pass td.verdict{color:#060}
tr.error td.verdict{background:#eee;color:#555}
.filters{margin:.6em 0}.filters label{margin-right:1em}.count{margin-left:1em}
td.paper,th.paper{background:#eef3fb}td{font-variant-numeric:tabular-nums}
.scroll{overflow-x:auto}.note{margin:.2em 0;color:#444;font-size:.92em}.meta{color:#333}
.plots{display:flex;flex-wrap:wrap;gap:1em}.plots img{max-width:100%;height:auto}figure{margin:0}
.md table{margin:.5em 0}small{color:#555}.noimg{color:#999}
"""

SCRIPT = """
(function(){
  const table=document.getElementById('cases'); if(!table) return;
  const body=table.tBodies[0], rows=Array.from(body.rows);
  const filters=Array.from(document.querySelectorAll('select[data-filter]'));
  function apply(){
    let shown=0, failing=0, errors=0;
    for(const r of rows){
      const ok=filters.every(f=>!f.value||r.dataset[f.dataset.filter]===f.value);
      r.hidden=!ok;
      if(ok){shown++; failing+=r.dataset.verdict==='FAIL'; errors+=r.dataset.verdict==='ERROR';}
    }
    document.getElementById('shown').textContent=shown;
    document.getElementById('failing').textContent=failing;
    document.getElementById('errors').textContent=errors;
  }
  filters.forEach(f=>f.addEventListener('change',apply));
  const heads=Array.from(table.tHead.rows[0].cells);
  heads.forEach((th,i)=>{ if(!th.dataset.sort) return;
    th.addEventListener('click',()=>{
      const num=th.dataset.sort==='num';
      let dir=th.classList.contains('asc')?-1:th.classList.contains('desc')?1:(th.dataset.better==='high'?-1:1);
      heads.forEach(h=>h.classList.remove('asc','desc')); th.classList.add(dir>0?'asc':'desc');
      const key=r=>num?r.cells[i].dataset.v:r.cells[i].textContent;
      rows.sort((a,b)=>{const x=key(a),y=key(b);
        if(num){ if(x===''||y==='') return (x==='')-(y===''); return dir*(parseFloat(x)-parseFloat(y)); }
        return dir*x.localeCompare(y);});
      rows.forEach(r=>body.appendChild(r));
    });});
  apply();
})();
"""


def page(title: str, sections: list[str], nav: list[tuple[str, str]], thumb: int, subtitle: str) -> str:
    links = "".join(f'<a href="#{a}">{esc(t)}</a>' for a, t in nav)
    return ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width\"><title>{esc(title)}</title>"
            f"<link rel=\"icon\" href=\"data:,\"><style>{STYLE}:root{{--thumb:{thumb}px}}</style></head><body>"
            f"<header><h1>{esc(title)}</h1><div class=\"meta\">{subtitle}</div><nav>{links}</nav></header>"
            + "".join(sections) + f"<script>{SCRIPT}</script></body></html>\n")


def write_report(results: str, out: str | None = None, profile: str = "default",
                 thumb_width: int | None = THUMB_WIDTH) -> str:
    """Write ``out/index.html`` (default ``results/report/``) and its images; returns the page's path."""
    from .tables import PROFILES
    out = out or os.path.join(results, "report")
    img_dir = os.path.join(out, "img")
    if os.path.isdir(img_dir):
        shutil.rmtree(img_dir)  # the page and its images are made whole each time
    os.makedirs(img_dir)
    p = PROFILES[profile]
    images = Images(out, img_dir, thumb_width)
    sets = find_validation(results)
    plats = platforms_of(p, results)
    sections = [validation_section(sets, images), tables_section(p, plats),
                plots_section(p, plats, results, img_dir, images), stability_section(results),
                platform_section(p, plats, sets)]
    from .runs import commit
    when = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    subtitle = (f"Made by <code>python -m harness report</code> from <code>{esc(_display_path(results))}</code> at "
                f"{esc(when)}, commit {esc(commit() or 'unknown')}.")
    nav = [("validation", "Validation"), ("tables", "The paper's tables"), ("plots", "Plots"),
           ("stability", "Stability"), ("platform", "Platform and protocol")]
    path = os.path.join(out, "index.html")
    with replacing(path) as f:
        f.write(page("gridrt: results", sections, nav, thumb_width or THUMB_WIDTH, subtitle))
    return path


def gate_failures_page(root: str) -> str | None:
    """``root/index.html``: the Validation section of the failing cases kept under ``root`` (images in
    place). Returns its path, or None when nothing is kept there."""
    sets = [read_gate_failures(root)]
    if not sets[0].cases:
        return None
    path = os.path.join(root, "index.html")
    section = validation_section(sets, Images(root, None, None), title="Gate failures")
    with replacing(path) as f:
        f.write(page("gridrt: gate failures", [section], [("validation", "Validation")], 256,
                     f"The cases the image gate failed, kept in <code>{esc(_display_path(root))}</code>."))
    return path


def page_size(folder: str) -> int:
    """Bytes of the page and everything under its folder."""
    return sum(os.path.getsize(os.path.join(d, f)) for d, _, files in os.walk(folder) for f in files)


@dataclass
class PageCheck:
    """What a browser saw of a report page."""
    images: int                 # <img> elements
    broken: list[str]           # their sources that did not load (naturalWidth 0)
    errors: list[str]           # console errors, exceptions, failed loads
    rows: int                   # validation rows
    failing: int                # rows whose verdict is FAIL
    could_not_run: int          # rows whose verdict is ERROR
    counters: dict              # the page's own counters: shown, total, failing, errors

    def problems(self, rows: int | None = None, failing: int | None = None) -> list[str]:
        """What is wrong, against the expected numbers of rows and failing gates (None: not checked)."""
        out = [f"image did not load: {b}" for b in self.broken] + list(self.errors)
        if rows is not None and self.rows != rows:
            out.append(f"{self.rows} validation rows on the page, {rows} in the records")
        if failing is not None and self.failing != failing:
            out.append(f"{self.failing} failing gates on the page, {failing} in the records")
        if self.counters.get("total") != self.rows or self.counters.get("failing") != self.failing:
            out.append(f"the page's counters {self.counters} disagree with its {self.rows} rows, {self.failing} failing")
        return out


CHECK_JS = """(() => {
  const rows = [...document.querySelectorAll('#cases tbody tr')];
  const num = id => { const e = document.getElementById(id); return e ? parseInt(e.textContent) : null; };
  return {images: document.images.length,
          broken: [...document.images].filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src),
          rows: rows.length, failing: rows.filter(r => r.dataset.verdict === 'FAIL').length,
          could_not_run: rows.filter(r => r.dataset.verdict === 'ERROR').length,
          counters: {shown: num('shown'), total: num('total'), failing: num('failing'), errors: num('errors')}};
})()"""

PICTURED_JS = """(() => {
  const t = document.getElementById('cases'), r = document.getElementById('pictured');
  if (!t || !r) return null;
  r.hidden = false;
  t.tBodies[0].insertBefore(r, t.tBodies[0].firstChild);  // the header, then the pictured row
  window.scrollTo(0, 0);
  const a = t.tHead.getBoundingClientRect(), b = r.getBoundingClientRect();
  return {x: a.left + window.scrollX, y: a.top + window.scrollY, width: a.width, height: b.bottom - a.top};
})()"""


def check_page(path: str, screenshot: str | None = None, row_picture: str | None = None) -> PageCheck:
    """Open a report page in headless Chromium (``harness.browser``) and say what it saw; save the
    top of the page as ``screenshot`` and the table's header above its pictured row (the largest
    mean FLIP) as ``row_picture``."""
    from .browser import Browser
    with Browser() as b:
        pg = b.open(path)
        seen = pg.evaluate(CHECK_JS)
        if screenshot:
            pg.screenshot(screenshot, full_page=False)
        if row_picture:
            clip = pg.evaluate(PICTURED_JS)  # reorders the rows: last thing done on this page
            if clip:
                pg.screenshot(row_picture, full_page=True, clip=clip)
        errors = pg.errors
    return PageCheck(seen["images"], seen["broken"], errors, seen["rows"], seen["failing"], seen["could_not_run"],
                     seen["counters"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m harness report", description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", default=os.path.join(REPO, "results"), help="results folder (default results/)")
    ap.add_argument("--out", help="output folder (default RESULTS/report)")
    from .tables import PROFILES
    ap.add_argument("--profile", choices=tuple(PROFILES), default="default",
                    help="the tables profile whose records the tables show (default: default)")
    ap.add_argument("--thumb-width", type=int, default=THUMB_WIDTH,
                    help=f"width in pixels of the page's copies of the validation images (default {THUMB_WIDTH})")
    ap.add_argument("--no-check", action="store_true",
                    help="do not open the page in headless Chromium (which checks that every image loads and no "
                         "script fails, and saves screenshot.png and row.png beside the page)")
    args = ap.parse_args(argv)
    if args.thumb_width < 8:
        ap.error(f"--thumb-width must be at least 8, got {args.thumb_width}")
    if not os.path.isdir(args.results):
        ap.error(f"--results: no folder {args.results}")
    path = write_report(args.results, args.out, args.profile, args.thumb_width)
    folder = os.path.dirname(path)
    print(f"report: {path} ({page_size(folder) / 1e6:.1f} MB with its images)")
    if args.no_check:
        return 0
    from .browser import ChromiumMissing
    try:
        seen = check_page(path, os.path.join(folder, "screenshot.png"), os.path.join(folder, "row.png"))
    except ChromiumMissing as e:
        print(f"report: not checked in a browser: {e}", file=sys.stderr)
        return 0
    problems = seen.problems()
    print(f"report: checked in headless Chromium: {seen.images} images, {seen.rows} validation rows, "
          f"{seen.failing} failing; screenshot.png and row.png beside it"
          + ("" if not problems else f"; {len(problems)} problems:\n  " + "\n  ".join(problems)))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
