"""Irradiance cache weights and first-order interpolation (docs/algorithms.md, Irradiance
caching).

The weight, after Tabellion & Lamorlette 2004:

    w_i(p) = 1 − κ · max( |p − p_i| / R_w,i ,  sqrt(1 − n·n_i) / sqrt(1 − cos 10°) )

with the weight radius R_w,i = clamp(RADIUS_SCALE · R_i, R_min, R_max) of the validity
radius R_i.  Record i is rejected (weight 0) when p lies behind it,
(p − p_i)·(n + n_i)/2 < −ε, or when n·n_i ≤ 0.  Over S(p) = {i : w_i > 0}

    E(p) = Σ w_i E_i(p) / Σ w_i,   E_i(p) = max(0, E_i + (n_i × n)·∇r E_i + (p − p_i)·∇t E_i).

The per-record kernel `record_contribution` is shared by every lookup structure (the
brute-force reference here, core.irradiance_octree, core.irradiance_grid), and each sums
the records of S(p) in ascending record index, so all of them return bit-identical results.
"""

import math

import numpy as np
from numba import njit, prange

from .parallel_kernels import one_at_a_time

# Distance-term scale of the textbook weight, which divides |p − p_i| by 2 R_i (other
# implementations use R_i/2 or 0.8 R_i: docs/algorithms.md, Irradiance caching).  It is
# only record_weight_radii's default: the irradiance cache passes the scale it was measured
# best with (core.irradiance_cache.WEIGHT_RADIUS_SCALE).
RADIUS_SCALE = 2.0

# The normal term reaches 1 (w = 0 at κ = 1) at this angle between n and n_i.
MAX_NORMAL_ANGLE_DEGREES = 10.0
NORMAL_TERM_SCALE = 1.0 / math.sqrt(1.0 - math.cos(math.radians(MAX_NORMAL_ANGLE_DEGREES)))

# Behind test tolerance as a fraction of R_min (the texel-footprint scale): a point on the
# same plane as the record but offset by float rounding or by the texel's ray offset must
# not count as behind, and the tolerance must shrink and grow with the scene (Radiance uses
# R_min·aa + 0.001; Mitsuba a fixed 0.05, which breaks at small scales).
BEHIND_TOLERANCE_FRACTION = 0.05


def record_weight_radii(validity_radii, min_radius, max_radius, radius_scale=RADIUS_SCALE):
    """R_w = clamp(radius_scale · R, R_min, R_max).  validity_radii: (r,); min_radius,
    max_radius: scalars or (r,).  Returns (r,) float32."""
    scaled = np.asarray(validity_radii, np.float64) * radius_scale
    return np.minimum(np.maximum(scaled, min_radius), max_radius).astype(np.float32)


def influence_radii(weight_radii, kappa):
    """Distance from p_i at which the distance term alone drives w_i to 0: R_w/κ.
    weight_radii: (r,).  Returns (r,) float32.  κ > 0."""
    if not kappa > 0:
        raise ValueError(f"kappa must be > 0, got {kappa}")
    return (np.asarray(weight_radii, np.float64) / kappa).astype(np.float32)


def behind_epsilons(min_radius):
    """ε of the behind test for query points with texel scale R_min: (q,) or scalar."""
    return (np.asarray(min_radius, np.float64) * BEHIND_TOLERANCE_FRACTION).astype(np.float32)


@njit(nogil=True, cache=True, inline="always")
def record_weight(i, px, py, pz, nx, ny, nz, epsilon, kappa, positions, normals, weight_radii):
    """w_i(p) for one record i and query (p, n); ≤ 0 means i ∉ S(p)."""
    mx, my, mz = normals[i, 0], normals[i, 1], normals[i, 2]
    cosine = nx * mx + ny * my + nz * mz
    if cosine <= 0.0:
        return 0.0
    dx = px - positions[i, 0]
    dy = py - positions[i, 1]
    dz = pz - positions[i, 2]
    if dx * (nx + mx) + dy * (ny + my) + dz * (nz + mz) < -2.0 * epsilon:
        return 0.0
    distance_term = math.sqrt(dx * dx + dy * dy + dz * dz) / weight_radii[i]
    normal_term = math.sqrt(max(0.0, 1.0 - cosine)) * NORMAL_TERM_SCALE
    return 1.0 - kappa * max(distance_term, normal_term)


@njit(nogil=True, cache=True, inline="always")
def record_contribution(i, px, py, pz, nx, ny, nz, use_gradients, positions, normals, irradiance,
                        rotational, translational, out):
    """E_i(p) into out (3,) float64: E_i + (n_i × n)·∇r E_i + (p − p_i)·∇t E_i, each ≥ 0."""
    for c in range(3):
        out[c] = irradiance[i, c]
    if use_gradients:
        mx, my, mz = normals[i, 0], normals[i, 1], normals[i, 2]
        ax = my * nz - mz * ny
        ay = mz * nx - mx * nz
        az = mx * ny - my * nx
        dx = px - positions[i, 0]
        dy = py - positions[i, 1]
        dz = pz - positions[i, 2]
        for c in range(3):
            value = (out[c]
                     + ax * rotational[i, 0, c] + ay * rotational[i, 1, c] + az * rotational[i, 2, c]
                     + dx * translational[i, 0, c] + dy * translational[i, 1, c] + dz * translational[i, 2, c])
            out[c] = max(0.0, value)


