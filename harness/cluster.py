"""Sweeps on a Dask cluster: ``--cluster local | tcp://HOST:PORT | slurm`` for tables, ablate, validate.

Without ``--cluster`` the harness measures in its own process (``runs.run_jobs``), as always.
With it, every configuration is one Dask task run on a worker, and the client (the harness
command) keeps the store:

* ``local`` starts a cluster on this machine: on CUDA one worker process per visible GPU, each
  with ``CUDA_VISIBLE_DEVICES`` set to its own card (by UUID); on LLVM one worker per core share,
  each pinned to cores of its own (``--workers N`` of them, default one per core) with Dr.Jit's
  thread pool sized to match. Timed work therefore never shares a card (or a core).
* ``tcp://HOST:PORT`` joins a running scheduler; its workers must each hold one card (or
  disjoint cores) and run one task at a time (``dask worker ADDRESS --nthreads 1``, one per
  GPU with its ``CUDA_VISIBLE_DEVICES``), which is checked when the sweep starts.
* ``slurm`` submits workers through dask-jobqueue's ``SLURMCluster`` with the options of the
  ``[slurm]`` table of a TOML file (``--cluster-config``, default ``cluster.toml``; README).

Every worker runs one task at a time (one thread), so a configuration holds its card alone while
it times; the task calls the very function the serial sweep calls (same protocol, same
figures) and returns, with the figures, the platform of its worker (``runs.platform_info``
there: its card, its cores). All workers must be of one platform: the store's folder is named
after it.

Who writes the records: the client. A task returns its figures; the client writes the record
with ``RunStore.save`` (atomically: a temporary file renamed over the record), as the serial
sweep does. Why the client rather than the task: workers need not see the client's disk (a
scheduler joined over tcp, SLURM nodes with local scratch); one process writes the store, so a
record is never written by two processes at once (Dask runs a task again when its worker dies,
even after it finished but before its result arrived; the client takes one result per task); and
what is already measured is decided in one place, before anything is submitted. A client killed
between a result and its write loses that one measurement; the next run makes it again.

Nothing lost, nothing twice: a rerun submits only the configurations without a record. A worker
killed mid-task is replaced (its nanny restarts it) and Dask runs the task again elsewhere, up
to ``distributed.scheduler.allowed-failures`` times; then, like a configuration that raises
(out of memory, ...), it is kept as failed with its error (``RunStore.fail``, under the store's
``failed/``) and reported at the end, and the sweep goes on. One progress bar runs over the whole
sweep (tasks done, running and failed, workers), and the Dask dashboard's address is printed.
"""
from __future__ import annotations

import argparse
import contextlib
import gc
import importlib.util
import logging
import os
import socket
import time
import tomllib
import uuid
from dataclasses import dataclass
from typing import Callable, Iterator

from .flags import positive_int
from .runs import BadRecord, Job, RunStore, config_key, platform_info, platform_slug
from .timing import Protocol

CORES_ENV = "GRIDRT_WORKER_CORES"
"""Comma-separated cores a local LLVM worker is pinned to (set by ``local`` in its environment)."""
DEFAULT_CONFIG = "cluster.toml"


class ClusterError(RuntimeError):
    """A cluster that cannot run a sweep as asked (bad --cluster, workers that would share a card, ...)."""


# ---------------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ClusterSpec:
    """What ``--cluster`` asked for: target 'local', 'slurm' or a scheduler address."""
    target: str
    workers: int | None = None
    config: str = DEFAULT_CONFIG


