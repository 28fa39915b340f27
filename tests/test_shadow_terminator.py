"""Cycles' shadow-terminator geometry offset and its bake footprint, in core alone.

A smooth low-poly sphere is shaded as a sphere; its shadow rays must leave from (close
to) that sphere too, or every facet shadows itself where the light is below its plane.
"""

import numpy as np

from gibake.core.direct import irradiance_from_lights
from gibake.core.lights import SunLight
from gibake.core.ray_kernels import BAKE_JITTER_TRIES, fill_footprint_rays
from gibake.core.ray_offset import offset_ray_origin
from gibake.core.shadow_terminator import smooth_surface_lift, smooth_surface_lifts, terminator_offset_amount
from gibake.core.tracer import Tracer


def octant_face():
    """The octahedron's face in the +x+y+z octant, inscribed in the unit sphere, with the
    sphere's normals at its corners."""
    corners = np.eye(3)
    return corners, corners.copy(), np.full(3, 1.0 / np.sqrt(3.0))


def test_lift_moves_a_facet_point_onto_the_sphere_its_normals_describe():
    corners, normals, face = octant_face()
    centroid = corners.mean(axis=0)
    lift = np.array(smooth_surface_lift(corners, normals, face, 1 / 3, 1 / 3, 1 / 3))
    # Worked by hand: h = 2/3 (the parabola; every corner's envelope allows it), so the
    # lift is (2/9, 2/9, 2/9) and the point moves from |p| = 0.577 to 0.962.
    np.testing.assert_allclose(lift, np.full(3, 2 / 9), atol=1e-12)
    assert abs(np.linalg.norm(centroid + lift) - 0.9623) < 1e-3
    # At a corner the point already lies on the sphere: no lift.
    assert np.allclose(smooth_surface_lift(corners, normals, face, 1.0, 0.0, 0.0), 0.0)
    # A flat face (corner normals = face normal) is its own smooth surface.
    flat = np.tile(face, (3, 1))
    assert np.allclose(smooth_surface_lift(corners, flat, face, 0.2, 0.3, 0.5), 0.0)
    # The batched form agrees with the single one.
    out = smooth_surface_lifts(corners[None], normals[None], face[None], np.array([[1 / 3, 1 / 3, 1 / 3]]),
                               np.empty((1, 3)))
    np.testing.assert_allclose(out[0], lift)


def test_offset_amount_fades_in_toward_either_horizon():
    cutoff = 0.1
    shading = np.array([0.9, 0.9, 0.05, 0.3, 0.3, 0.9])
    face = np.array([0.9, 0.05, 0.02, -0.01, 0.3, 0.9])
    amount = terminator_offset_amount(shading, face, cutoff)
    # Far above both horizons: none; the face's horizon near: 1 − NgL/cutoff; light below
    # the face's plane: all of it; shading horizon near: 2 − (NgL + NL)/cutoff, clamped.
    np.testing.assert_allclose(amount[[0, 1, 3, 4]], [0.0, 0.5, 1.0, 0.0])
    np.testing.assert_allclose(amount[2], 1.0)  # 2 − 0.07/0.1 = 1.3, clamped
    assert np.all(terminator_offset_amount(shading, face, 0.0) == 0.0)  # Geometry Offset 0: off


def low_poly_sphere(segments=8, rings=4):
    """A UV sphere of radius 1: (vertices (V, 3) float32, triangles (T, 3) int32)."""
    vertices = [(0.0, 0.0, 1.0)]
    for ring in range(1, rings):
        theta = np.pi * ring / rings
        for seg in range(segments):
            phi = 2 * np.pi * seg / segments
            vertices.append((np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)))
    vertices.append((0.0, 0.0, -1.0))
    triangles = []
    for seg in range(segments):
        triangles.append((0, 1 + seg, 1 + (seg + 1) % segments))
    for ring in range(rings - 2):
        top, bottom = 1 + ring * segments, 1 + (ring + 1) * segments
        for seg in range(segments):
            a, b = top + seg, top + (seg + 1) % segments
            c, d = bottom + seg, bottom + (seg + 1) % segments
            triangles += [(a, c, d), (a, d, b)]
    last = len(vertices) - 1
    base = 1 + (rings - 2) * segments
    for seg in range(segments):
        triangles.append((base + seg, last, base + (seg + 1) % segments))
    return np.array(vertices, np.float32), np.array(triangles, np.int32)