@njit(nogil=True, cache=True, inline="always")
def sort_by_index(ids, weights, count):
    """Insertion sort of ids[:count] (and weights alongside) by id: S(p) is small (tens)."""
    for a in range(1, count):
        key = ids[a]
        w = weights[a]
        b = a - 1
        while b >= 0 and ids[b] > key:
            ids[b + 1] = ids[b]
            weights[b + 1] = weights[b]
            b -= 1
        ids[b + 1] = key
        weights[b + 1] = w


@njit(nogil=True, cache=True, inline="always")
def accumulate(q, ids, weights, count, px, py, pz, nx, ny, nz, use_gradients, positions, normals, irradiance,
               rotational, translational, scratch, out_irradiance, out_weight_sums, out_counts):
    """Σ w_i E_i(p) / Σ w_i over ids[:count] (ascending), written to row q of the outputs."""
    total_w = 0.0
    e0 = 0.0
    e1 = 0.0
    e2 = 0.0
    for a in range(count):
        record_contribution(ids[a], px, py, pz, nx, ny, nz, use_gradients, positions, normals, irradiance,
                            rotational, translational, scratch)
        w = weights[a]
        total_w += w
        e0 += w * scratch[0]
        e1 += w * scratch[1]
        e2 += w * scratch[2]
    if total_w > 0.0:
        out_irradiance[q, 0] = e0 / total_w
        out_irradiance[q, 1] = e1 / total_w
        out_irradiance[q, 2] = e2 / total_w
    else:
        out_irradiance[q, 0] = 0.0
        out_irradiance[q, 1] = 0.0
        out_irradiance[q, 2] = 0.0
    out_weight_sums[q] = total_w
    out_counts[q] = count


@one_at_a_time
@njit(parallel=True, cache=True)
def _interpolate_brute_force(points, query_normals, epsilons, kappa, use_gradients, positions, normals, irradiance,
                             rotational, translational, weight_radii, out_irradiance, out_weight_sums, out_counts):
    q_count = points.shape[0]
    r_count = positions.shape[0]
    for q in prange(q_count):
        ids = np.empty(max(r_count, 1), np.int64)
        weights = np.empty(max(r_count, 1), np.float64)
        scratch = np.empty(3, np.float64)
        px, py, pz = points[q, 0], points[q, 1], points[q, 2]
        nx, ny, nz = query_normals[q, 0], query_normals[q, 1], query_normals[q, 2]
        count = 0
        for i in range(r_count):
            w = record_weight(i, px, py, pz, nx, ny, nz, epsilons[q], kappa, positions, normals, weight_radii)
            if w > 0.0:
                ids[count] = i
                weights[count] = w
                count += 1
        accumulate(q, ids, weights, count, px, py, pz, nx, ny, nz, use_gradients, positions, normals, irradiance,
                   rotational, translational, scratch, out_irradiance, out_weight_sums, out_counts)


def prepare_queries(points, query_normals, epsilons):
    """Contiguous float32 query arrays: points, normals (q, 3), epsilons (q,)."""
    points = np.ascontiguousarray(points, np.float32).reshape(-1, 3)
    query_normals = np.ascontiguousarray(query_normals, np.float32).reshape(-1, 3)
    epsilons = np.ascontiguousarray(np.broadcast_to(np.asarray(epsilons, np.float32), (len(points),)))
    return points, query_normals, epsilons


def empty_results(q):
    """(irradiance (q, 3) float32, weight_sums (q,) float32, counts (q,) int32) buffers."""
    return np.zeros((q, 3), np.float32), np.zeros(q, np.float32), np.zeros(q, np.int32)


def interpolate_brute_force(records, kappa, points, query_normals, epsilons, use_gradients=True):
    """The O(q·r) reference lookup: every record tested for every query.

    records: core.irradiance_records.IrradianceRecords; points, query_normals: (q, 3)
    float32; epsilons: (q,) or scalar behind-test tolerance (behind_epsilons).
    Returns irradiance (q, 3) float32 (0 where uncovered), weight_sums (q,) float32
    (0 = uncovered), counts (q,) int32 (|S(p)|).
    """
    points, query_normals, epsilons = prepare_queries(points, query_normals, epsilons)
    out = empty_results(len(points))
    _interpolate_brute_force(points, query_normals, epsilons, float(kappa), bool(use_gradients), records.positions,
                             records.normals, records.irradiance, records.rotational_gradients,
                             records.translational_gradients, records.weight_radii, *out)
    return out


def record_weights(records, kappa, points, query_normals, epsilons):
    """w_i(p) for every (query, record) pair, 0 outside S(p): (q, r) float64 (NumPy; tests)."""
    points, query_normals, epsilons = prepare_queries(points, query_normals, epsilons)
    p = points[:, None, :].astype(np.float64)
    n = query_normals[:, None, :].astype(np.float64)
    pi = records.positions[None].astype(np.float64)
    ni = records.normals[None].astype(np.float64)
    cosine = (n * ni).sum(-1)
    offset = p - pi
    behind = (offset * (n + ni)).sum(-1) / 2.0 < -epsilons[:, None].astype(np.float64)
    distance_term = np.linalg.norm(offset, axis=-1) / records.weight_radii[None].astype(np.float64)
    normal_term = np.sqrt(np.maximum(0.0, 1.0 - cosine)) * NORMAL_TERM_SCALE
    w = 1.0 - kappa * np.maximum(distance_term, normal_term)
    return np.where((cosine > 0) & ~behind & (w > 0), w, 0.0)
