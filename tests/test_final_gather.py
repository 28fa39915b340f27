"""The final gather (method 'brute') against the path-traced reference (method 'path').

Both estimate the same k-bounce light; the gather looks B_{k−1} up in the lightmaps of the
pass before (core.gather), which blurs it over about a texel of the hit surface.  Hits
nearer than NEAR_HIT_TEXELS of that surface's texels are evaluated on the spot instead.
"""

import numpy as np
import pytest

from gibake.core import gather
from gibake.core.bake import bake
from gibake.core.lights import EmissiveTriangles, SceneLights
from gibake.core.settings import BakeSettings

from gi_scenes import bake_pixels, box_on_floor, covered, relative_errors
from scenes import box, floor, geometry_of


def test_final_gather_matches_the_path_tracer_on_a_box_on_a_floor():
    # Sun and sky, two bounces, 48² texels.  Measured (path tracer at 2048 samples as the
    # reference): mean +0.01 % (floor), +0.08 % (box) at 256 samples.  The bound, 1 %, is
    # several times the standard error of the means (≈ 0.15 % for the floor, whose
    # indirect light is small and noisy).
    geometry, lights = box_on_floor()
    reference, _ = bake_pixels(geometry, lights, lighting="indirect", method="path", resolution=48, samples=1024,
                               bounces=2)
    gathered, _ = bake_pixels(geometry, lights, lighting="indirect", method="brute", resolution=48, samples=256,
                              bounces=2)
    for mean, _ in relative_errors(gathered, reference):
        assert abs(mean) < 0.01, mean


def test_full_light_shares_the_gathers_rays_with_the_sky():
    # Full light: the last gather's rays find the sky where they miss the box, so that part
    # of the direct light and the bounce come from the same rays.  Same mean as direct +
    # indirect baked apart, less noise than the two independent estimates.
    geometry, lights = box_on_floor()
    common = dict(resolution=24, samples=16, bounces=2)
    full = [bake_pixels(geometry, lights, lighting="full", method="brute", seed=seed, **common)[0] for seed in (0, 1)]
    def summed(direct, indirect):
        total = direct.copy()
        total[..., :3] += indirect[..., :3]
        return total

    apart = [[summed(d, i) for d, i in zip(
        bake_pixels(geometry, lights, lighting="direct", method="brute", seed=seed, **common)[0],
        bake_pixels(geometry, lights, lighting="indirect", method="brute", seed=seed, **common)[0])]
        for seed in (0, 1)]
    reference, _ = bake_pixels(geometry, lights, lighting="full", method="path", resolution=24, samples=1024,
                               bounces=2)
    for number in range(2):  # floor, box
        noise_full = np.std(covered(full[0][number]) - covered(full[1][number]))
        noise_apart = np.std(covered(apart[0][number]) - covered(apart[1][number]))
        # Measured: 0.48× (floor), 0.60× (box).
        assert noise_full < 0.8 * noise_apart, (number, noise_full, noise_apart)
    for mean, _ in relative_errors([0.5 * (a + b) for a, b in zip(*full)], reference):
        assert abs(mean) < 0.01, mean


def test_near_hits_are_evaluated_not_looked_up():
    # Without the near-hit rule the box's faces, which look at the floor right beside
    # them, read the floor's lightmap smeared across the box's shadow line; with it they
    # agree with the path tracer.  The price is noise where the rule applies: the floor's
    # own near hits (the box's base) take one light sample each instead of a texel mean.
    # Measured relative RMSE at NEAR_HIT_TEXELS 2 (4): box 0.016 (0.014) with the rule,
    # 0.120 without; floor 0.045 (0.047) with it, 0.044 without.
    geometry, lights = box_on_floor()
    reference, _ = bake_pixels(geometry, lights, lighting="indirect", method="path", resolution=24, samples=2048,
                               bounces=1)
    with_rule, _ = bake_pixels(geometry, lights, lighting="indirect", method="brute", resolution=24, samples=2048,
                               bounces=1)
    saved = gather.NEAR_HIT_TEXELS
    try:
        gather.NEAR_HIT_TEXELS = 0.0
        lookup_only, _ = bake_pixels(geometry, lights, lighting="indirect", method="brute", resolution=24,
                                     samples=2048, bounces=1)
    finally:
        gather.NEAR_HIT_TEXELS = saved
    (_, rule_floor), (_, rule_box) = relative_errors(with_rule, reference)
    (_, lookup_floor), (_, lookup_box) = relative_errors(lookup_only, reference)
    assert rule_box < 0.6 * lookup_box, (rule_box, lookup_box)
    assert rule_floor < 1.5 * lookup_floor, (rule_floor, lookup_floor)


