"""The configurations the tables share, each built by one function: gpu-ii's grid sweep (Tables VII,
IX-XI, the best grid, the plot), the image comparisons, the hits, the races, and what is read off
the sweep (its speeds, its best grid).

Keys: ("sweep", scene, grid) for the sweep (grid 'auto' too when the profile asks for it);
("quality", scene, variant); ("hits", scene, intersector).
"""
from __future__ import annotations

import functools

from .measure import (MITSUBA, MITSUBA_TRACED, compare_config, frames_config, measure_frames, measure_hits,
                      measure_quality, scaled_size)
from .profiles import Profile
from .runs import Job
from .scenes import scene_settings
from .speeds import Speed, basis, rate
from .tablespec import Context, Records

RACE = ("gpu-ii", MITSUBA, MITSUBA_TRACED)
"""The speed table's contenders, timed frame by frame in turn: gridrt, Mitsuba frozen and traced."""


def frames_cfg(p: Profile, scene: str, variant: str, backend: str, grid) -> dict:
    w, h = scaled_size(scene, p.scale)
    return frames_config(scene, variant, backend, grid=grid, width=w, height=h)


def quality_cfg(p: Profile, scene: str, variant: str, backend: str) -> dict:
    w, h = scaled_size(scene, p.quality_scale)
    return frames_config(scene, variant, backend, width=w, height=h, kind="quality")


def compare_cfg(p: Profile, scene: str, contenders, backend: str, grid) -> dict:
    w, h = scaled_size(scene, p.scale)
    return compare_config(scene, contenders, backend, grid=grid, width=w, height=h)


def hits_cfg(p: Profile, scene: str, intersector: str, backend: str) -> dict:
    w, h = scaled_size(scene, p.scale)
    return {"kind": "hits", "scene": scene, "intersector": intersector, "precision": "fp32", "backend": backend,
            "grid": scene_settings(scene)["grid"], "width": w, "height": h}


# -- needs shared by several tables -------------------------------------------------------------
def sweep_needs(ctx: Context) -> dict:
    """gpu-ii over each swept scene's grid sizes, and at 'auto'."""
    p = ctx.profile
    return {("sweep", scene, g): Job(frames_cfg(p, scene, "gpu-ii", ctx.backend, g), measure_frames, p.protocol)
            for scene, grids in p.sweeps.items() for g in grids + (("auto",) if p.auto else ())}


def quality_needs(ctx: Context) -> dict:
    """Each variant's image against Mitsuba's, at the quality size."""
    p = ctx.profile
    return {("quality", s, v): Job(quality_cfg(p, s, v, ctx.backend), measure_quality, p.protocol)
            for s in p.quality_scenes for v in p.quality_variants}


def hits_needs(ctx: Context) -> dict:
    """Each intersector's primary hits against Embree's, at the timing size."""
    p = ctx.profile
    return {("hits", s, i): Job(hits_cfg(p, s, i, ctx.backend), measure_hits, p.protocol)
            for s in p.quality_scenes for i in p.intersectors}


# -- read off the sweep --------------------------------------------------------------------------
def sweep_records(ctx: Context) -> Records:
    return Records(ctx.store, sweep_needs(ctx), "the grid sweep")


def sweep_speeds(ctx: Context, scene: str, recs: Records | None = None) -> dict:
    """grid n -> Speed of gpu-ii over the scene's sweep (None where not measured)."""
    recs = sweep_records(ctx) if recs is None else recs
    return {g: Speed.of(recs[("sweep", scene, g)]) for g in ctx.profile.sweeps.get(scene, ())}


def best_grid(ctx: Context, scene: str, recs: Records | None = None) -> tuple[int | None, float | None]:
    """(n, fps) of the fastest measured grid of the scene's sweep, compared on the sweep's ``basis``
    (wall fps, or kernel fps where some frames are not bound by their kernels); fps is on that
    basis. (None, None) before measuring."""
    speeds = sweep_speeds(ctx, scene, recs)
    on = basis(speeds.values())
    measured = {g: rate(sp, on) for g, sp in speeds.items() if rate(sp, on) is not None}
    if not measured:
        return None, None
    g = max(measured, key=measured.get)
    return g, measured[g]


def speed_grid(ctx: Context, scene: str):
    """The grid gridrt races Mitsuba at: the best of the scene's sweep, else the scene file's."""
    return best_grid(ctx, scene)[0] or scene_settings(scene)["grid"]


# -- notes -----------------------------------------------------------------------------------------
def res_note(p: Profile, scenes, scale=None) -> str:
    scale = scale or p.scale
    sizes = {}
    for s in scenes:
        sizes.setdefault("%dx%d" % scaled_size(s, scale), []).append(s)
    return "Image sizes: " + "; ".join(f"{k} ({', '.join(v)})" for k, v in sizes.items()) + "."


def header(ctx: Context) -> list[str]:
    return [f"Platform: {ctx.plat}; backend {ctx.backend.upper()}.", f"Measured with {ctx.profile.describe()}"]


@functools.lru_cache(maxsize=None)
def scene_counts(name: str) -> dict:
    """{'objects', 'lights', 'triangles'} of our scene file (loaded once per process)."""
    from gridrt.sceneio import load_scene
    scene = load_scene(scene_settings(name)["path"], width=8, height=8)
    return {"objects": len(scene.object_names), "lights": len(scene.lights), "triangles": scene.num_triangles}

