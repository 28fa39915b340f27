"""Contact: texels that lie on another object's surface (a box resting on a floor).

Cycles starts its rays exactly on the surface and skips only its own primitive, so a face
touching another face is occluded by it at distance 0 and bakes black.  embreex offers no
per-primitive filter, and offsetting the origin along the normal pushes it *through* a
coincident face.  So contact is found separately: a tiny probe segment, from just inside
the texel's face to just outside it (the same ULP offsets as the rays), is traced against
the other objects only.  Anything crossing that segment touches the texel.

Coincident faces within one object cannot be told apart this way; they bake as if the
other face were not there.
"""

import numpy as np

from .ray_offset import offset_ray_origin


def contact_mask(contact_tracer, surface):
    """(k,) bool: texels whose sample point lies on a face of another object."""
    inner = offset_ray_origin(surface.positions, -surface.geometric_normals)
    outer = offset_ray_origin(surface.positions, surface.geometric_normals)
    segment = outer - inner
    length = np.linalg.norm(segment, axis=1)
    return contact_tracer.occluded(inner, surface.geometric_normals, length)


def overlapping_instances(geometry, target_index: int, margin_scale: float = 1e-5):
    """Indices of the other instances whose bounds touch the target's bounds.

    Bounds are inflated by `margin_scale` × the scene's extent so exactly touching objects
    (the usual resting contact) are included.
    """
    ranges = geometry.instance_triangle_ranges
    start, stop = ranges[target_index]
    if stop == start:
        return []
    extent = float(np.ptp(geometry.vertices, axis=0).max()) if len(geometry.vertices) else 0.0
    margin = margin_scale * extent + 1e-6

    def bounds(first, last):
        pts = geometry.vertices[geometry.triangles[first:last].reshape(-1)]
        return pts.min(axis=0) - margin, pts.max(axis=0) + margin

    lo, hi = bounds(start, stop)
    result = []
    for other, (s, e) in enumerate(ranges):
        if other == target_index or e == s:
            continue
        olo, ohi = bounds(s, e)
        if np.all(olo <= hi) and np.all(ohi >= lo):
            result.append(other)
    return result