def test_hits_on_objects_that_are_not_baked_are_evaluated_on_the_spot():
    # Only the floor is baked; the box that lights it by reflection has no lightmap, so
    # every hit on it is evaluated by next-event estimation plus one continuing ray.
    geometry, lights = box_on_floor()
    geometry.instances[1].is_target = False
    targets = [0]

    def floor_light(method, samples):
        settings = BakeSettings(lighting="indirect", method=method, resolution=32, samples=samples, bounces=2,
                                margin=0)
        return bake(geometry, targets, settings, scene_lights=lights).lightmaps[0].pixels

    (mean, _), = relative_errors([floor_light("brute", 512)], [floor_light("path", 1024)])
    assert abs(mean) < 0.015, mean


@pytest.mark.parametrize("method", ["brute", "path", "ic", "pbgi"])
def test_closed_emissive_box_over_every_texel(method):
    # Inside a closed box of emission Le and albedo ρ: Le (1 − ρ^(k+1)) / (1 − ρ) after k
    # bounces (docs/algorithms.md, Analytic reference cases), at every texel, edges
    # included (MIS keeps the estimate next to the adjacent walls bounded).  Measured at
    # 128 samples (ic: 1024 rays per record, 128 per texel for the direct part): mean
    # within 0.2 %, per-texel std 1.0–1.9 % for every method.  Bounds: 0.5 % on the mean
    # (> 5 standard errors over 576 texels), 3 % on the std.
    from test_direct_analytic import inward_box

    le, rho = 0.5, 0.6
    inst = inward_box(le, rho)
    geometry = geometry_of(inst)
    lights = SceneLights([EmissiveTriangles.from_geometry(geometry)], None)
    for bounces in (0, 1, 3):
        settings = BakeSettings(lighting="full", method=method, resolution=24, margin=0, bounces=bounces,
                                samples=128, record_rays=1024)
        pixels = bake(geometry, [0], settings, scene_lights=lights).lightmaps[0].pixels
        values = pixels[..., 0][pixels[..., 3] == 1]
        expected = le * (1 - rho ** (bounces + 1)) / (1 - rho)
        assert abs(values.mean() / expected - 1.0) < 0.005, (bounces, values.mean() / expected)
        assert values.std() / expected < 0.03, (bounces, values.std() / expected)


def test_same_image_for_one_or_two_threads():
    # Every object's work items run as one stream per pass, two threads taking them as
    # they come; each item has its own random stream and results are written in item
    # order, so the thread count must not show.  At 64² and 64 samples the floor is four
    # items and the box two, so items of both objects are in flight together.
    from gibake.core.texel_rays import texels_per_work_item

    geometry, lights = box_on_floor()
    one, r1 = bake_pixels(geometry, lights, lighting="full", method="brute", resolution=64, samples=64, bounces=2,
                          threads=1)
    two, r2 = bake_pixels(geometry, lights, lighting="full", method="brute", resolution=64, samples=64, bounces=2,
                          threads=2)
    floor_texels = int((one[0][..., 3] == 1).sum())
    assert floor_texels / texels_per_work_item(64, floor_texels) > 3
    assert r1.rays == r2.rays
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a, b)


