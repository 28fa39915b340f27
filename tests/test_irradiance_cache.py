"""The irradiance cache (method 'ic') end to end: accuracy, leaks, stability, determinism.

References are the path tracer ('path') or brute force at many samples; the bounds are
the measured errors with a margin, each stated where it is asserted.
"""

import json
import os

import numpy as np
import pytest

from gibake.core.bake import bake
from gibake.core.geometry import MeshInstance
from gibake.core.lights import SceneLights
from gibake.core.settings import BakeSettings

from gi_scenes import bake_pixels, box_on_floor, covered, relative_errors
from scenes import floor, geometry_of, quad

RES = 48


@pytest.fixture(scope="module")
def path_reference():
    geometry, lights = box_on_floor()
    pixels, _ = bake_pixels(geometry, lights, lighting="indirect", method="path", resolution=RES, samples=2048,
                            bounces=2)
    return pixels


def test_cache_matches_the_path_tracer_and_gradients_reduce_its_error(path_reference):
    # Measured at the defaults (κ 4, 512 rays per record: 1039 records for 4416 texels at
    # this low resolution), relative to the mean: floor mean +0.3 %, RMSE 5.4 % (the
    # reference's own noise is a good part of that); box +0.2 %, 2.3 %.  Without gradients,
    # at the same records: RMSE 9.1 % and 4.4 %.  At κ 2 and 1024 rays (358 records): 8.5 %
    # and 3.4 % with gradients, 23 % and 10 % without.
    geometry, lights = box_on_floor()
    cached, result = bake_pixels(geometry, lights, lighting="indirect", method="ic", resolution=RES,
                                 record_rays=512, bounces=2)
    flat, flat_result = bake_pixels(geometry, lights, lighting="indirect", method="ic", resolution=RES,
                                    record_rays=512, bounces=2, gradients=False)
    assert result.statistics["ic"]["records"] == flat_result.statistics["ic"]["records"]
    assert result.statistics["ic"]["records"] < 0.3 * sum(covered(p).shape[0] for p in cached)
    (floor_mean, floor_rmse), (box_mean, box_rmse) = relative_errors(cached, path_reference)
    assert abs(floor_mean) < 0.015 and abs(box_mean) < 0.01, (floor_mean, box_mean)
    assert floor_rmse < 0.08 and box_rmse < 0.035, (floor_rmse, box_rmse)
    (_, flat_floor), (_, flat_box) = relative_errors(flat, path_reference)
    assert floor_rmse < 0.75 * flat_floor and box_rmse < 0.75 * flat_box, (floor_rmse, flat_floor, box_rmse, flat_box)
    for pixels in cached:
        assert np.all(np.isfinite(pixels)) and pixels[..., :3].min() >= 0.0
    sparse, _ = bake_pixels(geometry, lights, lighting="indirect", method="ic", resolution=RES, record_rays=1024,
                            bounces=2, kappa=2.0)
    sparse_flat, _ = bake_pixels(geometry, lights, lighting="indirect", method="ic", resolution=RES, record_rays=1024,
                                 bounces=2, kappa=2.0, gradients=False)
    (_, a), (_, b) = relative_errors(sparse, path_reference)
    (_, c), (_, d) = relative_errors(sparse_flat, path_reference)
    assert a < 0.6 * c and b < 0.6 * d, (a, c, b, d)


def chart_border(alpha):
    """(h, w) bool: covered texels with an uncovered 4-neighbour (texels across a chart's
    edge, whose centre lies on it)."""
    inside = np.pad(alpha == 1, 1)
    interior = inside[:-2, 1:-1] & inside[2:, 1:-1] & inside[1:-1, :-2] & inside[1:-1, 2:]
    return (alpha == 1) & ~interior


