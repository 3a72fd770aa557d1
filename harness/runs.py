"""Runs: the platform record, configuration keys, and the store of runs that lets sweeps resume.

Store. Every measured configuration becomes one JSON record,
``<root>/<platform-slug>/<config-key>.json``, written atomically (a temp file in the same folder,
then ``os.replace``), holding the configuration, the protocol, the figures, the platform (CPU
model and cores, GPU name and driver from nvidia-smi when present, Dr.Jit and Mitsuba versions)
and the date. ``run_jobs`` skips a configuration already on disk for this platform unless
``force=True``, so an interrupted sweep resumes where it stopped. What a configuration measures
is ``harness.measure``'s; how it is timed, ``harness.timing``'s.

    >>> store = RunStore("results/runs")
    >>> job = Job(frames_config("Pri_V", "gpu-ii", "llvm", grid=2, width=160, height=120),
    ...           measure_frames, Protocol(2, 5))
    >>> [record] = run_jobs([job], store)
    >>> record["figures"]["fps"]
"""
from __future__ import annotations

import contextlib
import datetime
import functools
import gc
import json
import math
import os
import platform as _platform
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from harness.files import replacing
from harness.timing import Protocol

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUNS = os.path.join(REPO, "results", "runs")


# ---------------------------------------------------------------------------------------------
# platform
# ---------------------------------------------------------------------------------------------
def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return _platform.processor() or _platform.machine() or "unknown CPU"


def _visible(gpu: dict, visible: str | None) -> bool:
    """Whether CUDA_VISIBLE_DEVICES (indices or UUID prefixes, comma-separated) lets this process see
    the card (nvidia-smi lists every card whatever that variable says)."""
    if visible is None:
        return True
    for entry in (e.strip() for e in visible.split(",")):
        if entry.isdigit() and int(entry) == gpu["index"]:
            return True
        if entry.startswith("GPU-") and gpu["uuid"].startswith(entry):
            return True
    return False


