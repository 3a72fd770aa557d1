"""Hit queries over the uniform grid: closest hit, any hit, shadow transmittance, all hits.

Each query is a visitor (``gridrt.visitors``) walked through the grid's cells by the one 3D-DDA
(``gridrt.dda``): this module only picks, per backend, the walk's knobs (empty-space skipping,
tests per iteration) and the loop shape each query uses.
"""
from __future__ import annotations

import drjit as dr

from . import intersectors as isect
from .dda import FAR_CELLS, GridConstants, GridDDA, Work
from .visitors import INVALID, SAME_CROSSING, Closest, Collect, Occluded, Transmittance

__all__ = ["FAR_CELLS", "INVALID", "SAME_CROSSING", "SKIP_EMPTY_BY_BACKEND", "TESTS_PER_ITERATION", "GridConstants",
           "Traverser"]

SKIP_EMPTY_BY_BACKEND = {"llvm": True, "cuda": False}
"""Whether ``Traverser`` skips empty space by default. Measured side by side on paper scenes
(``benchmarks/bench_traversal.py``): frames 1.04-1.71x and primary rays 1.00-1.97x on the CPU; frames
0.92-1.10x and rays 0.89-0.99x on an H200, where the jump's arithmetic costs more than the cell
steps it saves (docs/performance.md)."""
TESTS_PER_ITERATION = {"llvm": 2, "cuda": 1}
"""Triangle tests one iteration of the closest-hit and any-hit loops may make before it steps.
Two on the CPU: frames 1.00-1.06x and primary rays 1.00-1.08x side by side
(``benchmarks/bench_traversal.py --knob tests``; three or four gained less); one on CUDA, the
configuration measured there."""


class Traverser:
    """Hit queries over one device grid.

    storage: a ``gridrt.layout`` storage; constants: GridConstants; intersector: a name of
    ``gridrt.intersectors.NAMES``; skip_empty: jump over blocks of empty cells (``Grid.empty_reach``)
    instead of stepping through them one by one (the paper's plain 3D-DDA); None: the backend's
    default, ``SKIP_EMPTY_BY_BACKEND``; per_iteration: triangle tests per loop iteration of the
    closest-hit and any-hit walks (None: the backend's ``TESTS_PER_ITERATION``).
    """

    def __init__(self, storage, constants: GridConstants, intersector: str, skip_empty: bool | None = None,
                 per_iteration: int | None = None):
        self.storage, self.constants, self.name = storage, constants, intersector
        self.isect = isect.get(intersector)
        self.types = storage.t
        backend = dr.backend_v(self.types.Float).name.lower()
        if skip_empty is None:
            skip_empty = SKIP_EMPTY_BY_BACKEND[backend]
        self.skip_empty = bool(skip_empty)
        self.per_iteration = TESTS_PER_ITERATION[backend] if per_iteration is None else int(per_iteration)
        self.dda = GridDDA(constants, storage, self.skip_empty)

    def _walk(self, visitor, o, d, tmin, tmax, active, work=None, label="dda"):
        """(result, work): the visitor walked through the cells, in the fused loop or per cell."""
        entry = self.dda.enter(o, d, tmin, tmax, active)
        state, work = self.dda.walk(entry, visitor, visitor.start(), self.per_iteration if visitor.fused else None,
                                    work, label)
        return visitor.result(state), work

    def _visitor(self, kind, o, d, tmin, tmax, *args):
        return kind(self.storage, self.isect, o, d, tmin, tmax, self.dda.owns, *args)

    def closest(self, o, d, tmin=0.0, tmax=dr.inf, active=True, count=False):
        """Closest hit: a ``TriangleHit`` (valid, t, tri (INVALID on miss), u, v).

        count=True returns (TriangleHit, Work): the work per ray, triangles tested, cells stepped
        and loop iterations (UInt32 each); it is compiled in only then.
        """
        work = Work.zeros(self.types.m) if count else None
        hit, work = self._walk(self._visitor(Closest, o, d, tmin, tmax), o, d, tmin, tmax, active, work,
                               "grid-closest")
        return (hit, work) if count else hit

    def occluded(self, o, d, tmin=0.0, tmax=dr.inf, active=True):
        """Any hit in [tmin, tmax] (shadow rays of opaque scenes): Bool."""
        return self._walk(self._visitor(Occluded, o, d, tmin, tmax), o, d, tmin, tmax, active,
                          label="grid-occluded")[0]

    def transmittance(self, o, d, tmin=0.0, tmax=dr.inf, active=True):
        """Product of (1 - opacity) over every triangle crossed in [tmin, tmax]: Float."""
        return self._walk(self._visitor(Transmittance, o, d, tmin, tmax), o, d, tmin, tmax, active,
                          label="grid-transmittance")[0]

    def collect(self, o, d, tmin, tmax, out_t, out_tri, out_u, out_v, counts, capacity: int, active=True):
        """The ``capacity`` closest crossings in [tmin, tmax], ordered by t, in per-ray slots
        (``gridrt.visitors.Collect``): out_* flat (R * capacity,) buffers filled with the padding
        (t inf, tri INVALID), counts (R,) UInt32 set to the number of crossings of each ray."""
        visitor = self._visitor(Collect, o, d, tmin, tmax, out_t, out_tri, out_u, out_v, counts, capacity)
        self._walk(visitor, o, d, tmin, tmax, active, label="grid-collect")
