"""Point-based GI against analytic answers (REFERENCE §3 cases): view factors of a disk,
a floor beside a wall, AO within a distance, a plane under a uniform sky, the closed
emissive box (furnace)."""

import math

import numpy as np
import pytest

from gibake.core.lights import WorldLight
from scenes import box, floor, quad

from pbgi_helpers import FINE, disk, emission_only, pbgi_scene, world_points


def disk_view_factor(radius, height, offset):
    """View factor from a point parallel to a disk, `offset` from its axis."""
    h2, a2, r2 = height * height, offset * offset, radius * radius
    return 0.5 * (1.0 - (h2 + a2 - r2) / math.sqrt((h2 + a2 + r2) ** 2 - 4.0 * a2 * r2))


def polygon_view_factor(normal, corners):
    """Exact view factor from a point at the origin with unit `normal` to a planar polygon
    (corners (n, 3), wholly above the point's horizon): Lambert's edge sum."""
    total = 0.0
    for i in range(len(corners)):
        a, b = np.asarray(corners[i], float), np.asarray(corners[(i + 1) % len(corners)], float)
        cross = np.cross(a, b)
        angle = math.atan2(np.linalg.norm(cross), a @ b)
        total += angle * (cross @ normal) / np.linalg.norm(cross)
    return abs(total) / (2.0 * math.pi)


def patch(**kw):
    """A 0.1 × 0.1 target patch at the origin facing +z: its texels are nearly one point."""
    return floor("Patch", half=0.05, is_target=True, **kw)


@pytest.mark.parametrize("height", [0.5, 1.0, 2.0])
def test_emitting_disk_on_the_axis_gives_its_view_factor(height):
    scene, geometry, (surface,) = pbgi_scene([patch(), disk("Disk", 1.0, height, segments=256, emission=1.0)], 8,
                                             occluder_receivers=False, **FINE)
    values = scene.split_rows(emission_only(scene))[0][:, 0]
    offset = np.linalg.norm(world_points(geometry, surface)[:, :2], axis=1)
    expected = np.array([disk_view_factor(1.0, height, a) for a in offset])
    # Clusters are drawn as the hulls of their pieces (here slivers of the disk's fan, the
    # hardest case): within 0.4 % of the 256-gon's view factor.
    np.testing.assert_allclose(values, expected, rtol=4e-3)


@pytest.mark.parametrize("height", [0.5, 2.0])
def test_occluding_disk_on_the_axis_occludes_its_view_factor(height):
    scene, geometry, (surface,) = pbgi_scene([patch(), disk("Disk", 1.0, height, segments=256)], 8, **FINE)
    ao = scene.split_rows(scene.ambient_occlusion(np.inf))[0]
    offset = np.linalg.norm(world_points(geometry, surface)[:, :2], axis=1)
    expected = np.array([1.0 - disk_view_factor(1.0, height, a) for a in offset])
    np.testing.assert_allclose(ao, expected, atol=3e-3)


def wall(distance, height, half_width=50.0):
    """A wall in the plane x = distance facing −x, from z = 0 up to `height`."""
    x, w = distance, half_width
    return quad("Wall", [(x, -w, 0.0), (x, -w, height), (x, w, height), (x, w, 0.0)])


@pytest.mark.parametrize("distance,height", [(0.5, 1.0), (2.0, 1.0), (1.0, 200.0)])
def test_floor_beside_a_wall(distance, height):
    """A floor point d from a wall of height H occludes ½ (1 − d / √(d² + H²)) when the wall
    is infinitely wide (and ½ at any distance when it is infinitely high); this wall is 100
    wide, so each texel is held to its exact view factor of it."""
    inst = wall(distance, height)
    scene, geometry, (surface,) = pbgi_scene([patch(), inst], 4, **FINE)
    ao = scene.split_rows(scene.ambient_occlusion(np.inf))[0]
    points = world_points(geometry, surface)
    expected = np.array([1.0 - polygon_view_factor(np.array([0.0, 0.0, 1.0]), inst.local_positions - p)
                         for p in points])
    infinite = 1.0 - 0.5 * (1.0 - distance / math.hypot(distance, height))
    assert abs(expected.mean() - infinite) < 0.006
    np.testing.assert_allclose(ao, expected, atol=1.5e-3)


@pytest.mark.parametrize("a", [0.25, 0.5, 0.8])
def test_ao_distance_cuts_a_wall(a):
    """A wall at distance d = a·r with AO distance r: occlusion (acos a − a √(1 − a²)) / π."""
    r = 1.0
    scene, geometry, (surface,) = pbgi_scene([patch(), wall(a * r, 100.0)], 4)
    ao = scene.split_rows(scene.ambient_occlusion(r))[0]
    # Each texel at its own distance from the wall (the patch spans ±0.05).
    local = (a * r - world_points(geometry, surface)[:, 0]) / r
    expected = 1.0 - (np.arccos(local) - local * np.sqrt(1.0 - local * local)) / math.pi
    # Surfels straddling the AO distance count whole or not at all (by their centres).
    np.testing.assert_allclose(ao, expected, atol=0.01)