def test_records_across_chart_edges_stand_for_their_texel():
    # A record on a texel across its triangle's edge gathers from the footprint points
    # inside, so its strata's mean belongs to their centroid, not the texel centre where the
    # record stands; interpolation there averages the same points with the gradient.
    # Without shifting the record back to the centre, the box's edge ring (the cube's own
    # edges, where light changes fastest) read the gradient twice: measured relative RMSE
    # 3.2 % and mean −0.65 % against brute force at 4096 samples; with it, 1.3 % and +0.07 %,
    # as the box's interior (1.5 %).
    geometry, lights = box_on_floor()
    reference, _ = bake_pixels(geometry, lights, lighting="indirect", method="brute", resolution=64, samples=4096,
                               bounces=2)
    cached, _ = bake_pixels(geometry, lights, lighting="indirect", method="ic", resolution=64, record_rays=1024,
                            bounces=2)
    ours, theirs = cached[1], reference[1]
    ring = chart_border(theirs[..., 3]) & (ours[..., 3] == 1)
    assert ring.sum() > 400
    d = ours[..., :3][ring] - theirs[..., :3][ring]
    scale = theirs[..., :3][theirs[..., 3] == 1].mean()
    mean, rmse = d.mean() / scale, np.sqrt((d ** 2).mean()) / scale
    assert abs(mean) < 0.003 and rmse < 0.02, (mean, rmse)


def test_nothing_leaks_under_a_box_resting_on_the_floor():
    # Floor texels under the box touch it (core.contact): they get no light at all, as in
    # brute force and in Cycles, however big the records around them are.
    geometry, lights = box_on_floor()
    pixels, _ = bake_pixels(geometry, lights, lighting="indirect", method="ic", resolution=32, record_rays=512,
                            bounces=1)
    floor_pixels = pixels[0]
    centres = (np.arange(32) + 0.5) / 32 * 4.0 - 2.0
    x, y = np.meshgrid(centres, centres)
    under = (np.abs(x) < 0.4) & (np.abs(y) < 0.4)
    assert under.sum() > 30
    assert np.all(floor_pixels[..., :3][under] == 0.0)


def test_a_thin_gap_under_a_box_stays_dark():
    # A box 2 cm above the floor: the floor beneath sees almost only the box's dark
    # underside.  Records from the lit floor around it must not spread light in (the
    # radius follows the hit distances, ≈ the gap, and E/|∇t|).  Measured: the light under
    # the box is 0–0.15 % of the light around it, depending on a few lucky rays through
    # the gap (brute force at 1024 samples: 0.11 %); a leak of the light around would be
    # ≫ 1 %.
    geometry, lights = box_on_floor(gap=0.02)
    reference, _ = bake_pixels(geometry, lights, lighting="indirect", method="brute", resolution=32, samples=1024,
                               bounces=1)
    cached, _ = bake_pixels(geometry, lights, lighting="indirect", method="ic", resolution=32, record_rays=1024,
                            bounces=1)
    centres = (np.arange(32) + 0.5) / 32 * 4.0 - 2.0
    x, y = np.meshgrid(centres, centres)
    under = (np.abs(x) < 0.35) & (np.abs(y) < 0.35)
    outside = (np.abs(x) > 0.8) | (np.abs(y) > 0.8)
    around = reference[0][..., :3][outside].mean()
    assert reference[0][..., :3][under].mean() < 0.005 * around  # the scene is what the test says
    assert 0.0 <= cached[0][..., :3][under].mean() < 0.01 * around
    assert abs(cached[0][..., :3][outside].mean() / around - 1.0) < 0.05


def test_same_image_for_one_or_two_threads():
    geometry, lights = box_on_floor()
    one, r1 = bake_pixels(geometry, lights, lighting="indirect", method="ic", resolution=32, record_rays=256,
                          bounces=1, threads=1)
    two, r2 = bake_pixels(geometry, lights, lighting="indirect", method="ic", resolution=32, record_rays=256,
                          bounces=1, threads=2)
    for key in ("objects", "records", "record_rays", "hit_rate"):
        assert r1.statistics["ic"][key] == r2.statistics["ic"][key]
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a, b)


