"""Where rays hit: points, normals facing the arriving ray, shadow-terminator lifts.

Hit surfaces are two-sided, their normals turned toward the arriving ray, as Cycles
shades them; shared by the path tracer (core.indirect) and the lightmap gathers
(core.gather).
"""

import numpy as np
from numba import njit

from .shadow_terminator import smooth_surface_lifts


def hit_frames(geometry, triangle, u, v, directions, with_lifts=False):
    """Hit points and normals facing the arriving rays.

    Embree's (u, v) weight corners 1 and 2.  Returns (points (m, 3) float32, geometric
    normals (m, 3) float32, shading normals (m, 3) float64), and with `with_lifts` the
    shadow-terminator lifts (m, 3) float64 of the hit points (core.shadow_terminator), or
    None when the scene has no smooth faces.
    """
    m = len(triangle)
    triangle = np.ascontiguousarray(triangle)
    u = np.ascontiguousarray(u, dtype=np.float64)
    v = np.ascontiguousarray(v, dtype=np.float64)
    points, ground, shading = np.empty((m, 3), np.float32), np.empty((m, 3), np.float32), np.empty((m, 3))
    _hit_frames(geometry.vertices, geometry.triangles, geometry.corner_normals, geometry.geometric_normals, triangle,
                u, v, np.ascontiguousarray(directions), points, ground, shading)
    if not with_lifts:
        return points, ground, shading
    if not geometry.has_smooth_triangles:
        return points, ground, shading, None
    w = 1.0 - u - v
    lifts = smooth_surface_lifts(geometry.vertices[geometry.triangles[triangle]], geometry.corner_normals[triangle],
                                 ground, np.stack([w, u, v], axis=1), np.empty((m, 3)))
    return points, ground, shading, lifts


@njit(nogil=True, cache=True)
def _hit_frames(vertices, triangles, corner_normals, geometric_normals, triangle, u, v, directions, points, ground,
                shading):
    """hit_frames' points, facing geometric normals and facing shading normals, one hit
    at a time: its NumPy form spent more in (m, 3, 3) gathers and temporaries than the
    arithmetic (evaluated hits of every gather and cache stratum).  The same operations
    in the same order, so the same bits."""
    for i in range(triangle.shape[0]):
        t = triangle[i]
        a, b = u[i], v[i]
        w = 1.0 - a - b
        i0, i1, i2 = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        for k in range(3):
            points[i, k] = vertices[i0, k] * w + vertices[i1, k] * a + vertices[i2, k] * b
        s0 = corner_normals[t, 0, 0] * w + corner_normals[t, 1, 0] * a + corner_normals[t, 2, 0] * b
        s1 = corner_normals[t, 0, 1] * w + corner_normals[t, 1, 1] * a + corner_normals[t, 2, 1] * b
        s2 = corner_normals[t, 0, 2] * w + corner_normals[t, 1, 2] * a + corner_normals[t, 2, 2] * b
        length = max(np.sqrt(s0 * s0 + s1 * s1 + s2 * s2), 1e-30)
        g0, g1, g2 = geometric_normals[t, 0], geometric_normals[t, 1], geometric_normals[t, 2]
        facing = -1.0 if g0 * directions[i, 0] + g1 * directions[i, 1] + g2 * directions[i, 2] > 0.0 else 1.0
        ground[i, 0], ground[i, 1], ground[i, 2] = g0 * facing, g1 * facing, g2 * facing
        shading[i, 0], shading[i, 1], shading[i, 2] = s0 / length * facing, s1 / length * facing, s2 / length * facing