@pytest.mark.parametrize("ratio", [0.3, 0.7, 1.5])
def test_ao_distance_cuts_a_ceiling(ratio):
    """A ceiling at height h = ratio · r: occlusion max(0, 1 − h²/r²)."""
    r, w = 1.0, 50.0
    ceiling = quad("Ceiling", [(-w, -w, ratio), (-w, w, ratio), (w, w, ratio), (w, -w, ratio)])
    scene, _, _ = pbgi_scene([patch(), ceiling], 4)
    ao = scene.split_rows(scene.ambient_occlusion(r))[0]
    expected = 1.0 - max(0.0, 1.0 - ratio * ratio)
    np.testing.assert_allclose(ao, expected, atol=0.01)


def test_plane_under_a_uniform_sky_sees_exactly_the_sky():
    radiance = np.array([0.3, 0.4, 0.6])
    scene, _, _ = pbgi_scene([floor("Ground", half=2.0, is_target=True)], 8)
    values = scene.split_rows(scene.gather(np.zeros((scene.cloud.row_count, 3), np.float32),
                                           world=WorldLight(radiance)))[0]
    np.testing.assert_allclose(values, np.broadcast_to(radiance, values.shape), rtol=1e-5)


def closed_room(emission, albedo):
    """A 4 m cube seen from inside (faces turned inward), emitting and reflecting."""
    room = box("Room", [-2, -2, 0], [2, 2, 4], is_target=True)
    room.triangles = room.triangles[:, ::-1].copy()
    room.corner_normals = -room.corner_normals[:, ::-1]
    room.corner_uvs = room.corner_uvs[:, ::-1].copy()
    room.triangle_emission = np.full((len(room.triangles), 3), emission, np.float32)
    room.triangle_albedo = np.full((len(room.triangles), 3), albedo, np.float32)
    return room


@pytest.mark.parametrize("bounces", [0, 1, 3])
def test_closed_emissive_box_furnace(bounces):
    """Emission Le, albedo ρ: after k bounces Le (1 − ρ^(k+1)) / (1 − ρ) everywhere."""
    le, rho = 1.0, 0.5
    scene, _, _ = pbgi_scene([closed_room(le, rho)], 24, **FINE)
    direct = emission_only(scene)
    light = direct + scene.indirect(direct, bounces)
    values = scene.split_rows(light)[0][:, 0]
    expected = le * (1.0 - rho ** (bounces + 1)) / (1.0 - rho)
    assert abs(values.mean() / expected - 1.0) < 0.005
    # Per texel the hemicube misses at most a sliver along the room's edges.
    assert np.abs(values / expected - 1.0).max() < 0.03


def test_irradiance_at_points_matches_the_texels():
    """PBGI at arbitrary points (what a cache record would ask) equals it at the texels."""
    # Every texel rendered (no lattice interpolation), so each one is its own receiver's value.
    scene, geometry, (surface,) = pbgi_scene([patch(), disk("Disk", 1.0, 1.0, segments=64, emission=1.0)], 4,
                                             occluder_receivers=False, lattice_stride=1)
    texels = scene.split_rows(emission_only(scene))[0]
    zero = np.zeros((scene.cloud.row_count, 3), np.float32)
    points = scene.irradiance_at(surface.positions, surface.shading_normals, zero, with_emission=True)
    # Texels across the patch's edges average footprint points instead of their centres.
    inside = surface.footprint_inside
    assert inside.sum() >= 4
    np.testing.assert_allclose(points[inside], texels[inside], rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("case", ["emitting disk", "occluding disk", "wall", "furnace"])
def test_defaults_within_stated_bounds(case):
    """The default settings (a cut of 0.3 sr, an 8-pixel raster, lattice tolerance 0.15)
    on the cases above: clusters drawn whole up to 0.3 sr overhang the disk's rim (its
    fan's slivers) and a coarser raster weighs its pixels coarser, so the bounds are
    wider than at FINE (docs/pbgi.md has the figures)."""
    if case in ("emitting disk", "occluding disk"):
        for height in (0.5, 1.0, 2.0):
            emit = case == "emitting disk"
            scene, geometry, (surface,) = pbgi_scene(
                [patch(), disk("Disk", 1.0, height, segments=256, emission=1.0 if emit else None)], 8,
                occluder_receivers=False)
            offset = np.linalg.norm(world_points(geometry, surface)[:, :2], axis=1)
            expected = np.array([disk_view_factor(1.0, height, a) for a in offset])
            if emit:
                np.testing.assert_allclose(scene.split_rows(emission_only(scene))[0][:, 0], expected, rtol=0.06)
            else:
                ao = scene.split_rows(scene.ambient_occlusion(np.inf))[0]
                np.testing.assert_allclose(ao, 1.0 - expected, atol=0.02)
    elif case == "wall":
        for distance, height in ((0.5, 1.0), (2.0, 1.0), (1.0, 200.0)):
            inst = wall(distance, height)
            scene, geometry, (surface,) = pbgi_scene([patch(), inst], 4)
            ao = scene.split_rows(scene.ambient_occlusion(np.inf))[0]
            expected = np.array([1.0 - polygon_view_factor(np.array([0.0, 0.0, 1.0]), inst.local_positions - p)
                                 for p in world_points(geometry, surface)])
            np.testing.assert_allclose(ao, expected, atol=0.008)
    else:
        le, rho = 1.0, 0.5
        scene, _, _ = pbgi_scene([closed_room(le, rho)], 24)
        direct = emission_only(scene)
        for bounces in (0, 3):
            values = scene.split_rows(direct + scene.indirect(direct, bounces))[0][:, 0]
            expected = le * (1.0 - rho ** (bounces + 1)) / (1.0 - rho)
            assert abs(values.mean() / expected - 1.0) < 0.008
