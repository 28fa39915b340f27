"""Scene arrays: the world-space triangles that a bake traces against and bakes onto.

The Blender side (addon/export.py) fills one `MeshInstance` per evaluated object instance;
`build_scene_geometry` validates them, applies transforms in float64, and packs every
triangle into one array set for the tracer.  Positions are stored relative to the scene's
bounding-box centre (`origin_shift`) because float32 loses precision far from the origin
(REFERENCE.md §5): a mesh at 1e4 units bakes like one at the origin.
"""

from dataclasses import dataclass, field

import numpy as np

from .errors import BakeInputError

# A triangle whose doubled area is below this fraction of its squared longest edge is a
# sliver or a point: it has no usable normal and is neither traced nor baked.
DEGENERATE_RELATIVE_AREA = 1e-12


@dataclass
class MeshInstance:
    """One object instance as exported from the evaluated depsgraph.

    name: the object's name (instances of it share it).
    local_positions: (v, 3) float32 object-space vertex positions.
    triangles: (t, 3) int32 vertex indices.
    corner_normals: (t, 3, 3) float32 object-space split normals per triangle corner
        (flat/smooth faces and custom normals already resolved by Blender).
    matrix_world: (4, 4) float64.
    corner_uvs: (t, 3, 2) float32 per-corner UVs of the bake UV map, or None.
    is_target: baked onto (True) or only an occluder (False).
    triangle_emission: (t, 3) float32 emitted radiance per triangle (its material's
        Emission colour × strength), or None for a mesh that emits nothing.
    triangle_albedo: (t, 3) float32 diffuse albedo per triangle, or None (grey 0.8).
    """

    name: str
    local_positions: np.ndarray
    triangles: np.ndarray
    corner_normals: np.ndarray
    matrix_world: np.ndarray
    corner_uvs: np.ndarray = None
    is_target: bool = False
    triangle_emission: np.ndarray = None
    triangle_albedo: np.ndarray = None


