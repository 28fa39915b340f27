"""Direct light against closed forms, and the no-light and zero-light cases."""

import math

import numpy as np

from gibake.core.bake import bake
from gibake.core.direct import direct_light_steps
from gibake.core.lights import AreaLight, PointLight, SceneLights, SunLight, WorldLight
from gibake.core.settings import BakeSettings
from gibake.core.tracer import Tracer

from scenes import floor, geometry_of, points_facing, quad

K, S = 32, 256


def run(steps):
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def light_at(points, normal, lights, world=None, occluders=()):
    """E/π at points on the plane z = 0 (which is geometry too, centred on the origin so the
    scene needs no shift and the lights' positions are used as given)."""
    ground = quad("Ground", [(-10, -10, 0), (10, -10, 0), (10, 10, 0), (-10, 10, 0)])
    geometry = geometry_of(ground, *occluders)
    assert not geometry.origin_shift[:2].any()
    for light in lights:
        for attr in ("position", "centre"):
            if hasattr(light, attr):
                setattr(light, attr, getattr(light, attr) - geometry.origin_shift)
    with Tracer(geometry.vertices, geometry.triangles, threads=2) as tracer:
        surface = points_facing(points, normal, geometry.origin_shift)
        return run(direct_light_steps(tracer, surface, lights, world, S, seed=3))


def test_plane_under_uniform_sky_gets_the_sky_radiance():
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-1, 1, (K, 2)), np.zeros(K)]
    values = light_at(pts, (0, 0, 1), [], np.array([0.2, 0.5, 1.5]))
    assert np.allclose(values, [0.2, 0.5, 1.5], rtol=1e-6)


def test_sun_at_normal_incidence_is_strength_over_pi():
    pts = np.zeros((K, 3))
    sun = SunLight("Sun", np.array([0.0, 0.0, -1.0]), np.array([3.0, 3.0, 3.0]), angle=0.0)
    assert np.allclose(light_at(pts, (0, 0, 1), [sun]), 3.0 / math.pi, rtol=1e-6)
    tilted = SunLight("Sun", -np.array([0.0, math.sin(1.0), math.cos(1.0)]), np.array([2.0, 2.0, 2.0]), angle=0.0)
    assert np.allclose(light_at(pts, (0, 0, 1), [tilted]), 2.0 * math.cos(1.0) / math.pi, rtol=1e-5)


def test_point_light_inverse_square():
    pts = np.zeros((K, 3))
    h = 2.0
    lamp = PointLight("Lamp", np.array([0.0, 0.0, h]), 0.0, np.array([100.0, 100.0, 100.0]))
    expected = 100.0 / (4 * math.pi * h * h) / math.pi
    # Rays start 1/65536 above the plane (core.ray_offset), 1.5e-5 closer to the lamp.
    assert np.allclose(light_at(pts, (0, 0, 1), [lamp]), expected, rtol=5e-5)


def test_emitting_disk_view_factor():
    # A disk light of radius R at height h facing the point: E = π L R² / (R² + h²).
    R, h = 1.0, 1.5
    power = np.array([50.0, 50.0, 50.0])
    disk = AreaLight("Disk", np.array([0, 0, h]), np.array([R, 0, 0]), np.array([0, R, 0]),
                     np.array([0, 0, -1.0]), "DISK", power)
    L = power[0] / (math.pi * math.pi * R * R)
    expected = L * R * R / (R * R + h * h)  # E / π
    values = light_at(np.zeros((K, 3)), (0, 0, 1), [disk])
    # K·S area samples of a smooth integrand: the mean is within a fraction of a percent.
    assert abs(values.mean() / expected - 1.0) < 0.01


def test_stratified_area_light_samples_leave_little_noise_at_each_point():
    # Under the centre of a square light of half side R at height h, parallel: E/π = L · 4 F,
    # F the corner form factor (1/2π)(X/√(1+X²) atan(Y/√(1+X²)) + Y/√(1+Y²) atan(X/√(1+Y²))),
    # X = Y = R/h.  Each of the K points has its own S samples; drawn independently they
    # would scatter by ~1 % rms (disk: 0.96 %, square: 1.04 % measured), stratified over
    # the light by ~0.02 % and ~0.09 %.
    R, h = 1.0, 1.5
    power = np.array([50.0, 50.0, 50.0])
    x = R / h
    corner = 2 * x / math.sqrt(1 + x * x) * math.atan(x / math.sqrt(1 + x * x)) / (2 * math.pi)
    square = AreaLight("Square", np.array([0, 0, h]), np.array([R, 0, 0]), np.array([0, R, 0]),
                       np.array([0, 0, -1.0]), "RECTANGLE", power)
    disk = AreaLight("Disk", np.array([0, 0, h]), np.array([R, 0, 0]), np.array([0, R, 0]),
                     np.array([0, 0, -1.0]), "DISK", power)
    for light, exact, bound in ((square, 4 * corner, 0.005), (disk, R * R / (R * R + h * h), 0.002)):
        L = power[0] / (light.area * math.pi)
        values = light_at(np.zeros((K, 3)), (0, 0, 1), [light])[:, 0] / (L * exact)
        assert np.abs(values - 1.0).max() < bound, light.shape
        assert abs(values.mean() - 1.0) < bound / 5, light.shape


