"""Irradiance cache records: the estimator, the gradients against finite differences and
analytic derivatives on analytic scenes (docs/algorithms.md, Irradiance caching and Analytic
reference cases), radii, guards, clamping."""

import math

import numpy as np
import pytest

from gibake.core.irradiance_records import (
    MIN_RADIUS_ELEVATION_DEGREES, clamp_radii_to_neighbours, clamp_validity_radii, gradients_to_world,
    guard_translational_gradients, record_irradiance, record_strata_directions, record_sums, record_validity_radii,
    records_from_strata, rotational_gradient_local, strata_shape, strata_to_world, translational_gradient_local,
)
from gibake.core.sampling import randomly_rotated_frames
from gibake.core.tracer import Tracer

# Half-width of the "infinitely wide" wall: its missing ends subtend a projected solid
# angle of order d/WALL_HALF_WIDTH ≈ 1e-5 of the hemisphere, far below every tolerance.
WALL_HALF_WIDTH = 1e5


def wall_tracer(distance, height):
    """A black wall x = distance, z ∈ [0, height], facing a floor point at the origin."""
    w = WALL_HALF_WIDTH
    vertices = np.array([[distance, -w, 0], [distance, w, 0], [distance, w, height], [distance, -w, height]],
                        np.float32)
    return Tracer(vertices, np.array([[0, 1, 2], [0, 2, 3]], np.int32), threads=1)


def wall_irradiance(distance, height):
    """E at a floor point under a uniform sky of radiance 1 beside the black wall:
    π (1 − ½ (1 − d/sqrt(d² + H²))) (docs/algorithms.md, Analytic reference cases)."""
    return math.pi * (1.0 - 0.5 * (1.0 - distance / math.hypot(distance, height)))


def wall_irradiance_derivative(distance, height):
    """dE/dd of wall_irradiance: (π/2) H² / (d² + H²)^(3/2)."""
    return 0.5 * math.pi * height ** 2 / (distance ** 2 + height ** 2) ** 1.5


def gather(tracer, origins, normals, m, n, rng, sky=lambda w: np.ones(w.shape[:-1] + (3,), np.float32)):
    """Strata of r records traced against `tracer`: (frames, local directions, radiance,
    hit distances).  Hits are black; misses see `sky(world directions)` (…, 3)."""
    r = len(origins)
    local = record_strata_directions(r, m, n, rng)
    frames = randomly_rotated_frames(np.asarray(normals, np.float32), rng)
    world = strata_to_world(local, frames)
    tri, t, _, _ = tracer.intersect(np.repeat(np.asarray(origins, np.float32), m * n, axis=0),
                                    world.reshape(-1, 3), np.float32(np.inf))
    hit = (tri >= 0).reshape(r, m, n)
    distances = np.where(hit, t.reshape(r, m, n), np.inf).astype(np.float32)
    radiance = np.where(hit[..., None], 0.0, sky(world)).astype(np.float32)
    return frames, local, radiance, distances


def test_strata_shape_fills_the_requested_rays_with_n_about_3m():
    for rays in (1, 2, 7, 100, 392, 500, 1000, 2048, 5000):
        m, n = strata_shape(rays)
        assert 1 <= m and 1 <= n and m * n <= rays and rays - m * n < m, rays
        if rays >= 500:
            assert 2.5 <= n / m <= 3.6, (rays, m, n)


def test_each_direction_lies_in_its_stratum():
    m, n = 5, 13
    d = record_strata_directions(7, m, n, np.random.default_rng(3))
    assert d.shape == (7, m, n, 3) and d.dtype == np.float32
    d = d.astype(np.float64)
    assert np.allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-6)
    u1 = 1.0 - d[..., 2] ** 2  # sin²θ = (j + ξ1)/M
    phi = np.mod(np.arctan2(d[..., 1], d[..., 0]), 2 * math.pi)
    j = np.arange(m)[None, :, None]
    k = np.arange(n)[None, None, :]
    assert np.all(u1 >= j / m - 1e-6) and np.all(u1 <= (j + 1) / m + 1e-6)
    assert np.all(phi >= 2 * math.pi * k / n - 1e-5) and np.all(phi <= 2 * math.pi * (k + 1) / n + 1e-5)


