"""Acceleration structures on one traversal interface, selectable by name (``structure=``).

| name | build | traversal |
| --- | --- | --- |
| uniform | ``gridrt.grid`` (the paper's uniform grid, numpy; ``gridrt.grid_device`` on the device) | 3D-DDA, ``gridrt.traverse`` |
| two-level | ``gridrt.twolevel`` (a top grid whose cells hold grids at a per-cell density, numpy; ``gridrt.twolevel_device`` on the device) | the top DDA refined into leaf DDAs, ``gridrt.twotraverse`` |
| kdtree | ``gridrt.kdtree`` (binned SAH, level by level, numpy; ``gridrt.kdtree_device`` on the device) | stack in local memory, ``gridrt.kdtraverse`` |

A structure is one ``Structure`` entry: how to build it from a mesh, what its kernel constants
and its own device arrays are, and how to make its ``Traversal`` over a device storage
(``gridrt.layout``), which holds its triangle lists in the grid's CSR form (cells for the grid,
leaf cells for the two-level grid, leaves for the kd-tree). The Whitted shader, ``Renderer``, ``HitQuery`` and ``gridrt.intersect``
use nothing else, so the images and hits of every structure are the uniform grid's (up to ties
between equal-t hits).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Protocol

import drjit as dr

from .grid import build_grid
from .kdtraverse import KdConstants, KdNodes, KdTraverser
from .kdtree import build_kdtree
from .traverse import GridConstants, Traverser
from .twolevel import build_twolevel
from .twotraverse import TopCells, TwoLevelTraverser

class Traversal(Protocol):
    """The four queries of a structure over device arrays. o, d: Vec3 of the compute precision;
    tmin, tmax: floats or Float; active: Bool. ``storage`` is the storage (triangles, normals and
    materials for shading), ``types`` its ``gridrt.layout.Types``. Each query is a visitor of
    ``gridrt.visitors`` walked through the structure's cells or leaves."""
    storage: Any
    types: Any

    def closest(self, o, d, tmin=0.0, tmax=dr.inf, active=True, count=False):
        """A ``gridrt.visitors.TriangleHit`` (valid, t, tri (INVALID on miss), u, v); count=True
        returns (TriangleHit, ``gridrt.dda.Work``): tests, steps and iterations per ray."""

    def occluded(self, o, d, tmin=0.0, tmax=dr.inf, active=True):
        """Bool: any hit in [tmin, tmax]."""

    def transmittance(self, o, d, tmin=0.0, tmax=dr.inf, active=True):
        """Float: product of (1 - opacity) over the crossings in [tmin, tmax], each counted once."""

    def collect(self, o, d, tmin, tmax, out_t, out_tri, out_u, out_v, counts, capacity: int, active=True):
        """The closest ``capacity`` crossings, ordered by t, into per-ray slots of flat
        (R * capacity,) buffers; counts (R,) set to the number of crossings."""


@dataclass(frozen=True)
class Structure:
    name: str
    build: Callable        # (vertices (V,3), faces (F,3), spec, max_bytes) -> built; built.stats.as_dict()
    scene_spec: Callable   # the spec to build with when the caller gives none: scene.grid -> spec
    opaque: Callable       # (built, types) -> constants as opaque device arrays (RT(GPU))
    device: Callable       # (built, types) -> its arrays beside the storage (a PyTree, or None)
    traverser: Callable    # (storage, device, built, types, opaque | None, intersector, skip_empty,
    #                         per_iteration) -> Traversal
    build_device: Callable | None = None  # (vertices, faces, spec, max_bytes, backend) -> built, on the
    #                                       device (``gridrt.assembly.GRID_BUILDS``); None: host only


def _build_grid_device(vertices, faces, spec, max_bytes, backend):
    from .grid_device import build_grid_device  # its Dr.Jit kernels load only when asked for
    return build_grid_device(vertices, faces, spec, backend=backend, max_bytes=max_bytes)


def _build_twolevel_device(vertices, faces, spec, max_bytes, backend):
    from .twolevel_device import build_twolevel_device
    return build_twolevel_device(vertices, faces, spec, backend=backend, max_bytes=max_bytes)


def _build_kdtree_device(vertices, faces, spec, max_bytes, backend):
    from .kdtree_device import build_kdtree_device
    return build_kdtree_device(vertices, faces, spec, backend=backend, max_bytes=max_bytes)


STRUCTURES = {s.name: s for s in (
    Structure(
        "uniform",
        build=lambda v, f, spec, max_bytes: build_grid(v, f, spec, max_bytes=max_bytes),
        scene_spec=lambda grid: grid,
        opaque=GridConstants.opaque,
        device=lambda grid, types: None,   # the storage holds all of it
        traverser=lambda storage, device, grid, types, opaque, isect, skip_empty, per_iteration: Traverser(
            storage, GridConstants.of(grid, types, opaque), isect, skip_empty, per_iteration),
        build_device=_build_grid_device),
    Structure(
        "two-level",
        build=lambda v, f, spec, max_bytes: build_twolevel(v, f, spec, max_bytes=max_bytes),
        # a scene's grid spec is the uniform grid's; the two levels choose their own densities
        scene_spec=lambda grid: "auto",
        opaque=GridConstants.opaque,   # the top grid's box and resolution
        device=TopCells.of,
        traverser=lambda storage, top, grid, types, opaque, isect, skip_empty, per_iteration: TwoLevelTraverser(
            storage, top, GridConstants.of(grid, types, opaque), isect, skip_empty, per_iteration),
        build_device=_build_twolevel_device),
    Structure(
        "kdtree",
        build=lambda v, f, spec, max_bytes: build_kdtree(v, f, spec, max_bytes=max_bytes),
        # a scene's grid spec is the uniform grid's; the tree chooses its own planes
        scene_spec=lambda grid: "auto",
        opaque=KdConstants.opaque,
        device=KdNodes.of,
        traverser=lambda storage, nodes, tree, types, opaque, isect, skip_empty, per_iteration: KdTraverser(
            storage, nodes, KdConstants.of(tree, types, opaque), isect, per_iteration),
        build_device=_build_kdtree_device),
)}
NAMES = tuple(STRUCTURES)


def get(name) -> Structure:
    """The Structure of a name (or a Structure itself); ValueError naming the choices otherwise."""
    if isinstance(name, Structure):
        return name
    try:
        return STRUCTURES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown structure {name!r}; choose one of {', '.join(NAMES)}") from None


def device_bytes(device) -> int:
    """Bytes of a structure's own device arrays (``Structure.device``): 0 for None."""
    return 0 if device is None else int(device.bytes)
