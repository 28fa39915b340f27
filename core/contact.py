"""Contact: surface points that lie on another object's surface (a box resting on a floor).

Cycles starts its rays exactly on the surface and skips only its own primitive, so a face
touching another face is occluded by it at distance 0 and bakes black.  embreex offers no
per-primitive filter, and offsetting the origin along the normal pushes it *through* a
coincident face.  So contact is found separately: a tiny probe segment, from just inside
the surface to just outside it (the same ULP offsets as the rays), is traced against the
other objects only.  Anything crossing that segment touches the point.

Per texel, five probes (centre and footprint corners) classify it as free, fully in
contact (every ray blocked, none traced), or partly in contact, where each ray's own
footprint point is probed: a texel on a box's outline bakes the covered fraction, as
Cycles' footprint jitter does.

Coincident faces within one object cannot be told apart this way; they bake as if the
other face were not there.
"""

import numpy as np

from .ray_offset import offset_ray_origin
from .texels import FOOTPRINT_HALF

FREE, PARTIAL, FULL = 0, 1, 2


def points_in_contact(contact_tracer, points, normals):
    """(m,) bool: which surface points (m, 3) with unit normals (m, 3) touch another object."""
    inner = offset_ray_origin(points, -normals)
    outer = offset_ray_origin(points, normals)
    length = np.linalg.norm(outer - inner, axis=1)
    return contact_tracer.occluded(inner, normals, length)


def texel_contact_states(contact_tracer, surface):
    """(k,) int8 FREE / PARTIAL / FULL from probes at the centre and the footprint corners."""
    count = len(surface.positions)
    h = FOOTPRINT_HALF
    offsets = [(0.0, 0.0), (-h, -h), (h, -h), (h, h), (-h, h)]
    hits = np.zeros((count, len(offsets)), dtype=bool)
    for column, (dx, dy) in enumerate(offsets):
        points = surface.positions
        if surface.position_dx is not None and (dx or dy):
            points = (points + np.float32(dx) * surface.position_dx + np.float32(dy) * surface.position_dy)
        hits[:, column] = points_in_contact(contact_tracer, points.astype(np.float32), surface.geometric_normals)
    states = np.full(count, PARTIAL, dtype=np.int8)
    states[~hits.any(axis=1)] = FREE
    states[hits.all(axis=1)] = FULL
    return states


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
