"""``Renderer``: build the grid and device data once, then render frames with cached kernels."""
from __future__ import annotations

import gc
import time

import drjit as dr
import numpy as np

from . import backend as _backend
from . import structures as _structures
from . import variants as _variants
from .assembly import assemble
from .layout import Storage
from .memory import check_frame
from .scene import Scene
from .traverse import INVALID
from .whitted import Shader

TILE_ROWS = 4
"""Primary rays go down strips this many rows high, so 16 (32) consecutive lanes trace a 4x4 (8x4)
tile of pixels: an AVX-512 packet (a CUDA warp). ``Renderer(tile_rows=...)`` overrides it."""


class FrameInputs:
    """Everything a frame reads from device memory: what a frozen frame records as its inputs.

    storage: the scene and grid (``gridrt.layout.Storage``); opaque: None for variants that bake
    camera, grid and lights into the kernel as literals, else their device copies (RT(GPU));
    accel: the acceleration structure's own arrays beside the storage (``Structure.device``).
    """
    DRJIT_STRUCT = {"storage": object, "opaque": object, "accel": object}

    def __init__(self, storage: Storage | None = None, opaque: dict | None = None, accel=None):
        self.storage, self.opaque, self.accel = storage, opaque, accel


def _whole(value) -> bool:
    """Whether value is an integer >= 1 (numpy's too; not a bool)."""
    return not isinstance(value, (bool, np.bool_)) and isinstance(value, (int, np.integer)) and value >= 1


COMPACT_BY_BACKEND = {"llvm": False, "cuda": False}
"""Whether frames trace the ray list as a compacted wavefront (``Shader._trace_wavefront``)."""
BIN_RAYS_BY_BACKEND = {"llvm": False, "cuda": False}
"""Whether frames order each bounce's rays by origin cell and direction octant (``Shader(bin_rays=)``)."""