def test_uniform_sky_gives_pi_l_exactly_and_no_gradient():
    m, n = 12, 36
    local = record_strata_directions(3, m, n, np.random.default_rng(0))
    radiance = np.full((3, m, n, 3), 0.7, np.float32)
    misses = np.full((3, m, n), np.inf, np.float32)
    assert np.allclose(record_irradiance(radiance), math.pi * 0.7, rtol=1e-6)
    assert np.abs(translational_gradient_local(radiance, misses)).max() == 0.0
    raw = record_validity_radii(local, misses, "harmonic")
    assert np.all(np.isinf(raw))
    assert np.all(clamp_validity_radii(raw, 0.1, 1.0) == np.float32(1.0))  # all-miss → R_max


def test_half_space_blocked_is_exact_when_the_edge_follows_sector_boundaries():
    # Everything with ω_x > 0 dark: with N a multiple of 4 the dark set is exactly half the
    # sectors, each of projected solid angle π/(MN): E = π/2 with no noise.
    m, n = 8, 24
    local = record_strata_directions(4, m, n, np.random.default_rng(1))
    radiance = np.where(local[..., :1] > 0, 0.0, 1.0).repeat(3, -1).astype(np.float32)
    assert np.allclose(record_irradiance(radiance), math.pi / 2, rtol=1e-6)


def test_estimator_is_unbiased_beside_a_wall():
    # Floor point at distance d from a wall of height H: E = π(1 − ½(1 − d/√(d² + H²))).
    # 400 records of 12 × 36 rays; tolerance 4 standard errors of their mean.
    d, h = 0.7, 1.3
    rng = np.random.default_rng(7)
    with wall_tracer(d, h) as tracer:
        _, _, radiance, _ = gather(tracer, np.zeros((400, 3)), np.tile([0, 0, 1.0], (400, 1)), 12, 36, rng)
    e = record_irradiance(radiance)[:, 0].astype(np.float64)
    assert abs(e.mean() - wall_irradiance(d, h)) < 4 * e.std() / math.sqrt(len(e)) + 1e-6


# Křivánek's estimator puts an edge at the nearer of the two hit distances on either side
# of a stratum boundary: the hit below a wall's top edge is closer than the edge, by about
# one ring, so |∇t| comes out too large by a relative ≈ K/M.  Measured (100 records, M =
# 12…81, the bias halving as M doubles): K ≈ 1.1 for d = H, 3 for a low far wall, 4.9 for
# a tall near one (edge 11° from the zenith, where rings are widest in θ).
GRADIENT_BIAS_PER_RING = 6.0


@pytest.mark.parametrize("d, h", [(1.0, 1.0), (0.4, 2.0), (2.0, 0.5)])
def test_translational_gradient_matches_the_wall_derivative_and_finite_differences(d, h):
    """∇t E along x (towards the wall) against −dE/dd, analytic and by central differences
    of brute-force irradiance; its bias shrinks as 1/M.

    Tolerance: GRADIENT_BIAS_PER_RING/M of |∇t| for the estimator's bias plus 4 standard
    errors of the mean over the records.  The finite difference uses the same random
    numbers on both sides (common random numbers), so its noise is far smaller.
    """
    analytic = -wall_irradiance_derivative(d, h)
    records = 200
    normals = np.tile([0, 0, 1.0], (records, 1))
    errors = []
    with wall_tracer(d, h) as tracer:
        for m in (20, 40):
            frames, local, radiance, distances = gather(tracer, np.zeros((records, 3)), normals, m, 3 * m,
                                                        np.random.default_rng(11))
            gradient = gradients_to_world(translational_gradient_local(radiance, distances), frames)[:, :, 0]
            noise = 4 * gradient.std(axis=0) / math.sqrt(records)
            mean = gradient.mean(axis=0)
            assert abs(mean[0] - analytic) < GRADIENT_BIAS_PER_RING / m * abs(analytic) + noise[0], (m, mean, analytic)
            assert abs(mean[1]) < noise[1] + 1e-3 * abs(analytic) and mean[2] == pytest.approx(0.0, abs=1e-7)
            errors.append(mean[0] - analytic)
        # Same sign (too steep), and doubling M about halves the bias.
        assert errors[0] * errors[1] > 0 and 0.3 < errors[1] / errors[0] < 0.7, errors
        step = 0.02 * d
        brute = []
        for x in (-step, step):
            # Moving the point by x along +x is the wall at d − x; 1000 records of 25 × 80.
            _, _, rad, _ = gather(tracer, np.tile([x, 0.0, 0.0], (1000, 1)), np.tile([0, 0, 1.0], (1000, 1)),
                                  25, 80, np.random.default_rng(5))
            brute.append(record_irradiance(rad)[:, 0].astype(np.float64))
    per_record = (brute[1] - brute[0]) / (2 * step)
    finite_difference = per_record.mean()
    # Truncation O(step²) (< 0.1 % here) and 4 standard errors of the paired differences.
    fd_noise = 4 * per_record.std() / math.sqrt(len(per_record))
    assert abs(finite_difference - analytic) < 1e-3 * abs(analytic) + fd_noise
    assert abs(mean[0] - finite_difference) < GRADIENT_BIAS_PER_RING / 40 * abs(analytic) + noise[0] + fd_noise


