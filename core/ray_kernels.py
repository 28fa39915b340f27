"""Per-ray arithmetic in compiled loops (numba), for what NumPy cannot do fast enough.

Building a ray's origin and direction with NumPy takes several passes over the ray
arrays, which for a short AO ray costs about as much as Embree's trace of it
(docs/design_notes.md, Ray generation).  One fused loop per ray writes the
origin, direction and ray length in a few ns and releases the GIL, so it runs on the
tracer's thread pool beside Embree.  Compiled once and cached on disk (`cache=True`);
`warm_up` reports the compile time, which `make bench` prints.
"""

import math

import numpy as np
from numba import njit

from .ray_offset import FLOAT_SCALE, INT_SCALE, ORIGIN
from .shadow_terminator import smooth_surface_lift, smooth_surface_lifts

# A ray length that embreex reports as occluded without tracing (checked by a test): how a
# ray known to be blocked (below the surface, starting on another object) is marked.
SKIP_DISTANCE = np.float32(-1.0)
# Cycles' bake draws a footprint point's jitter at most this many times before it gives up
# and bakes the texel's centre (kernel/integrator/init_from_bake.h).
BAKE_JITTER_TRIES = 10
# Pattern rows between a ray's retries (odd, so it does not cycle through few rows).
JITTER_RETRY_STRIDE = 7919


@njit(nogil=True, cache=True, inline="always")
def _offset_coordinate(x, n):
    """One coordinate of core.ray_offset.offset_ray_origin: int(INT_SCALE·n) float32 ULPs
    along n, or FLOAT_SCALE·n near zero."""
    if abs(x) < ORIGIN:
        return x + FLOAT_SCALE * n
    ulps = int(INT_SCALE * n)
    _, exponent = math.frexp(x)
    return x + ulps * math.ldexp(1.0, exponent - 24)


@njit(nogil=True, cache=True, inline="always")
def _rotated_frame(nx, ny, nz, c, s):
    """Duff et al.'s orthonormal basis around a unit normal, turned by the angle (c, s)
    about it (core.sampling.randomly_rotated_frames, for one normal)."""
    sign = 1.0 if nz >= 0.0 else -1.0
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    tx, ty, tz = 1.0 + sign * nx * nx * a, sign * b, -sign * nx
    bx, by, bz = b, sign + ny * ny * a, -ny
    return (c * tx + s * bx, c * ty + s * by, c * tz + s * bz,
            c * bx - s * tx, c * by - s * ty, c * bz - s * tz)


