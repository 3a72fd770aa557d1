"""What one ablation configuration measures (``harness.ablate``): its speed against the baseline's,
timed in turn, and its accuracy against the sweep's reference render, Mitsuba's and Embree's hits,
with the shadow-ray figures (acne, shadow mismatch). ``measure_ablation`` is the record's measure.
"""
from __future__ import annotations

import numpy as np

from .measure import (MITSUBA, MITSUBA_CONTENDERS, MITSUBA_TRACED, build_figures, configured_scene,
                      gridrt_renderer, image_digest, mitsuba_image, mitsuba_renderer)
from .runs import grid_label
from .scenes import scene_settings
from .timing import Protocol, time_interleaved

BASE_VARIANT = "gpu-ii"
"""The variant every configuration is timed against (at the sweep's base grid, spp 1, the scene's
max_depth)."""
REFERENCE_VARIANT = "fp64"
"""The variant of the sweep's most accurate render, the reference of ssim_ref and shadow_mismatch."""


def structure_of(c: dict) -> str:
    """The acceleration structure of a configuration (uniform where it names none)."""
    return c.get("structure", "uniform")



# ---------------------------------------------------------------------------------------------
# accuracy
# ---------------------------------------------------------------------------------------------
_CACHE: dict = {}


def _cached(key, make):
    if key not in _CACHE:
        if len(_CACHE) > 64:
            _CACHE.clear()
        _CACHE[key] = make()
    return _CACHE[key]


def reference_image(ref: dict) -> np.ndarray:
    """The reference configuration's image (one frame, untimed), cached per process."""
    def make():
        from gridrt import Renderer
        scene, _ = configured_scene(ref)
        return Renderer(scene, ref["variant"], backend=ref["backend"], grid=ref["grid"], spp=ref["spp"]).render()
    return _cached(("image", tuple(sorted((k, str(v)) for k, v in ref.items()))), make)


def _primary(config: dict):
    scene, _ = configured_scene({**config, "spp": 1})
    from .rays import primary_rays
    o, d = primary_rays(scene.camera)
    return scene, o, d


def _embree_hits(config: dict):
    def make():
        from .embree_ref import EmbreeReference
        scene, o, d = _primary(config)
        return EmbreeReference(scene).intersect(o, d)
    return _cached(("embree", config["scene"], config["width"], config["height"]), make)