def linear_sky(g, c=1.0):
    """Sky radiance L(ω) = c + g·ω (positive for c > |g|)."""
    g = np.asarray(g, np.float32)
    return lambda w: (c + w @ g)[..., None].repeat(3, -1).astype(np.float32)


def test_rotational_gradient_under_a_directional_sky_with_a_tilted_normal():
    """Under L = c + g·ω, E(n) = cπ + (2π/3) g·n, so ∇r E = (2π/3) n × g; and E at the
    normal rotated by ±δ about each tangent axis (brute force, common random numbers)
    differentiates to ∇r E along that axis.

    Tolerance: the estimator is unbiased but tan θ makes its variance large (logarithmic
    in the last ring's cos θ); 4 standard errors of the mean over the records."""
    g = np.array([0.5, -0.3, 0.2])
    normal = np.array([0.3, 0.2, 0.9])
    normal /= np.linalg.norm(normal)
    sky = linear_sky(g)
    m, n = strata_shape(1000)
    records = 2000
    nothing = Tracer(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), threads=1)
    frames, local, radiance, _ = gather(nothing, np.zeros((records, 3)), np.tile(normal, (records, 1)), m, n,
                                        np.random.default_rng(2), sky)
    gradient = gradients_to_world(rotational_gradient_local(local, radiance), frames)[:, :, 0].astype(np.float64)
    analytic = 2 * math.pi / 3 * np.cross(normal, g)
    error = 4 * gradient.std(axis=0) / math.sqrt(records)
    assert np.all(np.abs(gradient.mean(axis=0) - analytic) < error), (gradient.mean(axis=0), analytic, error)
    assert np.abs(gradient @ normal).max() < 1e-5  # no component along the normal
    e = record_irradiance(radiance)[:, 0].astype(np.float64)
    assert abs(e.mean() - (math.pi + 2 * math.pi / 3 * g @ normal)) < 4 * e.std() / math.sqrt(records) + 1e-6
    # Finite differences of brute-force irradiance about the two axes ⟂ normal.
    axis_a = np.cross(normal, [0.0, 0.0, 1.0])
    axis_a /= np.linalg.norm(axis_a)
    for axis in (axis_a, np.cross(normal, axis_a)):
        delta = 0.01
        brute = []
        for s in (-delta, delta):
            # Rodrigues: n rotated by s about the axis (⟂ n).
            turned = normal * math.cos(s) + np.cross(axis, normal) * math.sin(s)
            _, _, rad, _ = gather(nothing, np.zeros((records, 3)), np.tile(turned, (records, 1)), m, n,
                                  np.random.default_rng(9), sky)
            brute.append(record_irradiance(rad)[:, 0].astype(np.float64).mean())
        finite_difference = (brute[1] - brute[0]) / (2 * delta)
        assert finite_difference == pytest.approx(analytic @ axis, abs=1e-3)
        assert abs(gradient.mean(axis=0) @ axis - finite_difference) < error.max() + 1e-3


