"""The one timer of the harness and the benchmarks: contenders timed call by call in turn.

A contender is a no-argument callable returning {'wall': seconds, 'kernel': seconds or None} for
one frame or call (``wall_timed`` makes one of any function, ``kernel_timed`` one that also sums
the Dr.Jit kernels the call launched). ``time_interleaved`` runs
``Protocol.warmup`` untimed rounds (the first compiles), then ``Protocol.frames`` timed rounds,
each contender once per round, so that load from other processes hits them alike.
"""
from __future__ import annotations

import contextlib
import dataclasses
import statistics
import time
from dataclasses import dataclass
from typing import Callable

__all__ = ["Protocol", "kernel_timed", "summary", "time_calls", "time_frames", "time_interleaved", "wall_timed"]


@dataclass(frozen=True)
class Protocol:
    """Untimed warm-up frames (at least one: it compiles), then timed frames."""
    warmup: int = 2
    frames: int = 5

    def __post_init__(self):
        # A record must say what was done: a frame count of 0 would still time one.
        if self.warmup < 1 or self.frames < 1:
            raise ValueError(f"a protocol needs at least 1 warm-up and 1 timed frame, got warmup={self.warmup}, "
                             f"frames={self.frames}")

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def summary(values) -> dict:
    """{'median', 'min', 'max'} of a non-empty sequence of seconds."""
    values = [float(v) for v in values]
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def time_interleaved(renders: dict[str, Callable[[], dict]], protocol: Protocol) -> dict[str, dict]:
    """The protocol over several renderers at once, frame by frame in turn.

    renders: name -> ``render() -> {'wall': s, 'kernel': s or None}``. Taking turns frame by frame
    means a burst of load from other processes slows every contender alike, so their ratios hold
    better than those of measurements made one after the other.
    Returns name -> {'wall_s': summary, 'kernel_s': summary or None, 'fps', 'first_frame_s',
    'frames', 'warmup'}; the first warm-up frame's wall time (it holds the compilation) is kept
    apart as first_frame_s.
    """
    first, walls, kernels = {}, {n: [] for n in renders}, {n: [] for n in renders}
    for i in range(max(1, protocol.warmup)):
        for name, render in renders.items():
            t = render()
            if i == 0:
                first[name] = t["wall"]
    for _ in range(max(1, protocol.frames)):
        for name, render in renders.items():
            t = render()
            walls[name].append(t["wall"])
            if t.get("kernel") is not None:
                kernels[name].append(t["kernel"])
    out = {}
    for name in renders:
        wall = summary(walls[name])
        out[name] = {"wall_s": wall, "kernel_s": summary(kernels[name]) if kernels[name] else None,
                     "fps": 1.0 / wall["median"] if wall["median"] > 0 else float("inf"),
                     "first_frame_s": first[name], "frames": len(walls[name]), "warmup": max(1, protocol.warmup)}
    return out


def time_frames(render: Callable[[], dict], protocol: Protocol) -> dict:
    """The protocol over one renderer (see ``time_interleaved``)."""
    return time_interleaved({"frame": render}, protocol)["frame"]


def wall_timed(fn: Callable[[], object], results: list | None = None) -> Callable[[], dict]:
    """``fn`` as a ``time_interleaved`` contender: {'wall': seconds of one call, 'kernel': None}.

    fn must finish its work before it returns (evaluate and synchronise Dr.Jit arrays, or bring the
    result to numpy). results: when given, what the first call returned is appended to it."""
    def timed():
        t0 = time.perf_counter()
        out = fn()
        wall = time.perf_counter() - t0
        if results is not None and not results:
            results.append(out)
        return {"wall": wall, "kernel": None}
    return timed


def kernel_timed(fn: Callable[[], object]) -> Callable[[], dict]:
    """fn as a ``time_interleaved`` contender: {'wall': seconds of one call (fn must finish its
    work before returning), 'kernel': the seconds of the kernels it launched, None if none}."""
    import drjit as dr

    def timed():
        with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
            dr.kernel_history()  # drop older entries
            t0 = time.perf_counter()
            fn()
            wall = time.perf_counter() - t0
            hist = dr.kernel_history()
        kernel = sum(k.get("execution_time", 0.0) for k in hist) / 1000.0
        return {"wall": wall, "kernel": kernel if hist else None}
    return timed


def frame_timed(renderer, images: dict, key, setting: Callable[[], object] | None = None) -> Callable[[], dict]:
    """A ``gridrt.Renderer``'s frames as a ``time_interleaved`` contender: {'wall', 'kernel'} from
    the renderer's own ``stats`` (frame and kernel seconds); each frame's image goes to
    ``images[key]``. setting: a context-manager factory entered around every frame."""
    def timed():
        with setting() if setting is not None else contextlib.nullcontext():
            images[key] = renderer.render()
        return {"wall": renderer.stats["frame_seconds"], "kernel": renderer.stats["kernel_seconds"]}
    return timed


def time_calls(fn: Callable[[], object], protocol: Protocol) -> tuple[dict, object]:
    """(the ``time_frames`` figures of calling ``fn``, what its first call returned)."""
    results: list = []
    return time_frames(wall_timed(fn, results), protocol), results[0]