def _gpus() -> list[dict]:
    """The cards this process may use (name, driver, memory, index, uuid), in nvidia-smi's order."""
    if shutil.which("nvidia-smi") is None:
        return []
    try:
        out = subprocess.run(["nvidia-smi", "--query-gpu=name,driver_version,memory.total,index,uuid",
                              "--format=csv,noheader"], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        return []
    if out.returncode != 0:
        return []
    gpus = []
    for line in out.stdout.strip().splitlines():
        parts = [p.strip() for p in line.split(",")]
        if len(parts) >= 5:
            gpus.append({"name": parts[0], "driver": parts[1], "memory": parts[2], "index": int(parts[3]),
                         "uuid": parts[4]})
    return [g for g in gpus if _visible(g, os.environ.get("CUDA_VISIBLE_DEVICES"))]


def _cores() -> int:
    """The cores this process may run on (its affinity: a cluster worker's own share)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _version(dist: str) -> str | None:
    from importlib import metadata
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


@functools.lru_cache(maxsize=1)
def commit() -> str | None:
    """The git commit of this checkout (short hash, '+' when the tree has changes); outside git (a copy
    of the tree on another machine) $GRIDRT_COMMIT, else None."""
    try:
        run = functools.partial(subprocess.run, cwd=REPO, capture_output=True, text=True, timeout=20)
        head = run(["git", "rev-parse", "--short=10", "HEAD"])
        if head.returncode != 0:
            return os.environ.get("GRIDRT_COMMIT") or None
        dirty = run(["git", "status", "--porcelain", "--untracked-files=no"]).stdout.strip()
        return head.stdout.strip() + ("+" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return os.environ.get("GRIDRT_COMMIT") or None


@functools.lru_cache(maxsize=1)
def platform_info() -> dict:
    """What a run ran on: CPU model and the cores it may use, the GPUs it may use (name, driver,
    index, uuid), library versions, OS, commit."""
    return {"cpu": _cpu_model(), "cores": _cores(), "machine": _platform.machine(),
            "gpus": _gpus(), "os": f"{_platform.system()} {_platform.release()}",
            "python": _platform.python_version(), "drjit": _version("drjit"), "mitsuba": _version("mitsuba"),
            "embreex": _version("embreex"), "commit": commit()}


def _slugify(text: str) -> str:
    text = re.sub(r"\((R|TM)\)|\b(CPU|Processor|with Radeon Graphics)\b|@.*$", "", text, flags=re.IGNORECASE)
    text = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")
    return text or "unknown"


def platform_slug(info: dict | None = None) -> str:
    """A folder name for the platform: ``<cpu>-<cores>c`` plus ``_<gpu>`` when a GPU is present."""
    info = platform_info() if info is None else info
    slug = f"{_slugify(info['cpu'])}-{info['cores']}c"
    if info.get("gpus"):
        slug += "_" + _slugify(info["gpus"][0]["name"])
    return slug


def platform_name(info: dict | None = None) -> str:
    """A human name for table titles: 'AMD EPYC, 2 cores' or '..., NVIDIA H100 80GB HBM3 (driver 580.x)'."""
    info = platform_info() if info is None else info
    name = f"{info['cpu']}, {info['cores']} cores"
    if info.get("gpus"):
        g = info["gpus"][0]
        name += f", {g['name']} (driver {g['driver']})"
    return name


# ---------------------------------------------------------------------------------------------
# configurations and their keys
# ---------------------------------------------------------------------------------------------
_KEY_ORDER = ("kind", "scene", "variant", "intersector", "precision", "backend", "grid", "width", "height",
              "spp", "max_depth")


def grid_label(grid) -> str:
    """'92', 'auto', '4x4x8' or 'density2.0' for a grid spec."""
    if isinstance(grid, (list, tuple)):
        return "x".join(str(int(g)) for g in grid)
    if isinstance(grid, dict):
        return "-".join(f"{k}{v}" for k, v in sorted(grid.items()))
    return str(grid)


def config_key(config: dict) -> str:
    """A file-name-safe key naming every field of a configuration, known fields first.

    >>> config_key({"kind": "frames", "scene": "Pri_V", "variant": "gpu-ii", "backend": "llvm",
    ...             "grid": 2, "width": 160, "height": 120, "spp": 1, "max_depth": 5})
    'frames__Pri_V__gpu-ii__llvm__g2__160x120__spp1__d5'
    """
    parts = []
    c = dict(config)
    for k in _KEY_ORDER:
        if k not in c:
            continue
        v = c.pop(k)
        if k == "grid":
            parts.append(f"g{grid_label(v)}")
        elif k == "width":
            parts.append(f"{v}x{c.pop('height', '?')}")
        elif k == "height":
            parts.append(f"h{v}")
        elif k == "spp":
            parts.append(f"spp{v}")
        elif k == "max_depth":
            parts.append(f"d{v}")
        else:
            parts.append(str(v))
    parts += [f"{k}-{c[k]}" for k in sorted(c)]
    return re.sub(r"[^A-Za-z0-9._-]+", "_", "__".join(parts))


# ---------------------------------------------------------------------------------------------
# the store
# ---------------------------------------------------------------------------------------------
def write_json_atomic(path: str, obj) -> str:
    """Write ``obj`` as JSON so that readers see the old file or the new one, never half of one."""
    with replacing(path) as f:
        json.dump(obj, f, indent=1, sort_keys=False, default=_json_default)
        f.write("\n")
    return path


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


class BadRecord(ValueError):
    """A record file that cannot be a measurement: unreadable, not JSON, of the wrong shape, for
    another configuration than its name says, or with NaN figures."""


REQUIRED_FIGURES = {"frames": ("fps", "wall_s"), "quality": ("fps", "wall_s", "ssim"), "ablate": ("fps", "wall_s"),
                    "compare": ("contenders",), "hits": ("hit_agree", "tri_agree")}
"""Figures the tables read from every record of a kind (kinds not named here need none)."""

_RECORD_FIELDS = {"key": str, "config": dict, "figures": dict, "platform": dict, "date": str}


def _has_nan(x) -> bool:
    if isinstance(x, float):
        return math.isnan(x)
    if isinstance(x, dict):
        return any(_has_nan(v) for v in x.values())
    if isinstance(x, (list, tuple)):
        return any(_has_nan(v) for v in x)
    return False


def check_record(record, key: str) -> None:
    """Raise BadRecord saying what is wrong unless ``record`` is a whole record of configuration
    ``key`` (its file name without .json): the fields ``RunStore.save`` writes, a config whose
    key is ``key``, the figures its kind needs (``REQUIRED_FIGURES``), and no NaN anywhere (an
    infinite PSNR of identical images is a figure; NaN is a measurement gone wrong)."""
    if not isinstance(record, dict):
        raise BadRecord(f"a JSON {type(record).__name__}, not a record (an object)")
    for name, kind in _RECORD_FIELDS.items():
        if not isinstance(record.get(name), kind):
            raise BadRecord(f"field {name!r} is missing or not a JSON {kind.__name__}")
    try:
        actual = config_key(record["config"])
    except (TypeError, ValueError) as e:
        raise BadRecord(f"its config has no key: {e}") from None
    if actual != key or record["key"] != key:
        raise BadRecord(f"its config is {actual!r}, not the configuration its name says")
    figures = record["figures"]
    for name in REQUIRED_FIGURES.get(record["config"].get("kind"), ()):
        if name not in figures:
            raise BadRecord(f"figure {name!r} is missing")
    if _has_nan(record):
        raise BadRecord("it holds NaN figures")


def _warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr, flush=True)


class RunStore:
    """Records of one platform under ``root/<slug>/``; ``slug`` defaults to this machine's.

    A bad record (``check_record``) counts as not measured: it is named through ``warn``, moved
    aside to ``<name>.json.bad`` (or ``<name>.json.<n>.bad``; never deleted), and the next sweep
    measures the configuration again. ``failures`` collects the configurations ``run_jobs`` could
    not measure with this store: key -> why (``fail``, which also keeps them under ``failed/``).
    """

    def __init__(self, root: str = RUNS, slug: str | None = None, warn: Callable[[str], None] = _warn):
        self.root = root
        self.slug = slug or platform_slug()
        self.folder = os.path.join(root, self.slug)
        self.warn = warn
        self.failures: dict[str, str] = {}

    def path(self, config: dict) -> str:
        return os.path.join(self.folder, config_key(config) + ".json")

    def failure_path(self, config: dict) -> str:
        """Where a configuration's last failure is kept: ``failed/<key>.json``, beside the records
        (never read as one, and not counted as measured: the next run tries it again)."""
        return os.path.join(self.folder, "failed", config_key(config) + ".json")

    def has(self, config: dict) -> bool:
        """Whether a good record of the configuration is on disk (a bad one is moved aside)."""
        return self.load(config) is not None

    def _read(self, path: str) -> dict | None:
        """The good record at ``path``, or None (no file, or a bad one, now set aside)."""
        try:
            with open(path, "rb") as f:
                data = f.read()
        except FileNotFoundError:
            return None
        except OSError as e:
            self.warn(f"cannot read record {path}: {e.strerror}; counted as not measured")
            return None
        try:
            record = json.loads(data)
            check_record(record, os.path.basename(path)[:-len(".json")])
        except (ValueError, RecursionError) as e:  # JSONDecodeError, UnicodeDecodeError, BadRecord
            why = "empty" if not data.strip() else str(e) if isinstance(e, BadRecord) else f"not JSON ({e})"
            self._set_aside(path, why)
            return None
        return record

    def _set_aside(self, path: str, why: str) -> None:
        n, bad = 0, path + ".bad"
        while os.path.exists(bad):
            n += 1
            bad = f"{path}.{n}.bad"
        try:
            os.rename(path, bad)
        except OSError as e:
            self.warn(f"bad record {path} ({why}); cannot move it aside: {e.strerror}; it will be re-measured")
            return
        self.warn(f"bad record {path} ({why}): moved to {os.path.basename(bad)}; it will be re-measured")

    def load(self, config: dict) -> dict | None:
        """The record of a configuration, or None when it was not measured on this platform."""
        return self._read(self.path(config))

    def figures(self, config: dict) -> dict | None:
        rec = self.load(config)
        return None if rec is None else rec["figures"]

    def save(self, config: dict, figures: dict, protocol: Protocol | None, seconds: float,
             platform: dict | None = None) -> dict:
        """Write the record of a configuration (whole, or not at all); BadRecord (nothing written)
        when it would not be a good record, e.g. NaN figures. platform: where it was measured
        (default: this process)."""
        key = config_key(config)
        record = {"key": key, "config": config,
                  "protocol": protocol.as_dict() if protocol else None, "figures": figures,
                  "platform": platform or platform_info(), "platform_slug": self.slug, "date": _now(),
                  "seconds": seconds}
        check_record(json.loads(json.dumps(record, default=_json_default)), key)
        write_json_atomic(self.path(config), record)
        with contextlib.suppress(FileNotFoundError):
            os.remove(self.failure_path(config))
        return record

    def fail(self, config: dict, error: str, platform: dict | None = None) -> dict:
        """Keep a configuration's failure: its error in ``failures`` and, with the configuration and
        the platform (default: this process), in ``failed/<key>.json``."""
        key = config_key(config)
        entry = {"key": key, "config": config, "error": error, "platform": platform or platform_info(),
                 "date": _now()}
        write_json_atomic(self.failure_path(config), entry)
        self.failures[key] = error
        return entry

    def records(self, kind: str | None = None) -> list[dict]:
        """Every good record of this platform (of one kind); bad ones are set aside."""
        if not os.path.isdir(self.folder):
            return []
        out = []
        for entry in sorted(os.listdir(self.folder)):
            if entry.endswith(".json") and not entry.startswith(".") \
                    and (kind is None or entry.startswith(kind + "__")):
                record = self._read(os.path.join(self.folder, entry))
                if record is not None:
                    out.append(record)
        return out


def platforms(root: str = RUNS) -> list[str]:
    """The platform slugs that have records under ``root``."""
    if not os.path.isdir(root):
        return []
    return sorted(e for e in os.listdir(root) if os.path.isdir(os.path.join(root, e)) and not e.startswith("."))


@dataclass
class Job:
    """One configuration and the function measuring it: ``measure(config, protocol) -> figures``."""
    config: dict
    measure: Callable[[dict, Protocol], dict]
    protocol: Protocol | None = None


def run_jobs(jobs: list[Job], store: RunStore, force: bool = False, desc: str = "measure",
             progress: bool = True, log=None, deadline: float | None = None) -> list[dict]:
    """Measure the jobs not yet in the store (all with ``force``); return every job's record, in order.

    A tqdm bar runs over the jobs to measure, with its estimate of the time left. A job that fails
    (its measurement raises, or its figures would not make a good record) is reported through
    ``log`` and kept by ``store.fail`` (in ``store.failures`` and under ``failed/``, not as a
    record: a later run retries it); its record is None.
    deadline: a ``time.monotonic()`` after which no new job starts (the rest stay unmeasured).
    ``harness.cluster.Session.run_jobs`` does the same on a Dask cluster.
    """
    from tqdm import tqdm

    todo = [j for j in jobs if force or not store.has(j.config)]
    done = {}
    bar = tqdm(todo, desc=f"{desc} ({len(jobs) - len(todo)} already measured)", unit="cfg",
               disable=not progress or not todo, dynamic_ncols=True)
    for i, job in enumerate(bar):
        if deadline is not None and time.monotonic() > deadline:
            if log:
                log(f"{desc}: out of time, {len(todo) - i} configurations left for the next run")
            break
        bar.set_postfix_str(config_key(job.config)[:60])
        t0 = time.perf_counter()
        try:
            figures = job.measure(job.config, job.protocol)
            done[id(job)] = store.save(job.config, figures, job.protocol, time.perf_counter() - t0)
        except Exception as e:  # a sweep goes on past one bad configuration
            store.fail(job.config, f"{type(e).__name__}: {e}")
            if log:
                log(f"{config_key(job.config)}: {type(e).__name__}: {e}")
        finally:
            gc.collect()
    return [done.get(id(j)) or store.load(j.config) for j in jobs]


def report_failures(command: str, store: RunStore) -> int:
    """A sweep's exit status: 0, or 1 after listing on stderr every configuration that failed."""
    if not store.failures:
        return 0
    print(f"{command}: {len(store.failures)} configurations failed (kept under {store.folder}/failed/, not "
          "recorded; the next run retries them):", file=sys.stderr)
    for key, why in store.failures.items():
        print(f"  {key}: {why}", file=sys.stderr)
    return 1