def test_first_order_extrapolation_beats_zeroth_order_beside_a_wall():
    # Records at d = 1 predict E at d = 0.9 and 1.1 better with ∇t than without.
    m, n = strata_shape(2000)
    with wall_tracer(1.0, 1.0) as tracer:
        frames, local, radiance, distances = gather(tracer, np.zeros((200, 3)), np.tile([0, 0, 1.0], (200, 1)),
                                                    m, n, np.random.default_rng(4))
    e = record_irradiance(radiance)[:, 0].mean()
    g = gradients_to_world(translational_gradient_local(radiance, distances), frames)[:, 0, 0].mean()
    for x in (-0.1, 0.1):
        truth = wall_irradiance(1.0 - x, 1.0)
        assert abs(e + g * x - truth) < 0.3 * abs(e - truth)


def test_radius_methods_on_known_distances():
    m, n = 4, 12
    local = record_strata_directions(1, m, n, np.random.default_rng(0))
    distances = np.full((1, m, n), np.inf, np.float32)
    distances[0, 0, :4] = [1.0, 2.0, 4.0, 4.0]
    assert record_validity_radii(local, distances, "harmonic")[0] == pytest.approx(4 / (1 + 0.5 + 0.25 + 0.25))
    assert record_validity_radii(local, distances, "mean")[0] == pytest.approx(11 / 4)
    assert record_validity_radii(local, distances, "minimum")[0] == pytest.approx(1.0)
    with pytest.raises(ValueError):
        record_validity_radii(local, distances, "median")


def test_radius_methods_equal_a_numpy_transcription_on_random_distances():
    rng = np.random.default_rng(13)
    local = record_strata_directions(50, 6, 18, rng)
    d = rng.uniform(0.01, 4.0, (50, 6, 18))
    d[rng.random(d.shape) < 0.5] = np.inf
    d[:3] = np.inf  # all-miss records
    d = d.astype(np.float32)
    hit = np.isfinite(d).reshape(50, -1)
    flat = d.reshape(50, -1).astype(np.float64)
    high = local.reshape(50, -1, 3)[..., 2] > math.sin(math.radians(MIN_RADIUS_ELEVATION_DEGREES))
    with np.errstate(divide="ignore", invalid="ignore"):
        expected = {
            "harmonic": hit.sum(1) / np.where(hit, 1.0 / flat, 0.0).sum(1),
            "mean": np.where(hit, flat, 0.0).sum(1) / hit.sum(1),
            "minimum": np.where(hit & high, flat, np.inf).min(1),
        }
    for method, radii in expected.items():
        radii = np.where(np.isnan(radii), np.inf, radii)
        got = record_validity_radii(local, d, method)
        assert np.all(np.isinf(got[:3])) and np.allclose(got, radii, rtol=1e-6), method


def test_minimum_radius_ignores_rays_within_10_degrees_of_the_tangent_plane():
    # One hit at elevation 10° ± 0.1°: counted just above, ignored just below.
    for elevation, counted in ((MIN_RADIUS_ELEVATION_DEGREES + 0.1, True),
                               (MIN_RADIUS_ELEVATION_DEGREES - 0.1, False)):
        local = np.zeros((1, 1, 2, 3), np.float32)
        e = math.radians(elevation)
        local[0, 0, 0] = [math.cos(e), 0.0, math.sin(e)]
        local[0, 0, 1] = [0.0, 0.0, 1.0]
        distances = np.array([[[0.5, np.inf]]], np.float32)
        raw = record_validity_radii(local, distances, "minimum")[0]
        assert (raw == np.float32(0.5)) == counted and (np.isinf(raw)) != counted, elevation


def test_gradient_guards():
    g = np.zeros((2, 3, 3), np.float32)
    g[:, 0] = 10.0
    e = np.ones((2, 3), np.float32)
    raw = np.array([0.01, 0.5], np.float32)  # record 0 raised to R_min = 0.1
    radii = clamp_validity_radii(raw, 0.1, 1.0)
    distances = np.array([[[0.02, np.inf]], [[0.5, 0.7]]], np.float32)
    guarded = guard_translational_gradients(g, e, raw, radii, 0.1, distances, "radiance")
    assert np.allclose(np.linalg.norm(guarded[0], axis=0) * radii[0], e[0])  # |∇t|·R = E
    assert np.array_equal(guarded[1], g[1])  # not raised: untouched
    guarded = guard_translational_gradients(g, e, raw, radii, 0.1, distances, "mitsuba")
    assert np.allclose(guarded[0], g[0] * 0.2) and np.array_equal(guarded[1], g[1])  # min(1, d_min/R_min)
    assert np.array_equal(guard_translational_gradients(g, e, raw, radii, 0.1, distances, "none"), g)


