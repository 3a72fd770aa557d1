"""The HTML report, opened in headless Chromium: every image loads, no script fails, and the page
counts as many validation rows and failing gates as the records hold.

The report is built from a small fixture: a validation run of synthetic images gated for real
(some pass, one fails), a kept summary with a case that could not run, a few stored timing and
quality records of results/runs, the ablation plots and the stability report. Chromium is
Debian's ``chromium`` (``make setup`` installs it as root); without it these tests fail saying so.
"""
from __future__ import annotations

import glob
import json
import os
import shutil

import numpy as np
import pytest

from harness import gate, metrics, report
from harness.browser import ChromiumMissing, find_chromium

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "results")
RECORDS = ("frames__Pri_I__gpu-ii__llvm__*", "quality__Pri_I__*", "quality__Dragon__*")


@pytest.fixture(scope="module")
def chromium():
    try:
        return find_chromium()
    except ChromiumMissing as e:
        pytest.fail(str(e))


def _scene_image(seed: int, h: int = 24, w: int = 32) -> np.ndarray:
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w]
    base = np.stack([x / w, y / h, 0.5 + 0.0 * x], axis=-1)
    return (0.8 * base + 0.05 * rng.random((h, w, 3))).astype(np.float32)


def write_validation_run(folder: str) -> list[dict]:
    """A ``harness validate`` folder of two scenes x two variants, the second scene's fp16 broken."""
    results = []
    for si, scene in enumerate(("SceneA", "SceneB")):
        ref = _scene_image(si)
        d = os.path.join(folder, scene)
        metrics.write_image(os.path.join(d, "mitsuba.png"), ref)
        for variant in ("gpu-ii", "fp16"):
            img = ref.copy()
            if scene == "SceneB" and variant == "fp16":
                img[4:14, 6:20] = 0.0  # a hole: fails the gate
            res = gate.check(img, ref, variant=variant)
            metrics.write_image(os.path.join(d, f"{variant}.png"), img)
            metrics.write_image(os.path.join(d, f"{variant}-error.png"), metrics.error_map(img, ref))
            metrics.write_image(os.path.join(d, f"{variant}-flip.png"), metrics.flip_heatmap(metrics.flip(img, ref)))
            results.append({"scene": scene, "variant": variant, "width": 32, "height": 24, **res.as_dict()})
    with open(os.path.join(folder, "summary.json"), "w") as f:
        json.dump({"backend": "llvm", "results": results}, f)
    return results


@pytest.fixture(scope="module")
def fixture_results(tmp_path_factory):
    """(results folder, the validation records it holds)."""
    res = str(tmp_path_factory.mktemp("results"))
    records = write_validation_run(os.path.join(res, "validation", "llvm"))
    kept = [{"scene": "SceneA", "variant": "gpu", "passed": True, "reasons": [],
             "figures": {"ssim": 0.9999, "psnr_srgb": "inf", "off_pixels": 0.0, "hit_agreement": 1.0}},
            {"scene": "SceneA", "variant": "cpu-ii", "passed": False, "error": "BackendError: llvm only"}]
    os.makedirs(os.path.join(res, "validation-summary"))
    with open(os.path.join(res, "validation-summary", "cuda.h200.json"), "w") as f:
        json.dump({"backend": "cuda", "results": kept}, f)
    src = os.path.join(RESULTS, "runs", "amd-epyc-2c")
    dst = os.path.join(res, "runs", "amd-epyc-2c")
    os.makedirs(dst)
    for pattern in RECORDS:
        for p in glob.glob(os.path.join(src, pattern + ".json")):
            shutil.copy(p, dst)
    os.makedirs(os.path.join(res, "ablation"))
    for p in glob.glob(os.path.join(RESULTS, "ablation", "Pri_V.*.png")):
        shutil.copy(p, os.path.join(res, "ablation"))
    shutil.copy(os.path.join(RESULTS, "stability.md"), res)
    return res, records + kept


@pytest.fixture(scope="module")
def built(fixture_results, chromium):
    res, records = fixture_results
    path = report.write_report(res, thumb_width=16)
    return path, records