def _target(text: str) -> str:
    if text in STARTERS or "://" in text:
        return text
    raise argparse.ArgumentTypeError(f"give local, slurm or a scheduler address tcp://HOST:PORT, got {text!r}")


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """--cluster, --workers, --cluster-config on a harness command's parser."""
    g = ap.add_argument_group("cluster (harness/cluster.py)")
    g.add_argument("--cluster", type=_target, metavar="local|slurm|tcp://HOST:PORT",
                   help="measure on a Dask cluster, one configuration a task (default: in this process)")
    g.add_argument("--workers", type=positive_int, help="workers: local default one per GPU (CUDA) or per core "
                   "(LLVM); slurm default the config file's `workers`")
    g.add_argument("--cluster-config", default=DEFAULT_CONFIG, metavar="TOML",
                   help=f"options of --cluster slurm (default {DEFAULT_CONFIG}; see README)")


def spec_from_args(args: argparse.Namespace) -> ClusterSpec | None:
    if getattr(args, "cluster", None) is None:
        return None
    return ClusterSpec(args.cluster, args.workers, args.cluster_config)


# ---------------------------------------------------------------------------------------------
# on the workers
# ---------------------------------------------------------------------------------------------
_PINNED: set[int] | None = None


def pin_worker() -> None:
    """Pin this process (every thread of it) to the cores of ``GRIDRT_WORKER_CORES`` and size
    Dr.Jit's LLVM thread pool to them; once per process, nothing without that variable."""
    global _PINNED
    spec = os.environ.get(CORES_ENV)
    if not spec or _PINNED is not None:
        return
    cores = {int(c) for c in spec.split(",")}
    for tid in os.listdir("/proc/self/task"):  # sched_setaffinity(0) would pin the calling thread only
        with contextlib.suppress(OSError):
            os.sched_setaffinity(int(tid), cores)
    import drjit as dr
    dr.set_thread_count(len(cores))
    _PINNED = cores
    platform_info.cache_clear()  # its cores are the pinned ones from now on


def measure_task(measure: Callable[[dict, Protocol], dict], config: dict, protocol: Protocol | None) -> dict:
    """One configuration on a worker: {'figures', 'seconds', 'platform'} (the serial measurement)."""
    pin_worker()
    t0 = time.perf_counter()
    try:
        figures = measure(config, protocol)
    finally:
        gc.collect()
    return {"figures": figures, "seconds": time.perf_counter() - t0, "platform": platform_info()}


def worker_facts() -> dict:
    """What the start-up checks need of a worker: host, platform, its cards' UUIDs, its cores."""
    pin_worker()
    info = platform_info()
    return {"host": socket.gethostname(), "platform": info, "slug": platform_slug(info),
            "gpus": [g.get("uuid") or g["name"] for g in info["gpus"]], "cores": sorted(os.sched_getaffinity(0))}


def resolve_backend(requested: str | None) -> str:
    """``gridrt.backend.resolve`` where it matters: on a worker."""
    from gridrt import backend as gbackend
    return gbackend.resolve(requested)


# ---------------------------------------------------------------------------------------------
# starting or joining a cluster
# ---------------------------------------------------------------------------------------------
def local_worker_env(backend: str, workers: int | None) -> list[dict[str, str]]:
    """The environment of each local worker: its own card (CUDA) or its own cores (LLVM)."""
    if backend == "cuda":
        from .runs import _gpus
        cards = _gpus()
        if not cards:
            raise ClusterError("--cluster local on CUDA: no GPU visible (nvidia-smi lists none)")
        n = workers or len(cards)
        if n > len(cards):
            raise ClusterError(f"--workers {n} with {len(cards)} GPUs: each worker holds a card of its own")
        return [{"CUDA_VISIBLE_DEVICES": c["uuid"]} for c in cards[:n]]
    cores = sorted(os.sched_getaffinity(0))
    n = workers or len(cores)
    if n > len(cores):
        raise ClusterError(f"--workers {n} with {len(cores)} cores: each worker runs on cores of its own")
    k = len(cores) // n
    return [{CORES_ENV: ",".join(map(str, cores[i * k:(i + 1) * k]))} for i in range(n)]


def _scheduler_config():
    # A scheduler started here hands a worker a task only when it has none (the default queues a
    # second one on it): a worker that dies then takes no task down with it but the one it ran
    # (each such death counts against a task's distributed.scheduler.allowed-failures).
    import dask
    return dask.config.set({"distributed.scheduler.worker-saturation": 1.0})


