"""Hemisphere sampling: stratified cosine-weighted directions and their pdf.

Paired names after pbrt-v4: `sample_cosine_hemisphere` / `cosine_hemisphere_pdf`.
Directions are generated in a local frame (z = normal) and turned to world space with an
orthonormal basis built from the normal (Duff et al. 2017, branchless and continuous enough
for sampling).
"""

import functools
import math

import numpy as np


def sample_cosine_hemisphere(u1, u2):
    """Map uniform numbers to cosine-distributed local directions (z up).

    u1, u2: (...,) float arrays in [0, 1).  Returns (..., 3) float32 unit vectors with
    z = cos θ = sqrt(1 − u1), so pdf(ω) = cos θ / π (docs/algorithms.md, Cosine-weighted
    directions).
    """
    cos_theta = np.sqrt(np.maximum(0.0, 1.0 - u1))
    sin_theta = np.sqrt(np.maximum(0.0, u1))
    phi = (2.0 * math.pi) * u2
    return np.stack(
        [sin_theta * np.cos(phi), sin_theta * np.sin(phi), cos_theta], axis=-1
    ).astype(np.float32)


def cosine_hemisphere_pdf(cos_theta):
    """Solid-angle pdf of `sample_cosine_hemisphere`: cos θ / π, 0 below the horizon."""
    return np.maximum(cos_theta, 0.0) / math.pi


def stratum_counts(samples: int):
    """Split `samples` rays into M (θ) × N (φ) strata with N ≈ 2M (docs/algorithms.md,
    Stratified directions).

    Returns (M, N, extra): M·N stratified rays plus `extra` unstratified ones, so the total
    is exactly `samples` and the estimator stays unbiased for any sample count.
    """
    samples = int(samples)
    m = max(1, int(math.sqrt(samples / 2.0)))
    n = max(1, samples // m)
    return m, n, samples - m * n


def stratified_cosine_hemisphere_local(count: int, samples: int, rng):
    """Stratified cosine-weighted directions for `count` points, `samples` each.

    Stratum (j, k) of an M×N grid: θ = acos sqrt(1 − (j + ξ1)/M), φ = 2π (k + ξ2)/N, which is
    the cosine map applied to jittered grid cells; fresh ξ per point and stratum.
    Returns (count, samples, 3) float32 local directions (z = normal).
    """
    m, n, extra = stratum_counts(samples)
    j = np.repeat(np.arange(m), n)
    k = np.tile(np.arange(n), m)
    xi = rng.random((count, m * n, 2), dtype=np.float32)
    u1 = (j + xi[..., 0]) / m
    u2 = (k + xi[..., 1]) / n
    if extra:
        free = rng.random((count, extra, 2), dtype=np.float32)
        u1 = np.concatenate([u1, free[..., 0]], axis=1)
        u2 = np.concatenate([u2, free[..., 1]], axis=1)
    return sample_cosine_hemisphere(u1, u2)


def orthonormal_basis(normals):
    """Tangent frames for unit normals (Duff et al., "Building an Orthonormal Basis, Revisited").

    normals: (n, 3) float32 unit vectors.  Returns tangents, bitangents: (n, 3) float32, with
    (tangent, bitangent, normal) right-handed.
    """
    nx, ny, nz = normals[:, 0], normals[:, 1], normals[:, 2]
    sign = np.where(nz >= 0.0, 1.0, -1.0).astype(np.float32)
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    tangents = np.stack([1.0 + sign * nx * nx * a, sign * b, -sign * nx], axis=-1)
    bitangents = np.stack([b, sign + ny * ny * a, -ny], axis=-1)
    return tangents.astype(np.float32), bitangents.astype(np.float32)


def randomly_rotated_frames(normals, rng, return_rotations=False):
    """Per-point frames (tangent', bitangent', normal), turned about the normal by a uniform
    random angle.

    Rotating the frame instead of the directions costs per point, not per ray: a shared
    local direction set seen through a randomly rotated frame is, for that point, a fresh
    uniformly rotated stratified set, so each point's estimate stays unbiased.
    normals: (n, 3) float32 unit.  Returns (n, 3, 3) float32 whose rows are the axes, so
    that world = local @ frame (and, with return_rotations, the (n, 2) float32 cos and
    sin of each turn).
    """
    tangents, bitangents = orthonormal_basis(normals)
    angle = rng.random(len(normals), dtype=np.float32) * np.float32(2.0 * math.pi)
    c = np.cos(angle)[:, None]
    s = np.sin(angle)[:, None]
    frames = np.empty((len(normals), 3, 3), dtype=np.float32)
    frames[:, 0] = c * tangents + s * bitangents
    frames[:, 1] = c * bitangents - s * tangents
    frames[:, 2] = normals
    if return_rotations:
        return frames, np.concatenate([c, s], axis=1)
    return frames


# Distinct direction sets and jitter patterns per object; each texel draws one of each at
# random, so neighbouring texels never share a pattern (which would show as structured
# noise).
DIRECTION_POOL_SIZE = 32


def footprint_jitter_pool(samples: int, rng, width: float = 1.0):
    """(8 · DIRECTION_POOL_SIZE, samples, 2) float32 offsets in [−width/2, width/2)².

    Each pattern is a Latin hypercube (every x and every y stratum of 1/samples holds one
    offset, paired by a random permutation), so footprint noise falls like stratified
    noise; the eight symmetries of the square (swap the axes, flip either) give 8× as many
    distinct patterns for the random numbers of one.  The pairing with direction strata is
    random too, so positions and directions stay uncorrelated.
    """
    xi = rng.random((DIRECTION_POOL_SIZE, samples, 2), dtype=np.float32)
    order = np.argsort(rng.random((DIRECTION_POOL_SIZE, samples, 2)), axis=1).astype(np.float32)
    pool = ((order + xi) / np.float32(samples) - np.float32(0.5)) * np.float32(width)
    flips = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=np.float32)[:, None, None, :]
    return np.concatenate([pool * flips, pool[..., ::-1] * flips]).reshape(-1, samples, 2)


