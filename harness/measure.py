"""The measurement protocol, the platform record, and the store of runs that lets sweeps resume.

Protocol. A configuration (a dict: kind, scene, variant, backend, grid, width, height, spp,
max_depth, ...) is measured by building everything once (scene load and grid build are timed and
reported apart from the frames), rendering ``warmup`` untimed frames (the first one compiles and
records the frozen kernel), then ``frames`` timed frames. Per frame we keep the wall time (launch
to synchronised result, ``Renderer.stats['frame_seconds']``) and the kernel time (the sum of the
frame's ``dr.kernel_history`` execution times). Figures: median, min and max of both, and
``fps = 1 / median wall``.

Store. Every measured configuration becomes one JSON record,
``<root>/<platform-slug>/<config-key>.json``, written atomically (a temp file in the same folder,
then ``os.replace``), holding the configuration, the protocol, the figures, the platform (CPU
model and cores, GPU name and driver from nvidia-smi when present, Dr.Jit and Mitsuba versions)
and the date. ``run_jobs`` skips a configuration already on disk for this platform unless
``force=True``, so an interrupted sweep resumes where it stopped. Contenders whose ratio matters
(the variants of Table VIII, CPU against GPU, gridrt against Mitsuba) are timed frame by frame
in turn (``measure_compare``), so that load from other processes hits them alike.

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
from harness.scenes import scene_settings
from harness.timing import Protocol, time_frames, time_interleaved  # noqa: F401  (time_interleaved: its old home)

import gridrt  # noqa: F401  (sets DRJIT_LIBLLVM_PATH before drjit or mitsuba load)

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


def scaled_size(name: str, scale: int) -> tuple[int, int]:
    """The scene's image size divided by ``scale`` (at least 8 x 8 pixels)."""
    s = scene_settings(name)
    return max(8, s["width"] // scale), max(8, s["height"] // scale)


def frames_config(scene: str, variant: str, backend: str, *, grid=None, width=None, height=None, spp=None,
                  max_depth=None, kind: str = "frames") -> dict:
    """A full configuration for ``measure_frames``; None takes the scene file's value."""
    from gridrt import variants
    s = scene_settings(scene)
    return {"kind": kind, "scene": scene, "variant": variant, "backend": variants.get(variant).backend or backend,
            "grid": s["grid"] if grid is None else grid, "width": s["width"] if width is None else int(width),
            "height": s["height"] if height is None else int(height), "spp": s["spp"] if spp is None else int(spp),
            "max_depth": s["max_depth"] if max_depth is None else int(max_depth)}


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


# ---------------------------------------------------------------------------------------------
# scenes, loaded once per process
# ---------------------------------------------------------------------------------------------
_SCENES: dict = {}


def configured_scene(config: dict):
    """(Scene, load seconds) for a configuration's scene and image settings; cached per process.

    The load time is that of the first load (a cached call returns the same figure).
    """
    from gridrt.sceneio import load_scene as _load
    key = (config["scene"], config["width"], config["height"], config["spp"], config["max_depth"])
    if key not in _SCENES:
        if len(_SCENES) > 8:  # keep memory bounded across long sweeps
            _SCENES.clear()
        path = scene_settings(config["scene"])["path"]
        t0 = time.perf_counter()
        scene = _load(path, width=config["width"], height=config["height"], spp=config["spp"],
                      max_depth=config["max_depth"])
        _SCENES[key] = (scene, time.perf_counter() - t0)
    return _SCENES[key]


# ---------------------------------------------------------------------------------------------
# the measurements
# ---------------------------------------------------------------------------------------------
def gridrt_renderer(config: dict, variant: str | None = None):
    """(Renderer, frame, last) for a configuration's scene and settings (variant: another one).

    ``frame()`` renders one frame and returns {'wall': s, 'kernel': s}; ``last['img']`` then holds
    that frame, (H, W, 3) float32.
    """
    from gridrt import Renderer, variants
    scene, _ = configured_scene(config)
    variant = variant or config["variant"]
    backend = variants.get(variant).backend or config["backend"]
    r = Renderer(scene, variant, backend=backend, grid=config["grid"], spp=config["spp"])
    last = {}

    def frame():
        # Wall time until the image is in a numpy array, as Mitsuba's frames are timed.
        t0 = time.perf_counter()
        last["img"] = r.render()
        return {"wall": time.perf_counter() - t0, "kernel": r.stats.get("kernel_seconds")}

    return r, frame, last


def build_figures(r) -> dict:
    """What building a Renderer cost and made: grid_s, upload_s, grid (stats), device_bytes, ..."""
    return {"grid_s": r.stats["grid_seconds"], "upload_s": r.stats["upload_seconds"], "grid": r.stats["grid"],
            "device_bytes": r.stats["device_bytes"], "kernels": r.stats.get("kernels"), "backend": r.backend,
            "frozen": r.frozen}


def image_digest(img: np.ndarray) -> str:
    """SHA-256 of an image's bytes (its shape and dtype included): records of one configuration made
    anywhere hold the same digest exactly when they rendered the same image bit for bit."""
    import hashlib
    a = np.ascontiguousarray(img)
    return hashlib.sha256(f"{a.dtype.str}{a.shape}".encode() + a.tobytes()).hexdigest()


def render_frames(config: dict, protocol: Protocol) -> tuple[dict, np.ndarray]:
    """gridrt's frames of a configuration: (figures, the last frame (H, W, 3) float32).

    Figures: the ``time_frames`` figures, plus load_s, grid_s (grid build), upload_s (device
    data), grid (its stats), device_bytes, rays (primary rays per frame), mrays (primary rays
    per second at the median wall time), kernels (launches per frame), backend, image_sha256
    (``image_digest`` of the last frame).
    """
    _, load_s = configured_scene(config)
    r, frame, last = gridrt_renderer(config)
    figs = time_frames(frame, protocol)
    rays = config["width"] * config["height"] * config["spp"] ** 2
    img = last["img"]
    figs.update(load_s=load_s, rays=rays, mrays=rays * figs["fps"] / 1e6, image_sha256=image_digest(img),
                **build_figures(r))
    del r
    return figs, img


def measure_frames(config: dict, protocol: Protocol) -> dict:
    """Figures of gridrt's frames (``render_frames`` without the image)."""
    return render_frames(config, protocol)[0]


_MITSUBA: dict = {}


def mitsuba_reference(config: dict):
    """A ``harness.mitsuba_ref.Reference`` for a configuration's scene and settings (cached)."""
    from . import mitsuba_ref
    variant = mitsuba_ref.MITSUBA_VARIANTS[config["backend"]]
    key = (config["scene"], config["width"], config["height"], config["spp"], config["max_depth"], variant)
    if key not in _MITSUBA:
        if len(_MITSUBA) > 4:
            _MITSUBA.clear()
        scene, _ = configured_scene(config)
        t0 = time.perf_counter()
        ref = mitsuba_ref.Reference(scene, variant=variant)
        _MITSUBA[key] = {"ref": ref, "convert_s": time.perf_counter() - t0, "image": None}
    return _MITSUBA[key]


def mitsuba_image(config: dict) -> np.ndarray:
    """Mitsuba's whitted render (H, W, 3) of a configuration's scene and settings (cached)."""
    m = mitsuba_reference(config)
    if m["image"] is None:
        m["image"] = m["ref"].render()
    return m["image"]


def mitsuba_renderer(config: dict, frozen: bool = True):
    """A frame function timing Mitsuba's whitted render of the configuration (wall time only).

    frozen: replay a recording of the render (``Reference.render(frozen=True)``, checked on its
    first call to give the traced image bit for bit), else trace it anew every frame.
    """
    import drjit as dr
    m = mitsuba_reference(config)

    def frame():
        t0 = time.perf_counter()
        img = m["ref"].render(frozen=frozen)  # a numpy copy: the frame is complete
        dr.sync_thread()
        m["image"] = img
        return {"wall": time.perf_counter() - t0, "kernel": None}

    return m, frame


MITSUBA = "mitsuba"
"""The contender name of Mitsuba's whitted integrator, frozen, in a 'compare' configuration."""
MITSUBA_TRACED = "mitsuba-traced"
"""The same render traced anew every frame."""
MITSUBA_CONTENDERS = {MITSUBA: True, MITSUBA_TRACED: False}
"""Contender name -> whether that Mitsuba render is frozen."""


def compare_config(scene: str, contenders, backend: str, *, grid=None, width=None, height=None) -> dict:
    """A 'compare' configuration: gridrt variants (and ``MITSUBA``) timed in turn on one scene."""
    c = frames_config(scene, "gpu-ii", backend, grid=grid, width=width, height=height, kind="compare")
    c["variant"] = "+".join(contenders)
    return c


def measure_compare(config: dict, protocol: Protocol) -> dict:
    """Contenders (config['variant'] = 'gpu+gpu-ml+gpu-ii', 'cpu-ii+gpu-ii', 'gpu-ii+mitsuba', ...)
    timed frame by frame in turn (``time_interleaved``) on the same scene, grid and image.

    Figures: {'contenders': {name: time figures + build figures (gridrt) or convert_s (Mitsuba)},
    'failed': {name: why} for contenders that cannot run here, 'load_s', 'rays'}.
    """
    from gridrt import BackendError
    _, load_s = configured_scene(config)
    renders, built, failed = {}, {}, {}
    for name in config["variant"].split("+"):
        try:
            if name in MITSUBA_CONTENDERS:
                built[name], renders[name] = mitsuba_renderer(config, MITSUBA_CONTENDERS[name])
            else:
                built[name], renders[name], _ = gridrt_renderer(config, name)
        except (BackendError, ImportError) as e:  # e.g. no libLLVM for cpu-ii on a GPU machine
            failed[name] = f"{type(e).__name__}: {e}"
    if not renders:
        raise RuntimeError(f"no contender could run: {failed}")
    timed = time_interleaved(renders, protocol)
    rays = config["width"] * config["height"] * config["spp"] ** 2
    for name, figs in timed.items():
        b = built[name]
        figs.update({"convert_s": b["convert_s"], "mitsuba_variant": b["ref"].variant,
                     "frozen": MITSUBA_CONTENDERS[name]} if name in MITSUBA_CONTENDERS
                    else build_figures(b), mrays=rays * figs["fps"] / 1e6)
    del built
    return {"contenders": timed, "failed": failed, "load_s": load_s, "rays": rays}


def measure_quality(config: dict, protocol: Protocol) -> dict:
    """gridrt's frames of a configuration compared with Mitsuba's render of the same settings.

    Figures: ``render_frames``'s, plus ssim, psnr_srgb, psnr_linear, off_pixels, max_abs,
    mean_abs (``harness.metrics.compare``, gridrt as the test image).
    """
    from .metrics import compare
    figs, img = render_frames(config, protocol)
    ref = mitsuba_image(config)
    figs.update(compare(img, ref))
    return figs


def measure_hits(config: dict, protocol: Protocol) -> dict:
    """gridrt's closest hits of the camera's primary rays against Embree's (robust mode).

    config: kind 'hits', scene, intersector, precision, backend, grid, width, height.
    Figures: ``harness.hits.hit_agreement`` (gridrt as a, Embree as b), plus mrays and
    embree_mrays (median of ``protocol.frames`` calls after ``protocol.warmup``, numpy in and
    out; Embree traces on one thread), build_s (gridrt's grid and device data).
    """
    from gridrt import HitQuery
    from .embree_ref import EmbreeReference, embree_timer, time_mrays
    from .hits import hit_agreement
    from .rays import primary_rays
    scene, load_s = configured_scene({**config, "spp": 1, "max_depth": 0})
    o, d = primary_rays(scene.camera)
    embree = EmbreeReference(scene)
    ref = embree.intersect(o, d)
    t0 = time.perf_counter()
    q = HitQuery(scene, intersector=config["intersector"], grid=config["grid"], backend=config["backend"],
                 precision=config["precision"])
    build_s = time.perf_counter() - t0
    hits = q.run(o, d)
    warm, reps = max(1, protocol.warmup), max(1, protocol.frames)
    ours = time_mrays(lambda: q.run(o, d), len(o), warm, reps)
    theirs = time_mrays(embree_timer(embree, o, d), len(o), warm, reps)
    return {**hit_agreement(hits, ref), "mrays": ours.mrays, "embree_mrays": theirs.mrays,
            "gridrt_s": ours.as_dict(), "embree_s": theirs.as_dict(), "build_s": build_s, "load_s": load_s}
