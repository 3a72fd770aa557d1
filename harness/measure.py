"""The measurements: what each kind of configuration measures, on the runs of ``harness.runs``.

Protocol. A configuration (a dict: kind, scene, variant, backend, grid, width, height, spp,
max_depth, ...) is measured by building everything once (scene load and grid build are timed and
reported apart from the frames), rendering ``warmup`` untimed frames (the first one compiles and
records the frozen kernel), then ``frames`` timed frames. Per frame we keep the wall time (launch
to synchronised result, ``Renderer.stats['frame_seconds']``) and the kernel time (the sum of the
frame's ``dr.kernel_history`` execution times). Figures: median, min and max of both, and
``fps = 1 / median wall``.

Contenders whose ratio matters (the variants of Table VIII, CPU against GPU, gridrt against
Mitsuba) are timed frame by frame in turn (``measure_compare``), so that load from other processes
hits them alike. Records go to the store of ``harness.runs`` (``RunStore``, ``run_jobs``).
"""
from __future__ import annotations

import time

import numpy as np

import gridrt  # noqa: F401  (sets DRJIT_LIBLLVM_PATH before drjit or mitsuba load)
from harness.runs import (REPO, REQUIRED_FIGURES, RUNS, BadRecord, Job, RunStore, check_record,  # noqa: F401
                          commit, config_key, grid_label, platform_info, platform_name, platform_slug,
                          platforms, report_failures, run_jobs, write_json_atomic)
from harness.scenes import scene_settings
from harness.timing import Protocol, time_frames, time_interleaved  # noqa: F401