def test_report_in_a_browser(built):
    path, records = built
    folder = os.path.dirname(path)
    shot, row = os.path.join(folder, "screenshot.png"), os.path.join(folder, "row.png")
    seen = report.check_page(path, shot, row)
    failing = sum(not r["passed"] and "error" not in r for r in records)
    assert seen.problems(rows=len(records), failing=failing) == []
    assert seen.rows == 6 and seen.failing == 1 and seen.could_not_run == 1
    # 4 rows with 4 pictures each, the plots of Table VII's sweep and of the variants, the ablation's
    assert seen.images >= 16 + 2 + 1
    for p in (shot, row):
        assert metrics.read_image(p).shape[1] > 100
    with open(path) as f:
        text = f.read()
    for section in ("validation", "tables", "plots", "stability", "platform"):
        assert f'<section id="{section}">' in text
    # each platform's tables name its CPU, its card (none here) and the commit of its records
    assert "AMD EPYC, 2 cores — LLVM" in text and "card: none (Dr.Jit LLVM backend)" in text and "commit: " in text
    assert "Table VII: fps of RT(GPU-ii) over grid size" in text and "paper_1x1x1" in text


def test_report_filters_and_sorts(built):
    from harness.browser import Browser
    path, records = built
    with Browser() as b:
        pg = b.open(path)
        shown = pg.evaluate("""(() => { const s = document.querySelector('select[data-filter=verdict]');
            s.value = 'FAIL'; s.dispatchEvent(new Event('change'));
            return [...document.querySelectorAll('#cases tbody tr')].filter(r => !r.hidden)
                   .map(r => [r.dataset.scene, r.dataset.variant, document.getElementById('shown').textContent]); })()""")
        assert shown == [["SceneB", "fp16", "1"]]
        order = pg.evaluate("""(() => { const s = document.querySelector('select[data-filter=verdict]');
            s.value = ''; s.dispatchEvent(new Event('change'));
            const th = [...document.querySelectorAll('#cases th')].find(t => t.textContent === 'SSIM');
            th.click();  // higher is better: best first
            return [...document.querySelectorAll('#cases tbody tr')].map(r => r.cells[th.cellIndex].dataset.v); })()""")
        assert pg.errors == []
    values = [float(v) for v in order if v != ""]
    assert values == sorted(values, reverse=True) and len(values) == 5
    assert order[-1] == ""  # the case that could not run has no SSIM: last


def test_check_sees_a_broken_image_and_wrong_counts(built, tmp_path):
    path, records = built
    copy = tmp_path / "report"
    shutil.copytree(os.path.dirname(path), copy)
    victim = sorted(glob.glob(str(copy / "img" / "**" / "*-flip.png"), recursive=True))[0]
    os.remove(victim)
    seen = report.check_page(str(copy / "index.html"))
    problems = seen.problems(rows=len(records) + 1, failing=0)
    assert any("image did not load" in p and victim.endswith(p.rsplit("/", 1)[-1]) for p in problems)
    assert any("validation rows on the page" in p for p in problems)
    assert any("failing gates on the page" in p for p in problems)


def test_gate_failures_get_a_page(tmp_path, chromium):
    a = _scene_image(3)
    b = a.copy()
    b[2:10, 2:10] = 1.0
    result = gate.check(a, b)
    assert not result.passed
    gate.keep_failure("scene one", "gpu-ii", a, b, result, root=str(tmp_path))
    page = tmp_path / "index.html"
    assert page.is_file()
    seen = report.check_page(str(page))
    assert seen.problems(rows=1, failing=1) == [] and seen.images == 4


def test_report_command_rejects_bad_arguments(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        report.main(["--results", str(tmp_path / "nowhere")])
    assert e.value.code == 2 and "--results" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        report.main(["--thumb-width", "0"])


def test_without_chromium_the_error_says_what_to_install(monkeypatch, tmp_path):
    monkeypatch.delenv("GRIDRT_CHROMIUM", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(ChromiumMissing, match="apt-get install chromium"):
        find_chromium()
    monkeypatch.setenv("GRIDRT_CHROMIUM", str(tmp_path / "nothing"))
    with pytest.raises(ChromiumMissing, match="GRIDRT_CHROMIUM"):
        find_chromium()


def test_records_name_their_commit(monkeypatch):
    from harness import runs
    here = runs.commit.__wrapped__()
    assert here and len(here.rstrip("+")) == 10  # this checkout is a git tree
    monkeypatch.setattr(runs, "REPO", "/")  # a copy of the tree without .git, as on the GPU machine
    monkeypatch.setenv("GRIDRT_COMMIT", "0123456789")
    assert runs.commit.__wrapped__() == "0123456789"
    monkeypatch.delenv("GRIDRT_COMMIT")
    assert runs.commit.__wrapped__() is None
    assert "commit" in runs.platform_info()