def test_a_generator_positioned_ahead_gives_the_draws_it_skips_to():
    from gibake.core.random_streams import work_item_rng, work_item_rng_at

    # A placement iteration's stream: frames (count float32), then 2 per stratum, then a
    # turn (below 2³⁰) per edge record; a chunk draws its strata's share from its place.
    count, strata = 7, 15
    rng = work_item_rng(3, 100_003, 1_000_004)
    rng.random(count, dtype=np.float32)
    xi = rng.random((count, strata, 2), dtype=np.float32)
    turns = rng.integers(0, 1 << 30, 4)
    for first in range(count):  # odd and even offsets
        ahead = work_item_rng_at(3, 100_003, 1_000_004, count + 2 * strata * first)
        np.testing.assert_array_equal(ahead.random((count - first, strata, 2), dtype=np.float32), xi[first:])
    after = work_item_rng_at(3, 100_003, 1_000_004, count + 2 * strata * count)
    np.testing.assert_array_equal(after.integers(0, 1 << 30, 4), turns)


def test_record_chunks_of_any_size_give_the_same_ao(monkeypatch):
    # AO draws no numbers at the hits, so the image must not depend on how an iteration's
    # records are cut into chunks (each draws its strata from its place in the stream):
    # what lets a chunk run alone on a cluster's worker.
    import gibake.core.irradiance_cache as cache_module

    geometry, lights = box_on_floor()
    images = []
    for strata in (cache_module.CHUNK_STRATA, 1000, 1 << 30):
        monkeypatch.setattr(cache_module, "CHUNK_STRATA", strata)
        pixels, report = bake_pixels(geometry, lights, lighting="ao", method="ic", resolution=32, record_rays=256)
        images.append(pixels)
        assert report.statistics["ic"]["objects"]["Floor"]["edge_records"] > 0
    for other in images[1:]:
        for a, b in zip(images[0], other):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("scale", [1e-3, 1e4])
def test_scaled_scenes_give_the_same_image(scale):
    # Radii, behind-test tolerances and ray offsets all follow the scene's size: the
    # records (measured 380 / 379 / 381 at scales 1, 1e-3, 1e4) and the image agree.
    # Light is scale-free (a sun and a sky), so the values must match within noise:
    # measured within 0.8 % on the means.
    geometry, lights = box_on_floor()
    base, base_result = bake_pixels(geometry, lights, lighting="indirect", method="ic", resolution=RES,
                                    bounces=1)
    geometry, lights = box_on_floor(scale=scale)
    scaled, result = bake_pixels(geometry, lights, lighting="indirect", method="ic", resolution=RES, bounces=1)
    assert abs(result.statistics["ic"]["records"] / base_result.statistics["ic"]["records"] - 1.0) < 0.05
    for a, b in zip(scaled, base):
        assert abs(covered(a).mean() / covered(b).mean() - 1.0) < 0.02


def test_doubling_the_resolution_does_not_double_the_records_of_a_flat_floor():
    # R_max follows the object's size (core.irradiance_cache.AUTO_MAX_RADIUS_FRACTION), so
    # a flat floor's records follow its lighting, not its texel count.  Measured floor
    # records at 32² / 64² / 128²: 184 / 231 / 385 (texels ×4 per step).
    counts = []
    for res in (48, 96):
        geometry, lights = box_on_floor()
        _, result = bake_pixels(geometry, lights, lighting="indirect", method="ic", resolution=res, record_rays=256,
                                bounces=1)
        counts.append(result.statistics["ic"]["objects"]["Floor"]["records"])
    assert counts[1] < 2.0 * counts[0], counts