def test_zero_and_black_lights_give_exact_zeros_and_a_warning():
    ground = floor("Ground", half=2.0, is_target=True)
    geometry = geometry_of(ground)
    settings = BakeSettings(lighting="direct", resolution=16, samples=8, margin=0)
    zero = PointLight("Off", np.array([0.0, 0.0, 1.0]), 0.1, np.zeros(3))
    result = bake(geometry, [0], settings, scene_lights=SceneLights([zero], WorldLight(np.zeros(3))))
    pixels = result.lightmaps[0].pixels
    assert np.all(pixels[..., :3] == 0.0) and np.all(np.isfinite(pixels))
    assert any("no light" in w for w in result.log.warnings)


def test_occluder_casts_a_shadow_and_shadowless_light_does_not():
    pts = np.zeros((K, 3))
    roof = quad("Roof", [(-10, -10, 1), (-10, 10, 1), (10, 10, 1), (10, -10, 1)])
    sun = SunLight("Sun", np.array([0.0, 0.0, -1.0]), np.array([1.0, 1.0, 1.0]), angle=0.0)
    assert np.all(light_at(pts, (0, 0, 1), [sun], occluders=[roof]) == 0.0)
    sun.casts_shadow = False
    assert np.allclose(light_at(pts, (0, 0, 1), [sun], occluders=[roof]), 1.0 / math.pi)


def inward_box(emission, albedo):
    """A closed unit box seen from inside: every face emits `emission` and has `albedo`."""
    from scenes import box

    inst = box("Room", (-1, -1, -1), (1, 1, 1), is_target=True)
    inst.triangles = inst.triangles[:, ::-1].copy()
    inst.corner_normals = -inst.corner_normals[:, ::-1]
    inst.corner_uvs = inst.corner_uvs[:, ::-1].copy()
    count = len(inst.triangles)
    inst.triangle_emission = np.full((count, 3), emission, np.float32)
    inst.triangle_albedo = np.full((count, 3), albedo, np.float32)
    return inst


# The closed emissive box after k = 0, 1, 3 bounces, over every texel and for every
# method, is in tests/test_final_gather.py (test_closed_emissive_box_over_every_texel).


def test_white_furnace_open_box_reflects_the_sky_exactly():
    # Albedo 1 under a uniform sky of radiance L: no energy is gained or lost, so with
    # enough bounces every texel of a concave open box sees L (docs/algorithms.md, Analytic
    # reference cases).  The box is shallow, so a path escapes within a few bounces and 12
    # bounces leave < 0.1 %.
    from scenes import box

    tray = box("Tray", (-1, -1, 0), (1, 1, 0.3), is_target=True)
    keep = np.flatnonzero(np.arange(len(tray.triangles)) // 2 != 1)  # remove the lid
    tray.triangles = tray.triangles[keep][:, ::-1].copy()  # inward: its inside is lit
    tray.corner_normals = -tray.corner_normals[keep][:, ::-1]
    tray.corner_uvs = tray.corner_uvs[keep][:, ::-1].copy()
    tray.triangle_albedo = np.ones((len(keep), 3), np.float32)
    geometry = geometry_of(tray)
    sky = np.array([1.0, 0.5, 0.25])
    settings = BakeSettings(lighting="full", resolution=24, samples=128, margin=0, bounces=12)
    pixels = bake(geometry, [0], settings, scene_lights=SceneLights([], WorldLight(sky))).lightmaps[0].pixels
    covered = pixels[..., 3] == 1.0
    mean = pixels[..., :3][covered].mean(axis=0)
    # Several hundred texels × 128 paths, each path's value bounded by L: well within 0.5 %.
    assert np.allclose(mean, sky, rtol=0.005), mean
