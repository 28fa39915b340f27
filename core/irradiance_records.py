"""Irradiance cache records from the strata of one hemisphere gather (docs/algorithms.md,
Irradiance caching).

A record is computed from an M×N stratified cosine-weighted gather at its position: the
radiance L_jk and hit distance d_jk of each stratum (θ ring j, φ sector k) give

- the irradiance E = π/(MN) Σ L_jk (before albedo, so textures interpolate smoothly);
- the rotational gradient ∇r E (Ward & Heckbert 1992) and the translational gradient ∇t E
  in Křivánek et al.'s 2005 form, both (axis, channel) matrices;
- the validity radius from the hit distances (harmonic mean, minimum, or mean), clamped to
  [R_min, R_max]; with a guard on ∇t for records whose radius was raised to R_min (near
  contact, where 1/d blows the gradient up), and neighbour clamping over a record set.

Everything runs on arrays of r records at once.  Local frames are (tangent, bitangent,
normal) with z = normal; a frame array (r, 3, 3) holds those axes as rows, so that
world = local @ frame (as core.sampling.randomly_rotated_frames builds them).
Shapes: r records, M θ rings, N φ sectors, C channels (3 for RGB light, 1 for AO).
"""

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from .parallel_kernels import one_at_a_time
from .vectors import rows_times_frames

# Rays closer than this to the tangent plane are left out of the minimum-distance radius
# (Mitsuba, Lightmass): grazing rays hit neighbouring geometry at tiny distances without
# the irradiance changing there, and would collapse every record near a wall to R_min.
MIN_RADIUS_ELEVATION_DEGREES = 10.0

RADIUS_METHODS = ("harmonic", "minimum", "mean")
GRADIENT_GUARDS = ("none", "radiance", "mitsuba")

# Ward & Heckbert: N ≈ πM makes the strata roughly square in solid angle at mid-latitudes,
# so the θ and φ terms of the translational gradient are estimated from boundaries of
# similar length; 3 is the nearest integer ratio.  (Mitsuba takes N = 2M, 14 × 28 = 392.)
# The translational gradient's bias falls as 1/M (tests/test_irradiance_records.py), so for
# a fixed ray count a larger ratio would trade gradient accuracy for finer sectors.
SECTORS_PER_RING = 3