def test_the_floor_is_measured_on_the_area_the_lightmap_covers():
    # R_min's floor is a fraction of √(covered area): the triangles that hold texels,
    # exactly, and the texel footprints' sum where a surface keeps no corners.
    import dataclasses

    from gibake.core.geometry import build_scene_geometry
    from gibake.core.irradiance_cache import covered_area
    from gibake.core.texels import rasterize_texels, texel_surface

    def area(uv_corners):
        strip = quad("Strip", [(-2, -0.5, 0), (2, -0.5, 0), (2, 0.5, 0), (-2, 0.5, 0)], uv_corners=uv_corners,
                     is_target=True)
        geometry = build_scene_geometry([strip])
        texels = rasterize_texels(np.asarray(strip.corner_uvs)[geometry.kept_local_triangles[0]], 32, 32)
        surface = texel_surface(texels, geometry, geometry.instance_triangle_ranges[0][0])
        return covered_area(surface), covered_area(dataclasses.replace(surface, corners=None))

    exact, footprints = area([(0, 0), (1, 0), (1, 1), (0, 1)])
    assert exact == pytest.approx(4.0, rel=1e-6)
    assert footprints == pytest.approx(4.0, rel=0.01)
    # One triangle's UVs collapsed onto the other's diagonal: it holds no texel, so only
    # the other triangle's area counts.
    exact, _ = area([(0, 0), (1, 0), (1, 1), (0.5, 0.5)])
    assert exact == pytest.approx(2.0, rel=1e-6)


def test_the_size_floor_keeps_records_from_crowding_edges_and_contacts_at_high_resolution(monkeypatch):
    # R_min is at least a fraction of the object's size for irradiance
    # (core.irradiance_cache.AUTO_MIN_RADIUS_FRACTION).  With R_min in texels alone the
    # records along the box's edges and its contact with the floor multiply with the
    # texels although the light there does not change faster; at 512² the floor binds
    # there.  Measured records at 512², 128 rays: 5784 with the floor, 9451 without
    # (256²: 3877 and 5665).
    import gibake.core.irradiance_cache as cache_module

    geometry, lights = box_on_floor()
    counts = []
    for fraction in (cache_module.AUTO_MIN_RADIUS_FRACTION, 0.0):
        monkeypatch.setattr(cache_module, "AUTO_MIN_RADIUS_FRACTION", fraction)
        _, result = bake_pixels(geometry, lights, lighting="indirect", method="ic", resolution=512, record_rays=128,
                                bounces=1)
        counts.append(result.statistics["ic"]["records"])
    assert counts[0] < 0.75 * counts[1], counts


def test_cached_ao_is_one_under_an_open_sky_and_close_to_brute_force():
    geometry = geometry_of(floor("Floor", is_target=True))
    pixels, _ = bake_pixels(geometry, SceneLights(), lighting="ao", method="ic", resolution=16, record_rays=512,
                            ao_distance=1.0)
    np.testing.assert_allclose(covered(pixels[0]), 1.0, atol=1e-6)  # float rounding of π·Σ/(MN) and back
    # Box on a floor, AO distance 1: measured mean +0.005, RMSE 0.014 (floor) and 0.023
    # (box) at 1024 rays per record, against brute force at 4096 samples.
    geometry, lights = box_on_floor()
    reference, _ = bake_pixels(geometry, lights, lighting="ao", method="brute", resolution=64, samples=2048,
                               ao_distance=1.0)
    cached, _ = bake_pixels(geometry, lights, lighting="ao", method="ic", resolution=64, record_rays=1024,
                            ao_distance=1.0)
    for a, b in zip(cached, reference):
        both = (a[..., 3] == 1) & (b[..., 3] == 1)
        d = a[..., 0][both] - b[..., 0][both]
        assert abs(d.mean()) < 0.012 and np.sqrt((d ** 2).mean()) < 0.035, (d.mean(), np.sqrt((d ** 2).mean()))
        assert a[..., 0][both].min() >= 0.0 and a[..., 0][both].max() <= 1.0