def _reverse_bits(x):
    """Reverse the 32 bits of each uint32."""
    x = ((x >> np.uint32(1)) & np.uint32(0x55555555)) | ((x & np.uint32(0x55555555)) << np.uint32(1))
    x = ((x >> np.uint32(2)) & np.uint32(0x33333333)) | ((x & np.uint32(0x33333333)) << np.uint32(2))
    x = ((x >> np.uint32(4)) & np.uint32(0x0F0F0F0F)) | ((x & np.uint32(0x0F0F0F0F)) << np.uint32(4))
    x = ((x >> np.uint32(8)) & np.uint32(0x00FF00FF)) | ((x & np.uint32(0x00FF00FF)) << np.uint32(8))
    return (x >> np.uint32(16)) | (x << np.uint32(16))


def _nested_uniform_scramble(x, seed):
    """Owen scrambling by hashing (Burley 2020, "Practical Hash-based Owen Scrambling",
    with the Laine–Karras permutation), applied to the bit-reversed value."""
    with np.errstate(over="ignore"):
        x = _reverse_bits(x)
        x = x + np.asarray(seed, dtype=np.uint32)
        x ^= x * np.uint32(0x6C50B47C)
        x ^= x * np.uint32(0xB82F1E52)
        x ^= x * np.uint32(0xC7AFE638)
        x ^= x * np.uint32(0x8D22F6E6)
        return _reverse_bits(x)


@functools.lru_cache(maxsize=16)
def _sobol_2d_bits(count: int):
    """The unscrambled 32-bit integers of the first `count` 2-D Sobol points: (first,
    second) (count,) uint32, read-only.  Built once per count: every pass of a bake draws
    its direction sets from the same counts, and the 32-step loop costs more than the
    scrambling at 16 rays per texel."""
    index = np.arange(count, dtype=np.uint32)
    first = _reverse_bits(index)  # van der Corput
    second = np.zeros(count, dtype=np.uint32)
    direction = np.uint32(1 << 31)
    for bit in range(32):
        mask = (index >> np.uint32(bit)) & np.uint32(1)
        second ^= np.where(mask == 1, direction, np.uint32(0))
        direction = direction ^ (direction >> np.uint32(1))
    first.flags.writeable = False
    second.flags.writeable = False
    return first, second


# Bits kept of a scrambled Sobol coordinate: as many as a float32 in [0, 1) holds exactly.
SOBOL_BITS = 24


def owen_scrambled_sobol_2d_bits(count: int, seeds):
    """owen_scrambled_sobol_2d's points as SOBOL_BITS-bit integers: (p, count, 2) uint32."""
    first, second = _sobol_2d_bits(int(count))
    seeds = np.asarray(seeds, dtype=np.uint64)
    out = np.empty((len(seeds), count, 2), dtype=np.uint32)
    for dim, bits in enumerate((first, second)):
        # One scramble seed per set and dimension (a golden-ratio hash of both).
        dim_seeds = (((seeds * 2 + dim) * 0x9E3779B9) & 0xFFFFFFFF).astype(np.uint32)[:, None]
        scrambled = _nested_uniform_scramble(np.broadcast_to(bits, (len(seeds), count)).copy(), dim_seeds)
        out[:, :, dim] = scrambled >> np.uint32(32 - SOBOL_BITS)
    return out


