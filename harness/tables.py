"""`python -m harness tables`: the paper's Tables II-IV and VII-XII regenerated beside its numbers.

    python -m harness tables [--profile tiny|default|full] [--backend llvm|cuda] [--force]
                             [--scenes Pri_I Dragon ...] [--results DIR] [--tables-only] [--max-seconds S]

Measures what the profile asks for (``harness.measure``, records by ``harness.runs`` under DIR/runs/<platform>/,
already measured configurations skipped unless --force), then writes, from the records,

* DIR/tables/table_II-IV.{md,csv}: objects, lights, triangles of each scene, ours and the paper's;
* per platform and backend P (``<platform-slug>.<backend>``) with records:
  table_VII.P (gpu-ii fps of Pri_I-V over grid sizes), table_VIII.P (gpu, gpu-ml, gpu-ii at each
  Pri scene's best grid, best as we measured it), table_IX-XI.P (Dragon, Buddha, Alexandra over
  the paper's grid sizes, beside the paper's three GPUs), table_XII.P (cpu-ii against gpu-ii),
  best_grid.P (our best grid against [cbrt N, 3 cbrt N] and against 'auto'),
  quality.P (SSIM/PSNR against Mitsuba per scene and variant), hits.P (agreement with Embree),
  speed.P (gridrt over Mitsuba's whitted fps, over Embree's Mrays/s), runs.P.csv (every frame
  record with median/min/max wall and kernel times);
* DIR/plots/fps_vs_grid.P.png (ours beside the paper's, each curve over its best) and
  DIR/plots/speed_accuracy.P.png (variants: speed relative to gpu-ii against SSIM, front marked).

In every table a column ``paper_X`` holds the paper's column X of harness/paper_numbers.toml and
``ours_X`` ours beside it. Each table is declared once (``harness.tablespec.TableSpec``: the
configurations it needs and its rows of their records) in ``harness.paper_tables.PAPER_TABLES`` or
``harness.our_tables.OUR_TABLES``; this module measures what they need and writes them.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from . import cluster, flags
from .files import replacing
from .our_tables import OUR_TABLES, PLOTS, RUNS_TABLE
from .paper_tables import PAPER_TABLES, table_scenes
from .profiles import PAPER_SCENES, PROFILES, Profile
from .runs import REPO, RunStore, platform_info, platform_name, platform_slug, platforms, report_failures, run_jobs
from .speeds import BOUND_BY_KERNELS, Speed, basis, rate
from .tablefile import write_table
from .tableconfigs import quality_cfg, sweep_needs
from .tablespec import PHASES, Context, phase_jobs

__all__ = ["BOUND_BY_KERNELS", "PROFILES", "TABLES", "Speed", "basis", "groups", "main", "measure_all", "rate",
           "write_all"]

TABLES = PAPER_TABLES + OUR_TABLES
"""Every table of a platform and backend, in the order they are written and listed."""


def measure_all(p: Profile, backend: str, store: RunStore, force: bool = False, progress: bool = True,
                log=print, deadline: float | None = None, run=run_jobs) -> int:
    """Run every job of the profile's tables not yet measured (all with ``force``), phase by phase
    (``harness.tablespec.PHASES``); returns how many ran.

    deadline: a ``time.monotonic()`` after which no new configuration starts (a later run goes on).
    run: ``runs.run_jobs`` (in this process) or a cluster ``Session.run_jobs``.
    """
    ctx = Context(p, store, backend)
    ran = 0
    seen = set()
    for phase in PHASES:
        # built when the phase starts: its configurations may read the records of earlier phases
        jobs = [j for j in phase_jobs(TABLES, phase, ctx) if store.path(j.config) not in seen]
        seen.update(store.path(j.config) for j in jobs)
        before = {store.path(j.config): _mtime(store.path(j.config)) for j in jobs}
        run(jobs, store, force=force, desc=phase, progress=progress, log=log, deadline=deadline)
        ran += sum(_mtime(path) != before[path] for path in before)
    return ran


def _mtime(path):
    try:
        return os.stat(path).st_mtime_ns
    except OSError:
        return None


def groups(p: Profile, root: str) -> list[tuple[RunStore, str]]:
    """(store, backend) of every platform under root holding some of the profile's sweep records
    (or a gpu-ii image comparison)."""
    out = []
    for slug in platforms(root):
        store = RunStore(root, slug)
        for backend in ("cuda", "llvm"):
            cfgs = [j.config for j in sweep_needs(Context(p, store, backend)).values()]
            cfgs += [quality_cfg(p, s, "gpu-ii", backend) for s in p.quality_scenes]
            if any(store.has(c) for c in cfgs):
                out.append((store, backend))
    return out


def contexts(p: Profile, root: str) -> list[Context]:
    """A ``Context`` for every (platform, backend) of ``groups``, named after its records' platform."""
    out = []
    for store, backend in groups(p, root):
        info = next(iter(store.records()), {}).get("platform")
        out.append(Context(p, store, backend, platform_name(info) if info else store.slug))
    return out