def test_neighbour_clamping_holds_for_every_pair_and_is_the_tightest_such_radius():
    rng = np.random.default_rng(8)
    positions = rng.random((1500, 3)) * [7.0, 7.0, 0.5]
    radii = rng.uniform(0.05, 1.5, 1500) ** 2
    clamped = clamp_radii_to_neighbours(positions, radii).astype(np.float64)
    distance = np.linalg.norm(positions[:, None] - positions[None], axis=-1)
    expected = (radii[None, :] + distance).min(axis=1)  # includes j = i: R_i itself
    assert np.allclose(clamped, expected, rtol=1e-6)
    assert np.all(clamped[:, None] <= clamped[None, :] + distance + 1e-5)
    assert np.all(clamped <= radii + 1e-6) and (clamped < radii - 1e-6).any()


def test_records_from_strata_carries_world_gradients_and_radii():
    m, n = strata_shape(500)
    with wall_tracer(1.0, 1.0) as tracer:
        frames, local, radiance, distances = gather(tracer, np.zeros((5, 3)), np.tile([0, 0, 1.0], (5, 1)), m, n,
                                                    np.random.default_rng(0))
    records, radii = records_from_strata(np.zeros((5, 3)), frames, local, radiance, distances, 0.1, 1.0)
    assert len(records) == 5 and records.translational_gradients.shape == (5, 3, 3)
    assert np.all((radii >= 0.1) & (radii <= 1.0))
    assert np.all(records.translational_gradients[:, 0, 0] < 0)  # darker towards the wall
    assert np.allclose(records.normals, [0, 0, 1])


# NumPy transcriptions of the two gradient formulas, term by term (the first version of
# core.irradiance_records), as references for its compiled kernels.
def numpy_rotational_gradient(local_directions, radiance):
    r, m, n = radiance.shape[:3]
    d = local_directions.astype(np.float64)
    # cos θ > 0 for every stratum except at ξ1 → 1 in the last ring; the floor only stops a
    # division by zero there.
    inv_cos = 1.0 / np.maximum(d[..., 2], 1e-9)
    axis = np.stack([-d[..., 1] * inv_cos, d[..., 0] * inv_cos], axis=-1)  # (r, M, N, 2)
    g = np.einsum("rmna,rmnc->rac", axis, radiance.astype(np.float64))
    out = np.zeros((r, 3, radiance.shape[-1]), np.float32)
    out[:, :2] = g * (math.pi / (m * n))
    return out


def numpy_translational_gradient(radiance, hit_distances):
    r, m, n = radiance.shape[:3]
    L = radiance.astype(np.float64)
    d = hit_distances.astype(np.float64)
    j = np.arange(m, dtype=np.float64)
    k = np.arange(n, dtype=np.float64)
    out = np.zeros((r, 3, L.shape[-1]), np.float64)
    if m > 1:
        # Ring boundaries θ_j− between ring j − 1 and ring j, j ≥ 1.
        jb = j[1:]
        ring_coefficient = (2.0 * math.pi / n) * (1.0 - jb / m) * np.sqrt(jb / m)  # (M−1,)
        closest = np.minimum(d[:, 1:], d[:, :-1])  # (r, M−1, N)
        with np.errstate(divide="ignore"):
            inv = 1.0 / closest
        step = (L[:, 1:] - L[:, :-1]) * (ring_coefficient[None, :, None] * inv)[..., None]
        per_sector = step.sum(axis=1)  # (r, N, 3)
        phi_centre = 2.0 * math.pi * (k + 0.5) / n
        u = np.stack([np.cos(phi_centre), np.sin(phi_centre)], axis=-1)  # (N, 2)
        out[:, :2] += np.einsum("ka,rkc->rac", u, per_sector)
    if n > 1:
        sin_mid = np.sqrt((j + 0.5) / m)
        cos_mid = np.sqrt(1.0 - (j + 0.5) / m)
        cos_lo = np.sqrt(1.0 - j / m)
        cos_hi = np.sqrt(np.maximum(0.0, 1.0 - (j + 1.0) / m))
        sector_coefficient = cos_mid * (cos_lo - cos_hi) / sin_mid  # (M,)
        closest = np.minimum(d, np.roll(d, 1, axis=2))  # (r, M, N): sector k and k − 1
        with np.errstate(divide="ignore"):
            inv = 1.0 / closest
        step = (L - np.roll(L, 1, axis=2)) * (sector_coefficient[None, :, None] * inv)[..., None]
        per_boundary = step.sum(axis=1)  # (r, N, 3)
        phi_boundary = 2.0 * math.pi * k / n + 0.5 * math.pi
        v = np.stack([np.cos(phi_boundary), np.sin(phi_boundary)], axis=-1)
        out[:, :2] += np.einsum("ka,rkc->rac", v, per_boundary)
    return out.astype(np.float32)