@dataclass
class SceneGeometry:
    """All traceable triangles of a scene, world space, recentred.

    vertices: (V, 3) float32 world positions minus `origin_shift`.
    triangles: (T, 3) int32 indices into vertices (non-degenerate triangles only).
    corner_normals: (T, 3, 3) float32 unit world-space split normals.
    geometric_normals: (T, 3) float32 unit face normals (winding order, mirrored
        transforms corrected).
    triangle_instance: (T,) int32 index into `instances`.
    origin_shift: (3,) float64.
    instance_triangle_ranges: list of (start, stop) into the triangle arrays.
    triangle_emission: (T, 3) float32 emitted radiance per triangle (zeros: none).
    triangle_albedo: (T, 3) float32 diffuse albedo per triangle.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    corner_normals: np.ndarray
    geometric_normals: np.ndarray
    triangle_instance: np.ndarray
    origin_shift: np.ndarray
    instances: list
    instance_triangle_ranges: list = field(default_factory=list)
    kept_local_triangles: list = field(default_factory=list)
    triangle_emission: np.ndarray = None
    triangle_albedo: np.ndarray = None

    @property
    def triangle_count(self) -> int:
        return len(self.triangles)


def _transform_points(matrix, points):
    """(4, 4) float64 × (v, 3) → (v, 3) float64."""
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def _transform_normals(matrix, normals):
    """Normals transform by the inverse transpose; returns unit (…, 3) float64."""
    linear = matrix[:3, :3]
    try:
        normal_matrix = np.linalg.inv(linear).T
    except np.linalg.LinAlgError:
        normal_matrix = linear
    out = normals @ normal_matrix.T
    length = np.linalg.norm(out, axis=-1, keepdims=True)
    return out / np.where(length > 0.0, length, 1.0)


def _check_instance(inst: MeshInstance):
    if not np.all(np.isfinite(inst.local_positions)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(inst.local_positions), axis=1)))
        raise BakeInputError(f"object '{inst.name}' has {bad} non-finite vertex position(s)")
    if not np.all(np.isfinite(inst.matrix_world)):
        raise BakeInputError(f"object '{inst.name}' has a non-finite transform")
    if inst.triangles.size and (
        inst.triangles.min() < 0 or inst.triangles.max() >= len(inst.local_positions)
    ):
        raise BakeInputError(f"object '{inst.name}' has triangle indices out of range")


def build_scene_geometry(instances) -> SceneGeometry:
    """Validate, transform and concatenate mesh instances.

    Raises BakeInputError naming the object for non-finite vertices or transforms, and for a
    target whose every triangle has zero area.
    """
    world_vertex_blocks, tri_blocks, normal_blocks, gnormal_blocks, owner_blocks = [], [], [], [], []
    emission_blocks, albedo_blocks = [], []
    kept_local = []
    world_points_all = []
    for inst in instances:
        _check_instance(inst)
        world_points_all.append(_transform_points(inst.matrix_world, inst.local_positions.astype(np.float64)))
    if world_points_all and any(len(p) for p in world_points_all):
        stacked = np.concatenate([p for p in world_points_all if len(p)])
        origin_shift = 0.5 * (stacked.min(axis=0) + stacked.max(axis=0))
    else:
        origin_shift = np.zeros(3)

    ranges = []
    vertex_base = 0
    triangle_base = 0
    for index, (inst, world) in enumerate(zip(instances, world_points_all)):
        tris = np.asarray(inst.triangles, dtype=np.int64).reshape(-1, 3)
        p0, p1, p2 = (world[tris[:, k]] for k in range(3))
        cross = np.cross(p1 - p0, p2 - p0)
        double_area = np.linalg.norm(cross, axis=1)
        longest_sq = np.max(
            [np.sum((p1 - p0) ** 2, 1), np.sum((p2 - p1) ** 2, 1), np.sum((p0 - p2) ** 2, 1)], axis=0
        ) if len(tris) else np.zeros(0)
        keep = double_area > DEGENERATE_RELATIVE_AREA * np.maximum(longest_sq, 1e-300)
        if inst.is_target and len(tris) and not keep.any():
            raise BakeInputError(f"object '{inst.name}' has only zero-area faces")
        kept = np.flatnonzero(keep)
        kept_local.append(kept)
        geometric = cross[kept] / double_area[kept, None]
        if np.linalg.det(inst.matrix_world[:3, :3]) < 0.0:
            # A mirroring transform reverses the winding; Blender's face normal does not flip.
            geometric = -geometric
        corner = np.asarray(inst.corner_normals, dtype=np.float64).reshape(-1, 3, 3)[kept]
        corner = _transform_normals(inst.matrix_world, corner)
        # A shading normal that is zero or not finite (broken custom normals) falls back to
        # the face normal rather than producing NaN directions.
        bad_corner = ~np.all(np.isfinite(corner), axis=2) | (np.linalg.norm(corner, axis=2) < 0.5)
        if bad_corner.any():
            corner[bad_corner] = np.repeat(geometric[:, None, :], 3, axis=1)[bad_corner]
        world_vertex_blocks.append(world - origin_shift)
        tri_blocks.append(tris[kept] + vertex_base)
        normal_blocks.append(corner)
        gnormal_blocks.append(geometric)
        owner_blocks.append(np.full(len(kept), index, dtype=np.int32))
        albedo = inst.triangle_albedo
        albedo_blocks.append(np.full((len(kept), 3), 0.8, np.float32) if albedo is None
                             else np.asarray(albedo, dtype=np.float32).reshape(-1, 3)[kept])
        emission = inst.triangle_emission
        emission_blocks.append(np.zeros((len(kept), 3), np.float32) if emission is None
                               else np.asarray(emission, dtype=np.float32).reshape(-1, 3)[kept])
        ranges.append((triangle_base, triangle_base + len(kept)))
        vertex_base += len(world)
        triangle_base += len(kept)

    def cat(blocks, shape, dtype):
        return np.concatenate(blocks).astype(dtype) if blocks else np.zeros(shape, dtype)

    return SceneGeometry(
        vertices=cat(world_vertex_blocks, (0, 3), np.float32),
        triangles=cat(tri_blocks, (0, 3), np.int32),
        corner_normals=cat(normal_blocks, (0, 3, 3), np.float32),
        geometric_normals=cat(gnormal_blocks, (0, 3), np.float32),
        triangle_instance=cat(owner_blocks, (0,), np.int32),
        origin_shift=origin_shift,
        instances=list(instances),
        instance_triangle_ranges=ranges,
        kept_local_triangles=kept_local,
        triangle_emission=cat(emission_blocks, (0, 3), np.float32),
        triangle_albedo=cat(albedo_blocks, (0, 3), np.float32),
    )