def shadow_tests(scene, query, hits, directions, precision: str) -> dict:
    """Shadow rays from the primary hits towards every light, spawned as the renderer spawns them.

    scene: the Scene; query: the ``HitQuery`` of the variant; hits: its closest hits of the primary
    rays (R,); directions (R, 3) the primary directions; precision: the variant's.
    Returns (R, L) bool arrays facing (surface faces the light), lit (facing and the offset shadow
    ray unoccluded), acne (offset shadow ray first hits the triangle it left), acne_raw (the same
    without the offset), and hit (R,) bool.
    """
    from gridrt.offset import magnitude_np, origin_np
    R, L = len(hits.hit), len(scene.lights)
    dt = np.float64 if precision == "fp64" else np.float32
    store = np.float16 if precision == "fp16" else dt  # fp16 stores vertices and normals in half
    out = {k: np.zeros((R, L), bool) for k in ("facing", "lit", "acne", "acne_raw")}
    out["hit"] = hits.hit.copy()
    idx = np.nonzero(hits.hit)[0]
    if len(idx) == 0 or L == 0:
        return out
    V = scene.vertices.astype(store).astype(dt)
    tri = hits.tri[idx].astype(np.int64)
    f = scene.faces[tri]
    v0, v1, v2 = V[f[:, 0]], V[f[:, 1]], V[f[:, 2]]
    u, w = hits.u[idx].astype(dt)[:, None], hits.v[idx].astype(dt)[:, None]
    p = v0 * (1 - u - w) + v1 * u + v2 * w
    ng = np.cross(v1 - v0, v2 - v0)
    ng /= np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), np.finfo(dt).tiny)
    flip = np.where(np.einsum("ij,ij->i", ng, directions[idx].astype(dt)) < 0, 1.0, -1.0).astype(dt)[:, None]
    ng = ng * flip
    n = ng
    if scene.normals is not None:
        N = scene.normals.astype(store).astype(dt)
        ni = N[f[:, 0]] * (1 - u - w) + N[f[:, 1]] * u + N[f[:, 2]] * w
        length = np.linalg.norm(ni, axis=1, keepdims=True)
        n = np.where(length > 0, ni / np.where(length > 0, length, 1), ng / flip) * flip
    mag = magnitude_np(v0, v1, v2)
    for li, light in enumerate(scene.lights):
        pos = light.position.astype(dt)[None, :]
        ldir = pos - p
        ldir /= np.linalg.norm(ldir, axis=1, keepdims=True)
        facing = np.einsum("ij,ij->i", n, ldir) > 0
        for name, origin in (("offset", origin_np(p, ng, mag, ldir)), ("raw", p)):
            # t is in units of the segment: the light sits at t = 1
            h = query.run(origin, pos - origin, tmin=0.0, tmax=1.0)
            own = h.hit & (h.tri.astype(np.int64) == tri)
            if name == "offset":
                out["facing"][idx, li] = facing
                out["lit"][idx, li] = facing & ~h.hit
                out["acne"][idx, li] = facing & own
            else:
                out["acne_raw"][idx, li] = facing & own
    return out


def _hit_query(scene, variant: str, grid, backend: str, structure: str = "uniform"):
    from gridrt import HitQuery, variants
    v = variants.get(variant)
    return HitQuery(scene, intersector=v.intersector, grid=grid, backend=backend, precision=v.precision,
                    storage=v.storage, structure=structure)


def _shadows(config: dict, variant: str, grid, structure: str = "uniform") -> tuple:
    """(hits, shadow_tests) of a variant at a grid (of a structure) on the configuration's primary
    rays (cached)."""
    def make():
        from gridrt import variants
        scene, o, d = _primary(config)
        q = _hit_query(scene, variant, grid, config["backend"], structure)
        hits = q.run(o, d)
        return hits, shadow_tests(scene, q, hits, d, variants.get(variant).precision)
    return _cached(("shadows", config["scene"], config["width"], config["height"], variant, grid_label(grid),
                    structure), make)


def hit_figures(config: dict, ref: dict) -> dict:
    """hit_disagree, tri_disagree (against Embree), acne, acne_no_offset, shadow_mismatch (see
    ``harness.ablate``'s docstring) of a configuration's variant and grid."""
    from .hits import hit_agreement
    hits, sh = _shadows(config, config["variant"], config["grid"], structure_of(config))
    rhits, rsh = _shadows(config, ref["variant"], ref["grid"])
    agree = hit_agreement(hits, _embree_hits(config))
    facing_px = sh["facing"].any(axis=1)
    nf = max(1, int(facing_px.sum()))
    same = hits.hit & rhits.hit & (hits.tri == rhits.tri)
    mismatch = (sh["lit"] != rsh["lit"]).any(axis=1) & same
    return {"hit_disagree": 1.0 - agree["hit_agree"], "tri_disagree": 1.0 - agree["tri_agree"],
            "embree": agree, "acne": float(sh["acne"].any(axis=1).sum() / nf),
            "acne_no_offset": float(sh["acne_raw"].any(axis=1).sum() / nf),
            "shadow_mismatch": float(mismatch.sum() / max(1, int(same.sum()))), "lit_facing_pixels": int(nf)}


def baseline_of(config: dict) -> dict:
    """The baseline configuration a configuration is timed against (on the uniform grid)."""
    base = dict(config, variant=BASE_VARIANT, grid=config["base_grid"], spp=1,
                max_depth=scene_settings(config["scene"])["max_depth"])
    base.pop("structure", None)
    return base


