"""A table declared once, as data: the configurations it needs, by key, and its rows made of their
records.

The same ``needs`` give the table's jobs (``harness.tables.measure_all`` measures them) and its
look-ups (``Records``), so the two cannot drift apart: a look-up of a key the table did not declare
is a ``KeyError`` naming the table, not a silent blank cell. A table's configurations may depend on
records of an earlier ``PHASES`` entry (Table VIII runs at the best grid of the sweep).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Hashable

from .profiles import Profile
from .runs import Job, RunStore
from .tablefile import Table

PHASES = ("grid sweeps", "variants", "references")
"""When tables' jobs run, in this order; a phase's configurations may read earlier phases' records."""

KIND_ORDER = ("frames", "compare", "hits", "quality")
"""Within a phase, jobs run scene by scene (a scene loads once), each scene's in this order of kind."""


@dataclass(frozen=True)
class Context:
    """What a table is made for: a profile, the records of one platform, a backend, and the
    platform's name (for titles and notes)."""
    profile: Profile
    store: RunStore
    backend: str
    plat: str = ""

    @property
    def tag(self) -> str:
        """'<platform-slug>.<backend>': the suffix of the table's files."""
        return f"{self.store.slug}.{self.backend}"


class Records:
    """The figures of a table's declared configurations by key (None where not measured yet)."""

    def __init__(self, store: RunStore, needs: dict[Hashable, Job], owner: str):
        self.store, self.needs, self.owner = store, needs, owner
        self._figures: dict = {}

    def __contains__(self, key) -> bool:
        return key in self.needs

    def config(self, key) -> dict:
        """The configuration declared under key."""
        try:
            return self.needs[key].config
        except KeyError:
            raise KeyError(f"{self.owner} reads {key!r}, which it does not declare in its needs") from None

    def __getitem__(self, key) -> dict | None:
        if key not in self._figures:
            self._figures[key] = self.store.figures(self.config(key))
        return self._figures[key]


Needs = Callable[[Context], "dict[Hashable, Job]"]


def no_needs(ctx: Context) -> dict:
    """For a table that reads no configuration of its own (every record, the scene files)."""
    return {}


@dataclass(frozen=True)
class TableSpec:
    """One table of a platform and backend.

    stem: its file name before '.<platform>.<backend>'; title: with {plat}, {backend} and {slug}
    filled in; needs: ctx -> {key: Job}, every configuration it measures and reads; rows:
    (ctx, Records) -> (columns, rows, notes); phase: one of ``PHASES``, when its jobs run (None: it
    measures nothing, e.g. it reads every record or only configurations other tables measure).
    """
    stem: str
    title: str
    needs: Needs
    rows: Callable[[Context, Records], tuple[list, list, list]]
    phase: str | None = None

    def __post_init__(self):
        if self.phase is not None and self.phase not in PHASES:
            raise ValueError(f"table {self.stem}: unknown phase {self.phase!r}; choose one of {', '.join(PHASES)}")

    def jobs(self, ctx: Context) -> list[Job]:
        return list(self.needs(ctx).values())

    def table(self, ctx: Context) -> Table:
        columns, rows, notes = self.rows(ctx, Records(ctx.store, self.needs(ctx), self.stem))
        return Table(f"{self.stem}.{ctx.tag}", self.title.format(plat=ctx.plat, backend=ctx.backend,
                                                                 slug=ctx.store.slug), columns, rows, notes)


@dataclass(frozen=True)
class PlotSpec:
    """One plot of a platform and backend: draw(ctx, Records, path) -> path written, or None when
    nothing is measured; the file is '<name>.<platform>.<backend>.png'. It measures nothing: its
    needs are configurations some table measures."""
    name: str
    needs: Needs
    draw: Callable[[Context, Records, str], str | None]

    def plot(self, ctx: Context, folder: str) -> str | None:
        import os
        path = os.path.join(folder, f"{self.name}.{ctx.tag}.png")
        return self.draw(ctx, Records(ctx.store, self.needs(ctx), self.name), path)


def phase_jobs(specs, phase: str, ctx: Context) -> list[Job]:
    """The jobs of the tables of one phase, each configuration once, scene by scene in the order
    scenes first appear, each scene's in ``KIND_ORDER``."""
    jobs, seen = [], set()
    for spec in specs:
        if spec.phase != phase:
            continue
        for job in spec.jobs(ctx):
            path = ctx.store.path(job.config)
            if path not in seen:
                seen.add(path)
                jobs.append(job)
    scenes = list(dict.fromkeys(j.config.get("scene") for j in jobs))
    rank = lambda j: (scenes.index(j.config.get("scene")), _kind_rank(j.config.get("kind")))  # noqa: E731
    return sorted(jobs, key=rank)


def _kind_rank(kind) -> int:
    return KIND_ORDER.index(kind) if kind in KIND_ORDER else len(KIND_ORDER)
