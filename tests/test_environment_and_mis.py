"""Environment-texture worlds, MIS of area lights and emitters, and textures, against closed
forms (core only, no bpy).

Tolerances come from the sample counts: K points × S footprint rays each give K·S
independent estimates per case, and each bound below is several standard errors of the
mean measured for that estimator (stated per test).
"""

import math

import numpy as np

from gibake.core.direct import direct_light_steps
from gibake.core.environment import (
    EnvironmentMap, environment_pdf, equirectangular_direction, equirectangular_uv, sample_environment,
)
from gibake.core.lights import AreaLight, EmissiveTriangles, WorldLight, as_world_light
from gibake.core.textures import ImageTexture, srgb_to_linear
from gibake.core.tracer import Tracer

from scenes import geometry_of, points_facing, quad
from test_direct_analytic import run

K, S = 64, 256


def light_at(points, normal, lights=(), world=None, occluders=(), samples=S, seed=3):
    """E/π at points over a ground plane z = 0 (as test_direct_analytic.light_at)."""
    ground = quad("Ground", [(-10, -10, 0), (10, -10, 0), (10, 10, 0), (-10, 10, 0)])
    geometry = geometry_of(ground, *occluders)
    with Tracer(geometry.vertices, geometry.triangles, threads=2) as tracer:
        surface = points_facing(points, normal, geometry.origin_shift)
        return run(direct_light_steps(tracer, surface, list(lights), world, samples, seed=seed))


def lifted(count=K, height=0.0):
    rng = np.random.default_rng(1)
    return np.c_[rng.uniform(-1, 1, (count, 2)), np.full(count, height)]


