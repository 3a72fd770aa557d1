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
  ``results/runs/`` (the declarations of ``harness.paper_tables`` and ``harness.our_tables``, as
  ``tables`` writes them), each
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
import datetime
import glob
import math
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass

from .files import replacing
from .htmlpage import Images, display_path, esc, md, md_inline, page, slug, table_html
from .pagecheck import PageCheck, check_page, page_size
from .validation_cases import METRICS, Metric, ValidationSet, find_validation, read_gate_failures

__all__ = ["PageCheck", "check_page", "gate_failures_page", "main", "page_size", "write_report"]

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
THUMB_WIDTH = 160

IMAGE_KINDS = ("gridrt", "mitsuba", "flip", "diff")
"""The pictures of a validation row, in column order."""
IMAGE_TITLES = {"gridrt": "gridrt", "mitsuba": "Mitsuba", "flip": "FLIP", "diff": "|difference| x8"}


# ---------------------------------------------------------------------------------------------
# the validation section
# ---------------------------------------------------------------------------------------------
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
        key = f"{s.key}/{slug(c.scene)}/{slug(c.variant)}"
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
                   f"(<code>{esc(display_path(s.source))}</code>)</li>" for s in sets)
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

    def context(self, p):
        """The ``harness.tablespec.Context`` of its tables under profile p."""
        from .tablespec import Context
        return Context(p, self.store, self.backend, self.name)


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
    from .paper_tables import table_scenes
    from .tables import TABLES
    parts = ['<section id="tables"><h2>The paper\'s tables beside ours</h2>',
             f"<p>{md_inline(p.describe())} Columns <code>paper_X</code> (shaded) hold the paper's figures "
             "(<code>harness/paper_numbers.toml</code>), <code>ours_X</code> ours, from the records under "
             "<code>results/runs/</code> (<code>python -m harness tables</code>).</p>",
             table_html(table_scenes())]
    for pl in plats:
        parts.append(f'<h3 id="p-{esc(slug(pl.store.slug + "." + pl.backend))}">{esc(pl.name)} — '
                     f"{esc(pl.backend.upper())}</h3><p class=\"meta\">{_platform_line(pl)}</p>")
        parts += [table_html(spec.table(pl.context(p))) for spec in TABLES]
    parts.append("</section>")
    return "".join(parts)


def _platform_line(pl: Platform) -> str:
    gpu = ", ".join(f"{g['name']} (driver {g['driver']}, {g.get('memory') or '?'})" for g in pl.info.get("gpus") or [])
    return (f"CPU {esc(pl.info.get('cpu', '?'))}, {esc(pl.info.get('cores', '?'))} cores; "
            f"card: {esc(gpu or 'none (Dr.Jit LLVM backend)')}; Dr.Jit {esc(pl.info.get('drjit'))}, Mitsuba "
            f"{esc(pl.info.get('mitsuba'))}; {pl.records} records, measured {esc(pl.dates[0])} to {esc(pl.dates[1])}; "
            f"commit: {esc(', '.join(pl.commits) or 'not recorded')}.")


def plots_section(p, plats: list[Platform], results: str, img_dir: str, images: Images) -> str:
    from .our_tables import PLOTS
    parts = ['<section id="plots"><h2>Plots</h2>',
             "<p>fps against grid size per scene, ours beside the paper's curves, each curve divided by its best "
             "(so shapes compare across machines); the variants' speed against SSIM to Mitsuba with the Pareto "
             "front; the ablation's speed-accuracy fronts.</p>"]
    for pl in plats:
        parts.append(f"<h3>{esc(pl.name)} — {esc(pl.backend.upper())}</h3><div class=\"plots\">")
        for plot in PLOTS:
            path = plot.plot(pl.context(p), img_dir)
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
        for summary in sorted(glob.glob(os.path.join(ablation, "summary.*.md"))):
            with open(summary) as f:
                parts.append(f'<div class="md">{md(_demote(f.read()))}</div>')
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
    return f'<section id="stability"><h2>Stability</h2><div class="md">{md(_demote(text, 1))}</div></section>'


def platform_section(p, plats: list[Platform], sets: list[ValidationSet]) -> str:
    from . import measure
    proto = measure.__doc__.split("\n\n")[1].replace("\n", " ")
    rows = "".join(f"<tr><td>{esc(pl.store.slug)}</td><td>{esc(pl.backend)}</td><td>{_platform_line(pl)}</td></tr>"
                   for pl in plats)
    sizes = sorted({c.size for s in sets for c in s.cases if c.size})
    return ('<section id="platform"><h2>Platform and protocol</h2>'
            f"<p>{md_inline(p.describe())}</p><p>{md_inline(proto)}</p>"
            f"<p>Validation image sizes: {esc(', '.join(sizes) or 'not recorded')}; runs: "
            + "; ".join(f"<code>{esc(s.key)}</code> {esc(s.label)}" for s in sets) + ".</p>"
            f'<table class="data"><thead><tr><th>records</th><th>backend</th><th>machine</th></tr></thead>'
            f"<tbody>{rows}</tbody></table></section>")


# ---------------------------------------------------------------------------------------------
# the page
# ---------------------------------------------------------------------------------------------
def write_report(results: str, out: str | None = None, profile: str = "default",
                 thumb_width: int | None = THUMB_WIDTH) -> str:
    """Write ``out/index.html`` (default ``results/report/``) and its images; returns the page's path."""
    from .profiles import PROFILES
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
    subtitle = (f"Made by <code>python -m harness report</code> from <code>{esc(display_path(results))}</code> at "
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
                     f"The cases the image gate failed, kept in <code>{esc(display_path(root))}</code>."))
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m harness report", description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", default=os.path.join(REPO, "results"), help="results folder (default results/)")
    ap.add_argument("--out", help="output folder (default RESULTS/report)")
    from .profiles import PROFILES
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
