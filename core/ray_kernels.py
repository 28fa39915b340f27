"""Per-ray arithmetic in compiled loops (numba), for what NumPy cannot do fast enough.

Tracing a short AO ray costs Embree ~25 ns; building its origin and direction with NumPy
took 5–10 passes over the ray arrays, as long again.  One fused loop per ray writes both in
~3 ns and releases the GIL, so it runs on the tracer's thread pool beside Embree.
Compiled once and cached on disk (`cache=True`); the first compile takes a few seconds,
measured by `make bench`.
"""

import numpy as np
from numba import njit


@njit(nogil=True, cache=True, fastmath=False)
def fill_footprint_rays(centres, axes, frames, ground_normals, tilted, direction_pool, jitter_pool,
                        direction_choice, jitter_choice, out_origins, out_directions, out_valid):
    """Origins over each texel's footprint and cosine directions in its frame.

    centres: (n, 3) float32 offset texel centres; axes: (n, 2, 3) float32 world step per
    footprint unit in x and y; frames: (n, 3, 3) float32 rows = rotated tangent, bitangent,
    normal; ground_normals: (n, 3) float32 geometric normals; tilted: (n,) bool (shading
    normal differs from the face: test rays against the face).
    direction_pool: (P, s, 3) float32 local directions; jitter_pool: (Q, s, 2) float32.
    direction_choice, jitter_choice: (n,) int64 pool rows per texel.
    Writes out_origins, out_directions: (n * s, 3) float32 and out_valid: (n * s,) bool
    (False for a direction below the geometric surface).
    """
    n = centres.shape[0]
    s = direction_pool.shape[1]
    for i in range(n):
        pd = direction_choice[i]
        pj = jitter_choice[i]
        cx, cy, cz = centres[i, 0], centres[i, 1], centres[i, 2]
        for j in range(s):
            r = i * s + j
            jx = jitter_pool[pj, j, 0]
            jy = jitter_pool[pj, j, 1]
            out_origins[r, 0] = cx + jx * axes[i, 0, 0] + jy * axes[i, 1, 0]
            out_origins[r, 1] = cy + jx * axes[i, 0, 1] + jy * axes[i, 1, 1]
            out_origins[r, 2] = cz + jx * axes[i, 0, 2] + jy * axes[i, 1, 2]
            lx = direction_pool[pd, j, 0]
            ly = direction_pool[pd, j, 1]
            lz = direction_pool[pd, j, 2]
            dx = lx * frames[i, 0, 0] + ly * frames[i, 1, 0] + lz * frames[i, 2, 0]
            dy = lx * frames[i, 0, 1] + ly * frames[i, 1, 1] + lz * frames[i, 2, 1]
            dz = lx * frames[i, 0, 2] + ly * frames[i, 1, 2] + lz * frames[i, 2, 2]
            out_directions[r, 0] = dx
            out_directions[r, 1] = dy
            out_directions[r, 2] = dz
            if tilted[i]:
                out_valid[r] = (dx * ground_normals[i, 0] + dy * ground_normals[i, 1]
                                + dz * ground_normals[i, 2]) > 0.0
            else:
                out_valid[r] = True


def warm_up():
    """Compile (or load from the cache) every kernel; returns the seconds it took."""
    import time

    start = time.perf_counter()
    f3 = np.zeros((1, 3), np.float32)
    fill_footprint_rays(
        f3, np.zeros((1, 2, 3), np.float32), np.zeros((1, 3, 3), np.float32), f3, np.zeros(1, np.bool_),
        np.zeros((1, 1, 3), np.float32), np.zeros((1, 1, 2), np.float32), np.zeros(1, np.int64),
        np.zeros(1, np.int64), np.zeros((1, 3), np.float32), np.zeros((1, 3), np.float32), np.zeros(1, np.bool_),
    )
    return time.perf_counter() - start
