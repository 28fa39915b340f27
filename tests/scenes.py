"""Synthetic scenes for core tests: MeshInstances built from NumPy, no bpy.

Every helper returns a core.geometry.MeshInstance with identity transform unless given one.
"""

import numpy as np

from gibake.core.geometry import MeshInstance, build_scene_geometry
from gibake.core.texels import TexelSurface


def quad(name, corners, uv_corners=None, is_target=False, matrix=None):
    """A planar quad from 4 corners (counter-clockwise seen from its front side)."""
    positions = np.asarray(corners, dtype=np.float32)
    triangles = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)
    normal = np.cross(positions[1] - positions[0], positions[2] - positions[0])
    normal = normal / np.linalg.norm(normal)
    corner_normals = np.tile(normal.astype(np.float32), (2, 3, 1))
    uvs = None
    if uv_corners is not None:
        uv = np.asarray(uv_corners, dtype=np.float32)
        uvs = uv[triangles]
    return MeshInstance(
        name=name,
        local_positions=positions,
        triangles=triangles,
        corner_normals=corner_normals,
        matrix_world=np.eye(4) if matrix is None else np.asarray(matrix, dtype=np.float64),
        corner_uvs=uvs,
        is_target=is_target,
    )


def floor(name="Floor", half=1.0, z=0.0, **kw):
    """Square in the plane z, facing +z, with the unit UV square."""
    h = half
    return quad(name, [(-h, -h, z), (h, -h, z), (h, h, z), (-h, h, z)],
                uv_corners=[(0, 0), (1, 0), (1, 1), (0, 1)], **kw)


BOX_FACES = [  # corner indices of a unit box, counter-clockwise from outside
    (0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7),
]


def box(name, lo, hi, is_target=False, with_uvs=True):
    """Axis-aligned closed box with outward faces; UVs: six faces in a 3×2 grid."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    corners = np.array([[x, y, z] for z in (lo[2], hi[2]) for (x, y) in
                        ((lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1]))])
    positions, triangles, normals, uvs = [], [], [], []
    for f, face in enumerate(BOX_FACES):
        p = corners[list(face)]
        n = np.cross(p[1] - p[0], p[2] - p[0])
        n /= np.linalg.norm(n)
        base = len(positions)
        positions.extend(p)
        triangles.extend([[base, base + 1, base + 2], [base, base + 2, base + 3]])
        normals.extend([[n] * 3] * 2)
        cx, cy = f % 3, f // 3
        cell = [((cx + 0.05 + 0.9 * u) / 3.0, (cy + 0.05 + 0.9 * v) / 2.0)
                for u, v in ((0, 0), (1, 0), (1, 1), (0, 1))]
        uvs.extend([[cell[0], cell[1], cell[2]], [cell[0], cell[2], cell[3]]])
    return MeshInstance(
        name=name,
        local_positions=np.array(positions, dtype=np.float32),
        triangles=np.array(triangles, dtype=np.int32),
        corner_normals=np.array(normals, dtype=np.float32),
        matrix_world=np.eye(4),
        corner_uvs=np.array(uvs, dtype=np.float32) if with_uvs else None,
        is_target=is_target,
    )


def points_facing(points, normal, shift=None):
    """A TexelSurface of points sharing one normal (shading = geometric).

    points: (k, 3) world positions; shift: the geometry's origin_shift to subtract.
    """
    points = np.asarray(points, dtype=np.float64)
    if shift is not None:
        points = points - shift
    n = np.tile(np.asarray(normal, dtype=np.float32), (len(points), 1))
    return TexelSurface(
        positions=points.astype(np.float32),
        shading_normals=n,
        geometric_normals=n.copy(),
        scene_triangle=np.zeros(len(points), np.int32),
    )


def geometry_of(*instances):
    return build_scene_geometry(list(instances))