def time_against_baseline(config: dict, protocol: Protocol) -> tuple[dict, np.ndarray]:
    """(figures, last image) of a configuration timed frame by frame in turn with its baseline.

    Figures: the configuration's time figures and build figures, fps_base (the baseline's fps in
    the same window) and x_base = fps / fps_base; fps_mitsuba and fps_mitsuba_traced: Mitsuba's
    whitted render of the configuration's spp and max_depth, frozen and traced anew, timed in the
    same turns, and x_mitsuba = fps / fps_mitsuba (None where Mitsuba cannot run); image_sha256
    (``measure.image_digest``).
    """
    base = baseline_of(config)
    same = all(grid_label(config[k]) == grid_label(base[k]) for k in ("variant", "grid", "spp", "max_depth")) \
        and structure_of(config) == structure_of(base)
    _, load_s = configured_scene(config)
    r, frame, last = gridrt_renderer(config)
    renders = {"config": frame}
    keep = [r]
    if not same:
        rb, renders["base"], _ = gridrt_renderer(base)
        keep.append(rb)
    mitsuba_error = None
    try:
        for name, frozen in MITSUBA_CONTENDERS.items():
            _, renders[name] = mitsuba_renderer(config, frozen)
    except Exception as e:  # Mitsuba absent (e.g. a bare GPU machine): the rest still stands
        mitsuba_error = f"{type(e).__name__}: {e}"
    timed = time_interleaved(renders, protocol)
    figs = dict(timed["config"], load_s=load_s, **build_figures(r))
    figs["fps_base"] = timed["base"]["fps"] if not same else figs["fps"]
    figs["x_base"] = figs["fps"] / figs["fps_base"]
    fm, ft = (timed[n]["fps"] if n in timed else None for n in (MITSUBA, MITSUBA_TRACED))
    figs.update(fps_mitsuba=fm, fps_mitsuba_traced=ft, x_mitsuba=fm and figs["fps"] / fm)
    if mitsuba_error:
        figs["mitsuba_timing_error"] = mitsuba_error
    img = last["img"]
    figs["image_sha256"] = image_digest(img)
    del keep, r
    return figs, img


def measure_ablation(config: dict, protocol: Protocol) -> dict:
    """Speed and every accuracy figure of one ablation configuration (see ``harness.ablate``'s docstring)."""
    from .metrics import psnr_linear, psnr_srgb, ssim
    figs, img = time_against_baseline(config, protocol)
    ref = {k: config[k] for k in ("kind", "scene", "backend", "width", "height", "base_grid", "ref_spp",
                                  "ref_depth")}
    ref.update(variant=REFERENCE_VARIANT, grid=config["base_grid"], spp=config["ref_spp"],
               max_depth=config["ref_depth"])
    is_ref = all(config[k] == ref[k] for k in ("variant", "spp", "max_depth")) and \
        grid_label(config["grid"]) == grid_label(ref["grid"]) and structure_of(config) == "uniform"
    rimg = img if is_ref else reference_image(ref)
    figs.update(ssim_ref=ssim(img, rimg), psnr_ref=psnr_srgb(img, rimg), psnr_linear_ref=psnr_linear(img, rimg))
    try:
        mimg = mitsuba_image(config)
        figs.update(ssim_mitsuba=ssim(img, mimg), psnr_mitsuba=psnr_srgb(img, mimg))
    except Exception as e:  # Mitsuba absent (e.g. a bare GPU machine): the rest still stands
        figs.update(ssim_mitsuba=None, psnr_mitsuba=None, mitsuba_error=f"{type(e).__name__}: {e}")
    try:
        figs.update(hit_figures(config, ref))
    except ImportError as e:  # Embree absent
        figs.update(hit_error=f"{type(e).__name__}: {e}")
    return figs
