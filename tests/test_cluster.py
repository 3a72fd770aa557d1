"""Sweeps on a Dask cluster (harness/cluster.py): a LocalCluster of 2 CPU workers against the serial
run, workers killed mid-task, a client killed mid-sweep, and the checks that keep timed work off
shared cards. Every test leaves no process behind (``no_stray_processes``)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import dask
import distributed  # noqa: F401  (its config defaults loaded before any dask.config.set here)
import psutil
import pytest

from harness import ablate, cluster, measure, runs, validate
from harness.timing import Protocol

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LOCAL2 = cluster.ClusterSpec("local", workers=2)
def _records(store: runs.RunStore) -> dict[str, dict]:
    return {r["key"]: r for r in store.records()}


# ---------------------------------------------------------------------------------------------
# a real sweep: cluster records against serial records
# ---------------------------------------------------------------------------------------------
SWEEP = dict(grids=[1, 2], variants=["gpu-ii", "fp16"], max_depths=[1], spps=[1], width=32, height=24,
             protocol=Protocol(1, 1), progress=False, log=None)


def test_local_cluster_sweep_records_equal_the_serial_ones(tmp_path):
    serial = runs.RunStore(str(tmp_path / "serial"))
    rows = ablate.sweep("Pri_I", store=serial, **SWEEP)
    with cluster.session(LOCAL2, "llvm", progress=False, log=lambda m: None) as s:
        assert len(s.client.nthreads()) == 2 and set(s.client.nthreads().values()) == {1}
        store = runs.RunStore(str(tmp_path / "cluster"), s.slug)
        crows = ablate.sweep("Pri_I", store=store, run=s.run_jobs, **SWEEP)
        cores = s.client.run(lambda: sorted(os.sched_getaffinity(0)))
    a, b = _records(serial), _records(store)
    assert len(a) == len(rows) == 6 and sorted(a) == sorted(b)
    for key in a:
        assert cluster.untimed(a[key]) == cluster.untimed(b[key]), key
        assert b[key]["figures"]["image_sha256"] == a[key]["figures"]["image_sha256"]
        assert b[key]["platform"]["cores"] == 1  # each worker on its own core, and the record says so
    assert sorted(c for cs in cores.values() for c in cs) == sorted(os.sched_getaffinity(0))[:2]
    assert [r["ssim_ref"] for r in crows] == [r["ssim_ref"] for r in rows]
    assert not os.path.exists(os.path.join(store.folder, "failed"))


def test_validate_on_a_cluster_writes_the_serial_images(tmp_path, capsys):
    args = ["--scene", "Pri_I", "--variant", "gpu", "--variant", "gpu-ii", "--width", "40"]
    assert validate.main(args + ["--out", str(tmp_path / "serial")]) == 0
    assert validate.main(args + ["--out", str(tmp_path / "cluster"), "--cluster", "local", "--workers", "2",
                                 "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "Dask dashboard: http" in out and "cluster local: 2 workers" in out
    from harness.metrics import read_image as read
    for name in ("gpu", "gpu-ii", "mitsuba", "gpu-error"):
        ext = ".png" if name.endswith("error") else ".exr"
        a = read(str(tmp_path / "serial" / "Pri_I" / (name + ext)))
        b = read(str(tmp_path / "cluster" / "Pri_I" / (name + ext)))
        assert a.shape == b.shape and a.tobytes() == b.tobytes(), name
    sa, sb = (json.load(open(tmp_path / d / "summary.json")) for d in ("serial", "cluster"))
    for r in sa["results"] + sb["results"]:
        r.pop("seconds")
    assert sb.pop("platform")["cores"] == 1 and sa.pop("platform")["cores"] == len(os.sched_getaffinity(0))
    assert sa == sb


# ---------------------------------------------------------------------------------------------
# workers killed mid-task, failing configurations, a client killed mid-sweep
# ---------------------------------------------------------------------------------------------
def measure_or_die(config: dict, protocol) -> dict:
    """A test measurement: kills its own worker while the marker file config['die'] is there (once
    when the marker says 'once'), else returns a figure and appends its key to config['log']."""
    marker = config.get("die")
    if marker and os.path.exists(marker):
        with open(marker) as f:
            once = f.read() == "once"
        if once:
            os.remove(marker)
        os.kill(os.getpid(), signal.SIGKILL)
    if config.get("raise") and os.path.exists(config["raise"]):
        raise MemoryError("out of device memory (on purpose)")
    with open(config["log"], "a") as f:
        f.write(runs.config_key(config) + "\n")
    return {"square": config["x"] ** 2}


def _jobs(tmp_path, n=6, die=None, raising=None):
    jobs = []
    for x in range(n):
        c = {"kind": "test", "x": x, "log": str(tmp_path / "measured.log")}
        if x in (die or {}):
            c["die"] = str(tmp_path / f"die{x}")
            (tmp_path / f"die{x}").write_text(die[x])
        if x == raising:
            c["raise"] = str(tmp_path / f"raise{x}")
            (tmp_path / f"raise{x}").write_text("")
        jobs.append(runs.Job(c, measure_or_die, None))
    return jobs


def _measured(tmp_path) -> list[str]:
    path = tmp_path / "measured.log"
    return path.read_text().split() if path.exists() else []


def test_a_worker_killed_mid_task_loses_nothing_and_the_rerun_completes(tmp_path):
    jobs = _jobs(tmp_path, die={1: "once", 3: "always"}, raising=4)
    keys = [runs.config_key(j.config) for j in jobs]
    logs = []
    # Two tries per task: job 1's worker dies once (its second try succeeds), job 3's always.
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        with cluster.session(LOCAL2, "llvm", progress=False, log=lambda m: None) as s:
            store = runs.RunStore(str(tmp_path / "runs"), s.slug)
            records = s.run_jobs(jobs, store, log=logs.append)
            assert s.failed == 2
    assert [r is not None for r in records] == [True, True, True, False, False, True]
    assert [r["figures"]["square"] for r in records if r] == [0, 1, 4, 25]
    # Every configuration that could be was measured (Dask may measure one again when a worker dies
    # holding its result before the client took it; the client writes one record all the same).
    assert set(_measured(tmp_path)) == {keys[i] for i in (0, 1, 2, 5)}
    failed = store.failures
    assert set(failed) == {keys[3], keys[4]}
    assert failed[keys[3]].startswith("KilledWorker") and failed[keys[4]].startswith("MemoryError")
    assert sorted(os.listdir(os.path.join(store.folder, "failed"))) == sorted(k + ".json" for k in failed)
    assert len(logs) == 2
    for name in os.listdir(store.folder):  # no half-written record, no temporary left
        if name.endswith(".json"):
            assert json.load(open(os.path.join(store.folder, name)))["figures"]["square"] >= 0
        else:
            assert name == "failed"
    # The rerun, the worker no longer dying and the failure fixed, measures exactly what is missing.
    os.remove(tmp_path / "die3")
    os.remove(tmp_path / "raise4")
    before = {n: os.stat(os.path.join(store.folder, n)).st_mtime_ns for n in os.listdir(store.folder)
              if n.endswith(".json")}
    with cluster.session(LOCAL2, "llvm", progress=False, log=lambda m: None) as s:
        store2 = runs.RunStore(str(tmp_path / "runs"), s.slug)
        again = s.run_jobs(jobs, store2)
    assert [r["figures"]["square"] for r in again] == [x * x for x in range(6)]
    assert set(_measured(tmp_path)) == set(keys) and _measured(tmp_path).count(keys[3]) == 1
    for n, t in before.items():
        assert os.stat(os.path.join(store.folder, n)).st_mtime_ns == t, n
    assert not os.listdir(os.path.join(store.folder, "failed"))


def test_a_client_killed_mid_sweep_is_finished_by_the_rerun(tmp_path):
    """`python -m harness ablate --cluster local` killed (SIGKILL) after its first records: its
    workers go with it, every record on disk is whole, and the rerun measures only the rest."""
    results = tmp_path / "results"
    args = [sys.executable, "-m", "harness", "ablate", "--scene", "Pri_I", "--grid", "1", "2", "3", "4", "5", "6",
            "7", "8", "--variant", "gpu-ii", "gpu", "--max-depth", "1", "--spp", "1", "--scale", "20", "--warmup",
            "1", "--frames", "1", "--results", str(results), "--cluster", "local", "--workers", "2",
            "--no-progress"]
    env = dict(os.environ, GRIDRT_BACKEND="llvm", PYTHONPATH=REPO)
    proc = subprocess.Popen(args, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    folder = None
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            runs_dir = results / "runs"
            folders = [runs_dir / d for d in os.listdir(runs_dir)] if runs_dir.is_dir() else []
            if folders and any(n.endswith(".json") for n in os.listdir(folders[0])):
                folder = folders[0]
                break
            time.sleep(0.05)
        assert folder is not None, proc.stderr.read().decode()[-2000:] if proc.poll() is not None else "too slow"
        workers = psutil.Process(proc.pid).children(recursive=True)
        assert len(workers) >= 2
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        gone, alive = psutil.wait_procs(workers, timeout=20)
        assert not alive, f"workers outlived their client: {[p.pid for p in alive]}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    first = {n: os.stat(folder / n).st_mtime_ns for n in os.listdir(folder) if n.endswith(".json")}
    for n in first:
        assert json.load(open(folder / n))["figures"]["fps"] > 0
    configs, _ = ablate.configurations("Pri_I", [1, 2, 3, 4, 5, 6, 7, 8], ["gpu-ii", "gpu"], [1], [1], "llvm",
                                       *measure.scaled_size("Pri_I", 20))
    assert 0 < len(first) < len(configs), "the sweep finished before it was killed: make it longer"
    assert ablate.main(args[4:]) == 0
    after = {n: os.stat(folder / n).st_mtime_ns for n in os.listdir(folder) if n.endswith(".json")}
    assert sorted(after) == sorted(runs.config_key(ablate._measured(c)) + ".json" for c in configs)
    assert {n: after[n] for n in first} == first  # measured once: the rerun left them alone


# ---------------------------------------------------------------------------------------------
# the checks
# ---------------------------------------------------------------------------------------------
def test_local_workers_get_cores_or_cards_of_their_own(monkeypatch):
    cores = sorted(os.sched_getaffinity(0))
    envs = cluster.local_worker_env("llvm", None)
    assert [e[cluster.CORES_ENV] for e in envs] == [str(c) for c in cores]
    with pytest.raises(cluster.ClusterError, match="cores of its own"):
        cluster.local_worker_env("llvm", len(cores) + 1)
    cards = [{"name": "GPU", "driver": "1", "memory": "1", "index": i, "uuid": f"GPU-{i}aa"} for i in range(3)]
    monkeypatch.setattr(runs, "_gpus", lambda: cards)
    assert cluster.local_worker_env("cuda", None) == [{"CUDA_VISIBLE_DEVICES": f"GPU-{i}aa"} for i in range(3)]
    assert len(cluster.local_worker_env("cuda", 2)) == 2
    with pytest.raises(cluster.ClusterError, match="a card of its own"):
        cluster.local_worker_env("cuda", 4)
    monkeypatch.setattr(runs, "_gpus", lambda: [])
    with pytest.raises(cluster.ClusterError, match="no GPU"):
        cluster.local_worker_env("cuda", None)


class FakeClient:
    def __init__(self, facts, nthreads=None):
        self.facts = facts
        self._nthreads = nthreads or {w: 1 for w in facts}

    def nthreads(self):
        return self._nthreads

    def run(self, fn):
        return self.facts


def _facts(host, gpus=(), cores=(0,), slug="cpu-1c"):
    return {"host": host, "platform": {"slug": slug}, "slug": slug, "gpus": list(gpus), "cores": list(cores)}


def test_workers_that_would_share_a_card_or_cores_are_refused():
    ok = {"a": _facts("h", ["GPU-1"]), "b": _facts("h", ["GPU-2"]), "c": _facts("k", ["GPU-1"])}
    assert cluster._check(FakeClient(ok), "cuda") == {"slug": "cpu-1c"}
    with pytest.raises(cluster.ClusterError, match="share GPU GPU-1"):
        cluster._check(FakeClient({**ok, "d": _facts("h", ["GPU-1"])}), "cuda")
    with pytest.raises(cluster.ClusterError, match="sees no GPU"):
        cluster._check(FakeClient({"a": _facts("h")}), "cuda")
    with pytest.raises(cluster.ClusterError, match="share core 0"):
        cluster._check(FakeClient({"a": _facts("h", cores=[0, 1]), "b": _facts("h", cores=[0])}), "llvm")
    with pytest.raises(cluster.ClusterError, match="--nthreads 1"):
        cluster._check(FakeClient(ok, {"a": 4, "b": 1, "c": 1}), "cuda")
    with pytest.raises(cluster.ClusterError, match="several platforms"):
        cluster._check(FakeClient({"a": _facts("h", cores=[0]), "b": _facts("k", cores=[0], slug="x")}), "llvm")


def test_the_record_names_the_visible_card(monkeypatch):
    card = {"index": 3, "uuid": "GPU-8d1e-77"}
    assert runs._visible(card, None)
    assert runs._visible(card, "0,3") and not runs._visible(card, "0,1")
    assert runs._visible(card, "GPU-8d1e") and not runs._visible(card, "GPU-9")
    assert not runs._visible(card, "")


def test_slurm_options_come_from_a_toml_file(tmp_path):
    path = tmp_path / "cluster.toml"
    path.write_text('workers = 3\n[slurm]\nqueue = "gpu"\njob_cpu = 8\nmemory = "32GB"\nwalltime = "01:00:00"\n'
                    'job_extra_directives = ["--gres=gpu:1"]\n')
    options, workers = cluster.slurm_options(str(path))
    assert workers == 3 and options["cores"] == 1 and options["processes"] == 1
    from dask_jobqueue import SLURMCluster
    with SLURMCluster(**options, scheduler_options={"dashboard_address": ":0"}) as c:
        script = c.job_script()
    assert "--gres=gpu:1" in script and "--nthreads 1" in script and "-p gpu" in script
    path.write_text('[slurm]\ncores = 4\nmemory = "8GB"\n')
    with pytest.raises(cluster.ClusterError, match="one thread per worker"):
        cluster.slurm_options(str(path))
    path.write_text("[slurm\n")
    with pytest.raises(cluster.ClusterError, match=str(path)):
        cluster.slurm_options(str(path))
    with pytest.raises(cluster.ClusterError, match="no config file"):
        cluster.slurm_options(str(tmp_path / "none.toml"))


def test_bad_cluster_flags_are_usage_errors(capsys):
    from harness.__main__ import main
    with pytest.raises(SystemExit) as e:
        main(["tables", "--cluster", "lokal"])
    assert e.value.code == 2 and "tcp://HOST:PORT" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["ablate", "--cluster", "local", "--workers", "0"])
    assert e.value.code == 2 and "--workers" in capsys.readouterr().err
    assert main(["ablate", "--cluster", "local", "--workers", "99", "--backend", "llvm"]) == 2
    assert "cores of its own" in capsys.readouterr().err
    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
        assert main(["validate", "--cluster", "tcp://127.0.0.1:9", "--backend", "llvm"]) == 2
    assert "--cluster tcp://127.0.0.1:9" in capsys.readouterr().err