def test_degenerate_slivers_coincident_faces_and_a_one_texel_chart():
    geometry, lights = box_on_floor()
    instances = list(geometry.instances)
    # A sliver (aspect 1e-6) and a point triangle next to a normal one, one object.
    points = np.array([[-1.5, -1.5, 0.3], [-0.5, -1.5, 0.3], [-1.0, -1.5 + 1e-6, 0.3], [-1.0, -1.2, 0.3],
                       [-1.5, -1.0, 0.3], [-0.5, -1.0, 0.3], [-1.0, -0.2, 0.3]], np.float32)
    triangles = np.array([[0, 1, 2], [3, 3, 3], [4, 5, 6]], np.int32)
    normals = np.tile(np.array([0, 0, 1], np.float32), (3, 3, 1))
    uvs = np.array([[[0.1, 0.1], [0.9, 0.1], [0.5, 0.1001]], [[0.5, 0.5]] * 3,
                    [[0.1, 0.2], [0.9, 0.2], [0.5, 0.9]]], np.float32)
    instances.append(MeshInstance("Slivers", points, triangles, normals, np.eye(4), uvs, is_target=True))
    # Two coincident quads and a quad whose whole chart is one texel.
    corners = [(0.8, 0.8, 0.4), (1.6, 0.8, 0.4), (1.6, 1.6, 0.4), (0.8, 1.6, 0.4)]
    instances.append(quad("TwinA", corners, [(0, 0), (1, 0), (1, 1), (0, 1)], is_target=True))
    instances.append(quad("TwinB", corners, [(0, 0), (1, 0), (1, 1), (0, 1)], is_target=True))
    tiny = [(0.25, 0.25), (0.26, 0.25), (0.26, 0.26), (0.25, 0.26)]
    instances.append(quad("OneTexel", [(-1.6, 1.0, 0.5), (-0.8, 1.0, 0.5), (-0.8, 1.8, 0.5), (-1.6, 1.8, 0.5)],
                          tiny, is_target=True))
    geometry = geometry_of(*instances)
    settings = BakeSettings(lighting="full", method="ic", resolution=16, record_rays=256, bounces=1, margin=1)
    result = bake(geometry, list(range(len(instances))), settings, scene_lights=lights)
    for lightmap in result.lightmaps:
        values = lightmap.pixels[..., :3][lightmap.pixels[..., 3] == 1]
        assert len(values) >= 1, lightmap.name
        assert np.all(np.isfinite(values)) and values.min() >= 0.0, lightmap.name
    assert result.statistics["ic"]["objects"]["OneTexel"]["records"] == 1


def test_settings_are_checked():
    from gibake.core.errors import BakeInputError

    for bad in (dict(kappa=0.0), dict(kappa=float("nan")), dict(min_radius=0.0), dict(max_radius=0.5)):
        with pytest.raises(BakeInputError):
            BakeSettings(method="ic", **bad).validate()


def test_cli_ic_settings_report_and_debug_records(tmp_path):
    pytest.importorskip("bpy")
    from gibake.addon.cli import run

    sample = os.path.join(os.path.dirname(__file__), "..", "sample_blends", "room.blend")
    out, debug = tmp_path / "out", tmp_path / "records"
    code = run(["bake", sample, "--lighting", "indirect", "--method", "ic", "--resolution", "32", "--record-rays", "300",
                "--kappa", "1.5", "--min-radius", "2", "--max-radius", "30", "--no-gradients", "--bounces", "1",
                "--direct-samples", "16", "--debug-records", str(debug), "--out", str(out), "--quiet"],
               with_scene=True)
    assert code == 0
    report = json.loads((out / "report.json").read_text())
    assert report["settings"]["kappa"] == 1.5 and report["settings"]["gradients"] is False
    cache = report["methods"]["ic"]
    assert cache["records"] > 0 and 0.0 < cache["hit_rate"] < 1.0
    per_record = cache["record_rays"] / cache["records"]
    assert 280 <= per_record <= 300  # M × N strata ≤ the rays asked for (core.irradiance_records)
    assert sorted(os.listdir(debug)) == sorted(f"{name}_records.png" for name in ("Room", "ShortBox", "TallBox"))
    assert run(["bake", sample, "--method", "ic", "--kappa", "-1", "--out", str(out), "--quiet"],
               with_scene=True) == 2