def scaled_size(name: str, scale: int) -> tuple[int, int]:
    """The scene's image size divided by ``scale`` (at least 8 x 8 pixels)."""
    s = scene_settings(name)
    return max(8, s["width"] // scale), max(8, s["height"] // scale)


def frames_config(scene: str, variant: str, backend: str, *, grid=None, width=None, height=None, spp=None,
                  max_depth=None, kind: str = "frames") -> dict:
    """A full configuration for ``measure_frames``; None takes the scene file's value."""
    from gridrt import variants
    s = scene_settings(scene)
    return {"kind": kind, "scene": scene, "variant": variant, "backend": variants.get(variant).backend or backend,
            "grid": s["grid"] if grid is None else grid, "width": s["width"] if width is None else int(width),
            "height": s["height"] if height is None else int(height), "spp": s["spp"] if spp is None else int(spp),
            "max_depth": s["max_depth"] if max_depth is None else int(max_depth)}


# ---------------------------------------------------------------------------------------------
# scenes, loaded once per process
# ---------------------------------------------------------------------------------------------
_SCENES: dict = {}


def configured_scene(config: dict):
    """(Scene, load seconds) for a configuration's scene and image settings; cached per process.

    The load time is that of the first load (a cached call returns the same figure).
    """
    from gridrt.sceneio import load_scene as _load
    key = (config["scene"], config["width"], config["height"], config["spp"], config["max_depth"])
    if key not in _SCENES:
        if len(_SCENES) > 8:  # keep memory bounded across long sweeps
            _SCENES.clear()
        path = scene_settings(config["scene"])["path"]
        t0 = time.perf_counter()
        scene = _load(path, width=config["width"], height=config["height"], spp=config["spp"],
                      max_depth=config["max_depth"])
        _SCENES[key] = (scene, time.perf_counter() - t0)
    return _SCENES[key]


# ---------------------------------------------------------------------------------------------
# the measurements
# ---------------------------------------------------------------------------------------------
def gridrt_renderer(config: dict, variant: str | None = None):
    """(Renderer, frame, last) for a configuration's scene and settings (variant: another one).

    ``frame()`` renders one frame and returns {'wall': s, 'kernel': s}; ``last['img']`` then holds
    that frame, (H, W, 3) float32.
    """
    from gridrt import Renderer, variants
    scene, _ = configured_scene(config)
    variant = variant or config["variant"]
    backend = variants.get(variant).backend or config["backend"]
    r = Renderer(scene, variant, backend=backend, grid=config["grid"], spp=config["spp"],
                 structure=config.get("structure", "uniform"))
    last = {}

    def frame():
        # Wall time until the image is in a numpy array, as Mitsuba's frames are timed.
        t0 = time.perf_counter()
        last["img"] = r.render()
        return {"wall": time.perf_counter() - t0, "kernel": r.stats.get("kernel_seconds")}

    return r, frame, last


def build_figures(r) -> dict:
    """What building a Renderer cost and made: grid_s, upload_s, grid (stats), device_bytes, ..."""
    return {"grid_s": r.stats["grid_seconds"], "upload_s": r.stats["upload_seconds"], "grid": r.stats["grid"],
            "device_bytes": r.stats["device_bytes"], "kernels": r.stats.get("kernels"), "backend": r.backend,
            "frozen": r.frozen}


def image_digest(img: np.ndarray) -> str:
    """SHA-256 of an image's bytes (its shape and dtype included): records of one configuration made
    anywhere hold the same digest exactly when they rendered the same image bit for bit."""
    import hashlib
    a = np.ascontiguousarray(img)
    return hashlib.sha256(f"{a.dtype.str}{a.shape}".encode() + a.tobytes()).hexdigest()


def render_frames(config: dict, protocol: Protocol) -> tuple[dict, np.ndarray]:
    """gridrt's frames of a configuration: (figures, the last frame (H, W, 3) float32).

    Figures: the ``time_frames`` figures, plus load_s, grid_s (grid build), upload_s (device
    data), grid (its stats), device_bytes, rays (primary rays per frame), mrays (primary rays
    per second at the median wall time), kernels (launches per frame), backend, image_sha256
    (``image_digest`` of the last frame).
    """
    _, load_s = configured_scene(config)
    r, frame, last = gridrt_renderer(config)
    figs = time_frames(frame, protocol)
    rays = config["width"] * config["height"] * config["spp"] ** 2
    img = last["img"]
    figs.update(load_s=load_s, rays=rays, mrays=rays * figs["fps"] / 1e6, image_sha256=image_digest(img),
                **build_figures(r))
    del r
    return figs, img


def measure_frames(config: dict, protocol: Protocol) -> dict:
    """Figures of gridrt's frames (``render_frames`` without the image)."""
    return render_frames(config, protocol)[0]


_MITSUBA: dict = {}


def mitsuba_reference(config: dict):
    """A ``harness.mitsuba_ref.Reference`` for a configuration's scene and settings (cached)."""
    from . import mitsuba_ref
    variant = mitsuba_ref.MITSUBA_VARIANTS[config["backend"]]
    key = (config["scene"], config["width"], config["height"], config["spp"], config["max_depth"], variant)
    if key not in _MITSUBA:
        if len(_MITSUBA) > 4:
            _MITSUBA.clear()
        path = scene_settings(config["scene"])["path"]
        t0 = time.perf_counter()
        ref = mitsuba_ref.Reference(path, variant=variant, width=config["width"], height=config["height"],
                                    spp=config["spp"], max_depth=config["max_depth"])
        _MITSUBA[key] = {"ref": ref, "convert_s": time.perf_counter() - t0, "image": None}
    return _MITSUBA[key]


def mitsuba_image(config: dict) -> np.ndarray:
    """Mitsuba's whitted render (H, W, 3) of a configuration's scene and settings (cached)."""
    m = mitsuba_reference(config)
    if m["image"] is None:
        m["image"] = m["ref"].render()
    return m["image"]


def mitsuba_renderer(config: dict, frozen: bool = True):
    """A frame function timing Mitsuba's whitted render of the configuration (wall time only).

    frozen: replay a recording of the render (``Reference.render(frozen=True)``, checked on its
    first call to give the traced image bit for bit), else trace it anew every frame.
    """
    import drjit as dr
    m = mitsuba_reference(config)

    def frame():
        t0 = time.perf_counter()
        img = m["ref"].render(frozen=frozen)  # a numpy copy: the frame is complete
        dr.sync_thread()
        m["image"] = img
        return {"wall": time.perf_counter() - t0, "kernel": None}

    return m, frame


MITSUBA = "mitsuba"
"""The contender name of Mitsuba's whitted integrator, frozen, in a 'compare' configuration."""
MITSUBA_TRACED = "mitsuba-traced"
"""The same render traced anew every frame."""
MITSUBA_CONTENDERS = {MITSUBA: True, MITSUBA_TRACED: False}
"""Contender name -> whether that Mitsuba render is frozen."""


def compare_config(scene: str, contenders, backend: str, *, grid=None, width=None, height=None) -> dict:
    """A 'compare' configuration: gridrt variants (and ``MITSUBA``) timed in turn on one scene."""
    c = frames_config(scene, "gpu-ii", backend, grid=grid, width=width, height=height, kind="compare")
    c["variant"] = "+".join(contenders)
    return c


def measure_compare(config: dict, protocol: Protocol) -> dict:
    """Contenders (config['variant'] = 'gpu+gpu-ml+gpu-ii', 'cpu-ii+gpu-ii', 'gpu-ii+mitsuba', ...)
    timed frame by frame in turn (``time_interleaved``) on the same scene, grid and image.

    Figures: {'contenders': {name: time figures + build figures (gridrt) or convert_s (Mitsuba)},
    'failed': {name: why} for contenders that cannot run here, 'load_s', 'rays'}.
    """
    from gridrt import BackendError
    _, load_s = configured_scene(config)
    renders, built, failed = {}, {}, {}
    for name in config["variant"].split("+"):
        try:
            if name in MITSUBA_CONTENDERS:
                built[name], renders[name] = mitsuba_renderer(config, MITSUBA_CONTENDERS[name])
            else:
                built[name], renders[name], _ = gridrt_renderer(config, name)
        except (BackendError, ImportError) as e:  # e.g. no libLLVM for cpu-ii on a GPU machine
            failed[name] = f"{type(e).__name__}: {e}"
    if not renders:
        raise RuntimeError(f"no contender could run: {failed}")
    timed = time_interleaved(renders, protocol)
    rays = config["width"] * config["height"] * config["spp"] ** 2
    for name, figs in timed.items():
        b = built[name]
        figs.update({"convert_s": b["convert_s"], "mitsuba_variant": b["ref"].variant,
                     "frozen": MITSUBA_CONTENDERS[name]} if name in MITSUBA_CONTENDERS
                    else build_figures(b), mrays=rays * figs["fps"] / 1e6)
    del built
    return {"contenders": timed, "failed": failed, "load_s": load_s, "rays": rays}


def measure_quality(config: dict, protocol: Protocol) -> dict:
    """gridrt's frames of a configuration compared with Mitsuba's render of the same settings.

    Figures: ``render_frames``'s, plus ssim, psnr_srgb, psnr_linear, off_pixels, max_abs,
    mean_abs (``harness.metrics.compare``, gridrt as the test image).
    """
    from .metrics import compare
    figs, img = render_frames(config, protocol)
    ref = mitsuba_image(config)
    figs.update(compare(img, ref))
    return figs


def measure_hits(config: dict, protocol: Protocol) -> dict:
    """gridrt's closest hits of the camera's primary rays against Embree's (robust mode).

    config: kind 'hits', scene, intersector, precision, backend, grid, width, height.
    Figures: ``harness.hits.hit_agreement`` (gridrt as a, Embree as b), plus mrays and
    embree_mrays (median of ``protocol.frames`` calls after ``protocol.warmup``, numpy in and
    out; Embree traces on one thread), build_s (gridrt's grid and device data).
    """
    from gridrt import HitQuery
    from .embree_ref import EmbreeReference, embree_timer, time_mrays
    from .hits import hit_agreement
    from .rays import primary_rays
    scene, load_s = configured_scene({**config, "spp": 1, "max_depth": 0})
    o, d = primary_rays(scene.camera)
    embree = EmbreeReference(scene)
    ref = embree.intersect(o, d)
    t0 = time.perf_counter()
    q = HitQuery(scene, intersector=config["intersector"], grid=config["grid"], backend=config["backend"],
                 precision=config["precision"])
    build_s = time.perf_counter() - t0
    hits = q.run(o, d)
    warm, reps = max(1, protocol.warmup), max(1, protocol.frames)
    ours = time_mrays(lambda: q.run(o, d), len(o), warm, reps)
    theirs = time_mrays(embree_timer(embree, o, d), len(o), warm, reps)
    return {**hit_agreement(hits, ref), "mrays": ours.mrays, "embree_mrays": theirs.mrays,
            "gridrt_s": ours.as_dict(), "embree_s": theirs.as_dict(), "build_s": build_s, "load_s": load_s}
