"""The store of runs: a bad record (truncated, empty, not JSON, the wrong shape, another
configuration's, NaN figures) is named in a warning, counted as not measured, set aside as
``*.bad`` (never deleted) and measured again; a measurement that would make a bad record is a
failure of its configuration, not a file."""
from __future__ import annotations

import json
import os

import pytest

from harness import runs
from harness.timing import Protocol

CONFIG = {"kind": "frames", "scene": "x", "variant": "gpu-ii", "backend": "llvm", "grid": 2, "width": 8,
          "height": 6, "spp": 1, "max_depth": 5}
GOOD = {"fps": 2.0, "wall_s": {"median": 0.5, "min": 0.5, "max": 0.5}}


@pytest.fixture
def store(tmp_path):
    notes = []
    s = runs.RunStore(str(tmp_path), "test-platform", warn=notes.append)
    s.notes = notes
    return s


def _good_record(store):
    store.save(CONFIG, GOOD, Protocol(1, 1), 0.1)
    with open(store.path(CONFIG)) as f:
        return json.load(f)


def _other_config_record(store):
    rec = _good_record(store)
    rec["config"]["grid"] = 3
    return json.dumps(rec)


def _nan_record(store):
    rec = _good_record(store)
    rec["figures"]["fps"] = float("nan")
    return json.dumps(rec)


def _missing_figure(store):
    rec = _good_record(store)
    del rec["figures"]["wall_s"]
    return json.dumps(rec)


BAD = {
    "truncated": lambda s: open(s.path(CONFIG)).read()[:40],
    "empty": lambda s: "",
    "not JSON": lambda s: "\x00\xff binary junk",
    "a list": lambda s: "[1, 2, 3]",
    "figures not an object": lambda s: json.dumps({**_good_record(s), "figures": 3}),
    "no config": lambda s: json.dumps({k: v for k, v in _good_record(s).items() if k != "config"}),
    "another configuration": _other_config_record,
    "NaN figures": _nan_record,
    "a figure missing": _missing_figure,
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_record_is_set_aside_and_measured_again(store, case):
    store.save(CONFIG, GOOD, Protocol(1, 1), 0.1)
    text = BAD[case](store)
    with open(store.path(CONFIG), "w") as f:
        f.write(text)
    assert not store.has(CONFIG)
    assert len(store.notes) == 1 and store.path(CONFIG) in store.notes[0]
    assert open(store.path(CONFIG) + ".bad").read() == text  # kept, renamed
    assert store.records() == []
    calls = []
    job = runs.Job(CONFIG, lambda c, p: calls.append(1) or GOOD, Protocol(1, 1))
    [rec] = runs.run_jobs([job], store, progress=False)
    assert calls == [1] and rec["figures"] == GOOD and store.has(CONFIG)


def test_bad_records_never_overwrite_each_other(store):
    os.makedirs(store.folder)
    for i in range(3):
        with open(store.path(CONFIG), "w") as f:
            f.write(f"junk {i}")
        assert store.load(CONFIG) is None
    assert [open(store.path(CONFIG) + s).read() for s in (".bad", ".1.bad", ".2.bad")] == ["junk 0", "junk 1",
                                                                                              "junk 2"]


def test_records_skip_bad_files(store):
    store.save(CONFIG, GOOD, Protocol(1, 1), 0.1)
    other = {**CONFIG, "grid": 3}
    with open(store.path(other), "w") as f:
        f.write("{")
    assert [r["config"]["grid"] for r in store.records("frames")] == [2]
    assert os.path.exists(store.path(other) + ".bad")


def test_nan_figures_are_a_failure_not_a_record(store):
    notes = []
    job = runs.Job(CONFIG, lambda c, p: {**GOOD, "fps": float("nan")}, Protocol(1, 1))
    assert runs.run_jobs([job], store, progress=False, log=notes.append) == [None]
    assert not os.path.exists(store.path(CONFIG))
    assert list(store.failures) == [runs.config_key(CONFIG)] and "NaN" in notes[0]
    assert runs.report_failures("test", store) == 1
    assert runs.report_failures("test", runs.RunStore(store.root, "test-platform")) == 0


def test_every_shipped_record_is_good():
    for slug in runs.platforms():
        for entry in os.listdir(os.path.join(runs.RUNS, slug)):
            if entry.endswith(".json"):
                with open(os.path.join(runs.RUNS, slug, entry)) as f:
                    runs.check_record(json.load(f), entry[:-5])
