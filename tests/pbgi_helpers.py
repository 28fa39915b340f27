"""Scenes and drivers for the PBGI tests: core.pbgi driven directly, no bpy."""

import math

import numpy as np

from gibake.core.contact import contact_probe_for
from gibake.core.geometry import MeshInstance, build_scene_geometry
from gibake.core.pbgi import PbgiScene, PbgiSettings
from gibake.core.pbgi_points import TargetTexels
from gibake.core.texel_rays import contact_states
from gibake.core.texels import rasterize_texels, texel_surface


# The fine settings the analytic and artifact bounds below hold at (the defaults trade a
# coarser cut and raster for speed; tests of the defaults state their own bounds).
FINE = {"max_solid_angle": 0.03, "raster_resolution": 10, "lattice_tolerance": 0.05}


def disk(name, radius, z, segments=128, facing=-1.0, emission=None):
    """A flat disk (triangle fan) of `radius` in the plane z, facing ±z."""
    angles = np.arange(segments) * 2.0 * math.pi / segments
    ring = np.stack([radius * np.cos(angles), radius * np.sin(angles), np.full(segments, z)], axis=1)
    positions = np.vstack([[0.0, 0.0, z], ring]).astype(np.float32)
    triangles = np.array([[0, 1 + i, 1 + (i + 1) % segments] for i in range(segments)], np.int32)
    if facing < 0:
        triangles = triangles[:, [0, 2, 1]]
    normal = np.array([0.0, 0.0, facing], np.float32)
    inst = MeshInstance(name, positions, triangles, np.tile(normal, (segments, 3, 1)), np.eye(4))
    if emission is not None:
        inst.triangle_emission = np.full((segments, 3), emission, np.float32)
    return inst


def polygon_area(radius, segments):
    """Area of the regular polygon `disk` builds (its view factor is not the circle's)."""
    return 0.5 * segments * radius * radius * math.sin(2.0 * math.pi / segments)


def pbgi_scene(instances, resolution, contact=True, threads=2, **settings):
    """(PbgiScene, geometry, [TexelSurface per target]) of MeshInstances; targets are the
    instances with is_target, baked at `resolution` on their own UVs."""
    geometry = build_scene_geometry(list(instances))
    targets, surfaces, states, probes = [], [], [], []
    for index, inst in enumerate(instances):
        if not inst.is_target:
            continue
        kept = geometry.kept_local_triangles[index]
        texels = rasterize_texels(np.asarray(inst.corner_uvs)[kept], resolution, resolution)
        start, _ = geometry.instance_triangle_ranges[index]
        surface = texel_surface(texels, geometry, start)
        targets.append(TargetTexels(index, inst.corner_uvs, resolution, texels))
        surfaces.append(surface)
        probe = contact_probe_for(geometry, index) if contact else None
        probes.append(probe)
        states.append(contact_states(probe, surface))
    scene = PbgiScene.build(geometry, targets, surfaces, PbgiSettings(**settings), states, probes, threads=threads)
    scene.test_targets = targets
    for probe in probes:
        if probe is not None:
            probe.tracer.close()
    return scene, geometry, surfaces


def world_points(geometry, surface):
    """(k, 3) float64 world positions of a surface's texels."""
    return surface.positions.astype(np.float64) + geometry.origin_shift


def emission_only(scene):
    """E/π per row from the surfels' emission alone (light 0)."""
    return scene.gather(np.zeros((scene.cloud.row_count, 3), np.float32), with_emission=True)