def strata_shape(rays_per_record: int):
    """M (θ rings) × N (φ sectors) for a requested ray count per record.

    N ≈ SECTORS_PER_RING · M, M·N ≤ rays_per_record and within M − 1 of it (the last
    rays_per_record − M·N rays are not traced: the gradients need a full grid).
    Returns (M, N) ints, M ≥ 1, N ≥ 1.
    """
    rays = max(1, int(rays_per_record))
    m = max(1, int(math.sqrt(rays / SECTORS_PER_RING)))
    n = max(1, rays // m)
    return m, n


def record_strata_directions(count: int, m: int, n: int, rng):
    """Stratified cosine-weighted local directions (z = normal), one per stratum.

    θ_jk = arccos sqrt(1 − (j + ξ1)/M), φ_jk = 2π (k + ξ2)/N with fresh ξ per record and
    stratum; pdf cos θ / π.  Returns (count, M, N, 3) float32 unit vectors.
    """
    xi = rng.random((count, m, n, 2), dtype=np.float32)
    out = np.empty((count, m, n, 3), np.float32)
    _strata_directions(xi, out)
    return out


@one_at_a_time
@njit(parallel=True, cache=True)
def _strata_directions(xi, out):
    count, m, n = xi.shape[:3]
    for i in prange(count):
        for j in range(m):
            for k in range(n):
                u1 = (j + xi[i, j, k, 0]) / m
                phi = 2.0 * math.pi * (k + xi[i, j, k, 1]) / n
                sin_theta = math.sqrt(min(1.0, u1))
                out[i, j, k, 0] = sin_theta * math.cos(phi)
                out[i, j, k, 1] = sin_theta * math.sin(phi)
                out[i, j, k, 2] = math.sqrt(max(0.0, 1.0 - u1))


def strata_to_world(local_directions, frames):
    """local_directions: (r, M, N, 3) float32; frames: (r, 3, 3) float32, rows tangent,
    bitangent, normal.  Returns (r, M, N, 3) float32 world directions."""
    r, m, n = local_directions.shape[:3]
    flat = rows_times_frames(np.asarray(local_directions, np.float32).reshape(r, m * n, 3), frames)
    return flat.reshape(r, m, n, 3)


def record_irradiance(radiance):
    """E = π/(MN) Σ_jk L_jk.  radiance: (r, M, N, C) float32.  Returns (r, C) float32."""
    return record_sums(radiance)[0]


def rotational_gradient_local(local_directions, radiance):
    """∇r E = π/(MN) Σ_jk (−tan θ_jk) L_jk v_jk (Ward & Heckbert), v = u turned by −π/2.

    Written with each stratum's own direction ω: tan θ · (u turned by +π/2) = (z × ω)/cos θ,
    the Monte Carlo estimate of ∫ L(ω) (n × ω) dω, the derivative of E under a rotation of
    the normal (as Radiance's ambcomp.c does, with the sample's direction, not the stratum
    centre).  local_directions: (r, M, N, 3) float32; radiance: (r, M, N, C) float32.
    Returns (r, 3, C) float32 (local axis, channel); the normal row is 0.
    """
    return record_sums(radiance, local_directions=local_directions)[1]


def translational_gradient_local(radiance, hit_distances):
    """Křivánek et al. 2005's translational gradient from the strata (docs/algorithms.md,
    Gradients).

    ∇t E = Σ_k [ Σ_{j≥1} u_k · 2π/N · cos²θ_j− sin θ_j− / min(d_jk, d_j−1,k) · (L_jk − L_j−1,k)
           + Σ_j v_k− · cos θ_j (cos θ_j− − cos θ_j+) / (sin θ_j · min(d_jk, d_j,k−1)) · (L_jk − L_j,k−1) ]
    with sin²θ_j− = j/M, sin²θ_j = (j + ½)/M, cos θ_j+ = sqrt(1 − (j + 1)/M); u_k the
    direction of the sector centre 2π(k + ½)/N, v_k− that of the sector boundary 2πk/N + π/2
    (sector k − 1 wraps to N − 1).  A miss (d = inf) on both sides of a boundary adds 0.

    Its bias: an edge is placed at the nearer of the two hit distances, but the hit just
    below a wall's top edge is nearer than the edge, so |∇t| comes out too large by about
    K/M (K ≈ 1 to 5; tests/test_irradiance_records.py measures it).
    radiance: (r, M, N, C) float32; hit_distances: (r, M, N) float32, inf for misses.
    Returns (r, 3, C) float32 (local axis, channel); the normal row is 0.
    """
    return record_sums(radiance, hit_distances=hit_distances)[2]


def record_sums(radiance, local_directions=None, hit_distances=None, parallel=True):
    """A record's sums over its strata in one pass: (E (r, C), ∇r E (r, 3, C), ∇t E (r, 3,
    C)) float32 as record_irradiance, rotational_gradient_local and
    translational_gradient_local define them, a gradient left 0 where its input
    (local_directions (r, M, N, 3), hit_distances (r, M, N)) is None.  Each bounce needs
    all three of every record, and one pass reads the strata's radiance once.
    radiance: (r, M, N, C) float32, C ≤ 3.  parallel: spread the records over Numba's
    threads (launches wait for each other: core.parallel_kernels); False runs on the
    calling thread without the GIL, for a caller that is itself one of a pool's threads."""
    radiance = np.ascontiguousarray(radiance, np.float32)
    r, m, n, channels = radiance.shape
    if not 1 <= channels <= 3:
        raise ValueError(f"records carry 1 to 3 channels, not {channels}")
    rotational, translational = local_directions is not None, hit_distances is not None
    local = (np.ascontiguousarray(local_directions, np.float32) if rotational
             else np.zeros((0, m, n, 3), np.float32))
    distances = (np.ascontiguousarray(hit_distances, np.float32) if translational
                 else np.zeros((0, m, n), np.float32))
    irradiance = np.zeros((r, channels), np.float64)
    rotation = np.zeros((r, 3, channels), np.float64)
    translation = np.zeros((r, 3, channels), np.float64)
    kernel = _strata_sums if parallel else _strata_sums_here
    kernel(radiance, local, distances, *_boundary_weights(m, n), rotational, translational, irradiance, rotation,
           translation)
    return irradiance.astype(np.float32), rotation.astype(np.float32), translation.astype(np.float32)


_BOUNDARY_WEIGHTS = {}


def _boundary_weights(m: int, n: int):
    """The translational gradient's constants of an M × N strata grid (record_sums'
    ring (M,), sector (M,), u (N, 2), v (N, 2) float64), made once per grid: the cache
    asks for them per chunk and bounce."""
    key = (int(m), int(n))
    if key not in _BOUNDARY_WEIGHTS:
        j = np.arange(m, dtype=np.float64)
        k = np.arange(n, dtype=np.float64)
        # Ring boundary θ_j− (between rings j − 1 and j): 2π/N cos²θ_j− sin θ_j−.
        ring = (2.0 * math.pi / n) * (1.0 - j / m) * np.sqrt(j / m)
        # Sector boundaries across ring j: cos θ_j (cos θ_j− − cos θ_j+) / sin θ_j.
        sector = (np.sqrt(1.0 - (j + 0.5) / m)
                  * (np.sqrt(1.0 - j / m) - np.sqrt(np.maximum(0.0, 1.0 - (j + 1.0) / m))) / np.sqrt((j + 0.5) / m))
        centre = 2.0 * math.pi * (k + 0.5) / n
        boundary = 2.0 * math.pi * k / n + 0.5 * math.pi
        u = np.stack([np.cos(centre), np.sin(centre)], axis=-1)
        v = np.stack([np.cos(boundary), np.sin(boundary)], axis=-1)
        for array in (ring, sector, u, v):
            array.flags.writeable = False
        _BOUNDARY_WEIGHTS[key] = (ring, sector, u, v)
    return _BOUNDARY_WEIGHTS[key]


@one_at_a_time
@njit(parallel=True, cache=True)
def _strata_sums(radiance, local, distances, ring, sector, u, v, rotational, translational, irradiance, rotation,
                 translation):
    for i in prange(radiance.shape[0]):
        _record_strata_sums(i, radiance, local, distances, ring, sector, u, v, rotational, translational, irradiance,
                            rotation, translation)


# _strata_sums' loop again, as a function of its own: one Python function compiled both
# parallel and nogil would share a cache entry under Numba's `cache=True`.
@njit(nogil=True, cache=True)
def _strata_sums_here(radiance, local, distances, ring, sector, u, v, rotational, translational, irradiance, rotation,
                      translation):
    for i in range(radiance.shape[0]):
        _record_strata_sums(i, radiance, local, distances, ring, sector, u, v, rotational, translational, irradiance,
                            rotation, translation)


@njit(nogil=True, cache=True, inline="always")
def _record_strata_sums(i, radiance, local, distances, ring, sector, u, v, rotational, translational, irradiance,
                        rotation, translation):
    """record_sums' pass over record i, for C ≤ 3 channels.  Its sums are kept in scalars
    until its last stratum: summed into the output arrays, every term would wait on the
    store of the one before (Numba cannot tell that they do not alias the input)."""
    m, n, channels = radiance.shape[1], radiance.shape[2], radiance.shape[3]
    scale = math.pi / (m * n)
    e0 = e1 = e2 = 0.0
    rx0 = rx1 = rx2 = ry0 = ry1 = ry2 = 0.0
    tx0 = tx1 = tx2 = ty0 = ty1 = ty2 = 0.0
    for j in range(m):
        for k in range(n):
            l0 = np.float64(radiance[i, j, k, 0])
            l1 = np.float64(radiance[i, j, k, 1]) if channels > 1 else 0.0
            l2 = np.float64(radiance[i, j, k, 2]) if channels > 2 else 0.0
            e0, e1, e2 = e0 + l0, e1 + l1, e2 + l2
            if rotational:
                # cos θ > 0 for every stratum except at ξ1 → 1 in the last ring; the
                # floor only stops a division by zero there.
                inv_cos = 1.0 / max(float(local[i, j, k, 2]), 1e-9)
                ax = -local[i, j, k, 1] * inv_cos
                ay = local[i, j, k, 0] * inv_cos
                rx0, rx1, rx2 = rx0 + ax * l0, rx1 + ax * l1, rx2 + ax * l2
                ry0, ry1, ry2 = ry0 + ay * l0, ry1 + ay * l1, ry2 + ay * l2
            if not translational:
                continue
            if j >= 1:
                closest = min(distances[i, j, k], distances[i, j - 1, k])
                if closest < np.inf:
                    w = ring[j] / max(float(closest), 1e-30)
                    s0 = w * (l0 - radiance[i, j - 1, k, 0])
                    s1 = w * (l1 - radiance[i, j - 1, k, 1]) if channels > 1 else 0.0
                    s2 = w * (l2 - radiance[i, j - 1, k, 2]) if channels > 2 else 0.0
                    tx0, tx1, tx2 = tx0 + u[k, 0] * s0, tx1 + u[k, 0] * s1, tx2 + u[k, 0] * s2
                    ty0, ty1, ty2 = ty0 + u[k, 1] * s0, ty1 + u[k, 1] * s1, ty2 + u[k, 1] * s2
            if n > 1:
                previous = k - 1 if k > 0 else n - 1
                closest = min(distances[i, j, k], distances[i, j, previous])
                if closest < np.inf:
                    w = sector[j] / max(float(closest), 1e-30)
                    s0 = w * (l0 - radiance[i, j, previous, 0])
                    s1 = w * (l1 - radiance[i, j, previous, 1]) if channels > 1 else 0.0
                    s2 = w * (l2 - radiance[i, j, previous, 2]) if channels > 2 else 0.0
                    tx0, tx1, tx2 = tx0 + v[k, 0] * s0, tx1 + v[k, 0] * s1, tx2 + v[k, 0] * s2
                    ty0, ty1, ty2 = ty0 + v[k, 1] * s0, ty1 + v[k, 1] * s1, ty2 + v[k, 1] * s2
    sums = ((e0, rx0, ry0, tx0, ty0), (e1, rx1, ry1, tx1, ty1), (e2, rx2, ry2, tx2, ty2))
    for c in range(channels):
        e, rx, ry, tx, ty = sums[c]
        irradiance[i, c] = e * scale
        rotation[i, 0, c] = rx * scale
        rotation[i, 1, c] = ry * scale
        translation[i, 0, c] = tx
        translation[i, 1, c] = ty


def gradients_to_world(local_gradients, frames):
    """local_gradients: (r, 3, C) (local axis, channel); frames: (r, 3, 3) rows tangent,
    bitangent, normal.  Returns (r, 3, C) float32 (world axis, channel)."""
    local_gradients = np.ascontiguousarray(local_gradients)
    out = np.empty(local_gradients.shape, np.float32)
    _gradients_to_world(local_gradients, np.ascontiguousarray(frames), out)
    return out


@njit(nogil=True, cache=True)
def _gradients_to_world(local, frames, out):
    # Σ_l g[l, c] · frame[l, a] written out: einsum takes a generic loop over these
    # 3-long axes, slower than the records' sums themselves.
    for i in range(local.shape[0]):
        for a in range(3):
            for c in range(local.shape[2]):
                out[i, a, c] = (local[i, 0, c] * frames[i, 0, a] + local[i, 1, c] * frames[i, 1, a]
                                + local[i, 2, c] * frames[i, 2, a])


def record_validity_radii(local_directions, hit_distances, method="harmonic"):
    """Raw validity radius per record from its hit distances (misses: d = inf).

    method "harmonic": (hits) / Σ_hits 1/d (Radiance, misses excluded); "minimum": the
    smallest hit distance over rays more than MIN_RADIUS_ELEVATION_DEGREES above the
    tangent plane (Mitsuba, Lightmass); "mean": the mean hit distance (for comparison).
    A record with no counted hit gets inf (clamp_validity_radii turns it into R_max).
    local_directions: (r, M, N, 3) (only z is used, by "minimum"); hit_distances: (r, M, N).
    Returns (r,) float32.
    """
    if method not in RADIUS_METHODS:
        raise ValueError(f"unknown radius method {method!r}; expected one of {RADIUS_METHODS}")
    r = hit_distances.shape[0]
    out = np.empty(r, np.float64)
    # Elevation above the tangent plane > 10°  ⇔  cos θ > sin 10°.
    _validity_radii(np.ascontiguousarray(local_directions, np.float32).reshape(r, -1, 3),
                    np.ascontiguousarray(hit_distances, np.float32).reshape(r, -1), RADIUS_METHODS.index(method),
                    math.sin(math.radians(MIN_RADIUS_ELEVATION_DEGREES)), out)
    return out.astype(np.float32)


@one_at_a_time
@njit(parallel=True, cache=True)
def _validity_radii(local, distances, method, min_cos, out):
    r, rays = distances.shape
    for i in prange(r):
        hits = 0
        total = 0.0
        smallest = np.inf
        for s in range(rays):
            d = float(distances[i, s])
            if not d < np.inf:
                continue
            if method == 1:
                if local[i, s, 2] > min_cos and d < smallest:
                    smallest = d
            else:
                hits += 1
                total += 1.0 / max(d, 1e-30) if method == 0 else d
        if method == 1:
            out[i] = smallest
        elif hits == 0:
            out[i] = np.inf
        else:
            out[i] = hits / total if method == 0 else total / hits


def clamp_validity_radii(raw_radii, min_radius, max_radius):
    """clip(raw, R_min, R_max) per record; inf (no hit) → R_max.
    raw_radii: (r,); min_radius, max_radius: scalars or (r,).  Returns (r,) float32."""
    return np.minimum(np.maximum(raw_radii, min_radius), max_radius).astype(np.float32)


def guard_translational_gradients(translational, irradiance, raw_radii, radii, min_radius,
                                  hit_distances, guard="radiance"):
    """Limit ∇t E where the record sits near contact (tiny hit distances).

    guard "radiance": where the radius was raised to R_min (raw < R_min), scale each
    channel's ∇t so that |∇t|·R ≤ E (the first-order term cannot swing a texel at the edge
    of the record by more than the record's own value; Radiance's ambcomp.c).
    "mitsuba": scale ∇t by min(1, d_min/R_min), d_min the smallest hit distance over all
    strata (Mitsuba's irrcache).  "none": unchanged.
    translational: (r, 3, C) world or local; irradiance: (r, C); raw_radii, radii: (r,);
    min_radius: scalar or (r,); hit_distances: (r, M, N).  Returns (r, 3, C) float32.
    """
    if guard not in GRADIENT_GUARDS:
        raise ValueError(f"unknown gradient guard {guard!r}; expected one of {GRADIENT_GUARDS}")
    g = translational.astype(np.float64)
    r = g.shape[0]
    min_radius = np.broadcast_to(np.asarray(min_radius, np.float64), (r,))
    if guard == "radiance":
        raised = np.asarray(raw_radii) < min_radius
        _radiance_guard(g, np.ascontiguousarray(irradiance, np.float64).reshape(r, -1),
                        np.ascontiguousarray(np.broadcast_to(np.asarray(radii, np.float64), (r,))), raised)
    elif guard == "mitsuba":
        d_min = hit_distances.reshape(r, -1).min(axis=1).astype(np.float64)
        g = g * np.minimum(1.0, d_min / min_radius)[:, None, None]
    return g.astype(np.float32)


@njit(nogil=True, cache=True)
def _radiance_guard(g, irradiance, radii, raised):
    """The "radiance" guard in place on g (r, 3, C) float64: per record and channel,
    |∇t| · R ≤ max(E, 0) where `raised`.  Once per bounce for every record: in NumPy
    its (r, 3, C) temporaries cost more than its arithmetic."""
    for i in range(g.shape[0]):
        if not raised[i]:
            continue
        for c in range(g.shape[2]):
            swing = math.sqrt(g[i, 0, c] * g[i, 0, c] + g[i, 1, c] * g[i, 1, c] + g[i, 2, c] * g[i, 2, c]) * radii[i]
            limit = max(irradiance[i, c], 0.0)
            if swing > limit:
                scale = limit / swing
                for a in range(3):
                    g[i, a, c] *= scale


@one_at_a_time
@njit(parallel=True, cache=True)
def _clamp_to_neighbours(query_positions, query_radii, best_in, positions, radii, order, table, cell_keys, starts,
                         origin, cell, dims):
    """best_in[i] lowered to min_j (radii[j] + |q_i − p_j|) over the records j within
    query_radii[i] of q_i, found through a uniform grid of `cell`: `table` (dims product,)
    int64 maps a cell to its slot in starts (−1: empty), or is empty, and then the sorted
    cell_keys are searched."""
    count = query_positions.shape[0]
    out = best_in.copy()
    dense = table.shape[0] > 0
    for i in prange(count):
        px, py, pz = query_positions[i, 0], query_positions[i, 1], query_positions[i, 2]
        reach = query_radii[i]
        lo = np.empty(3, np.int64)
        hi = np.empty(3, np.int64)
        for a in range(3):
            lo[a] = max(0, int(math.floor((query_positions[i, a] - reach - origin[a]) / cell)))
            hi[a] = min(dims[a] - 1, int(math.floor((query_positions[i, a] + reach - origin[a]) / cell)))
        best = best_in[i]
        for cx in range(lo[0], hi[0] + 1):
            for cy in range(lo[1], hi[1] + 1):
                for cz in range(lo[2], hi[2] + 1):
                    key = (cx * dims[1] + cy) * dims[2] + cz
                    if dense:
                        slot = table[key]
                        if slot < 0:
                            continue
                    else:
                        slot = np.searchsorted(cell_keys, key)
                        if slot >= cell_keys.shape[0] or cell_keys[slot] != key:
                            continue
                    for s in range(starts[slot], starts[slot + 1]):
                        jj = order[s]
                        dx = positions[jj, 0] - px
                        dy = positions[jj, 1] - py
                        dz = positions[jj, 2] - pz
                        bound = radii[jj] + math.sqrt(dx * dx + dy * dy + dz * dz)
                        if bound < best:
                            best = bound
        out[i] = best
    return out


@one_at_a_time
@njit(parallel=True, cache=True)
def _clamp_to_all(query_positions, query_radii, best_in, positions, radii):
    """_clamp_to_neighbours against every record, without a grid (few pairs)."""
    out = best_in.copy()
    for i in prange(query_positions.shape[0]):
        px, py, pz = query_positions[i, 0], query_positions[i, 1], query_positions[i, 2]
        reach = query_radii[i]
        best = best_in[i]
        for jj in range(positions.shape[0]):
            dx = positions[jj, 0] - px
            dy = positions[jj, 1] - py
            dz = positions[jj, 2] - pz
            distance = math.sqrt(dx * dx + dy * dy + dz * dz)
            if distance > reach:
                continue
            bound = radii[jj] + distance
            if bound < best:
                best = bound
        out[i] = best
    return out


# Below this many query × record pairs the neighbour clamp compares every pair; above, it
# goes through a grid.  A dense cell table is used while it has at most this many cells.
CLAMP_ALL_PAIRS = 20_000_000
CLAMP_DENSE_CELLS = 1 << 22


def clamped_against(query_positions, query_radii, best, positions, radii):
    """(q,) float64: best lowered to min_j (radii[j] + |q_i − p_j|) over the records j
    (positions (r, 3), radii (r,) float) within query_radii of each query point; only
    those can lower a radius that is at most query_radii."""
    query_positions = np.ascontiguousarray(query_positions, np.float64)
    query_radii = np.ascontiguousarray(query_radii, np.float64)
    best = np.ascontiguousarray(best, np.float64)
    positions = np.ascontiguousarray(positions, np.float64)
    radii = np.ascontiguousarray(radii, np.float64)
    if not len(query_radii) or not len(radii):
        return best.copy()
    if len(query_radii) * len(radii) <= CLAMP_ALL_PAIRS:
        return _clamp_to_all(query_positions, query_radii, best, positions, radii)
    cell = max(float(np.median(radii)), 1e-30)
    origin = np.minimum(positions.min(axis=0), query_positions.min(axis=0))
    coords = np.floor((positions - origin) / cell).astype(np.int64)
    top = np.floor((query_positions - origin) / cell).astype(np.int64).max(axis=0)
    dims = np.maximum(coords.max(axis=0), top) + 1
    keys = (coords[:, 0] * dims[1] + coords[:, 1]) * dims[2] + coords[:, 2]
    order = np.argsort(keys, kind="stable")
    cell_keys, first = np.unique(keys[order], return_index=True)
    starts = np.append(first, len(keys)).astype(np.int64)
    table = np.zeros(0, np.int64)
    if int(np.prod(dims)) <= CLAMP_DENSE_CELLS:
        table = np.full(int(np.prod(dims)), -1, np.int64)
        table[cell_keys] = np.arange(len(cell_keys))
    return _clamp_to_neighbours(query_positions, query_radii, best, positions, radii, order, table, cell_keys,
                                starts, origin, cell, dims)


def clamp_radii_to_neighbours(positions, radii):
    """Křivánek 2006's neighbour clamping: R_i ← min_j (R_j + |p_i − p_j|) over all records.

    One pass is enough: by the triangle inequality the result already satisfies
    R_i ≤ R_j + |p_i − p_j| for every pair.  Only records j within R_i of p_i can lower
    R_i, so a uniform grid (cell = the median radius) finds them in about O(r·k).
    positions: (r, 3) float; radii: (r,) float.  Returns (r,) float32 (≤ radii).
    """
    radii = np.ascontiguousarray(radii, np.float64)
    if len(radii) < 2:
        return radii.astype(np.float32)
    return clamped_against(positions, radii, radii, positions, radii).astype(np.float32)


def clamp_added_radii_to_neighbours(positions, radii, clamped, first_new: int):
    """clamp_radii_to_neighbours after records [first_new:] were added to records whose
    clamped radii are `clamped` (r_old,): the same result, bit for bit, at the cost of the
    pairs that involve a new record.  The minimum over all j of R_j + |p_i − p_j| is the
    minimum of the old records' (the old result) and the new ones'.
    positions (r, 3), radii (r,) the unclamped radii of all records.  Returns (r,) float32."""
    radii = np.ascontiguousarray(radii, np.float64)
    positions = np.ascontiguousarray(positions, np.float64)
    if first_new <= 0 or len(clamped) != first_new:
        return clamp_radii_to_neighbours(positions, radii)
    old = clamped_against(positions[:first_new], radii[:first_new], np.asarray(clamped, np.float64),
                          positions[first_new:], radii[first_new:])
    new = clamped_against(positions[first_new:], radii[first_new:], radii[first_new:], positions, radii)
    return np.concatenate([old, new]).astype(np.float32)


@dataclass
class IrradianceRecords:
    """A set of r irradiance cache records, world space.

    positions: (r, 3) float32; normals: (r, 3) float32 unit; irradiance: (r, 3) float32
    (RGB, before albedo); rotational_gradients, translational_gradients: (r, 3, 3) float32
    (world axis, channel); weight_radii: (r,) float32, the radius in the weight's distance
    term (core.irradiance_weights.record_weight_radii of the validity radius).
    """

    positions: np.ndarray
    normals: np.ndarray
    irradiance: np.ndarray
    rotational_gradients: np.ndarray
    translational_gradients: np.ndarray
    weight_radii: np.ndarray

    def __post_init__(self):
        self.positions = np.ascontiguousarray(self.positions, np.float32).reshape(-1, 3)
        r = len(self.positions)
        self.normals = np.ascontiguousarray(self.normals, np.float32).reshape(r, 3)
        self.irradiance = np.ascontiguousarray(self.irradiance, np.float32).reshape(r, 3)
        self.rotational_gradients = np.ascontiguousarray(self.rotational_gradients, np.float32).reshape(r, 3, 3)
        self.translational_gradients = np.ascontiguousarray(self.translational_gradients, np.float32).reshape(r, 3, 3)
        self.weight_radii = np.ascontiguousarray(self.weight_radii, np.float32).reshape(r)

    def __len__(self):
        return len(self.positions)

    @classmethod
    def empty(cls):
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3, 3)),
                   np.zeros((0, 3, 3)), np.zeros(0))

    def concatenate(self, other):
        """These records followed by `other`'s (indices of these stay the same)."""
        return IrradianceRecords(*(np.concatenate([getattr(self, f), getattr(other, f)])
                                   for f in ("positions", "normals", "irradiance", "rotational_gradients",
                                             "translational_gradients", "weight_radii")))


