"""Frame rates read from the records, and the basis (wall or kernel fps) a comparison is made on."""
from __future__ import annotations

from dataclasses import dataclass

BOUND_BY_KERNELS = 1.2
"""A frame whose median wall time is within this factor of its kernels' median time is bound by its
kernels: its wall fps is then the tracer's own figure. Past it, launches and host work dominate,
and the kernel fps is what tells how fast the tracer is."""


def ratio(a, b):
    """a / b, None where either is missing (or b is 0)."""
    return a / b if a is not None and b else None


@dataclass(frozen=True)
class Speed:
    """One configuration's frame rates: ``fps`` = 1 / median wall time per frame, ``kernel_fps`` =
    1 / median summed kernel time per frame (``dr.kernel_history``; None where not recorded)."""
    fps: float
    kernel_fps: float | None = None

    @staticmethod
    def of(figures: dict | None) -> "Speed | None":
        if figures is None:
            return None
        k = (figures.get("kernel_s") or {}).get("median")
        return Speed(figures["fps"], 1.0 / k if k else None)

    @property
    def kernel_bound(self) -> bool:
        return self.kernel_fps is None or self.kernel_fps <= BOUND_BY_KERNELS * self.fps


def basis(speeds) -> str:
    """'wall' when every measured speed is bound by its kernels, else 'kernel': comparisons (best
    grid, variant ratios) then use the kernel fps of all of them, so that host time measured on some
    and not on others cannot decide them."""
    return "wall" if all(sp.kernel_bound for sp in speeds if sp is not None) else "kernel"


def rate(speed: Speed | None, on: str):
    """The fps of ``speed`` on basis ``on`` ('wall' or 'kernel'); None when not measured or on no
    basis (e.g. 'mixed freezing')."""
    if speed is None or on not in ("wall", "kernel"):
        return None
    return speed.fps if on == "wall" else speed.kernel_fps


def contender_speeds(figures: dict | None) -> dict[str, Speed]:
    """name -> Speed of a 'compare' record's figures ({} when not measured)."""
    return {} if figures is None else {n: Speed.of(c) for n, c in figures["contenders"].items()}


def freezing(figures: dict | None) -> set:
    """The freezing states (True, False; None where not recorded) of a 'compare' record's contenders."""
    return set() if figures is None else {c.get("frozen") for c in figures["contenders"].values()}