def test_equirectangular_convention_is_cycles():
    # Cycles' direction_to_equirectangular: u = ½ − atan2(y, x)/2π, v = 1 − acos(z)/π.
    u, v = equirectangular_uv(np.array([[1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]]))
    assert np.allclose(u[:3], [0.5, 0.25, 0.75]) and np.allclose(v, [0.5, 0.5, 0.5, 1.0, 0.0])
    rng = np.random.default_rng(0)
    d = rng.normal(size=(1000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    assert np.allclose(equirectangular_direction(*equirectangular_uv(d)), d, atol=1e-12)


def blob_environment(width=64, height=32, blob=200.0):
    """A dim vertical gradient plus one bright blob of a few pixels, 40° above +X."""
    v = (np.arange(height) + 0.5) / height
    pixels = np.zeros((height, width, 3), np.float32)
    pixels[:] = (0.05 + 0.2 * v)[:, None, None] * np.array([0.6, 0.8, 1.0])
    row = int((1.0 - math.radians(50) / math.pi) * height)
    pixels[row:row + 2, width // 2 - 1:width // 2 + 1] = blob
    return EnvironmentMap(pixels)


def test_environment_sampling_pdf_matches_and_integrates_to_one():
    env = blob_environment()
    rng = np.random.default_rng(5)
    directions, pdf = sample_environment(env, rng.random(20000), rng.random(20000))
    assert np.allclose(environment_pdf(env, directions), pdf, rtol=1e-9)
    # ∫ pdf dω = 1: uniform directions, 4π · mean pdf.  The pdf ranges over ~10⁴ between
    # the blob and the sky, so 2·10⁵ uniform samples leave ~2 % standard error.
    uniform = rng.normal(size=(200000, 3))
    assert abs(4 * math.pi * environment_pdf(env, uniform).mean() - 1.0) < 0.06
    # Directions land on the blob (its 2 × 2 pixels and, for bilinear filtering, their
    # neighbours) in proportion to its share of the weights.
    u, v = equirectangular_uv(directions)
    assert np.mean(np.abs(u - 0.5) < 2.0 / 64) > 0.9


def test_constant_environment_equals_the_uniform_world():
    radiance = np.array([0.2, 0.5, 1.5])
    env = WorldLight.from_environment(EnvironmentMap(np.broadcast_to(radiance, (16, 32, 3)).astype(np.float32)))
    assert np.allclose(env.radiance, radiance)
    values = light_at(lifted(), (0, 0, 1), world=env)
    # MIS of two strategies for a constant sky: every sample lies in [0, 2]·L, and the
    # per-point std of the S-sample mean measured ≈ 0.3 %; the mean over K points ≤ 0.2 %.
    assert np.allclose(values.mean(axis=0), radiance, rtol=0.002), values.mean(axis=0)
    assert np.allclose(light_at(lifted(), (0, 0, 1), world=WorldLight(radiance)), radiance, rtol=1e-6)


def test_half_bright_environment_gives_half_on_an_upward_plane():
    # Bright (L) where x > 0, i.e. 0.25 < u < 0.75, black elsewhere: an upward plane gets
    # E/π = L/2 (the cosine-weighted half hemisphere); tilted toward +X by α it gets
    # L (1 + sin α)/2.  Bilinear filtering blurs the edge symmetrically (no change to
    # first order at 128 columns).
    width = 128
    pixels = np.zeros((64, width, 3), np.float32)
    pixels[:, width // 4:3 * width // 4] = 2.0
    world = WorldLight.from_environment(EnvironmentMap(pixels))
    up = light_at(lifted(height=5.0), (0, 0, 1), world=world)
    assert abs(up[:, 0].mean() / 1.0 - 1.0) < 0.01, up[:, 0].mean()
    alpha = math.radians(30)
    normal = (math.sin(alpha), 0.0, math.cos(alpha))
    tilted = light_at(lifted(height=5.0), normal, world=world)
    assert abs(tilted[:, 0].mean() / (1.0 + math.sin(alpha)) - 1.0) < 0.01, tilted[:, 0].mean()


def test_importance_sampling_with_mis_beats_cosine_rays_on_a_bright_blob():
    env = blob_environment()
    world = WorldLight.from_environment(env)
    points = lifted(256, height=5.0)
    mis = light_at(points, (0, 0, 1), world=world, samples=64)[:, 0]
    # Cosine rays alone: E/π = mean of L over cosine-distributed directions (nothing occludes).
    rng = np.random.default_rng(9)
    u1, u2 = rng.random((256, 64)), rng.random((256, 64))
    directions = np.stack([np.sqrt(u1) * np.cos(2 * math.pi * u2), np.sqrt(u1) * np.sin(2 * math.pi * u2),
                           np.sqrt(1 - u1)], axis=-1).reshape(-1, 3)
    cosine_only = env.radiance(directions)[:, 0].reshape(256, 64).mean(axis=1)
    # Same expectation (5 standard errors of the two means) ...
    error = 5 * math.sqrt(mis.var() / len(mis) + cosine_only.var() / len(cosine_only))
    assert abs(mis.mean() - cosine_only.mean()) < error
    # ... at a small fraction of the variance (measured ratio ≈ 0.003).
    assert mis.var() < 0.05 * cosine_only.var(), (mis.var(), cosine_only.var())


def test_black_or_zero_strength_environment_gives_exact_zeros():
    black = WorldLight.from_environment(EnvironmentMap(np.zeros((8, 16, 3), np.float32)))
    assert as_world_light(black) is None
    values = light_at(lifted(8), (0, 0, 1), world=black)
    assert np.all(values == 0.0)


def lambert_polygon_factor(point, normal, polygon):
    """Point-to-polygon form factor F (Lambert): E = π L F for a polygon of radiance L."""
    r = np.asarray(polygon, dtype=np.float64) - point
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    total = 0.0
    for a, b in zip(r, np.roll(r, -1, axis=0)):
        cross = np.cross(a, b)
        total += math.acos(np.clip(a @ b, -1, 1)) * (cross @ normal) / np.linalg.norm(cross)
    return abs(total) / (2 * math.pi)


def emissive_fan(radius, height, segments, emission, texture=None, texture_uvs=None):
    """A downward-facing triangle fan at z = height, emitting `emission`."""
    angles = 2 * math.pi * np.arange(segments) / segments
    rim = np.c_[radius * np.cos(angles), radius * np.sin(angles), np.full(segments, height)]
    positions = np.vstack([[0, 0, height], rim]).astype(np.float32)
    triangles = np.array([[0, 1 + (i + 1) % segments, 1 + i] for i in range(segments)], np.int32)
    inst = quad("Fan", [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)])
    inst.local_positions, inst.triangles = positions, triangles
    inst.corner_normals = np.tile(np.array([0, 0, -1], np.float32), (segments, 3, 1))
    inst.triangle_emission = np.full((segments, 3), emission, np.float32)
    inst.triangle_albedo = np.zeros((segments, 3), np.float32)
    if texture is not None:
        inst.textures = [texture]
        inst.triangle_emission_texture = np.zeros(segments, np.int32)
        inst.corner_texture_uvs = (positions[triangles][..., :2] / (2 * radius) + 0.5).astype(np.float32)
    return inst, rim


def fan_light(inst, points, samples=S):
    ground = quad("Ground", [(-10, -10, 0), (10, -10, 0), (10, 10, 0), (-10, 10, 0)])
    geometry = geometry_of(ground, inst)
    assert not geometry.origin_shift[:2].any()
    emitters = EmissiveTriangles.from_geometry(geometry)
    with Tracer(geometry.vertices, geometry.triangles, threads=2) as tracer:
        surface = points_facing(points, (0, 0, 1), geometry.origin_shift)
        return run(direct_light_steps(tracer, surface, [emitters], None, samples, seed=7))


def test_emitting_fan_point_below_gets_pi_l_f_with_mis():
    # A point below an emitting disk (here a 48-gon, its exact Lambert form factor; the disk's
    # R²/(R² + h²) is within 0.3 %) gets E/π = L F.  Two-sided triangles, picked by power,
    # MIS with the cosine rays: the per-point std at 256 samples is ≈ 1 %, so the mean of
    # 64 points is within 0.5 % (4 standard errors).
    radius, height, le = 1.0, 1.5, 0.7
    inst, rim = emissive_fan(radius, height, 48, le)
    factor = lambert_polygon_factor(np.zeros(3), np.array([0, 0, 1.0]), rim)
    assert abs(factor / (radius ** 2 / (radius ** 2 + height ** 2)) - 1) < 0.003
    values = fan_light(inst, np.zeros((K, 3)))
    assert abs(values[:, 0].mean() / (le * factor) - 1.0) < 0.005, values[:, 0].mean() / (le * factor)


def test_emitting_disk_area_light_with_mis_close_up():
    # An area-light disk only 0.05 above the point (F = 0.9975): area sampling alone has a
    # heavy 1/d² tail here; with MIS each sample is bounded by π L, so 64 × 256 samples
    # put the mean within 0.3 %.
    R, h = 1.0, 0.05
    power = np.array([50.0, 50.0, 50.0])
    disk = AreaLight("Disk", np.array([0, 0, h + 1e-4]), np.array([R, 0, 0]), np.array([0, R, 0]),
                     np.array([0, 0, -1.0]), "DISK", power)
    expected = power[0] / (math.pi * math.pi * R * R) * R * R / (R * R + h * h)
    values = light_at(np.zeros((K, 3)), (0, 0, 1), [disk])
    assert abs(values[:, 0].mean() / expected - 1.0) < 0.003, values[:, 0].mean() / expected
    assert values[:, 0].std() / expected < 0.01


def test_textured_emission_half_bright_equals_uniform_by_symmetry():
    # Texture 2 L on one half of the fan, 0 on the other: a point on the axis sees the same
    # light as from a uniform fan of L (mirror symmetry), so both give L F.  Picking by the
    # triangles' mean texture emission and MIS keep the std near that of the uniform case.
    pixels = np.zeros((4, 64, 3), np.float32)
    pixels[:, :32] = 2.0
    texture = ImageTexture("half", pixels, "Closest")
    radius, height, le = 1.0, 1.5, 0.7
    inst, rim = emissive_fan(radius, height, 48, le, texture)
    factor = lambert_polygon_factor(np.zeros(3), np.array([0, 0, 1.0]), rim)
    values = fan_light(inst, np.zeros((K, 3)))
    assert abs(values[:, 0].mean() / (le * factor) - 1.0) < 0.01, values[:, 0].mean() / (le * factor)


def test_texture_lookup_is_bilinear_with_repeat_and_srgb_decodes():
    pixels = np.array([[[0, 0, 0], [1, 1, 1]], [[2, 2, 2], [3, 3, 3]]], np.float32)  # row 0 = v 0
    tex = ImageTexture("t", pixels)
    centres = np.array([[0.25, 0.25], [0.75, 0.25], [0.25, 0.75], [0.75, 0.75]])
    assert np.allclose(tex.lookup(centres)[:, 0], [0, 1, 2, 3])
    assert np.allclose(tex.lookup([[0.5, 0.25]])[:, 0], 0.5)
    assert np.allclose(tex.lookup([[0.0, 0.25]])[:, 0], 0.5)  # wraps to the other side
    assert np.allclose(tex.lookup(centres + 3.0), tex.lookup(centres))
    assert np.allclose(srgb_to_linear(np.array([0.0, 0.04045, 0.5019608, 1.0])),
                       [0.0, 0.04045 / 12.92, 0.2158605, 1.0], atol=1e-6)


def test_albedo_at_reads_the_texture_at_the_hit_uv():
    pixels = np.zeros((2, 2, 3), np.float32)
    pixels[0, 0], pixels[0, 1], pixels[1, 0], pixels[1, 1] = 0.1, 0.2, 0.3, 0.4
    floor = quad("Floor", [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)])
    floor.textures = [ImageTexture("t", pixels, "Closest")]
    floor.triangle_albedo = np.full((2, 3), 0.5, np.float32)
    floor.triangle_albedo_texture = np.array([0, -1], np.int32)
    floor.corner_texture_uvs = np.array([[(0, 0), (1, 0), (1, 1)], [(0, 0), (1, 1), (0, 1)]], np.float32)
    geometry = geometry_of(floor)
    # Triangle 0 at barycentrics weighting corner 1 by 0.9 (uv ≈ (0.93, 0.03)): pixel (0, 1).
    albedo = geometry.albedo_at(np.array([0, 0, 1]), np.array([0.9, 0.05, 0.3]), np.array([0.05, 0.9, 0.3]))
    assert np.allclose(albedo[:, 0], [0.5 * 0.2, 0.5 * 0.4, 0.5])
