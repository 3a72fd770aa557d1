"""The renderer against closed-form answers, across every variant (LLVM backend)."""
import numpy as np
import pytest

import gridrt
from gridrt import Material, Renderer, offset
from gridrt.variants import NAMES as VARIANTS
from harness import shapes

from . import analytic


def render(scene, variant, **kw):
    return Renderer(scene, variant, backend="llvm", **kw).render()


@pytest.fixture(scope="module")
def sphere():
    return analytic.inside_sphere()


@pytest.mark.parametrize("variant", VARIANTS)
def test_inside_sphere_is_half(sphere, variant):
    img = render(sphere, variant)
    # fp16 stores vertices in half precision: the sphere is no longer unit, 1/r^2 moves ~1e-3.
    tol = 3e-3 if variant == "fp16" else 1e-4
    assert np.abs(img - 0.5).max() < tol


@pytest.mark.parametrize("variant", VARIANTS)
def test_every_variant_replays_its_frozen_frame(variant):
    """Frames of every variant, textures included, are recorded once and then replayed: the
    storage is an input of the frozen frame, and a replay gives the traced image bit for bit."""
    scene = analytic.mirror_and_wall()
    traced = Renderer(scene, variant, backend="llvm", freeze=False).render()
    r = Renderer(scene, variant, backend="llvm")
    frames = [r.render() for _ in range(3)]
    assert r.frozen and r.recordings == 1
    for img in frames:
        assert np.array_equal(img, traced)


