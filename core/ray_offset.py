"""Robust ray origins: Wächter & Binder, "A Fast and Robust Method for Avoiding
Self-Intersection" (Ray Tracing Gems, ch. 6).

A fixed epsilon fails at large and small scales; offsetting by a number of float ULPs along
the geometric normal scales with the coordinates' own precision.  Near zero, where ULPs
become tiny, a fixed float offset takes over.
"""

import numpy as np

# Constants from the paper: below ORIGIN the integer offset would be denormal-tiny.
ORIGIN = 1.0 / 32.0
FLOAT_SCALE = 1.0 / 65536.0
INT_SCALE = 256.0


def offset_ray_origin(points, geometric_normals):
    """Push points off their surface along the geometric normal by a few ULPs.

    points: (n, 3) float32 on the surface; geometric_normals: (n, 3) float32 unit normals on
    the side the rays leave from.  Returns (n, 3) float32 origins.
    """
    points = np.ascontiguousarray(points, dtype=np.float32)
    normals = np.asarray(geometric_normals, dtype=np.float32)
    int_offsets = (INT_SCALE * normals).astype(np.int32)
    as_int = points.view(np.int32)
    stepped = np.where(points < 0.0, as_int - int_offsets, as_int + int_offsets)
    int_moved = stepped.astype(np.int32).view(np.float32)
    float_moved = points + np.float32(FLOAT_SCALE) * normals
    return np.where(np.abs(points) < ORIGIN, float_moved, int_moved).astype(np.float32)