class Renderer:
    """Renders one scene with one variant.

    scene: a Scene; variant: a name of ``gridrt.variants.NAMES``; backend: 'cuda' | 'llvm' | None
    (the variant's own, else $GRIDRT_BACKEND, else CUDA when present); grid: a grid spec overriding
    the scene's; general: compile every effect even where the scene does not use it; skip_empty:
    jump over blocks of empty cells (False: the paper's plain 3D-DDA, the same image; None: the
    backend's default, ``gridrt.traverse.SKIP_EMPTY_BY_BACKEND``); compact: trace the ray list as a
    wavefront of compacted shadow and secondary rays (the same image; None: ``COMPACT_BY_BACKEND``);
    bin_rays: order each bounce's rays by origin cell and direction octant, in a wavefront (the
    same image; None: ``BIN_RAYS_BY_BACKEND``);
    structure: a name of ``gridrt.structures.NAMES`` (``grid`` is then its spec; the scene's grid is
    the uniform grid's); grid_build: where the structure is built, one of
    ``gridrt.assembly.GRID_BUILDS`` (the same structure either way); tile_rows: rows of a strip of
    primary rays (``TILE_ROWS``); tests_per_iteration: triangle tests per traversal loop iteration
    (None: the backend's ``gridrt.traverse.TESTS_PER_ITERATION``); llvm_block_size: lanes per task
    of Dr.Jit's LLVM thread pool while a frame runs (``gridrt.backend.LLVM_BLOCK_SIZE``; None:
    Dr.Jit's default).

    ``render()`` returns (H, W, 3) float32 linear RGB. ``stats`` holds build seconds, the last
    frame's wall and kernel seconds, and (after ``count_rays()``, or any ray-tree frame) the rays
    of a frame by kind.
    """

    def __init__(self, scene: Scene, variant="gpu-ii", backend=None, grid=None, general=False,
                 spp=None, freeze=True, skip_empty=None, compact=None, structure="uniform", *,
                 grid_build="host", tile_rows=TILE_ROWS, tests_per_iteration=None,
                 llvm_block_size=_backend.LLVM_BLOCK_SIZE, bin_rays=None):
        if not isinstance(scene, Scene):
            raise ValueError(f"Renderer needs a gridrt.Scene, got {type(scene).__name__}")
        self.scene = scene
        self.variant = _variants.get(variant)
        if self.variant.backend and backend and backend != self.variant.backend:
            raise _backend.BackendError(f"variant {self.variant.name!r} runs on {self.variant.backend} only, "
                                        f"not {backend!r}")
        self.backend = _backend.resolve(self.variant.backend or backend)
        spp = scene.spp if spp is None else spp
        if not _whole(spp):
            raise ValueError(f"spp (samples per pixel axis) must be an integer >= 1, got {spp!r}")
        self.spp = int(spp)
        if not _whole(tile_rows):
            raise ValueError(f"tile_rows must be an integer >= 1, got {tile_rows!r}")
        if llvm_block_size is not None and not _whole(llvm_block_size):
            raise ValueError(f"llvm_block_size must be an integer >= 1 or None, got {llvm_block_size!r}")
        rays = scene.camera.width * scene.camera.height * self.spp ** 2
        if rays > 2**32 - 1:
            # Dr.Jit arrays hold fewer than 2^32 entries; it would fail deep inside a kernel launch.
            raise ValueError(f"{scene.camera.width}x{scene.camera.height} pixels at spp {self.spp} "
                             f"({self.spp ** 2} samples each) are {rays:,} rays per frame, more than the "
                             f"{2**32 - 1:,} one launch can hold; lower the resolution or spp")
        self.memory = check_frame(scene, scene.grid if grid is None else grid, self.spp, self.variant, self.backend)
        kind = _structures.get(structure)
        v = self.variant
        self.assembly = asm = assemble(
            scene, self.backend, v.precision, v.storage, v.intersector, kind,
            kind.scene_spec(scene.grid) if grid is None else grid, opaque=not v.literals, skip_empty=skip_empty,
            tests_per_iteration=tests_per_iteration, grid_build=grid_build)
        self.general = general
        self._tile_rows = int(tile_rows)
        self.llvm_block_size = None if llvm_block_size is None else int(llvm_block_size)
        self.compact = COMPACT_BY_BACKEND[self.backend] if compact is None else bool(compact)
        self.bin_rays = BIN_RAYS_BY_BACKEND[self.backend] if bin_rays is None else bool(bin_rays)
        if freeze and self.compact and self.bin_rays and self.backend == "llvm":
            # Dr.Jit 1.5 cannot replay a dr.compress that follows a scatter-reduce in an LLVM kernel
            # of the same frozen function: every frame would record anew.
            raise ValueError("compact=True with bin_rays=True does not freeze on LLVM (the binning's histogram "
                             "comes before the next pass's dr.compress); pass freeze=False, or one of the two")
        t1 = time.perf_counter()
        opaque = None
        if not v.literals:
            V, F = self.types.Vec3, self.types.Float
            c = self._camera_values()
            cam = {k: dr.opaque(V, c[k]) for k in ("eye", "right", "up", "forward")}
            cam["inv_size"] = [dr.opaque(F, x) for x in c["inv_size"]]
            opaque = {"grid": asm.opaque, "shade": Shader.opaque(scene, self.types), "camera": cam}
        self._inputs = FrameInputs(asm.storage, opaque, asm.accel)
        dr.eval()
        dr.sync_thread()
        t2 = time.perf_counter()
        self.stats = {"grid_seconds": asm.build_seconds, "upload_seconds": asm.upload_seconds + (t2 - t1),
                      "grid": self.grid.stats.as_dict(), "device_bytes": asm.device_bytes,
                      "variant": v.name, "structure": kind.name,
                      "backend": self.backend, "features": Shader.compiled_features(scene, general)}
        self.frozen = asm.freezes(freeze)
        self._frame = dr.freeze(self._trace_frame) if self.frozen else self._trace_frame
        self._recorded = False

    # The assembly's parts, by the names callers know them.
    types = property(lambda self: self.assembly.types, doc="``gridrt.layout.Types`` of the variant")
    grid = property(lambda self: self.assembly.built, doc="the built structure (a ``gridrt.grid.Grid``, ...)")
    storage = property(lambda self: self.assembly.storage, doc="the device storage (``gridrt.layout``)")
    structure = property(lambda self: self.assembly.structure, doc="the ``gridrt.structures.Structure``")
    skip_empty = property(lambda self: self.assembly.skip_empty)

    @property
    def recordings(self) -> int:
        """How many times the frame function was traced: 1 once frames replay (0 before the first
        frame, or when frames are not frozen)."""
        return self._frame.n_recordings if self.frozen else 0

    def shader(self, inputs: FrameInputs | None = None) -> Shader:
        """The traversal and shading pipeline over ``inputs`` (default: this renderer's own).

        Literal constants are created here, not in __init__, so that a frozen frame records them.
        """
        inputs = self._inputs if inputs is None else inputs
        opaque = inputs.opaque
        traverser = self.assembly.traverser(inputs.storage, inputs.accel, opaque and opaque["grid"],
                                            literal=opaque is None)
        return Shader(self.scene, traverser, opaque and opaque["shade"], general=self.general, compact=self.compact,
                      bin_rays=self.bin_rays)

    def _camera_values(self) -> dict:
        cam = self.scene.camera
        r, u, f = cam.basis()
        th = np.tan(np.radians(cam.fov) / 2.0)
        aspect = cam.width / cam.height
        vec = lambda a: [float(x) for x in a]
        return {"eye": vec(cam.eye), "right": vec(r * th * aspect), "up": vec(u * th), "forward": vec(f),
                "inv_size": [1.0 / cam.width, 1.0 / cam.height]}

    def _camera(self, inputs: FrameInputs) -> dict:
        if inputs.opaque is not None:
            return inputs.opaque["camera"]
        V = self.types.Vec3
        c = self._camera_values()
        out = {k: V(*c[k]) for k in ("eye", "right", "up", "forward")}
        out["inv_size"] = [self.types.Float(x) for x in c["inv_size"]]
        return out

    def _strips(self) -> tuple[int, int, int]:
        """(width, strip height, rows in whole strips, rows of the last, thinner strip or 1)."""
        w, h, rows = self.scene.camera.width, self.scene.camera.height, self._tile_rows
        full = h // rows * rows
        return w, rows, full, max(h - full, 1)

    def _pixel_of_lane(self, lane):
        """(row, col) of the pixel that ``lane`` traces (UInt32 each; see ``TILE_ROWS``)."""
        w, rows, full, last = self._strips()
        inner = lane < full * w
        rest = lane - full * w
        col = dr.select(inner, lane % (rows * w) // rows, rest // last)
        row = dr.select(inner, lane // (rows * w) * rows + lane % rows, full + rest % last)
        return row, col

    def _in_pixel_order(self, values):
        """Per-lane values (one per pixel, lane order) gathered into row-major pixel order."""
        w, rows, full, last = self._strips()
        pix = dr.arange(self.types.m.UInt32, w * self.scene.camera.height)
        row, col = pix // w, pix % w
        lane = dr.select(row < full, row // rows * (rows * w) + col * rows + row % rows,
                         full * w + col * last + (row - full))
        # Evaluate every channel in one kernel first: a gather evaluates its source alone, and the
        # frame would be traced once per channel.
        dr.eval(values)
        return dr.gather(type(values), values, lane)

    def _rays(self, spp: int, inputs=None):
        """Primary rays at the centres of spp x spp strata of every pixel, samples innermost.

        Pixels go in strips of ``TILE_ROWS`` rows, column by column, so a SIMD packet or warp of
        consecutive lanes traces a compact tile of the image (rows of the image would stretch it
        across up to 32 columns), and its rays meet the same cells and triangles.
        Pixel indices are literal (the launch size fixes them); the camera is literal or opaque
        by variant. Both multiply by 1/size so literal and opaque variants round alike.
        """
        t, m = self.types, self.types.m
        F = t.Float
        cam = self.scene.camera
        c = self._camera(self._inputs if inputs is None else inputs)
        n = spp * spp
        idx = dr.arange(m.UInt32, cam.width * cam.height * n)
        pix = idx // n
        sub = idx - pix * n
        row, col = self._pixel_of_lane(pix)
        sy, sx = sub // spp, sub % spp
        x = (F(col) + (F(sx) + 0.5) * (1.0 / spp)) * c["inv_size"][0]
        y = (F(row) + (F(sy) + 0.5) * (1.0 / spp)) * c["inv_size"][1]
        d = dr.normalize(c["forward"] + (2.0 * x - 1.0) * c["right"] + (1.0 - 2.0 * y) * c["up"])
        o = t.Vec3(c["eye"]) + dr.zeros(t.Vec3, dr.width(idx))
        return o, d

    def _trace_frame(self, inputs):
        shader = self.shader(inputs)
        o, d = self._rays(self.spp, inputs)
        L = shader.trace_list(o, d)
        return self._in_pixel_order(self._average_strata(L))

    def _average_strata(self, L):
        """(H*W*n^2) samples -> (H*W) pixel means; samples of a pixel are adjacent lanes."""
        n = self.spp * self.spp
        if n == 1:
            return L
        # One kernel for all three channels: reducing an unevaluated channel would re-trace it.
        dr.eval(L)
        return type(L)(*[dr.block_sum(L[i], n) * (1.0 / n) for i in range(3)])

    def count_rays(self) -> dict[str, int]:
        """Rays one frame casts, by kind (primary, shadow, reflection, refraction), from an
        instrumented frame traced apart from the timed one; also kept in ``stats['rays']``."""
        if self.scene.ray_tree == "tree":
            self.render()
            return self.stats["rays"]
        o, d = self._rays(self.spp)
        _, counts = self.shader().trace_list(o, d, count=True)
        self.stats["rays"] = {k: int(dr.sum(v)[0]) for k, v in counts.items()}
        return self.stats["rays"]

    def render(self) -> np.ndarray:
        """One frame: (H, W, 3) float32 linear RGB."""
        block = self.llvm_block_size if self.backend == "llvm" else None
        with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True), _backend.llvm_block_size(block):
            dr.kernel_history()  # drop older entries
            t0 = time.perf_counter()
            if self.scene.ray_tree == "tree":
                L = self._trace_tree()
            else:
                L = self._frozen_call()
            dr.eval(L)
            dr.sync_thread()
            t1 = time.perf_counter()
            hist = dr.kernel_history()
        img = np.stack([np.asarray(L[i].numpy(), np.float32) for i in range(3)], axis=-1)
        cam = self.scene.camera
        self.stats["frame_seconds"] = t1 - t0
        self.stats["kernel_seconds"] = sum(k.get("execution_time", 0.0) for k in hist) / 1000.0
        self.stats["kernels"] = len(hist)
        self.stats["kernel_ops"] = sum(int(k.get("operation_count") or 0) for k in hist)
        return img.reshape(cam.height, cam.width, 3)

    def _frozen_call(self):
        # While a frozen function records, a garbage collection that frees another renderer's
        # textures would enqueue host work that cannot be recorded, and Dr.Jit aborts the process.
        # So collect before, and keep the collector off while the frame runs.
        enabled = gc.isenabled()
        if not self._recorded:
            gc.collect()
        gc.disable()
        try:
            L = self._frame(self._inputs)
        finally:
            if enabled:
                gc.enable()
        self._recorded = True
        return L

    def _trace_tree(self):
        shader = self.shader()
        o, d = self._rays(self.spp)
        count = {}
        L = shader.trace_tree(o, d, count)
        self.stats["rays"] = count
        return self._in_pixel_order(self._average_strata(L))

    def primary_hits(self) -> tuple[np.ndarray, np.ndarray]:
        """First hits of the pixel-centre rays: t (H, W) float32 (inf on miss), tri (H, W) int32 (-1)."""
        traverser = self.shader().traverser
        o, d = self._rays(1)
        hit, t, tri, u, v = traverser.closest(o, d)
        dr.eval(t, tri)  # one trace for both
        t, tri = self._in_pixel_order(t), self._in_pixel_order(tri)
        dr.eval(t, tri)
        cam = self.scene.camera
        tri = tri.numpy().astype(np.int64)
        tri[tri == INVALID] = -1
        return (t.numpy().astype(np.float32).reshape(cam.height, cam.width),
                tri.astype(np.int32).reshape(cam.height, cam.width))