def test_the_compiled_lookup_reads_what_the_prepared_lookup_reads():
    # The gather checks and reads most hits in one compiled pass (add_looked_up); the cache
    # keeps prepared hits (HitLight.prepare) and reads them at every level.  Both must pick the same hits (near ones, back
    # faces and other objects' are left to be evaluated) and read the same values.
    from gibake.core.tracer import Tracer

    geometry, lights = box_on_floor()
    lookup = gather.LightmapLookup(geometry, [0, 1], [inst.corner_uvs for inst in geometry.instances], [16, 8])
    rng = np.random.default_rng(5)
    m = 4000
    # From high above (far hits on the floor and the box's top) and from just above the
    # floor in every direction (near hits on the box's sides, back faces from inside it).
    origins = np.where(rng.random((m, 1)) < 0.5, [0.0, 0.0, 3.0], [0.0, 0.0, 0.05]) + \
        rng.uniform(-1.5, 1.5, (m, 3)) * [1.0, 1.0, 0.0]
    directions = rng.normal(size=(m, 3))
    directions[origins[:, 2] > 1.0, 2] = -np.abs(directions[origins[:, 2] > 1.0, 2])
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    with Tracer(geometry.vertices, geometry.triangles, threads=1) as tracer:
        hit_light = gather.HitLight(tracer, geometry, lookup, lights.lights, lights.world)
        hit_light.add_level([rng.random((16, 16, 3)).astype(np.float32), rng.random((8, 8, 3)).astype(np.float32)])
        triangle, distance, u, v = tracer.intersect(origins.astype(np.float32), directions.astype(np.float32))
        hit = triangle >= 0
        triangle, distance, u, v, d = triangle[hit], distance[hit], u[hit], v[hit], directions[hit].astype(np.float32)
        prepared = hit_light.prepare(triangle, u, v, d, distance, 0, rng)
        expected = hit_light.outgoing_prepared(prepared, 0)
        out = np.zeros((len(triangle), 3))
        looked = hit_light.add_looked_up(triangle, u, v, distance, d, 0, np.arange(len(triangle)), out)
        missed = np.zeros(3)
        assert not hit_light.add_looked_up(np.full(1, -1, np.int32), np.zeros(1), np.zeros(1), np.ones(1), d[:1], 0,
                                           np.zeros(1, np.int64), missed[None]).any() and not missed.any()
    np.testing.assert_array_equal(np.flatnonzero(looked), prepared.looked_up)
    assert 0.2 * len(looked) < looked.sum() < 0.95 * len(looked)  # both kinds are exercised
    np.testing.assert_allclose(out[looked], expected[looked], rtol=1e-5, atol=1e-7)
    assert not out[~looked].any()
    # The cache's strata take the values in place: added into rows of a float32 array.
    rows = rng.permutation(2 * len(triangle))[:len(triangle)].astype(np.int32)
    strata = np.full((2 * len(triangle), 3), 0.25, np.float32)
    assert hit_light.outgoing_prepared(prepared, 0, strata, rows) is strata
    np.testing.assert_allclose(strata[rows], 0.25 + expected, rtol=1e-6, atol=1e-7)
    untouched = np.ones(len(strata), bool)
    untouched[rows] = False
    assert (strata[untouched] == 0.25).all()