@pytest.mark.parametrize("variant", VARIANTS)
def test_mirror_shows_the_wall(variant):
    img = render(analytic.mirror_and_wall(), variant)
    h, w, _ = img.shape
    centre = img[h // 4: 3 * h // 4, w // 4: 3 * w // 4].reshape(-1, 3)
    assert np.abs(centre - analytic.WALL_COLOUR).max() < 1e-6


@pytest.mark.parametrize("variant", VARIANTS)
def test_glass_slab_displacement(variant):
    scene = analytic.glass_slab()
    r = Renderer(scene, variant, backend="llvm")
    theta = np.radians(35.0)
    predicted_edge = -analytic.slab_exit_x(0.0, theta)   # x0 whose ray lands on x = 0
    x0 = np.linspace(predicted_edge - 0.05, predicted_edge + 0.05, 1001)
    t = r.types
    n = len(x0)
    F = t.Float
    o = t.Vec3(F(x0), F(np.ones(n)), F(np.zeros(n)))
    d = t.Vec3(F(np.full(n, np.sin(theta))), F(np.full(n, -np.cos(theta))), F(np.zeros(n)))
    L = r.shader().trace_list(o, d)
    green = L.y.numpy() > 0.5
    red = L.x.numpy() > 0.5
    assert np.all(green ^ red)
    edge = x0[np.argmax(green)]                            # first ray landing on the green side
    assert not green[0] and green[-1]
    # Each secondary ray starts OFFSET_ULPS float spacings of the slab's size (100) off the surface
    # (4.9e-4, float32 spacings in every precision), which moves the landing point by less than that
    # per interface; the rays are 1e-4 apart; a wrong ior (1.4) would move it by 1.4e-2.
    eps = offset.OFFSET_ULPS * 2.0 ** (6 - offset.SPACING_BITS)
    assert abs(edge - predicted_edge) < max(1e-4 + 2 * eps, 5e-4 if variant != "fp16" else 2e-3)


@pytest.mark.parametrize("variant", VARIANTS)
def test_transparent_occluder_leaves_seventy_percent(variant):
    lit = render(analytic.shadow_scene(None), variant)
    shaded = render(analytic.shadow_scene(0.3), variant)
    ratio = shaded[..., 0] / lit[..., 0]
    in_shadow = ratio < 0.99
    assert 0.05 < in_shadow.mean() < 0.9
    np.testing.assert_allclose(ratio[in_shadow], 0.7, atol=1e-5)
    np.testing.assert_allclose(ratio[~in_shadow], 1.0, atol=1e-5)


def all_effects_scene(width=64, height=48, ray_tree="list"):
    """Mirror sphere, glass sphere, diffuse floor, two lights: every effect of the model."""
    a = shapes.icosphere(2, 0.6, (-0.7, 0.6, 0))
    b = shapes.icosphere(2, 0.5, (0.7, 0.5, 0.3))
    fl = shapes.quad([-4, 0, -4], [8, 0, 0], [0, 0, 8])
    v, f, mids, oids = shapes.combine([(a[0], a[1], 0), (b[0], b[1], 1), (fl[0], fl[1], 2)])
    mats = [Material("mirror", kd=[0.1] * 3, ks=[0.6] * 3, ns=40, reflectivity=0.7, ka=[0.1] * 3),
            Material("glass", kd=[0.05] * 3, ks=[0.5] * 3, ns=60, opacity=0.2, ior=1.5),
            Material("floor", kd=[0.7, 0.6, 0.4], ka=[0.7, 0.6, 0.4])]
    return gridrt.Scene(v, f, mats, mids, gridrt.Camera([0, 1.5, 4], [0, 0.4, 0], fov=40, width=width, height=height),
                        lights=[gridrt.Light([2, 4, 3], [20, 20, 20]), gridrt.Light([-3, 3, 1], [6, 5, 4])],
                        object_ids=oids, background=[0.1, 0.1, 0.2], ambient=[0.15] * 3, max_depth=5,
                        ray_tree=ray_tree, grid=4)


def test_layout_only_variants_agree():
    scene = all_effects_scene()
    ref = render(scene, "gpu")
    assert np.abs(render(scene, "gpu-ml") - ref).max() <= 1e-6
    ii = render(scene, "gpu-ii")
    assert np.abs(render(scene, "cpu-ii") - ii).max() <= 1e-6


def test_list_and_tree_agree():
    a = render(all_effects_scene(ray_tree="list"), "gpu-ii")
    b = render(all_effects_scene(ray_tree="tree"), "gpu-ii")
    assert np.abs(a - b).max() <= 1e-5


def test_tree_follows_both_rays():
    scene = all_effects_scene(ray_tree="tree")
    mats = list(scene.materials)
    mats[1] = Material("glassy-mirror", kd=[0.05] * 3, opacity=0.2, ior=1.5, reflectivity=0.3)
    both = scene.replace(materials=mats)
    with pytest.raises(gridrt.SceneError, match="glassy-mirror"):
        scene.replace(materials=mats, ray_tree="list")
    r = Renderer(both, "gpu-ii", backend="llvm")
    img = r.render()
    assert np.isfinite(img).all()
    assert r.stats["rays"]["reflection"] > 0 and r.stats["rays"]["refraction"] > 0
    # The reflected part adds light wherever the material is seen.
    no_refl = Renderer(scene, "gpu-ii", backend="llvm").render()
    assert (img - no_refl).max() > 1e-3


def _kernel_ops(renderer):
    renderer.render()
    return renderer.stats["kernel_ops"]


def diffuse_only_scene():
    s = all_effects_scene(width=48, height=36)
    mats = [Material(m.name, kd=m.kd, ka=m.ka) for m in s.materials]
    return s.replace(materials=mats)


def test_kernel_carries_only_the_scene_effects():
    # One triangle test per loop iteration: the specialised kernel's shadow loop (any hit) and the
    # general one's (transmittance) are different code, and unrolled tests would make that swap,
    # not the effects left out, dominate the operation counts.
    one = {"freeze": False, "tests_per_iteration": 1}
    diffuse = diffuse_only_scene()
    assert not any(diffuse.features()[k] for k in ("reflection", "refraction", "transmittance", "specular"))
    special = Renderer(diffuse, "gpu-ii", backend="llvm", **one)
    general = Renderer(diffuse, "gpu-ii", backend="llvm", general=True, **one)
    full = Renderer(all_effects_scene(48, 36), "gpu-ii", backend="llvm", **one)
    ops_special, ops_general, ops_full = _kernel_ops(special), _kernel_ops(general), _kernel_ops(full)
    # Measured: 2231 operations specialised, 2848 general; the traversal loops dominate both.
    assert ops_special < 0.85 * ops_full
    assert ops_special < 0.85 * ops_general
    np.testing.assert_allclose(special.render(), general.render(), atol=1e-6)


def test_frames_reuse_the_kernel_and_match():
    scene = all_effects_scene(32, 24)
    r = Renderer(scene, "gpu-ii", backend="llvm")
    first = r.render()
    second = r.render()
    assert np.array_equal(first, second)
    assert r.stats["kernels"] >= 1 and r.stats["kernel_seconds"] > 0


def test_a_frame_traces_its_rays_once():
    """One kernel traces the frame (all three channels), one puts its pixels in image order: a
    channel evaluated on its own would trace the whole frame again."""
    r = Renderer(all_effects_scene(32, 24), "gpu-ii", backend="llvm")
    r.render()
    r.render()
    assert r.stats["kernels"] <= 2


def test_supersampling_averages_strata():
    scene = all_effects_scene(16, 12)
    one = render(scene, "gpu-ii", spp=1)
    four = render(scene, "gpu-ii", spp=2)
    assert four.shape == one.shape
    assert 0 < np.abs(four - one).mean() < 0.05


def test_no_nan_and_primary_hits():
    scene = all_effects_scene(32, 24)
    r = Renderer(scene, "gpu-ii", backend="llvm")
    t, tri = r.primary_hits()
    assert t.shape == (24, 32) and tri.shape == (24, 32)
    assert (tri >= 0).mean() > 0.5 and np.all(np.isinf(t[tri < 0]))
    assert np.isfinite(r.render()).all()


def test_cuda_without_gpu_is_a_clear_error():
    from gridrt.backend import has_cuda
    if has_cuda():
        pytest.skip("a GPU is present")
    with pytest.raises(gridrt.BackendError, match="cuda"):
        Renderer(all_effects_scene(8, 6), "gpu-ii", backend="cuda")


def test_ray_counts_by_kind_agree_between_list_and_tree():
    scene = all_effects_scene(32, 24)
    lst = Renderer(scene, "gpu-ii", backend="llvm").count_rays()
    tree = Renderer(scene.replace(ray_tree="tree"), "gpu-ii", backend="llvm").count_rays()
    assert lst == tree
    assert lst["primary"] == 32 * 24
    assert 0 < lst["shadow"] <= len(scene.lights) * 32 * 24 * (scene.max_depth + 1)
    assert lst["reflection"] > 0 and lst["refraction"] > 0
    diffuse = Renderer(diffuse_only_scene(), "gpu-ii", backend="llvm").count_rays()
    assert diffuse["reflection"] == diffuse["refraction"] == 0


def test_skipping_empty_cells_keeps_the_image():
    """Every ray kind (camera, reflected, refracted, shadow through glass) with and without jumps
    over empty cells, on a grid fine enough to have large empty blocks."""
    scene = all_effects_scene().replace(grid=24)
    plain = Renderer(scene, "gpu-ii", backend="llvm", skip_empty=False)
    skip = Renderer(scene, "gpu-ii", backend="llvm", skip_empty=True)
    assert skip.grid.empty_reach().max() >= 4
    assert np.array_equal(plain.render(), skip.render())


@pytest.mark.parametrize("width,height", [(30, 19), (7, 4), (5, 1), (16, 22)])
@pytest.mark.parametrize("tile_rows", [gridrt.render.TILE_ROWS, 1, 3])
def test_tile_order_covers_every_pixel_once(width, height, tile_rows):
    """Lanes trace pixels in strips of tile_rows rows (the last one thinner): every pixel once,
    and the frame's gather puts each lane's value back at its pixel."""
    import drjit as dr
    r = Renderer(all_effects_scene(width, height), "gpu-ii", backend="llvm", tile_rows=tile_rows)
    m = r.types.m
    row, col = r._pixel_of_lane(dr.arange(m.UInt32, width * height))
    pixel_of_lane = (row * width + col).numpy()
    assert np.array_equal(np.sort(pixel_of_lane), np.arange(width * height))
    back = r._in_pixel_order(m.UInt32(pixel_of_lane)).numpy()
    assert np.array_equal(back, np.arange(width * height))


@pytest.mark.parametrize("variant", ["gpu-ii", "cpu-ii"])
@pytest.mark.parametrize("compact,bin_rays", [(True, False), (True, True), (False, True)])
def test_wavefront_keeps_the_image(variant, compact, bin_rays):
    """The ray list traced as a wavefront, its shadow and secondary rays compacted, its bounces
    binned by origin and direction, or both (every effect: mirrors, glass, transmittance through
    glass, deeper than most rays go), gives the one-kernel image bit for bit, and its frozen frame
    is recorded once."""
    scene = all_effects_scene(32, 24).replace(max_depth=7)
    one = Renderer(scene, variant, backend="llvm", compact=False, bin_rays=False)
    # Both at once do not freeze on LLVM (Renderer says so): traced anew each frame there.
    frozen = not (compact and bin_rays)
    wave = Renderer(scene, variant, backend="llvm", compact=compact, bin_rays=bin_rays, freeze=frozen)
    frames = [wave.render() for _ in range(3)]
    ref = one.render()
    assert wave.recordings == (1 if frozen else 0) and wave.stats["kernels"] > one.stats["kernels"]
    for img in frames:
        assert np.array_equal(img, ref)
    diffuse = diffuse_only_scene()
    assert np.array_equal(render(diffuse, variant, compact=compact, bin_rays=bin_rays, freeze=frozen),
                          render(diffuse, variant, compact=False))
    if not frozen:
        with pytest.raises(ValueError, match="does not freeze on LLVM"):
            Renderer(scene, variant, backend="llvm", compact=True, bin_rays=True)


def test_ray_bins_order_lanes_by_origin_cell_and_octant():
    """Binning is a permutation of the lanes that sorts their keys (dead lanes last), and the key
    puts rays from one coarse cell into one octant together, apart from any other."""
    import drjit as dr

    from gridrt.whitted import RayBins, _binned
    scene = all_effects_scene(8, 8)
    bins = RayBins.of(scene, cells=64)
    assert 1 <= np.prod(bins.res) <= 64
    rng = np.random.default_rng(3)
    lo, hi = scene.bounds()
    n = 1000
    o = rng.uniform(lo, hi, (n, 3)).astype(np.float32)
    d = rng.normal(size=(n, 3)).astype(np.float32)
    alive = rng.random(n) < 0.8
    m = dr.llvm
    V = m.Array3f
    key = bins.key(V(*(m.Float(o[:, a]) for a in range(3))), V(*(m.Float(d[:, a]) for a in range(3))), m.Bool(alive))
    k = key.numpy()
    assert np.all(k[~alive] == bins.dead) and np.all(k[alive] < bins.dead)
    assert np.array_equal(k[alive] % 8, (d[alive, 0] < 0) + 2 * (d[alive, 1] < 0) + 4 * (d[alive, 2] < 0))
    scaled = (o - np.float32(bins.lo)) * np.float32(bins.scale)   # in float32, as the kernel
    cell = np.clip(np.floor(scaled), 0, np.asarray(bins.res) - 1).astype(int)
    flat = cell[:, 0] + bins.res[0] * (cell[:, 1] + bins.res[1] * cell[:, 2])
    assert np.array_equal(k[alive] // 8, flat[alive])
    order = _binned(key, bins.dead + 1).numpy()
    assert np.array_equal(np.sort(order), np.arange(n))
    assert np.all(np.diff(k[order]) >= 0)


def test_frames_set_their_block_size_and_restore_it(monkeypatch):
    """A frame launches with gridrt's LLVM block size and gives the process back Dr.Jit's; the
    block size moves work between threads, not the answer."""
    from gridrt import backend
    fns = backend._block_size_functions()
    if fns is None:
        pytest.skip("this drjit-core exports no block size setter")
    get, _ = fns
    before = get()
    seen = []
    real = backend.llvm_block_size

    def spy(size):
        seen.append(size)
        return real(size)
    monkeypatch.setattr(backend, "llvm_block_size", spy)
    scene = all_effects_scene(32, 24)
    img = Renderer(scene, "cpu-ii", backend="llvm").render()
    assert seen == [backend.LLVM_BLOCK_SIZE] and get() == before
    assert np.array_equal(Renderer(scene, "cpu-ii", backend="llvm", llvm_block_size=None).render(), img)
    assert seen[1:] == [None] and get() == before