def write_all(p: Profile, results: str) -> list[str]:
    """Write every table and plot of the profile from the records under ``results/runs``."""
    root = os.path.join(results, "runs")
    tables_dir, plots_dir = os.path.join(results, "tables"), os.path.join(results, "plots")
    written = write_table(table_scenes(), tables_dir)
    index = [f"# Tables ({p.name} profile)", "", p.describe(), "", "- [Tables II-IV](table_II-IV.md)"]
    for ctx in contexts(p, root):
        for spec in TABLES:
            t = spec.table(ctx)
            written += write_table(t, tables_dir)
            index.append(f"- [{t.title}]({t.stem}.md)")
        written += write_table(RUNS_TABLE.table(ctx), tables_dir)
        for plot in PLOTS:
            path = plot.plot(ctx, plots_dir)
            if path:
                written.append(path)
                index.append(f"- plot: [{os.path.basename(path)}](../plots/{os.path.basename(path)})")
    index_path = os.path.join(tables_dir, f"index.{p.name}.md")
    with replacing(index_path) as f:
        f.write("\n".join(index) + "\n")
    written.append(index_path)
    return written


def _parser() -> argparse.ArgumentParser:
    ap = flags.Parser(prog="python -m harness tables", description=__doc__.split("\n")[0])
    ap.add_argument("--profile", choices=tuple(PROFILES), default="default")
    ap.add_argument("--backend", choices=("llvm", "cuda"), help="default: CUDA when a GPU is present, else LLVM")
    ap.add_argument("--force", action="store_true", help="re-measure configurations already on disk")
    ap.add_argument("--scenes", nargs="+", choices=PAPER_SCENES, metavar="SCENE",
                    help="measure only these of the paper's scenes (tables still list every paper row)")
    ap.add_argument("--results", type=flags.directory, default=os.path.join(REPO, "results"),
                    help="results folder (default: results/)")
    ap.add_argument("--max-seconds", type=flags.nonnegative_float, help="start no new measurement after this many seconds, "
                    "then write the tables of what is measured (the next run goes on from there)")
    ap.add_argument("--tables-only", action="store_true",
                    help="measure nothing: write the tables and plots from the records already there")
    ap.add_argument("--no-progress", action="store_true")
    cluster.add_arguments(ap)
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from gridrt import backend as gbackend
    p = PROFILES[args.profile].restrict(args.scenes)
    t0 = time.perf_counter()
    deadline = None if args.max_seconds is None else time.monotonic() + args.max_seconds
    spec = None if args.tables_only else cluster.spec_from_args(args)
    with cluster.session(spec, args.backend, progress=not args.no_progress,
                         log=lambda m: print(f"tables: {m}", flush=True)) as session:
        backend = session.backend if session else gbackend.resolve(args.backend)
        info = session.platform if session else platform_info()
        store = RunStore(os.path.join(args.results, "runs"), platform_slug(info))
        print(f"tables: {p.describe()}\nplatform {platform_name(info)} -> {store.folder}; backend {backend}",
              flush=True)
        ran = 0 if args.tables_only else measure_all(
            p, backend, store, force=args.force, progress=not args.no_progress, deadline=deadline,
            log=lambda m: print(f"tables: {m}", file=sys.stderr, flush=True),
            run=session.run_jobs if session else run_jobs)
    t1 = time.perf_counter()
    written = write_all(p, args.results)
    t2 = time.perf_counter()
    print(f"tables: measured {ran} configurations in {t1 - t0:.0f} s, wrote {len(written)} files in "
          f"{t2 - t1:.0f} s under {args.results}", flush=True)
    return report_failures("tables", store)


if __name__ == "__main__":
    sys.exit(main())