def start_local(spec: ClusterSpec, backend: str | None):
    """A SpecCluster of one Nanny per card (CUDA) or core share (LLVM), one thread each."""
    from distributed import Nanny, Scheduler, SpecCluster
    backend = resolve_backend(backend)  # here: this machine's cards are the workers'
    envs = local_worker_env(backend, spec.workers)
    prefix = "gpu" if backend == "cuda" else "cpu"
    # memory_limit 0: no Dask memory management (a task holds no Dask data); a worker that runs
    # the machine out of memory dies, and its configuration is recorded as failed.
    workers = {f"{prefix}{i}": {"cls": Nanny, "options": {"nthreads": 1, "env": env, "memory_limit": 0,
                                                         "silence_logs": logging.ERROR}}
               for i, env in enumerate(envs)}
    scheduler = {"cls": Scheduler, "options": {"host": "127.0.0.1", "dashboard_address": ":8787"}}
    with _scheduler_config():
        return SpecCluster(scheduler=scheduler, workers=workers, silence_logs=logging.ERROR)


def slurm_options(path: str) -> tuple[dict, int | None]:
    """(SLURMCluster keyword arguments, workers) from a TOML file's [slurm] table and ``workers``."""
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except FileNotFoundError:
        raise ClusterError(f"--cluster slurm: no config file {path} (see README: Sweeps on a cluster)") from None
    except tomllib.TOMLDecodeError as e:
        raise ClusterError(f"{path}: {e}") from None
    options = doc.get("slurm")
    if not isinstance(options, dict):
        raise ClusterError(f"{path}: no [slurm] table")
    workers = doc.get("workers")
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise ClusterError(f"{path}: workers must be a number >= 1, got {workers!r}")
    # One thread per worker process: a worker times one configuration at a time on its card.
    options = {"cores": 1, "processes": 1, **options}
    if options["cores"] != options["processes"]:
        raise ClusterError(f"{path}: cores ({options['cores']}) must equal processes ({options['processes']}): "
                           "one thread per worker (give the job its CPUs with job_cpu)")
    return options, workers


def start_slurm(spec: ClusterSpec, backend: str | None):
    """dask-jobqueue's SLURMCluster with the config file's options, scaled to the workers asked for."""
    from dask_jobqueue import SLURMCluster
    options, workers = slurm_options(spec.config)
    options.setdefault("scheduler_options", {"dashboard_address": ":8787"})
    try:
        with _scheduler_config():
            cluster = SLURMCluster(**options)
    except (TypeError, ValueError) as e:
        raise ClusterError(f"{spec.config}: {e}") from None
    cluster.scale(n=spec.workers or workers or 1)
    return cluster


STARTERS = {"local": start_local, "slurm": start_slurm}
"""Cluster targets the harness starts (and stops); any other target is a scheduler address."""


