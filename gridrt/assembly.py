"""The pipeline under every frame and hit query, assembled in one place: acceleration structure,
device storage, kernel constants and traverser.

``Renderer`` (``gridrt.render``) and ``HitQuery`` (``gridrt.query``) both call ``assemble``; what
differs between them (rays, shading, the result) lives in those modules. A storage reads only the
surfaces of what it stores (``Surfaces``): a ``Scene``, or a bare triangle soup (``TriangleSoup``).
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import drjit as dr
import numpy as np

from . import intersectors as _intersectors
from . import structures as _structures
from .layout import STORAGES, Storage, Types
from .scene import Material
from .traverse import TESTS_PER_ITERATION

FREEZE_CUDA_TEXTURES = os.environ.get("GRIDRT_FREEZE_CUDA_TEXTURES", "1") != "0"
"""Freeze frames and queries that read CUDA hardware textures too (the storage, textures included,
is an input of the frozen function). ``GRIDRT_FREEZE_CUDA_TEXTURES=0`` traces them anew each call
instead, for a Dr.Jit whose replay of hardware textures fails (``tools/probe_texture_freeze.py``
tells)."""

GRID_BUILDS = ("host", "device")
"""Where the structure is built: its numpy build (``Structure.build``) or its Dr.Jit build on the
backend's device (``Structure.build_device``: ``gridrt.grid_device`` for the uniform grid,
``gridrt.twolevel_device``, ``gridrt.kdtree_device``; a ``Structure`` may have none); both give
the same arrays."""


class Surfaces(Protocol):
    """What a storage (``gridrt.layout``) reads of a scene: vertices (V,3) float32, faces (F,3)
    int32, normals (V,3) float32 or None, material_ids (F,) int32 into materials (``Material``)."""
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None
    material_ids: np.ndarray
    materials: list


@dataclass
class TriangleSoup:
    """A bare mesh as ``Surfaces``: vertices (V,3) and faces (F,3), stored as float32 and int32,
    no normals, every face the default (opaque) ``Material``."""
    vertices: np.ndarray
    faces: np.ndarray
    normals: None = None
    material_ids: np.ndarray = field(init=False)
    materials: list = field(default_factory=lambda: [Material()])

    def __post_init__(self):
        self.vertices = np.ascontiguousarray(self.vertices, np.float32)
        self.faces = np.ascontiguousarray(self.faces, np.int32)
        self.material_ids = np.zeros(len(self.faces), np.int32)


@dataclass
class Assembly:
    """A built structure and its device data, and how to make a traverser over them.

    structure: the ``gridrt.structures.Structure``; built: what it built (a ``gridrt.grid.Grid``,
    a ``gridrt.kdtree.KdTree``); types: ``gridrt.layout.Types``; storage: the device storage;
    accel: the structure's own device arrays (``Structure.device``, None for the grid);
    opaque: the structure's constants as opaque device values, None where they are literals in the
    kernel; intersector, skip_empty, per_iteration: as ``gridrt.traverse.Traverser``;
    build_seconds, upload_seconds: the structure's build, and the device data's upload.
    """
    structure: _structures.Structure
    built: Any
    types: Types
    storage: Storage
    accel: Any
    opaque: Any
    intersector: str
    skip_empty: bool | None
    per_iteration: int
    backend: str
    build_seconds: float
    upload_seconds: float

    def traverser(self, storage=None, accel=None, opaque=None, literal=None):
        """A ``gridrt.structures.Traversal`` over ``storage`` and ``accel`` (default: this
        assembly's own), with ``opaque`` constants (default: this assembly's; ``literal=True``:
        none, the constants become literals). Inside a frozen function pass the function's inputs,
        so that the recording reads them."""
        storage = self.storage if storage is None else storage
        accel = self.accel if accel is None else accel
        opaque = None if literal else (self.opaque if opaque is None else opaque)
        return self.structure.traverser(storage, accel, self.built, self.types, opaque, self.intersector,
                                        self.skip_empty, self.per_iteration)

    @property
    def device_bytes(self) -> int:
        """Device bytes of the storage and the structure's own arrays."""
        return int(self.storage.bytes) + _structures.device_bytes(self.accel)

    def freezes(self, freeze: bool) -> bool:
        """Whether a function over this data is frozen when ``freeze`` asks for it: always, except
        over CUDA hardware textures with ``GRIDRT_FREEZE_CUDA_TEXTURES=0``."""
        hw_textures = self.backend == "cuda" and self.storage.textures
        return bool(freeze) and (FREEZE_CUDA_TEXTURES or not hw_textures)


def assemble(surfaces: Surfaces, backend: str, precision: str = "fp32", storage: str = "gather",
             intersector: str = _intersectors.DEFAULT, structure="uniform", spec="auto", *,
             opaque: bool = True, skip_empty: bool | None = None, tests_per_iteration: int | None = None,
             grid_build: str = "host", grid_vertices=None, max_bytes: int = 2**31) -> Assembly:
    """Build the structure over ``surfaces`` and upload its device data.

    backend: 'cuda' | 'llvm' (resolved); precision: a name of ``gridrt.layout.PRECISIONS``;
    storage: a name of ``gridrt.layout.STORAGES``; intersector: a name of
    ``gridrt.intersectors.NAMES``; structure: a name of ``gridrt.structures.NAMES`` and spec its
    build spec; opaque: make the structure's constants opaque device values (False: the traverser
    bakes them in as literals); skip_empty: see ``gridrt.traverse.Traverser``;
    tests_per_iteration: triangle tests per traversal loop iteration (None: the backend's
    ``gridrt.traverse.TESTS_PER_ITERATION``); grid_build: one of ``GRID_BUILDS``; grid_vertices:
    the (V,3) vertices to build the structure from, where they are not ``surfaces.vertices`` (a
    caller's float64 soup); max_bytes: the build's memory budget.
    Device work is evaluated and synchronised before returning.
    """
    _intersectors.get(intersector)
    if not isinstance(storage, str) or storage not in STORAGES:
        raise ValueError(f"unknown storage {storage!r}; choose one of {', '.join(STORAGES)}")
    if grid_build not in GRID_BUILDS:
        raise ValueError(f"unknown grid_build {grid_build!r}; choose one of {', '.join(GRID_BUILDS)}")
    if tests_per_iteration is not None and (isinstance(tests_per_iteration, bool)
                                            or tests_per_iteration not in (1, 2)):
        raise ValueError(f"tests_per_iteration must be 1 or 2, got {tests_per_iteration!r}")
    from . import backend as _backend
    types = Types.of(_backend.array_module(backend), precision)
    kind = _structures.get(structure)
    vertices = surfaces.vertices if grid_vertices is None else grid_vertices
    t0 = time.perf_counter()
    if grid_build == "device":
        if kind.build_device is None:
            raise ValueError(f"structure {kind.name!r} has no device build; use grid_build='host'")
        built = kind.build_device(vertices, surfaces.faces, spec, max_bytes, backend)
    else:
        built = kind.build(vertices, surfaces.faces, spec, max_bytes)
    t1 = time.perf_counter()
    store = STORAGES[storage](surfaces, built, types)
    accel = kind.device(built, types)
    constants = kind.opaque(built, types) if opaque else None
    dr.eval()
    dr.sync_thread()
    t2 = time.perf_counter()
    per_iteration = TESTS_PER_ITERATION[backend] if tests_per_iteration is None else int(tests_per_iteration)
    return Assembly(kind, built, types, store, accel, constants, intersector, skip_empty, per_iteration, backend,
                    t1 - t0, t2 - t1)