def test_a_chain_of_evaluated_hits_ends_where_the_cache_asks():
    # The cache lets one generation of evaluated hits bounce on (chain 1 at the strata's
    # hits); their onward hits (chain 0) are read from their lightmap even when near, and
    # back faces there keep their own B_0, so no ray is traced onward from them.
    from gibake.core.tracer import Tracer

    geometry, lights = box_on_floor()
    lookup = gather.LightmapLookup(geometry, [0, 1], [inst.corner_uvs for inst in geometry.instances], [16, 8])
    rng = np.random.default_rng(7)
    m = 3000
    # From just above the floor in every direction: near hits on the box's sides and the
    # floor, back faces from inside the box.
    origins = np.array([0.0, 0.0, 0.05]) + rng.uniform(-1.5, 1.5, (m, 3)) * [1.0, 1.0, 0.0]
    directions = rng.normal(size=(m, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    with Tracer(geometry.vertices, geometry.triangles, threads=1) as tracer:
        hit_light = gather.HitLight(tracer, geometry, lookup, lights.lights, lights.world)
        for level in range(3):
            hit_light.add_level([np.full((16, 16, 3), 0.5 + level, np.float32),
                                 np.full((8, 8, 3), 1.0 + level, np.float32)])
        triangle, distance, u, v = tracer.intersect(origins.astype(np.float32), directions.astype(np.float32))
        hit = triangle >= 0
        triangle, distance, u, v, d = triangle[hit], distance[hit], u[hit], v[hit], directions[hit].astype(np.float32)
        back = np.einsum("ij,ij->i", geometry.geometric_normals[triangle], d) >= 0.0
        near = hit_light._is_looked_up(triangle, distance, d, 0.0) & ~hit_light._is_looked_up(triangle, distance, d)
        assert near.sum() > 50 and back.sum() > 50  # both kinds are exercised

        ended = hit_light.prepare(triangle, u, v, d, distance, 2, np.random.default_rng(1), chain=0)
        np.testing.assert_array_equal(ended.evaluated, np.flatnonzero(back))
        assert ended.onward is None
        # B_2 there: the lightmap (times albedo) where looked up, B_0 at the back faces.
        at_two, at_zero = hit_light.outgoing_prepared(ended, 2), hit_light.outgoing_prepared(ended, 0)
        np.testing.assert_array_equal(at_two[back], at_zero[back])
        assert (at_two[near] > at_zero[near]).all()

        going = hit_light.prepare(triangle, u, v, d, distance, 2, np.random.default_rng(1), chain=1)
        assert set(np.flatnonzero(near)) <= set(going.evaluated)
        assert going.onward is not None and going.onward.count and going.onward.onward is None
        everything = hit_light.prepare(triangle, u, v, d, distance, 2, np.random.default_rng(1))
        assert everything.onward.onward is not None


def test_the_lookup_blends_texel_centres_bilinearly():
    image = np.zeros((2, 2, 3), np.float32)
    image[0, 1] = 1.0  # row 0 = v near 0, column 1 = u near 1
    uv = np.array([[0.75, 0.25], [0.5, 0.25], [0.25, 0.75], [0.0, 0.0], [1.0, 1.0], [0.625, 0.375]])
    values = gather.bilinear_lookup(image, uv)[:, 0]
    np.testing.assert_allclose(values, [1.0, 0.5, 0.0, 0.0, 0.0, 0.5625], atol=1e-6)


def test_zero_uv_area_triangles_are_never_looked_up():
    inst = floor("Floor", is_target=True)
    inst.corner_uvs[1] = inst.corner_uvs[1][[0, 0, 0]]  # second triangle collapsed in UV
    geometry = geometry_of(inst, box("Box", (-0.5, -0.5, 0), (0.5, 0.5, 1)))
    lookup = gather.LightmapLookup(geometry, [0], [inst.corner_uvs], [16])
    assert np.isfinite(lookup.texel_size[0]) and np.isinf(lookup.texel_size[1])


def test_back_faces_are_not_read_from_the_front_sides_lightmap():
    # A one-sided roof lit from above over a floor: the floor's rays meet the roof's back,
    # which is dark; its lightmap holds the sunlit front.  Reading it there made the
    # courtyard's arch (parts meeting inside one object) 1.2 % too bright.  Here nothing
    # bounces light onto the floor at all (the sun is straight-ish above the roof, there
    # is no sky), so its indirect light is exactly 0 for both estimators; the lookup
    # would have given ρ × the sunlit roof × its view factor.
    from gi_scenes import SUN
    from gibake.core.lights import SunLight

    ground = floor("Floor", half=2.0, is_target=True)
    roof = floor("Roof", half=1.0, z=1.0, is_target=True)
    geometry = geometry_of(ground, roof)
    sun = SunLight("Sun", np.array([0.0, 0.3, -1.0]) / np.linalg.norm([0.0, 0.3, -1.0]), SUN["strength"], 0.0)
    lights = SceneLights([sun], None)
    reference, _ = bake_pixels(geometry, lights, lighting="indirect", method="path", resolution=24, samples=512,
                               bounces=1)
    gathered, _ = bake_pixels(geometry, lights, lighting="indirect", method="brute", resolution=24, samples=512,
                              bounces=1)
    floor_path, floor_brute = reference[0], gathered[0]
    assert np.all(floor_path[..., :3] == 0.0)
    assert np.all(floor_brute[..., :3] == 0.0)


def test_direct_light_rays_per_texel_follow_what_the_texel_shows():
    # Indirect light alone only looks the direct light up (B_0), so brute force bakes it
    # with an intermediate pass's rays; full and direct light show it and take them all.
    from gibake.core.settings import BakeSettings

    def rays(**kw):
        return BakeSettings(method="brute", **kw).texel_samples

    assert rays(lighting="indirect", samples=1024) == 256
    assert rays(lighting="indirect", samples=8) == 4
    assert rays(lighting="indirect", samples=2) == 2
    assert rays(lighting="indirect", samples=1024, direct_samples=100) == 100
    assert rays(lighting="full", samples=1024) == rays(lighting="direct", samples=1024) == 1024
