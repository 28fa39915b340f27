"""Adaptive sampling per texel (core.adaptive): converged texels stop, the rest get more."""

import numpy as np

from gibake.core.adaptive import first_samples, unconverged_texels
from gibake.core.bake import bake
from gibake.core.contact import contact_probe_for
from gibake.core.geometry import build_scene_geometry
from gibake.core.direct import direct_light_pass
from gibake.core.lights import AreaLight, SceneLights, WorldLight
from gibake.core.settings import BakeSettings
from gibake.core.texel_rays import RayWindow, TexelRays, fill_passes, refine_rows_of_item
from gibake.core.tracer import Tracer
from gibake.core.texels import rasterize_texels, texel_surface

from gi_scenes import box_on_floor, covered
from scenes import box, floor, geometry_of


def test_a_plane_under_a_uniform_sky_converges_with_its_first_rays():
    # Every cosine ray of an open plane sees the same sky: zero variance, so no texel is
    # refined, and the value is the sky's radiance exactly (E/π = L).
    geometry = geometry_of(floor("Floor", half=1.0, is_target=True))
    lights = SceneLights([], WorldLight(np.array([0.2, 0.3, 0.5])))
    settings = BakeSettings(lighting="direct", method="brute", resolution=16, samples=32, margin=0,
                            adaptive_threshold=0.01)
    result = bake(geometry, [0], settings, scene_lights=lights)
    budget = result.statistics["brute"]["adaptive"]["rays_per_texel"]
    assert budget == {"min": first_samples(32), "mean": float(first_samples(32)), "max": first_samples(32)}
    assert np.allclose(covered(result.lightmaps[0].pixels), [0.2, 0.3, 0.5], rtol=1e-5)


def _box(**extra):
    geometry, lights = box_on_floor()
    values = dict(lighting="full", method="brute", resolution=32, samples=64, bounces=1, margin=0, seed=4)
    return bake(geometry, [0, 1], BakeSettings(**{**values, **extra}), scene_lights=lights)


def test_adaptive_sampling_refines_edges_is_deterministic_and_keeps_the_error():
    reference = _box(samples=512, seed=9)
    uniform = _box()
    one, two = _box(adaptive_threshold=0.02, threads=1), _box(adaptive_threshold=0.02, threads=2)
    for a, b in zip(one.lightmaps, two.lightmaps):
        assert np.array_equal(a.pixels, b.pixels)
    budget = one.statistics["brute"]["adaptive"]["rays_per_texel"]
    # Direct light and one gather of 64 rays each: at most 128, at least their first 16.
    assert budget["max"] == 128 and budget["min"] == 32 and budget["min"] < budget["mean"] < budget["max"]
    for ref, u, a in zip(reference.lightmaps, uniform.lightmaps, one.lightmaps):
        r = covered(ref.pixels)
        e_uniform = np.sqrt(np.mean((covered(u.pixels) - r) ** 2))
        e_adaptive = np.sqrt(np.mean((covered(a.pixels) - r) ** 2))
        assert e_adaptive < 1.15 * e_uniform


def test_unconverged_texels_are_those_above_the_threshold():
    values = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]], np.float32)
    variances = np.array([0.0001, 0.01, 0.0], np.float32)  # relative errors 0.01, 0.1, 0
    assert list(unconverged_texels(values, variances, 0.05)) == [1]
    assert list(unconverged_texels(values, variances, 0.005)) == [0, 1]


def _floor_rays(samples, with_geometry=False):
    """TexelRays of a 16² floor under a box resting on it (contact texels included), and
    with_geometry the scene's SceneGeometry too."""
    instances = [floor("Floor", half=2.0, is_target=True), box("Box", [-0.5, -0.5, 0.0], [0.5, 0.5, 1.0])]
    geometry = build_scene_geometry(instances)
    kept = geometry.kept_local_triangles[0]
    texels = rasterize_texels(np.asarray(instances[0].corner_uvs)[kept], 16, 16)
    surface = texel_surface(texels, geometry, geometry.instance_triangle_ranges[0][0])
    rays = TexelRays(surface, samples, seed=2, stream=1, contact_probe=contact_probe_for(geometry, 0))
    return (rays, geometry) if with_geometry else rays


