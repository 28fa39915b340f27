"""`--method pbgi` through the bake pipeline: settings, AO, bounces, threads, cancel, report.

core.pbgi's own analytic cases and artifacts are tests/test_pbgi_analytic.py and
tests/test_pbgi_artifacts.py; here the method is driven as a user's bake drives it, on
the synthetic box on a floor (tests/gi_scenes.py) against brute force.
"""

import numpy as np
import pytest

from gibake.core.bake import bake_steps, BakeResult
from gibake.core.errors import BakeCancelled, BakeInputError
from gibake.core.estimator import estimators
from gibake.core.settings import BakeSettings, setting_named

from gi_scenes import bake_pixels, box_on_floor, relative_errors
from test_cycles_ao import masked_box_blur


def test_pbgi_is_a_method_with_its_settings():
    from gibake.core.pbgi import PbgiSettings

    method = estimators()["pbgi"]
    assert set(method.lightings) >= {"ao", "indirect", "full"}
    defaults = PbgiSettings()
    for name in ("max_solid_angle", "raster_resolution", "surfel_density"):
        setting = setting_named(name)
        assert setting.group == "pbgi"
        # The schema's default is core.pbgi's (declared twice: the declaration must stay
        # importable without numba).
        assert setting.default == getattr(defaults, name), name
    with pytest.raises(BakeInputError, match="even"):
        method.check(BakeSettings(method="pbgi", raster_resolution=9))


def test_ao_matches_brute_force():
    """The issue's AO bounds (against Cycles, which brute force matches): mean within
    0.005, 5×5-blurred RMSE within 0.02, per object."""
    geometry, lights = box_on_floor()
    reference, _ = bake_pixels(geometry, lights, lighting="ao", method="brute", resolution=48, samples=1024,
                               ao_distance=2.0)
    ours, result = bake_pixels(geometry, lights, lighting="ao", method="pbgi", resolution=48, ao_distance=2.0)
    for a, b in zip(ours, reference):
        both = (a[..., 3] == 1) & (b[..., 3] == 1)
        assert abs(a[..., 0][both].mean() - b[..., 0][both].mean()) < 0.005
        blurred = masked_box_blur(a[..., 0], both) - masked_box_blur(b[..., 0], both)
        assert np.sqrt(np.mean(blurred[both] ** 2)) < 0.02
    stats = result.statistics["pbgi"]
    assert stats["surfels"] > 0 and stats["receivers"] > 0 and stats["renders"] >= 1


def test_indirect_light_matches_brute_force_and_rereads_bounces():
    """Sun and sky on the box and floor, three bounces: the means within 2 % of brute
    force's (PBGI's error is bias; measured +0.3 % floor, +0.5 % box), one render and a
    re-read per later bounce."""
    geometry, lights = box_on_floor()
    reference, _ = bake_pixels(geometry, lights, lighting="indirect", method="brute", resolution=48, samples=512,
                               bounces=3)
    ours, result = bake_pixels(geometry, lights, lighting="indirect", method="pbgi", resolution=48, bounces=3)
    for mean, _ in relative_errors(ours, reference):
        assert abs(mean) < 0.02, mean
    stats = result.statistics["pbgi"]
    assert stats["renders"] == 1 + 2  # the first render and the lattice's two refinements
    assert stats["seconds"]["reread"] > 0
    assert stats["bounces"]["traced"] == 3
    # The direct pass of an indirect bake: an eighth of --samples (128) unless given.
    assert stats["direct_samples"] == 16


def test_direct_samples_given_or_full_light_keep_their_count():
    from gibake.core.methods.pbgi import direct_pass_samples

    assert direct_pass_samples(BakeSettings(method="pbgi", lighting="indirect", samples=128)) == 16
    assert direct_pass_samples(BakeSettings(method="pbgi", lighting="indirect", samples=8)) == 4
    assert direct_pass_samples(BakeSettings(method="pbgi", lighting="indirect", direct_samples=40)) == 40
    assert direct_pass_samples(BakeSettings(method="pbgi", lighting="full", samples=128)) == 128


def test_full_light_is_direct_plus_indirect():
    geometry, lights = box_on_floor()
    # The same direct light in all three (indirect light alone takes fewer samples by default).
    settings = dict(method="pbgi", resolution=24, bounces=2, samples=64, direct_samples=64)
    full, _ = bake_pixels(geometry, lights, lighting="full", **settings)
    direct, _ = bake_pixels(geometry, lights, lighting="direct", **settings)
    indirect, _ = bake_pixels(geometry, lights, lighting="indirect", **settings)
    for f, d, i in zip(full, direct, indirect):
        np.testing.assert_allclose(f[..., :3], d[..., :3] + i[..., :3], rtol=1e-5, atol=1e-6)


def test_same_image_for_one_or_two_threads():
    geometry, lights = box_on_floor()
    one, _ = bake_pixels(geometry, lights, lighting="full", method="pbgi", resolution=32, samples=16, bounces=2,
                         threads=1)
    two, _ = bake_pixels(geometry, lights, lighting="full", method="pbgi", resolution=32, samples=16, bounces=2,
                         threads=2)
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a, b)


def test_cancel_stops_the_render():
    geometry, lights = box_on_floor()
    settings = BakeSettings(lighting="indirect", method="pbgi", resolution=48, margin=0, samples=16, bounces=2)
    seen = []

    def should_stop():
        return any("bounce" in m for m in seen)

    result = BakeResult()
    with pytest.raises(BakeCancelled):
        for _, message in bake_steps(geometry, [0, 1], settings, result, should_stop, scene_lights=lights):
            seen.append(message)
    assert not result.lightmaps


def test_cache_records_gathered_by_pbgi():
    """`--method ic --record-gather pbgi`: the cache places its records, PBGI renders each
    record's irradiance; the means stay within 2 % of brute force's."""
    geometry, lights = box_on_floor()
    reference, _ = bake_pixels(geometry, lights, lighting="indirect", method="brute", resolution=48, samples=512,
                               bounces=2)
    ours, result = bake_pixels(geometry, lights, lighting="indirect", method="ic", record_gather="pbgi",
                               record_rays=64, resolution=48, bounces=2)
    assert result.statistics["ic"]["records"] > 0
    for mean, _ in relative_errors(ours, reference):
        assert abs(mean) < 0.02, mean