def records_from_strata(positions, frames, local_directions, radiance, hit_distances, min_radius, max_radius,
                        radius_method="harmonic", gradient_guard="radiance", radius_scale=None):
    """Everything above, in order, for r records of one gather.

    positions: (r, 3) float32 record points; frames: (r, 3, 3) float32 rows tangent,
    bitangent, normal (the frames the strata were traced in); local_directions: (r, M, N, 3)
    float32 (record_strata_directions); radiance: (r, M, N, 3) float32, the light arriving
    along each stratum's ray (the previous bounce at the hit, 0 for emitters and, for
    indirect light, for misses); hit_distances: (r, M, N) float32, inf for misses;
    min_radius, max_radius: scalars or (r,) (R_min, R_max).
    Returns (IrradianceRecords, validity_radii (r,) float32 — clamped, before neighbour
    clamping, which needs the whole set: clamp_radii_to_neighbours, then
    core.irradiance_weights.record_weight_radii to refresh weight_radii).
    """
    from .irradiance_weights import RADIUS_SCALE, record_weight_radii

    irradiance = record_irradiance(radiance)
    raw = record_validity_radii(local_directions, hit_distances, radius_method)
    radii = clamp_validity_radii(raw, min_radius, max_radius)
    rotational = gradients_to_world(rotational_gradient_local(local_directions, radiance), frames)
    translational = translational_gradient_local(radiance, hit_distances)
    translational = guard_translational_gradients(translational, irradiance, raw, radii, min_radius, hit_distances,
                                                  gradient_guard)
    translational = gradients_to_world(translational, frames)
    scale = RADIUS_SCALE if radius_scale is None else radius_scale
    records = IrradianceRecords(positions, frames[:, 2], irradiance, rotational, translational,
                                record_weight_radii(radii, min_radius, max_radius, scale))
    return records, radii