def test_direct_light_windows_continue_each_texels_light_samples():
    """Rays [0, 4) of every texel and then [4, 16) of some are, for those, one pass of 16
    rays: the same footprint points, directions and light samples (the light's stratified
    set is the texel's, not the window's), so the mean of the two is the uniform value."""
    rays, geometry = _floor_rays(16, with_geometry=True)
    surface, probe = rays.surface, rays.contact_probe
    lamp = AreaLight("Lamp", np.array([1.0, 0.3, 2.5]) - geometry.origin_shift, np.array([0.4, 0, 0]),
                     np.array([0, 0.4, 0]), np.array([0, 0, -1.0]), "RECTANGLE", np.array([80.0, 80.0, 80.0]))
    refined = np.arange(1, len(surface.positions), 2)
    with Tracer(geometry.vertices, geometry.triangles, threads=2) as tracer:
        def run(window):
            texel_pass = direct_light_pass(tracer, surface, [lamp], None, 16, seed=2, stream=1, contact_probe=probe,
                                           window=window)
            steps = fill_passes(tracer, [texel_pass])
            while True:
                try:
                    next(steps)
                except StopIteration as done:
                    return done.value[0]

        whole = run(None)
        first = run(RayWindow(0, 4))
        rest = run(RayWindow(4, 16, refine_rows_of_item(refined)))
    assert np.any(whole[refined] > 0) and np.any(whole[refined] == 0)  # lit and shadowed texels
    assert np.allclose((4 * first[refined] + 12 * rest[refined]) / 16, whole[refined], rtol=1e-5, atol=1e-7)


def test_a_ray_window_makes_exactly_those_rays_of_the_whole_item():
    """Adaptive sampling's second pass makes only rays [first, stop) of its texels: they must
    be the very rays a uniform pass makes for them (origins, directions, lengths, contact
    and shading normals), or refined texels lose the set's stratification."""
    samples = 16
    rays = _floor_rays(samples)
    whole = rays.item_rays(0, 5.0, with_normals=True, with_lifts=True, with_contact=True)
    texels = whole[0]
    n = texels.stop - texels.start
    whole = [np.array(a).reshape(n, samples, -1) for a in whole[1:4] + whole[5:]]
    assert np.any(whole[-1]) and not np.all(whole[-1])  # some footprint points touch the box
    local = np.arange(0, n, 3)
    window = RayWindow(4, 12, refine_rows_of_item(texels.start + local))
    part = rays.item_rays(0, 5.0, with_normals=True, with_lifts=True, with_contact=True, window=window)
    assert part[0] == texels
    for a, b in zip(whole, part[1:4] + part[5:]):
        assert np.array_equal(a[local, 4:12], np.asarray(b).reshape(len(local), 8, -1))


def test_a_ray_window_without_texels_makes_no_rays():
    """A work item none of whose texels is refined, as a thread's first item."""
    rays = _floor_rays(8)
    window = RayWindow(2, 8, refine_rows_of_item(np.zeros(0, np.int64)))
    texels, origins, directions, lengths, _ = rays.item_rays(0, 5.0, window=window)
    assert origins.shape == (0, 3) and directions.shape == (0, 3) and lengths.shape == (0,)


def test_the_benchs_allocation_bound_is_the_optimum_for_known_variances():
    # adaptive_bench states how much any per-texel share of the rays could gain.  Half the
    # texels with variance 1 and half with 16, variance ∝ 1/n (exponent 1): n ∝ √v gives
    # the summed variance (Σ √v)² / N against uniform's Σ v / n̄, a factor 8.5 / 2.5² =
    # 1.36 in rays.
    from gibake.bench.adaptive_bench import allocation_bound

    z = np.array([1.0, -1.0] * 5)  # the same noise pattern in every texel: exact variances
    sigma = np.where(np.arange(64) % 2, 4.0, 1.0).reshape(1, 8, 8)
    bakes = np.ones((10, 1, 8, 8, 4), np.float32)
    bakes[..., :3] += (z[:, None, None, None] * sigma)[..., None]
    bound = allocation_bound(bakes, np.ones((1, 8, 8), bool), 1.0)
    assert abs(bound["any"] - 8.5 / 2.5 ** 2) < 1e-6
    # Refine the noisy half: variance 4 · 1 + 16 over rays 1/4 + 3/4 · 1/2 = 5/8, against
    # uniform's 17 at the same rays: (17 / 20) / (5 / 8) = 1.36.
    assert abs(bound["two_counts"] - (17 / 20) / (5 / 8)) < 1e-6
