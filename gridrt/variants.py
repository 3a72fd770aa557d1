"""The paper's ray tracer versions, and ours, as data.

| name | paper | storage | camera/grid constants | intersector | precision |
| --- | --- | --- | --- | --- | --- |
| gpu | RT(GPU) | gathers from global memory | opaque kernel parameters | classic | fp32 |
| gpu-ml | RT(GPU-ml) | textures (texture memory) | kernel literals (constant memory) | classic | fp32 |
| gpu-ii | RT(GPU-ii) | textures | literals | moller | fp32 |
| cpu-ii | RT(CPU-ii) | gathers (a CPU has no texture units: Dr.Jit would emulate them), on the LLVM backend | literals | moller | fp32 |
| watertight | ours | as gpu-ii | literals | watertight | fp32 |
| fp16 | ours | as gpu-ii, vertices and normals stored in half precision | literals | moller | fp16 storage |
| fp64 | ours | as gpu-ii, everything in double precision | literals | moller | fp64 |
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Variant:
    name: str
    paper: str
    storage: str        # a name of gridrt.layout.STORAGES
    literals: bool      # camera, grid and lights baked into the kernel (else opaque parameters)
    intersector: str    # a name of gridrt.intersectors.NAMES
    precision: str      # 'fp16' | 'fp32' | 'fp64'
    backend: str | None = None  # forced backend (RT(CPU-ii) runs on the CPU)


VARIANTS = {v.name: v for v in (
    Variant("gpu", "RT(GPU)", "gather", False, "classic", "fp32"),
    Variant("gpu-ml", "RT(GPU-ml)", "texture", True, "classic", "fp32"),
    Variant("gpu-ii", "RT(GPU-ii)", "texture", True, "moller", "fp32"),
    Variant("cpu-ii", "RT(CPU-ii)", "gather", True, "moller", "fp32", backend="llvm"),
    Variant("watertight", "ours", "texture", True, "watertight", "fp32"),
    Variant("fp16", "ours", "texture", True, "moller", "fp16"),
    Variant("fp64", "ours", "texture", True, "moller", "fp64"),
)}
NAMES = tuple(VARIANTS)


def get(name) -> Variant:
    """The Variant of a name (or a Variant itself); ValueError naming the choices otherwise."""
    if isinstance(name, Variant):
        return name
    try:
        return VARIANTS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown variant {name!r}; choose one of {', '.join(NAMES)}") from None