def test_smooth_low_poly_sphere_is_lit_up_to_its_smooth_terminator():
    vertices, triangles = low_poly_sphere()
    tracer = Tracer(vertices, triangles, threads=1)
    corners = vertices[triangles].astype(np.float64)
    face = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    face /= np.linalg.norm(face, axis=1, keepdims=True)
    normals = corners / np.linalg.norm(corners, axis=2, keepdims=True)  # a sphere's normals
    rng = np.random.default_rng(3)
    bary = rng.dirichlet(np.ones(3), size=(len(triangles), 64)).reshape(-1, 3)
    tri = np.repeat(np.arange(len(triangles)), 64)
    points = np.einsum("mc,mcj->mj", bary, corners[tri])
    shading = np.einsum("mc,mcj->mj", bary, normals[tri])
    shading /= np.linalg.norm(shading, axis=1, keepdims=True)
    ground = face[tri]
    sun_toward = np.array([1.0, 0.0, 0.3]) / np.linalg.norm([1.0, 0.0, 0.3])
    sun = SunLight("Sun", -sun_toward, np.ones(3), 0.0)
    shading_cos, face_cos = shading @ sun_toward, ground @ sun_toward
    band = (shading_cos > 0.02) & (face_cos < 0.0)  # lit as a sphere, behind the facet's plane
    assert band.sum() > 30
    origins = offset_ray_origin(points.astype(np.float32), ground.astype(np.float32))
    lifts = smooth_surface_lifts(corners[tri].astype(np.float32), normals[tri].astype(np.float32),
                                 ground.astype(np.float32), bary, np.empty((len(tri), 3)))

    def lit(offset):
        e = irradiance_from_lights(tracer, [sun], origins, shading, ground, np.random.default_rng(0),
                                   lifts=lifts, geometry_offset=offset)[:, 0]
        return e / np.maximum(shading_cos, 1e-9)  # 1 = lit as the smooth sphere would be

    with_offset, without = lit(0.1), lit(0.0)
    assert np.all(without[band] == 0.0)  # the facets shadow themselves (offset off, as before)
    assert with_offset[band].mean() > 0.9, with_offset[band].mean()
    # Away from the terminator nothing changes.
    clear = face_cos > 0.15
    np.testing.assert_array_equal(with_offset[clear], without[clear])


def test_footprint_points_off_the_triangle_are_drawn_again_inside_it():
    # A texel whose centre lies on a right triangle's long edge (a quad's diagonal): its
    # footprint points must lie both in the footprint square and in the triangle, uniformly
    # over the half of the square inside (Cycles redraws; mirroring back would land points
    # outside the square and crowd the edge).
    corners = np.array([[[0, 0, 0], [10, 0, 0], [0, 10, 0]]], np.float32)
    bary = np.array([[0.0, 0.5, 0.5]])  # the point (5, 5, 0), on the edge x + y = 10
    bary_axes = np.array([[[-0.1, 0.1, 0.0], [-0.1, 0.0, 0.1]]])  # a texel is 1 × 1 here
    axes = np.array([[[1, 0, 0], [0, 1, 0]]], np.float32)
    centre = np.array([[5, 5, 0]], np.float32)
    up = np.array([[0, 0, 1]], np.float32)
    samples, patterns, half = 4096, 64, 0.25
    rng = np.random.default_rng(2)
    jitter = ((rng.random((patterns, samples, 2)) - 0.5) * 2 * half).astype(np.float32)
    out_o = np.empty((samples, 3), np.float32)
    fill_footprint_rays(offset_ray_origin(centre, up), axes, np.eye(3, dtype=np.float32)[None], up,
                        np.zeros(1, bool), np.zeros(1, bool), bary, bary_axes, corners, np.tile(up, (1, 3, 1)),
                        np.array([[1.0, 0.0]], np.float32), np.tile(np.float32([0, 0, 1]), (1, samples, 1)),
                        jitter, np.zeros(1, np.int64), np.zeros(1, np.int64), np.float32(1.0), out_o,
                        np.empty((samples, 3), np.float32), np.empty(samples, np.float32),
                        np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32), np.zeros(1, np.int64), 0,
                        samples)
    offset = out_o[:, :2] - 5.0
    assert np.all(np.abs(offset) <= half + 1e-5)
    assert np.all(offset.sum(axis=1) <= 1e-5)
    # Centroid of the half square below the diagonal: (−half/3, −half/3); the fraction of
    # points that gave up after BAKE_JITTER_TRIES draws (at the centre) is 2^−10.
    np.testing.assert_allclose(offset.mean(axis=0), -half / 3, atol=0.004)
    assert np.mean(np.all(offset == 0.0, axis=1)) < 4 * 0.5 ** BAKE_JITTER_TRIES + 1e-3