def test_compiled_gradients_equal_the_numpy_transcription():
    rng = np.random.default_rng(12)
    m, n = 7, 20
    local = record_strata_directions(30, m, n, rng)
    radiance = rng.random((30, m, n, 3), dtype=np.float32)
    distances = rng.uniform(0.01, 3.0, (30, m, n)).astype(np.float32)
    distances[rng.random((30, m, n)) < 0.3] = np.inf
    for got, expected in ((rotational_gradient_local(local, radiance), numpy_rotational_gradient(local, radiance)),
                          (translational_gradient_local(radiance, distances),
                           numpy_translational_gradient(radiance, distances))):
        assert got.shape == expected.shape == (30, 3, 3)
        # Same terms, summed in another order: float32 rounding of the result.
        assert np.allclose(got, expected, rtol=1e-5, atol=1e-5 * np.abs(expected).max())
    one_channel = translational_gradient_local(radiance[..., :1], distances)  # AO: C = 1
    assert one_channel.shape == (30, 3, 1) and np.allclose(one_channel[..., 0],
                                                           numpy_translational_gradient(radiance, distances)[..., 0],
                                                           rtol=1e-5, atol=1e-5)
    # The cache asks for all three sums of a record in one pass: each as asked alone,
    # for every channel count a record can carry.
    for channels in (1, 2, 3):
        part = radiance[..., :channels]
        together = record_sums(part, local, distances)
        alone = (record_irradiance(part), rotational_gradient_local(local, part),
                 translational_gradient_local(part, distances))
        here = record_sums(part, local, distances, parallel=False)  # on a pool's thread
        for got, on_this_thread, expected in zip(together, here, alone, strict=True):
            assert got.shape == expected.shape and got.shape[-1] == channels
            np.testing.assert_array_equal(got, expected)
            np.testing.assert_array_equal(on_this_thread, expected)
        assert np.allclose(together[2], numpy_translational_gradient(radiance, distances)[..., :channels], rtol=1e-5,
                           atol=1e-5 * np.abs(together[2]).max())
    with pytest.raises(ValueError, match="1 to 3 channels"):
        record_sums(np.zeros((1, m, n, 4), np.float32))


def test_neighbour_clamp_of_added_records_equals_clamping_all_again():
    from gibake.core import irradiance_records as ir

    rng = np.random.default_rng(5)
    positions = rng.random((3000, 3)) * [4.0, 4.0, 0.01]
    radii = np.exp(rng.normal(-2.5, 1.0, 3000))
    whole = ir.clamp_radii_to_neighbours(positions, radii)
    for first in (1, 700, 2999):
        # Grid or all pairs: both paths, as the pair count decides.
        for all_pairs in (0, 1 << 40):
            saved = ir.CLAMP_ALL_PAIRS
            ir.CLAMP_ALL_PAIRS = all_pairs
            try:
                earlier = ir.clamp_radii_to_neighbours(positions[:first], radii[:first])
                added = ir.clamp_added_radii_to_neighbours(positions, radii, earlier, first)
            finally:
                ir.CLAMP_ALL_PAIRS = saved
            assert np.array_equal(added, whole)
    assert np.all(whole <= radii.astype(np.float32))
