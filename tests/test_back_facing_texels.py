"""Texels whose smooth normal points behind their face, and one mesh passing through itself.

Cycles' bake shades a texel as if a camera ray arrived along its smooth normal N; where
N · Ng < 0 the face is back-facing from there, so both normals turn over and the back of
the face is shaded (its rays start on that side, sampled around −N, valid where they
leave the back).  Suzanne's folds near the eyes have such texels.  The sheet below has
corner normals tilted 120° from its face normal: lit from above only by sun A and from
below only by sun B, it must bake sun B's light, as Cycles does (before, gibake baked
sun A's: the front of the face).

A small cube half inside a big one in the same mesh: the texels inside the big cube see
its inner (back) faces and get no light, those outside get the sun's; no contact test is
needed for that, the rays find the enclosing faces themselves.
"""

import math

import numpy as np
import pytest

from gibake.core.bake import bake
from gibake.core.geometry import MeshInstance
from gibake.core.lights import SceneLights, SunLight
from gibake.core.settings import BakeSettings
from gibake.core.texels import rasterize_texels

from scenes import box, floor, geometry_of

TILT = math.radians(120.0)
SHADING_NORMAL = np.array([math.sin(TILT), 0.0, math.cos(TILT)], np.float32)
# Unit directions toward each sun: A above the sheet (in front of its face), B below.
TOWARD_A = np.array([1.0, 0.0, 0.3]) / math.hypot(1.0, 0.3)
TOWARD_B = -TOWARD_A
STRENGTH_A, STRENGTH_B = 3.0, 1.0


def tilted_sheet(below=None):
    """A 2 × 2 sheet at z = 0 facing +z whose corner normals all lean 120° off its face,
    no shadow-terminator offset; `below`: an occluder box (lo, hi) or None."""
    sheet = floor("Sheet", half=1.0, is_target=True)
    sheet.corner_normals = np.tile(SHADING_NORMAL, (2, 3, 1))
    sheet.terminator_offset = 0.0
    instances = [sheet]
    if below is not None:
        instances.append(box("Blocker", *below))
    return geometry_of(*instances)


def two_suns():
    suns = [SunLight("A", -TOWARD_A, np.full(3, STRENGTH_A), 0.0),
            SunLight("B", -TOWARD_B, np.full(3, STRENGTH_B), 0.0)]
    return SceneLights(suns, None)


def sheet_values(geometry, scene_lights=None, **settings):
    settings = BakeSettings(**{"resolution": 16, "margin": 0, "bounces": 1, **settings})
    result = bake(geometry, [0], settings, scene_lights=scene_lights)
    pixels = result.lightmaps[0].pixels
    return pixels[..., :3][pixels[..., 3] == 1]


@pytest.mark.parametrize("method", ["brute", "path", "ic", "pbgi"])
def test_back_facing_texels_bake_the_back_of_the_face(method):
    # Cycles' rule: shading normal −N, face normal −Ng: sun B at cos(−N, toward B) counts,
    # sun A (behind −Ng) does not.
    expected = STRENGTH_B * float(np.dot(-SHADING_NORMAL, TOWARD_B)) / math.pi
    front = STRENGTH_A * float(np.dot(SHADING_NORMAL, TOWARD_A)) / math.pi
    assert expected == pytest.approx(0.2184, abs=1e-3) and front > 2.5 * expected
    values = sheet_values(tilted_sheet(), two_suns(), lighting="direct", method=method, samples=16,
                          record_rays=16)
    assert len(values) > 200
    np.testing.assert_allclose(values, expected, rtol=1e-4)


def test_back_facing_texels_see_the_occluders_behind_their_face():
    # AO from the back of the face: a slab just under the sheet closes most of its rays;
    # without it the open wedge is the same size on either side.
    open_ao = sheet_values(tilted_sheet(), lighting="ao", samples=64, ao_distance=1.0).mean()
    closed = sheet_values(tilted_sheet(below=((-3.0, -3.0, -0.5), (3.0, 3.0, -0.02))), lighting="ao",
                          samples=64, ao_distance=1.0).mean()
    assert open_ao > 0.05
    assert closed < 0.25 * open_ao


def cube_through_cube():
    """One mesh: a 2 m cube and a 1 m cube half inside it (x from 1.5 to 2.5), their UVs
    side by side; returns (geometry, the small cube's local triangle offset)."""
    big = box("Big", (0.0, 0.0, 0.0), (2.0, 2.0, 2.0), is_target=True)
    small = box("Small", (1.5, 0.5, 0.5), (2.5, 1.5, 1.5))
    uvs = np.concatenate([big.corner_uvs * np.float32([0.5, 1.0]),
                          small.corner_uvs * np.float32([0.5, 1.0]) + np.float32([0.5, 0.0])])
    mesh = MeshInstance(
        name="Cubes",
        local_positions=np.concatenate([big.local_positions, small.local_positions]),
        triangles=np.concatenate([big.triangles, small.triangles + len(big.local_positions)]),
        corner_normals=np.concatenate([big.corner_normals, small.corner_normals]),
        matrix_world=np.eye(4),
        corner_uvs=uvs,
        is_target=True,
    )
    return geometry_of(mesh), len(big.triangles)


def test_a_cube_half_inside_another_of_the_same_mesh_is_dark_inside_it():
    geometry, offset = cube_through_cube()
    toward = np.array([0.6, 0.0, 0.8])
    sun = SunLight("Sun", -toward, np.full(3, 2.0), 0.0)
    settings = BakeSettings(resolution=96, margin=0, lighting="direct", samples=16)
    pixels = bake(geometry, [0], settings, scene_lights=SceneLights([sun], None)).lightmaps[0].pixels
    mesh = geometry.instances[0]
    texels = rasterize_texels(mesh.corner_uvs, 96, 96)
    surface_x = (mesh.local_positions[mesh.triangles[texels.triangle]] * texels.barycentrics[:, :, None]).sum(axis=1)
    # The small cube's top face (its faces are BOX_FACES order: the second is +z).
    top = np.isin(texels.triangle, [offset + 2, offset + 3])
    value = pixels.reshape(-1, 4)[texels.texel_index, 0]
    inside = top & (surface_x[:, 0] < 1.9)
    outside = top & (surface_x[:, 0] > 2.1)
    assert inside.sum() > 20 and outside.sum() > 20
    np.testing.assert_array_equal(value[inside], 0.0)
    np.testing.assert_allclose(value[outside], 2.0 * 0.8 / math.pi, rtol=1e-4)