# ---------------------------------------------------------------------------------------------
# the session
# ---------------------------------------------------------------------------------------------
@dataclass
class Session:
    """A client on a checked cluster, its backend and platform, and the sweep's one progress bar."""
    client: object
    backend: str
    platform: dict
    progress: bool = True
    bar: object = None
    failed: int = 0
    skipped: int = 0

    @property
    def slug(self) -> str:
        """The workers' platform slug: the store's folder."""
        return platform_slug(self.platform)

    # -- progress ------------------------------------------------------------------------------
    def _grow(self, n: int) -> None:
        if not self.progress:
            return
        if self.bar is None:
            from tqdm import tqdm
            self.bar = tqdm(total=0, desc="sweep", unit="cfg", dynamic_ncols=True)
        self.bar.total += n
        self.bar.set_description(f"sweep ({self.skipped} already measured)")
        self.bar.refresh()

    def _workers(self) -> int:
        try:
            return len(self.client.nthreads())
        except Exception:  # the scheduler is busy: assume one worker until it answers
            return 1

    def _tick(self, failed: bool) -> None:
        self.failed += failed
        if self.bar is not None:
            self.bar.update(1)

    # -- running tasks -------------------------------------------------------------------------
    def map(self, fn: Callable, items: list[tuple], names: list[str] | None = None, deadline: float | None = None,
            log=None) -> Iterator[tuple[int, object, str | None]]:
        """``fn(*item)`` of every item, one task each; yields (index, result, None) or (index, None,
        error) as tasks finish.

        Tasks are handed to the scheduler as workers free up (as many in flight as there are
        workers), in the items' order: a worker never has a second task waiting on it (a worker that
        dies takes back only the task it ran), "running" counts what runs, and after ``deadline``
        (a ``time.monotonic()``) no new task starts; the rest are left for the next run.
        """
        from distributed import as_completed
        names = names or [getattr(fn, "__name__", "task")] * len(items)
        run = uuid.uuid4().hex[:8]
        queue = list(range(len(items)))[::-1]
        inflight: dict = {}  # key -> index
        finished = as_completed()
        self._grow(len(items))
        workers, checked = self._workers(), time.monotonic()
        while queue or inflight:
            now = time.monotonic()
            if now - checked > 1.0:
                workers, checked = self._workers(), now
                if self.bar is not None:
                    self.bar.set_postfix_str(f"workers {workers}, running {len(inflight)}, failed {self.failed}")
            if queue and deadline is not None and now > deadline:
                if log:
                    log(f"out of time, {len(queue)} configurations left for the next run")
                queue.clear()
            while queue and len(inflight) < max(1, workers):
                i = queue.pop()
                f = self.client.submit(fn, *items[i], key=f"{names[i]}-{run}-{i}", pure=False)
                inflight[f.key] = i
                finished.add(f)
            batch = finished.next_batch(block=False) if inflight else []
            if not batch:
                time.sleep(0.05)
                continue
            for f in batch:
                i = inflight.pop(f.key)
                try:
                    out, error = f.result(), None
                except Exception as e:  # the task raised, or its workers kept dying (KilledWorker)
                    out, error = None, f"{type(e).__name__}: {e}"
                f.release()
                self._tick(error is not None)
                yield i, out, error

    def run_jobs(self, jobs: list[Job], store: RunStore, force: bool = False, desc: str = "measure",
                 progress: bool = True, log=None, deadline: float | None = None) -> list[dict]:
        """``runs.run_jobs`` on the cluster: the same jobs skipped, the same records, written here."""
        if store.slug != self.slug:
            raise ClusterError(f"the store is for {store.slug}, the workers are {self.slug}")
        todo, seen = [], set()
        for j in jobs:
            path = store.path(j.config)
            if (force or not store.has(j.config)) and path not in seen:
                seen.add(path)
                todo.append(j)
        self.skipped += len(jobs) - len(todo)
        items = [(j.measure, j.config, j.protocol) for j in todo]
        names = [f"{j.config.get('kind', 'job')}" for j in todo]
        for i, out, error in self.map(measure_task, items, names, deadline, log):
            job = todo[i]
            if error is None and platform_slug(out["platform"]) != store.slug:
                error = f"ran on {platform_slug(out['platform'])}, a worker of another platform than {store.slug}"
                self.failed += 1
            if error is None:
                try:
                    store.save(job.config, out["figures"], job.protocol, out["seconds"], platform=out["platform"])
                except BadRecord as e:  # e.g. NaN figures: not a record, as in the serial sweep
                    error = f"{type(e).__name__}: {e}"
                    self.failed += 1
            if error is not None:
                store.fail(job.config, error, platform=(out or {}).get("platform") or self.platform)
                if log:
                    log(f"{config_key(job.config)}: {error}")
        return [store.load(j.config) for j in jobs]