def test_full_light_under_a_sky_takes_the_sky_from_the_records():
    # For full light the records' strata find the sky and interpolate it with the
    # indirect light, rather than each texel's 32 cosine rays (docs/design_notes.md,
    # Irradiance cache).  Box on a floor, sun and blue sky, 32², against brute force at
    # 512 samples: measured relative RMSE 0.0032 (floor) and 0.0075 (box), means within
    # 0.06 %; the bounds fail when each texel finds the sky with its own 32 rays.
    geometry, lights = box_on_floor()
    reference, _ = bake_pixels(geometry, lights, lighting="full", method="brute", resolution=32, samples=512,
                               bounces=2, seed=7)
    cached, _ = bake_pixels(geometry, lights, lighting="full", method="ic", resolution=32, samples=32,
                            record_rays=256, bounces=2, seed=1)
    (floor_bias, floor_rmse), (box_bias, box_rmse) = relative_errors(cached, reference)
    assert abs(floor_bias) < 0.005 and abs(box_bias) < 0.005
    assert floor_rmse < 0.006 and box_rmse < 0.012


def test_the_cache_runs_on_numbas_workqueue_threading_layer():
    # Where Numba finds neither TBB nor OpenMP it falls back to its workqueue layer, which
    # terminates the process when two threads launch parallel kernels at once; placement
    # sizes its chunks' records on the pool's threads (core.parallel_kernels).
    import subprocess
    import sys

    tests = os.path.dirname(os.path.abspath(__file__))
    script = f"""
import sys
sys.path.insert(0, {tests!r})
import numba
from gibake.core.bake import bake
from gibake.core.settings import BakeSettings
from gi_scenes import box_on_floor
geometry, lights = box_on_floor()
settings = BakeSettings(lighting="indirect", method="ic", resolution=48, margin=0, bounces=2, record_rays=256,
                        threads=2)
result = bake(geometry, [0, 1], settings, scene_lights=lights)
print("layer", numba.threading_layer(), "records", result.statistics["ic"]["records"])
"""
    env = {**os.environ, "NUMBA_THREADING_LAYER": "workqueue"}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, (done.returncode, done.stderr[-2000:])
    assert "layer workqueue" in done.stdout and "records" in done.stdout


def test_cancel_during_placement_leaves_no_chunk_running(monkeypatch):
    # A stop request during placement ends the bake at the next placement step (placement
    # did not look before it ended), and not while any chunk it sent to the pool still
    # runs: it keeps one object's chunks there while it works out the other's next
    # iteration.
    import threading
    import time

    from gibake.core.bake import BakeResult, bake_steps
    from gibake.core.errors import BakeCancelled
    from gibake.core.irradiance_cache import TexelIrradianceCache

    running, started, lock = [0], [0], threading.Lock()
    placed_chunk = TexelIrradianceCache._placed_chunk

    def slow_chunk(self, *args, **kwargs):
        with lock:
            running[0] += 1
            started[0] += 1
        try:
            time.sleep(0.2)
            return placed_chunk(self, *args, **kwargs)
        finally:
            with lock:
                running[0] -= 1

    monkeypatch.setattr(TexelIrradianceCache, "_placed_chunk", slow_chunk)
    geometry, lights = box_on_floor()
    settings = BakeSettings(lighting="indirect", method="ic", resolution=48, margin=0, record_rays=64, bounces=2,
                            threads=2)
    seen = []
    result = BakeResult()
    with pytest.raises(BakeCancelled):
        for _, message in bake_steps(geometry, [0, 1], settings, result,
                                     lambda: sum("placing" in m for m in seen) >= 2, scene_lights=lights):
            seen.append(message)
    assert started[0] >= 2 and running[0] == 0
    assert not result.lightmaps


@pytest.mark.parametrize("lighting", ["ao", "indirect", "full"])
def test_progress_rises_to_one_and_no_further(lighting):
    # Placement counts for a pass over the texels; the plan must count it too, or the
    # progress of indirect and full light ran past 100 % (to 125 % at 3 bounces).
    from gibake.core.bake import BakeResult, bake_steps

    geometry, lights = box_on_floor()
    settings = BakeSettings(lighting=lighting, method="ic", resolution=32, margin=0, record_rays=64, bounces=3,
                            samples=8)
    fractions = [f for f, _ in bake_steps(geometry, [0, 1], settings, BakeResult(), scene_lights=lights)]
    assert all(a <= b + 1e-12 for a, b in zip(fractions, fractions[1:]))
    assert 0.99 <= max(fractions) <= 1.0 + 1e-9, max(fractions)
