"""Sampling routines: distributions and stratification properties (after pbrt-v4's tests)."""

import math

import numpy as np

from gibake.core.sampling import (
    cosine_hemisphere_pdf, draw_light_sample_sets, footprint_jitter_pool, light_sample_pool, orthonormal_basis,
    owen_scrambled_sobol_2d, randomly_rotated_frames, sample_cosine_hemisphere, sobol_cosine_hemisphere_local,
    stratified_light_uniforms, stratum_counts, stratified_cosine_hemisphere_local,
)


def _is_02_net(pts, log2):
    """Every box of 2^k × 2^(log2 − k) holds one of the 2^log2 points (n, 2)."""
    for k in range(log2 + 1):
        nx, ny = 2 ** k, 2 ** (log2 - k)
        cells = (np.floor(pts[:, 0] * nx) * ny + np.floor(pts[:, 1] * ny)).astype(int)
        if not np.array_equal(np.sort(cells), np.arange(2 ** log2)):
            return False
    return True


def test_owen_sobol_is_a_02_net_for_every_scramble():
    points = owen_scrambled_sobol_2d(64, np.arange(5, dtype=np.uint32))
    assert all(_is_02_net(pts, 6) for pts in points)
    assert not np.allclose(points[0], points[1])  # different scrambles


def test_light_samples_keep_the_net_per_texel_and_are_uniform_over_texels():
    rng = np.random.default_rng(4)
    pool = light_sample_pool(64, rng)
    choice, shift = draw_light_sample_sets(2000, rng)
    u = stratified_light_uniforms(pool, choice, shift, 0, 64).reshape(2000, 64, 2)
    assert u.min() >= 0.0 and u.max() < 1.0
    # The digital shift keeps each texel's set a (0, 6, 2)-net, and so do its halves'
    # (0, 5, 2)-nets (adaptive sampling's windows), while the sets differ by texel.
    assert all(_is_02_net(u[t], 6) and _is_02_net(u[t, 32:], 5) for t in range(50))
    assert not np.allclose(u[0], u[1])
    # The same point of every texel's set is uniform: its first coordinate's histogram
    # over 2000 texels matches 1/10 per bin within 5 σ.
    counts, _ = np.histogram(u[:, 7, 0], bins=10, range=(0, 1))
    assert np.all(np.abs(counts - 200) < 5 * math.sqrt(200 * 0.9))
    # A window's points are those of the whole set.
    assert np.array_equal(stratified_light_uniforms(pool, choice[:3], shift[:3], 16, 48).reshape(3, 32, 2),
                          u[:3, 16:48])


def test_cosine_directions_follow_the_cosine_pdf():
    rng = np.random.default_rng(0)
    dirs = sobol_cosine_hemisphere_local(64, 256, rng).reshape(-1, 3)
    assert np.allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-6) and dirs[:, 2].min() >= 0
    # Histogram of cos θ against the pdf: P(cos θ ≤ c) = c² for cosine-weighted directions.
    counts, edges = np.histogram(dirs[:, 2], bins=16, range=(0, 1))
    expected = len(dirs) * np.diff(edges ** 2)
    chi2 = np.sum((counts - expected) ** 2 / expected)
    assert chi2 < 40  # 15 degrees of freedom: p < 1e-3 above 37.7
    assert abs(cosine_hemisphere_pdf(np.array([1.0]))[0] - 1 / math.pi) < 1e-12


def test_stratified_grid_has_one_sample_per_stratum():
    m, n, extra = stratum_counts(128)
    assert (m, n, extra) == (8, 16, 0)
    rng = np.random.default_rng(1)
    local = stratified_cosine_hemisphere_local(3, 128, rng)
    u1 = 1.0 - local[..., 2] ** 2  # invert cos θ = sqrt(1 − u1)
    j = np.floor(u1 * m).astype(int)
    assert np.all(np.bincount(j[0], minlength=m) == n)
    assert stratum_counts(100)[0] * stratum_counts(100)[1] + stratum_counts(100)[2] == 100


def test_rotated_frames_are_orthonormal_and_keep_the_normal():
    rng = np.random.default_rng(2)
    normals = rng.normal(size=(500, 3)).astype(np.float32)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    frames = randomly_rotated_frames(normals, rng)
    gram = np.einsum("nij,nkj->nik", frames, frames)
    assert np.allclose(gram, np.eye(3), atol=1e-5)
    assert np.allclose(frames[:, 2], normals)
    t, b = orthonormal_basis(np.array([[0, 0, -1.0]], np.float32))
    assert np.allclose(np.cross(t, b), [[0, 0, -1]], atol=1e-6)


def test_footprint_jitter_is_a_latin_hypercube_in_the_footprint():
    rng = np.random.default_rng(3)
    pool = footprint_jitter_pool(32, rng, width=0.5)
    assert pool.min() >= -0.25 and pool.max() < 0.25
    for pattern in pool[:8]:
        for axis in range(2):
            strata = np.floor((pattern[:, axis] + 0.25) / 0.5 * 32).astype(int)
            assert np.array_equal(np.sort(strata), np.arange(32))


def test_sample_cosine_hemisphere_maps_the_unit_square():
    d = sample_cosine_hemisphere(np.array([0.0, 1.0 - 1e-9]), np.array([0.0, 0.25]))
    assert np.allclose(d[0], [0, 0, 1]) and abs(d[1, 2]) < 1e-4