def in_process_map(fn: Callable, items: list[tuple]) -> Iterator[tuple[int, object, None]]:
    """``Session.map`` without a cluster: ``fn(*item)`` of each item in turn, in this process."""
    for i, item in enumerate(items):
        yield i, fn(*item), None


_UNTIMED_DROP = {"date", "platform", "platform_slug", "seconds"}


def untimed(record):
    """A record (or any part of one) without what timing decides: times ('*_s', '*_seconds'), rates
    ('fps*', 'x_*', '*mrays'), the date and the platform. Two runs of one configuration, here or on
    a cluster, must agree on the rest exactly (image digests included)."""
    if not isinstance(record, dict):
        return record
    return {k: untimed(v) for k, v in record.items()
            if k not in _UNTIMED_DROP and not k.endswith(("_s", "_seconds", "mrays")) and not k.startswith(("fps", "x_"))}


def _check(client, backend: str) -> dict:
    """The workers' common platform, once they run one task at a time, each on a card (or cores)
    of its own; ClusterError otherwise."""
    nthreads = client.nthreads()
    many = {w: n for w, n in nthreads.items() if n != 1}
    if many:
        raise ClusterError(f"workers with several threads would time configurations side by side: {many}; "
                           "start them with --nthreads 1")
    facts = client.run(worker_facts)
    slugs = sorted({f["slug"] for f in facts.values()})
    if len(slugs) > 1:
        raise ClusterError(f"workers of several platforms ({', '.join(slugs)}): a sweep's records are of one "
                           "platform; run one sweep per kind of worker")
    held: dict = {}
    for worker, f in sorted(facts.items()):
        devices = f["gpus"] if backend == "cuda" else f["cores"]
        if backend == "cuda" and not devices:
            raise ClusterError(f"worker {worker} on {f['host']} sees no GPU")
        for d in devices:
            other = held.setdefault((f["host"], d), worker)
            if other != worker:
                what = f"GPU {d}" if backend == "cuda" else f"core {d}"
                raise ClusterError(f"workers {other} and {worker} on {f['host']} share {what}: give each its own "
                                   "(CUDA_VISIBLE_DEVICES, or one worker per machine on LLVM)")
    return next(iter(facts.values()))["platform"]


def dashboard_line(client) -> str:
    link = client.dashboard_link
    if importlib.util.find_spec("bokeh") is None:
        return f"Dask dashboard: {link} (served once bokeh>=3.1 is installed)"
    return f"Dask dashboard: {link}"


@contextlib.contextmanager
def session(spec: ClusterSpec | None, backend: str | None = None, progress: bool = True,
            log=print) -> Iterator[Session | None]:
    """A Session on the cluster ``spec`` names (None without one: the caller measures in-process).

    backend: the one asked for (None: CUDA where the workers have a GPU). A cluster this starts
    (local, slurm) is shut down on leaving, whatever happens; a joined one is left running.
    """
    if spec is None:
        yield None
        return
    from distributed import Client
    with contextlib.ExitStack() as stack:
        if spec.target in STARTERS:
            cluster = stack.enter_context(STARTERS[spec.target](spec, backend))
            client = stack.enter_context(Client(cluster))
            expected = len(cluster.worker_spec) if spec.target == "local" else 1
        else:
            try:
                import dask
                client = stack.enter_context(Client(spec.target,
                                                    timeout=dask.config.get("distributed.comm.timeouts.connect")))
            except OSError as e:
                raise ClusterError(f"--cluster {spec.target}: {e}") from None
            expected = 1
        log(dashboard_line(client))
        if len(client.nthreads()) < expected:
            log(f"waiting for {expected} worker(s) ...")
        client.wait_for_workers(expected)
        backend = client.submit(resolve_backend, backend, pure=False).result()
        platform = _check(client, backend)
        s = Session(client, backend, platform, progress)
        log(f"cluster {spec.target}: {len(client.nthreads())} workers, {backend}, platform {s.slug}")
        try:
            yield s
        finally:
            if s.bar is not None:
                s.bar.close()