@njit(nogil=True, cache=True)
def fill_footprint_rays(centres, axes, frames, ground_normals, tilted, inside, barycentrics, bary_axes,
                        corners, corner_normals, rotations, direction_pool, jitter_pool, direction_choice,
                        jitter_choice, distance, out_origins, out_directions, out_distances, out_normals,
                        out_lifts, rows, first, stop):
    """Origins over each texel's footprint, cosine directions in its frame, ray lengths.

    Per texel i (n texels, s rays each):
    centres: (n, 3) float32 offset texel centres; axes: (n, 2, 3) float32 world step per
    footprint unit in x and y; frames: (n, 3, 3) float32, rows = rotated tangent,
    bitangent, normal; ground_normals: (n, 3) float32 geometric normals; tilted: (n,) bool,
    the shading normal differs from the face (test each ray against the face); inside: (n,)
    bool, the footprint lies in the triangle; barycentrics: (n, 3) float64; bary_axes:
    (n, 2, 3) float64 barycentric step per footprint unit; corners: (n, 3, 3) float32;
    corner_normals: (n, 3, 3) float32 split normals at the corners; rotations: (n, 2)
    float32 (cos, sin) of the frame's random turn.  Smooth texels (tilted) get each ray's
    own shading normal, interpolated at its footprint point as Cycles shades it, and a
    frame around it; flat texels use `frames`.
    direction_pool: (P, s, 3) float32 local directions; jitter_pool: (Q, s, 2) float32;
    direction_choice, jitter_choice: (n,) int64 pool rows per texel.
    Writes out_origins, out_directions (n·s, 3) float32 and out_distances (n·s,) float32:
    `distance`, or SKIP_DISTANCE for a direction below the geometric surface; and, when
    out_normals has n·s rows, each ray's shading normal (a (0, 3) array skips them); and,
    when out_lifts has n·s rows, each smooth (tilted) ray's shadow-terminator lift
    (core.shadow_terminator.smooth_surface_lift; zero for flat texels).

    An origin moves the offset centre within the face's plane, to a footprint point inside
    the triangle: for edge texels, jitter is drawn again (other pool patterns) until the
    point is inside, as Cycles' bake does.

    rows (m,) int64, first, stop: only rays [first, stop) of texels `rows` are made (the
    same rays as in a full call), written m · (stop − first) in that order; the outputs
    then have that many rows (adaptive sampling's windows, core.texel_rays.RayWindow).
    """
    count = stop - first
    for row in range(rows.shape[0]):
        i = rows[row]
        pd = direction_choice[i]
        pj = jitter_choice[i]
        # Per-texel values in locals: the compiler cannot prove the output arrays do not
        # alias the inputs, so it would reload them for every ray otherwise.
        c0, c1, c2 = centres[i, 0], centres[i, 1], centres[i, 2]
        ax0, ax1, ax2 = axes[i, 0, 0], axes[i, 0, 1], axes[i, 0, 2]
        ay0, ay1, ay2 = axes[i, 1, 0], axes[i, 1, 1], axes[i, 1, 2]
        t0, t1, t2 = frames[i, 0, 0], frames[i, 0, 1], frames[i, 0, 2]
        b0_, b1_, b2_ = frames[i, 1, 0], frames[i, 1, 1], frames[i, 1, 2]
        n0, n1, n2 = frames[i, 2, 0], frames[i, 2, 1], frames[i, 2, 2]
        g0, g1, g2 = ground_normals[i, 0], ground_normals[i, 1], ground_normals[i, 2]
        test_below = tilted[i]
        edge = not inside[i]
        rc, rs = rotations[i, 0], rotations[i, 1]
        want_normals = out_normals.shape[0] > 0
        want_lifts = out_lifts.shape[0] > 0
        pool_size = jitter_pool.shape[0]
        base = row * count - first
        for j in range(first, stop):
            r = base + j
            jx = jitter_pool[pj, j, 0]
            jy = jitter_pool[pj, j, 1]
            lx = direction_pool[pd, j, 0]
            ly = direction_pool[pd, j, 1]
            lz = direction_pool[pd, j, 2]
            # The footprint point's barycentrics.  Where it leaves the triangle (edge
            # texels), Cycles' bake (bake_jitter_barycentric) draws new jitter until the
            # point lies inside, up to BAKE_JITTER_TRIES times, then takes the texel's own
            # sample point: the footprint ∩ triangle sampled uniformly.  Retries take the
            # same ray's offset from other patterns of the pool.
            w0 = barycentrics[i, 0] + jx * bary_axes[i, 0, 0] + jy * bary_axes[i, 1, 0]
            w1 = barycentrics[i, 1] + jx * bary_axes[i, 0, 1] + jy * bary_axes[i, 1, 1]
            w2 = barycentrics[i, 2] + jx * bary_axes[i, 0, 2] + jy * bary_axes[i, 1, 2]
            if edge:
                tries = 1
                while w0 <= 0.0 or w1 <= 0.0 or w2 <= 0.0:
                    if tries == BAKE_JITTER_TRIES:
                        jx, jy = np.float32(0.0), np.float32(0.0)
                        w0, w1, w2 = barycentrics[i, 0], barycentrics[i, 1], barycentrics[i, 2]
                        break
                    row = (pj + tries * JITTER_RETRY_STRIDE) % pool_size
                    jx = jitter_pool[row, j, 0]
                    jy = jitter_pool[row, j, 1]
                    w0 = barycentrics[i, 0] + jx * bary_axes[i, 0, 0] + jy * bary_axes[i, 1, 0]
                    w1 = barycentrics[i, 1] + jx * bary_axes[i, 0, 1] + jy * bary_axes[i, 1, 1]
                    w2 = barycentrics[i, 2] + jx * bary_axes[i, 0, 2] + jy * bary_axes[i, 1, 2]
                    tries += 1
            if test_below:
                # The shading normal at this ray's footprint point, as Cycles shades it.
                n0 = w0 * corner_normals[i, 0, 0] + w1 * corner_normals[i, 1, 0] + w2 * corner_normals[i, 2, 0]
                n1 = w0 * corner_normals[i, 0, 1] + w1 * corner_normals[i, 1, 1] + w2 * corner_normals[i, 2, 1]
                n2 = w0 * corner_normals[i, 0, 2] + w1 * corner_normals[i, 1, 2] + w2 * corner_normals[i, 2, 2]
                length = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
                if length > 1e-12:
                    n0, n1, n2 = n0 / length, n1 / length, n2 / length
                    t0, t1, t2, b0_, b1_, b2_ = _rotated_frame(n0, n1, n2, rc, rs)
                else:
                    n0, n1, n2 = frames[i, 2, 0], frames[i, 2, 1], frames[i, 2, 2]
            if want_normals:
                out_normals[r, 0] = n0
                out_normals[r, 1] = n1
                out_normals[r, 2] = n2
            if want_lifts:
                if test_below:
                    hx, hy, hz = smooth_surface_lift(corners[i], corner_normals[i], ground_normals[i], w0, w1, w2)
                else:
                    hx, hy, hz = 0.0, 0.0, 0.0
                out_lifts[r, 0] = hx
                out_lifts[r, 1] = hy
                out_lifts[r, 2] = hz
            dx = lx * t0 + ly * b0_ + lz * n0
            dy = lx * t1 + ly * b1_ + lz * n1
            dz = lx * t2 + ly * b2_ + lz * n2
            out_directions[r, 0] = dx
            out_directions[r, 1] = dy
            out_directions[r, 2] = dz
            if test_below and dx * g0 + dy * g1 + dz * g2 <= 0.0:
                out_distances[r] = SKIP_DISTANCE
            else:
                out_distances[r] = distance
            out_origins[r, 0] = c0 + jx * ax0 + jy * ay0
            out_origins[r, 1] = c1 + jx * ax1 + jy * ay1
            out_origins[r, 2] = c2 + jx * ax2 + jy * ay2


def warm_up():
    """Compile (or load from the cache) every kernel; returns the seconds it took."""
    import time

    start = time.perf_counter()
    f3 = np.zeros((1, 3), np.float32)
    f33 = np.zeros((1, 3, 3), np.float32)
    fill_footprint_rays(
        f3, np.zeros((1, 2, 3), np.float32), f33, f3, np.zeros(1, np.bool_), np.ones(1, np.bool_),
        np.zeros((1, 3)), np.zeros((1, 2, 3)), f33, f33, np.zeros((1, 2), np.float32),
        np.zeros((1, 1, 3), np.float32), np.zeros((1, 1, 2), np.float32), np.zeros(1, np.int64),
        np.zeros(1, np.int64), np.float32(1.0), np.zeros((1, 3), np.float32), np.zeros((1, 3), np.float32),
        np.zeros(1, np.float32), np.zeros((0, 3), np.float32), np.zeros((1, 3), np.float32),
        np.zeros(1, np.int64), 0, 1,
    )
    smooth_surface_lifts(f33, f33, f3, np.zeros((1, 3)), np.zeros((1, 3)))
    return time.perf_counter() - start