def owen_scrambled_sobol_2d(count: int, seeds):
    """The first `count` points of the 2-D Sobol sequence, Owen-scrambled once per seed.

    seeds: (p,) uint32, one independent scramble each.  Returns (p, count, 2) float32 in
    [0, 1).  Sobol's first two dimensions form a (0, 2)-sequence: every elementary interval
    (1 × count, 2 × count/2, ..., count × 1 boxes) holds one point, which beats an M × N
    jittered grid on visibility edges; Owen scrambling keeps that and makes each set an
    unbiased random sample.
    """
    bits = owen_scrambled_sobol_2d_bits(count, seeds)
    return bits.astype(np.float32) * np.float32(1.0 / (1 << SOBOL_BITS))


def sobol_cosine_hemisphere_local(count: int, samples: int, rng):
    """`count` sets of `samples` cosine-weighted local directions from Owen-scrambled Sobol
    points (see owen_scrambled_sobol_2d).  Returns (count, samples, 3) float32."""
    seeds = rng.integers(0, 2**32, count, dtype=np.uint64).astype(np.uint32)
    points = owen_scrambled_sobol_2d(samples, seeds)
    return sample_cosine_hemisphere(points[..., 0], points[..., 1])


def light_sample_pool(samples: int, rng):
    """(DIRECTION_POOL_SIZE, samples, 2) uint32: Owen-scrambled 2-D Sobol sets as
    SOBOL_BITS-bit integers (a digital shift of them stays on that grid), from which each
    texel's light samples are drawn (stratified_light_uniforms)."""
    seeds = rng.integers(0, 2**32, DIRECTION_POOL_SIZE, dtype=np.uint64).astype(np.uint32)
    return owen_scrambled_sobol_2d_bits(samples, seeds)


def draw_light_sample_sets(count: int, rng):
    """Each of `count` texels' pick of a light_sample_pool set and its digital shift:
    (choice (count,) int64, shift (count, 2) uint32)."""
    choice = rng.integers(0, DIRECTION_POOL_SIZE, count)
    shift = rng.integers(0, 1 << SOBOL_BITS, (count, 2), dtype=np.uint64).astype(np.uint32)
    return choice, shift


def stratified_light_uniforms(pool, choice, shift, first: int, stop: int):
    """(m · (stop − first), 2) float64 uniforms in [0, 1): points [first, stop) of m texels'
    sets, texel by texel.

    pool: light_sample_pool; choice (m,) int, shift (m, 2) uint32: draw_light_sample_sets.
    XOR with a uniform random shift (a digital shift) keeps every elementary interval of
    an Owen-scrambled Sobol set holding one point, and makes each point uniform on its own,
    so a texel's light samples are stratified over the light and its estimate unbiased
    (docs/algorithms.md, Stratified light samples).
    """
    bits = pool[choice, first:stop] ^ shift[:, None, :]
    return bits.reshape(-1, 2).astype(np.float64) * (1.0 / (1 << SOBOL_BITS))


def sample_discrete(cdf, probabilities, u):
    """Rows picked with `probabilities` (k,) (cdf (k,) their running sum) by uniforms u
    (m,): (rows (m,) int64, where each u lies within its row's step of the CDF (m,)
    float64 in [0, 1)).  The second is uniform and independent of the pick, so one
    stratified number can both pick a row and place a point in it."""
    u = np.asarray(u, dtype=np.float64)
    rows = np.minimum(np.searchsorted(cdf, u, side="right"), len(cdf) - 1)
    below = np.where(rows > 0, cdf[np.maximum(rows - 1, 0)], 0.0)
    across = np.clip((u - below) / np.maximum(probabilities[rows], 1e-300), 0.0, 1.0 - 1e-12)
    return rows, across


def sample_cosine_directions(normals, rng):
    """One cosine-distributed direction about each of (m, 3) float unit normals (frames by
    orthonormal_basis).  Returns (directions (m, 3) float32, local (m, 3) float32 with
    local z = cos θ, so pdf = local z / π)."""
    count = len(normals)
    local = sample_cosine_hemisphere(rng.random(count), rng.random(count))
    normals = np.asarray(normals)
    t, b = orthonormal_basis(normals.astype(np.float32))
    directions = (local[:, 0:1] * t + local[:, 1:2] * b + local[:, 2:3] * normals).astype(np.float32)
    return directions, local
