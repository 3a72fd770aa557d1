"""`python -m harness tables --profile tiny` end to end, into a temporary results folder.

One run measures Pri_I at two grid sizes (and the few references the tiny profile asks for);
the tests then read what it wrote: every expected file, the paper's columns against
harness/paper_numbers.toml, our columns where measured, the records, and the resume logic.
"""
from __future__ import annotations

import json
import math
import os
import shutil

import pytest

from harness import paper, runs, tables
from harness.tablefile import read_csv


@pytest.fixture(scope="module")
def backend():
    from gridrt import backend as gbackend
    return gbackend.resolve()


@pytest.fixture(scope="module")
def results(tmp_path_factory, backend):
    root = tmp_path_factory.mktemp("results")
    assert tables.main(["--profile", "tiny", "--results", str(root), "--no-progress"]) == 0
    return root


@pytest.fixture(scope="module")
def tag(backend):
    return f"{runs.platform_slug()}.{backend}"


def _csv(results, stem):
    return read_csv(os.path.join(results, "tables", stem + ".csv"))


def _num(text):
    return None if text == "" else float(text)


def test_every_expected_file_exists(results, tag):
    stems = ["table_II-IV"] + [f"{s}.{tag}" for s in ("table_VII", "table_VIII", "table_IX-XI", "table_XII",
                                                     "best_grid", "quality", "hits", "speed", "runs")]
    for stem in stems:
        for ext in (".md", ".csv"):
            path = os.path.join(results, "tables", stem + ext)
            assert os.path.isfile(path) and os.path.getsize(path) > 0, path
    for plot in ("fps_vs_grid", "speed_accuracy"):
        with open(os.path.join(results, "plots", f"{plot}.{tag}.png"), "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    assert os.path.isfile(os.path.join(results, "tables", "index.tiny.md"))


def _assert_paper_columns(rows, key, paper_rows, columns, prefix="paper_"):
    assert [r[key] for r in rows] == [str(p[key]) for p in paper_rows]
    for r, p in zip(rows, paper_rows):
        for c in columns:
            assert _num(r[prefix + c]) == pytest.approx(p[c], abs=1e-9), (r[key], c)


def test_paper_columns_match_paper_numbers(results, tag):
    numbers = paper.load()["tables"]
    for t in ("II", "III", "IV"):
        rows = [r for r in _csv(results, "table_II-IV") if r["table"] == t]
        _assert_paper_columns(rows, "scene", paper.table(t), ("objects", "lights", "triangles"))
    _assert_paper_columns(_csv(results, f"table_VII.{tag}"), "scene", paper.table("VII"), numbers["VII"]["columns"][1:])
    _assert_paper_columns(_csv(results, f"table_VIII.{tag}"), "scene", paper.table("VIII"),
                          numbers["VIII"]["columns"][1:])
    _assert_paper_columns(_csv(results, f"table_XII.{tag}"), "scene", paper.table("XII"),
                          ("cpu_fps", "gpu_fps", "acceleration"))
    rows = _csv(results, f"table_IX-XI.{tag}")
    for t in ("IX", "X", "XI"):
        for r, p in zip(rows, paper.table(t), strict=True):
            for s in ("dragon", "buddha", "alexandra"):
                assert int(r[f"{s}_grid"]) == p[f"{s}_grid"]
                assert _num(r[f"paper_{t}_{s}_fps"]) == pytest.approx(p[f"{s}_fps"])


def test_ours_where_measured_and_blank_elsewhere(results, tag):
    rows = {r["scene"]: r for r in _csv(results, f"table_VII.{tag}")}
    assert _num(rows["Pri_I"]["ours_1x1x1"]) > 0 and _num(rows["Pri_I"]["ours_2x2x2"]) > 0
    assert rows["Pri_I"]["ours_4x4x4"] == "" and rows["Pri_V"]["ours_2x2x2"] == ""
    viii = {r["scene"]: r for r in _csv(results, f"table_VIII.{tag}")}["Pri_I"]
    assert int(viii["ours_optimal_grid"]) == int(rows["Pri_I"]["ours_best"])
    assert all(_num(viii[f"ours_{c}"]) > 0 for c in ("rt_gpu_fps", "rt_gpu_ml_fps", "rt_gpu_ii_fps"))
    quality = _csv(results, f"quality.{tag}")
    assert [(q["scene"], q["variant"]) for q in quality] == [("Pri_I", "gpu-ii")]
    assert 0.9 < float(quality[0]["ssim"]) <= 1.0
    assert 0.0 <= float(quality[0]["mean_flip"]) < 0.05  # FLIP measured beside SSIM
    hits = _csv(results, f"hits.{tag}")
    assert float(hits[0]["hit_agree"]) > 0.99


def test_records_follow_the_protocol(results):
    store = runs.RunStore(os.path.join(results, "runs"))
    frames = store.records("frames")
    assert len(frames) == 3  # two grids and auto
    for rec in frames:
        f = rec["figures"]
        assert f["wall_s"]["min"] <= f["wall_s"]["median"] <= f["wall_s"]["max"]
        assert f["kernel_s"]["min"] <= f["kernel_s"]["median"] <= f["kernel_s"]["max"]
        assert f["fps"] == pytest.approx(1.0 / f["wall_s"]["median"])
        assert f["frames"] == tables.PROFILES["tiny"].protocol.frames
        assert {"load_s", "grid_s", "upload_s"} <= set(f)
        assert {"cpu", "cores", "gpus", "drjit", "mitsuba"} <= set(rec["platform"])
        assert rec["key"] == runs.config_key(rec["config"]) and rec["date"]
    compares = {r["config"]["variant"]: r["figures"]["contenders"] for r in store.records("compare")}
    assert set(compares) == {"gpu+gpu-ml+gpu-ii", "gpu-ii+mitsuba+mitsuba-traced"}  # Table VIII; the race with Mitsuba
    race = compares["gpu-ii+mitsuba+mitsuba-traced"]
    assert race["gpu-ii"]["frozen"] and race["mitsuba"]["frozen"] and not race["mitsuba-traced"]["frozen"]
    for contenders in compares.values():
        for f in contenders.values():
            assert f["fps"] == pytest.approx(1.0 / f["wall_s"]["median"]) and f["frames"] >= 1
    assert not [n for n in os.listdir(store.folder) if n.startswith(".tmp-")]


def _mtimes(folder):
    return {n: os.stat(os.path.join(folder, n)).st_mtime_ns for n in os.listdir(folder)}


def test_second_run_measures_nothing(results, backend):
    store = runs.RunStore(os.path.join(results, "runs"))
    before = _mtimes(store.folder)
    assert tables.measure_all(tables.PROFILES["tiny"], backend, store, progress=False) == 0
    assert _mtimes(store.folder) == before


def test_force_measures_again(results, backend, tmp_path):
    shutil.copytree(results, tmp_path / "copy")
    store = runs.RunStore(os.path.join(tmp_path / "copy", "runs"))
    calls = []

    figures = {"fps": 1.0, "wall_s": {"median": 1.0}, "ssim": 1.0, "contenders": {}, "hit_agree": 1.0,
               "tri_agree": 1.0}  # what each kind's records need (runs.REQUIRED_FIGURES)

    def fake(config, protocol):
        calls.append(config["kind"])
        return figures

    def run(jobs, store, **kw):  # every job as it is, measured by the fake
        return runs.run_jobs([runs.Job(j.config, fake, j.protocol) for j in jobs], store, **kw)

    n = len(os.listdir(store.folder))
    assert tables.measure_all(tables.PROFILES["tiny"], backend, store, progress=False, run=run) == 0 and not calls
    assert tables.measure_all(tables.PROFILES["tiny"], backend, store, force=True, progress=False, run=run) == n
    assert len(calls) == n
    assert json.load(open(os.path.join(store.folder, os.listdir(store.folder)[0])))["figures"] == figures


def test_cli_passes_force_and_scenes(monkeypatch, tmp_path):
    seen = {}
    monkeypatch.setattr(tables, "measure_all",
                        lambda p, b, s, force, progress, log, deadline, run: seen.update(p=p, force=force) or 0)
    monkeypatch.setattr(tables, "write_all", lambda p, results: [])
    assert tables.main(["--profile", "default", "--force", "--scenes", "Dragon", "--results", str(tmp_path)]) == 0
    assert seen["force"] is True and list(seen["p"].sweeps) == ["Dragon"] and seen["p"].xii == ()
    with pytest.raises(SystemExit, match="2"):
        tables.main(["--scenes", "Nonsense", "--results", str(tmp_path)])


def test_run_jobs_stops_at_its_deadline(tmp_path):
    store = runs.RunStore(str(tmp_path), "test-platform")
    jobs = [runs.Job({"kind": "unit", "n": i}, lambda c, p: {"v": c["n"]}) for i in range(2)]
    notes = []
    assert runs.run_jobs(jobs, store, progress=False, deadline=0.0, log=notes.append) == [None, None]
    assert "2 configurations left" in notes[0]


def test_run_jobs_skips_what_is_stored(tmp_path):
    store = runs.RunStore(str(tmp_path), "test-platform")
    calls = []
    jobs = [runs.Job({"kind": "unit", "scene": "x", "n": i}, lambda c, p: calls.append(c["n"]) or {"v": c["n"]})
            for i in range(3)]
    assert [r["figures"]["v"] for r in runs.run_jobs(jobs, store, progress=False)] == [0, 1, 2]
    assert [r["figures"]["v"] for r in runs.run_jobs(jobs, store, progress=False)] == [0, 1, 2]
    assert calls == [0, 1, 2]
    runs.run_jobs(jobs[:1], store, force=True, progress=False)
    assert calls == [0, 1, 2, 0]


def test_profile_default_covers_the_papers_sweeps():
    p = tables.PROFILES["default"]
    assert p.sweeps["Pri_III"] == (1, 2, 4, 6, 10, 15)
    assert p.sweeps["Dragon"] == (20, 46, 92, 138, 180, 230) and p.sweeps["Alexandra"] == (1, 3, 6, 10, 15, 30)
    assert set(p.xii) == {"Dist_I", "Dist_II", "Dist_III", "Bunny"}
    assert not math.isnan(p.scale) and p.scale > 1


def test_a_bad_record_is_set_aside_and_measured_again(results, backend, tmp_path, capsys):
    shutil.copytree(results, tmp_path / "copy")
    store = runs.RunStore(os.path.join(tmp_path / "copy", "runs"))
    victim = os.path.join(store.folder, sorted(n for n in os.listdir(store.folder) if n.startswith("frames__"))[0])
    text = open(victim).read()
    open(victim, "w").write(text[:len(text) // 2])  # truncated, as by a full disk
    assert tables.main(["--profile", "tiny", "--results", str(tmp_path / "copy"), "--tables-only",
                        "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert victim in err and "Traceback" not in err
    assert open(victim + ".bad").read() == text[:len(text) // 2] and not os.path.exists(victim)
    # at least the victim (the best grid it was may change, and with it Table VIII's configurations)
    assert tables.measure_all(tables.PROFILES["tiny"], backend, store, progress=False) >= 1
    assert json.load(open(victim))["key"] == os.path.basename(victim)[:-5]


def test_a_failed_configuration_fails_the_run(monkeypatch, tmp_path, capsys):
    def measure_all(p, backend, store, force, progress, log, deadline, run):
        store.failures["frames__Pri_I__x"] = "RuntimeError: out of luck"
        return 0
    monkeypatch.setattr(tables, "measure_all", measure_all)
    monkeypatch.setattr(tables, "write_all", lambda p, results: [])
    assert tables.main(["--profile", "tiny", "--results", str(tmp_path), "--no-progress"]) == 1
    assert "frames__Pri_I__x: RuntimeError: out of luck" in capsys.readouterr().err


def test_comparisons_use_kernel_fps_once_a_frame_is_not_bound_by_its_kernels():
    from harness.tables import BOUND_BY_KERNELS, Speed, basis, rate
    bound = Speed.of({"fps": 100.0, "kernel_s": {"median": 1 / 110}})        # wall within 1.2x of kernels
    host = Speed.of({"fps": 100.0, "kernel_s": {"median": 1 / (110 * BOUND_BY_KERNELS)}})
    assert bound.kernel_bound and not host.kernel_bound
    assert basis([bound, bound, None]) == "wall"
    assert basis([bound, host]) == "kernel"
    assert rate(host, "kernel") == pytest.approx(110 * BOUND_BY_KERNELS)
    assert rate(host, "wall") == 100.0
    assert rate(host, "mixed freezing") is None and rate(None, "wall") is None
    assert Speed.of({"fps": 5.0}).kernel_fps is None and Speed.of({"fps": 5.0}).kernel_bound


def test_table_numbers_go_past_xii():
    assert [paper.roman(n) for n in (1, 4, 9, 12, 13, 14, 19, 40, 1999)] == \
        ["I", "IV", "IX", "XII", "XIII", "XIV", "XIX", "XL", "MCMXCIX"]
    with pytest.raises(KeyError, match="no table 'Table 13'"):
        paper.table("Table 13")
    assert paper.table(12) == paper.table("table_XII") == paper.table("12")
    with pytest.raises(ValueError, match="integer >= 1"):
        paper.roman(0)


def _context(tmp_path, profile="default", backend="llvm"):
    from harness.tablespec import Context
    return Context(tables.PROFILES[profile], runs.RunStore(str(tmp_path), "test-platform"), backend, "test")


@pytest.mark.parametrize("profile", sorted(tables.PROFILES))
def test_every_table_reads_only_what_it_declares(tmp_path, profile):
    """Built over no records, every table reads only keys of its own needs (an undeclared look-up
    would be a KeyError), and every row has a value per column."""
    from harness.our_tables import PLOTS, RUNS_TABLE
    ctx = _context(tmp_path, profile)
    for spec in tables.TABLES + (RUNS_TABLE,):
        t = spec.table(ctx)
        assert t.stem == f"{spec.stem}.test-platform.llvm" and "{" not in t.title
        assert all(len(r) == len(t.columns) for r in t.rows), spec.stem
    assert all(plot.plot(ctx, str(tmp_path)) is None for plot in PLOTS)  # nothing measured, nothing drawn


def test_a_look_up_outside_the_needs_names_the_table(tmp_path):
    from harness.tablespec import TableSpec
    spec = TableSpec("table_drift", "drift", lambda ctx: {},
                     lambda ctx, recs: (["x"], [[recs[("sweep", "Pri_I", 2)]]], []))
    with pytest.raises(KeyError, match="table_drift reads .*'Pri_I', 2.* not declare"):
        spec.table(_context(tmp_path))
    with pytest.raises(ValueError, match="unknown phase 'later'"):
        TableSpec("t", "t", lambda ctx: {}, lambda ctx, recs: ([], [], []), phase="later")


def test_a_new_table_is_one_declaration(tmp_path, monkeypatch, backend):
    """One TableSpec in tables.TABLES: measure_all measures its configurations, write_all writes and
    lists it from their records."""
    from harness.tableconfigs import frames_cfg
    from harness.tablespec import TableSpec
    p = tables.PROFILES["tiny"]
    grids = p.sweeps["Pri_I"]

    def needs(ctx):
        return {("new", g): runs.Job(frames_cfg(ctx.profile, "Pri_I", "gpu", ctx.backend, g), None, p.protocol)
                for g in grids}

    def rows(ctx, recs):
        return ["grid", "fps"], [[g, recs[("new", g)] and recs[("new", g)]["fps"]] for g in grids], ["a note"]

    spec = TableSpec("table_new", "A new table — ours on {plat} ({backend})", needs, rows, phase="references")
    monkeypatch.setattr(tables, "TABLES", (spec,))
    store = runs.RunStore(str(tmp_path / "runs"))
    seen = []

    def run(jobs, store, **kw):
        seen.extend(j.config["grid"] for j in jobs)
        def figures(config, protocol):
            wall = 1 / (10.0 + config["grid"])
            return {"fps": 10.0 + config["grid"], "wall_s": {"median": wall, "min": wall, "max": wall}}
        return runs.run_jobs([runs.Job(j.config, figures, j.protocol) for j in jobs], store, **kw)

    assert tables.measure_all(p, backend, store, progress=False, run=run) == len(grids)
    assert seen == list(grids)
    # groups() finds a platform by its sweep records: give it one
    sweep_cfg = frames_cfg(p, "Pri_I", "gpu-ii", backend, grids[0])
    store.save(sweep_cfg, {"fps": 1.0, "wall_s": {"median": 1.0, "min": 1.0, "max": 1.0}}, p.protocol, 0.0)
    tables.write_all(p, str(tmp_path))
    got = _csv(tmp_path, f"table_new.{store.slug}.{backend}")
    assert [(int(r["grid"]), float(r["fps"])) for r in got] == [(g, 10.0 + g) for g in grids]
    index = open(os.path.join(tmp_path, "tables", "index.tiny.md")).read()
    assert f"(table_new.{store.slug}.{backend}.md)" in index


def test_the_stored_tables_are_what_the_stored_records_give(tmp_path):
    """results/tables/ is written from results/runs/ by this code: re-rendering the records gives
    every stored table byte for byte (a look-up that drifted from its job would blank a cell)."""
    stored = os.path.join(runs.REPO, "results")
    if not os.path.isdir(os.path.join(stored, "runs")):
        pytest.skip("no stored records")
    shutil.copytree(os.path.join(stored, "runs"), tmp_path / "runs")
    written = tables.write_all(tables.PROFILES["default"], str(tmp_path))
    tables_written = [p for p in written if p.endswith((".md", ".csv"))]
    assert len(tables_written) > 20
    for path in tables_written:
        name = os.path.relpath(path, tmp_path)
        with open(path, "rb") as new, open(os.path.join(stored, name), "rb") as old:
            assert new.read() == old.read(), name
