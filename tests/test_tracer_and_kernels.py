"""The tracer's contract and the compiled ray kernel against the NumPy reference code."""

import numpy as np

from gibake.core.ray_kernels import SKIP_DISTANCE, _offset_coordinate, fill_footprint_rays, warm_up
from gibake.core.ray_offset import offset_ray_origin
from gibake.core.tracer import Tracer


def one_triangle_tracer(threads=1):
    vertices = np.array([[0, 0, 1], [1, 0, 1], [0, 1, 1]], np.float32)
    return Tracer(vertices, np.array([[0, 1, 2]], np.int32), threads=threads)


def test_skip_distance_reports_occluded_without_a_hit():
    # The AO kernel marks rays known to be blocked with SKIP_DISTANCE; embreex must report
    # them occluded even when they point away from all geometry.
    with one_triangle_tracer() as tracer:
        origins = np.zeros((3, 3), np.float32) + np.float32(0.2)
        origins[:, 2] = 0.0
        directions = np.array([[0, 0, 1], [0, 0, -1], [0, 0, -1]], np.float32)
        lengths = np.array([2.0, 2.0, SKIP_DISTANCE], np.float32)
        assert tracer.occluded(origins, directions, lengths).tolist() == [True, False, True]


def test_intersect_reports_triangle_distance_and_barycentrics():
    with one_triangle_tracer() as tracer:
        tri, t, u, v = tracer.intersect(np.array([[0.25, 0.25, 0.0], [2, 2, 0]], np.float32),
                                        np.array([[0, 0, 1], [0, 0, 1]], np.float32))
        assert tri.tolist() == [0, -1]
        assert abs(t[0] - 1.0) < 1e-6 and abs(u[0] - 0.25) < 1e-6 and abs(v[0] - 0.25) < 1e-6


def test_kernel_offset_matches_numpy_offset():
    rng = np.random.default_rng(0)
    points = (rng.normal(size=(2000, 3)) * np.array([1e-3, 1.0, 1e4])).astype(np.float32)
    normals = rng.normal(size=(2000, 3)).astype(np.float32)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    expected = offset_ray_origin(points, normals)
    got = np.array([[_offset_coordinate(np.float32(p), n) for p, n in zip(pt, nr)]
                    for pt, nr in zip(points, normals)], np.float32)
    # Same ULP step, except where the step crosses a power of two (one ULP apart there).
    ulp = np.spacing(np.abs(expected))
    assert np.all(np.abs(got - expected) <= ulp)


def test_kernel_rays_leave_the_footprint_inside_the_triangle():
    # One edge texel of a right triangle: every origin must lie on the triangle (z = 0 up to
    # the offset) and within its bounds, however far the footprint pokes out.
    corners = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], np.float32)
    bary = np.array([[0.02, 0.02, 0.96]])  # near the corner (0, 1)
    step = 0.1
    # The texel steps +x (bary: −step on corner 0, +step on corner 1) and +y (corner 2).
    bary_axes = np.array([[[-step, step, 0.0], [-step, 0.0, step]]])
    axes = np.array([[[step, 0, 0], [0, step, 0]]], np.float32)
    centre = np.einsum("c,cj->j", bary[0], corners[0].astype(np.float64)).astype(np.float32)[None]
    samples = 64
    rng = np.random.default_rng(1)
    jitter = ((rng.random((1, samples, 2)) - 0.5) * 4.0).astype(np.float32)  # up to ±2 texels
    frames = np.eye(3, dtype=np.float32)[None]
    directions = np.tile(np.array([0, 0, 1], np.float32), (1, samples, 1))
    out_o = np.empty((samples, 3), np.float32)
    out_d = np.empty((samples, 3), np.float32)
    out_t = np.empty(samples, np.float32)
    up = np.array([[0, 0, 1]], np.float32)
    corner_normals = np.tile(up, (1, 3, 1))
    fill_footprint_rays(offset_ray_origin(centre, up), axes, frames, up, np.zeros(1, bool), np.zeros(1, bool),
                        bary, bary_axes, corners, corner_normals, np.array([[1.0, 0.0]], np.float32), directions,
                        jitter, np.zeros(1, np.int64), np.zeros(1, np.int64), np.float32(1.0), out_o, out_d, out_t,
                        np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32), np.zeros(1, np.int64), 0, samples)
    assert np.all(out_o[:, 2] > 0) and np.all(out_o[:, 2] < 1e-4)
    assert np.all(out_o[:, :2] >= -1e-6) and np.all(out_o[:, 0] + out_o[:, 1] <= 1 + 1e-5)
    assert np.all(out_t == 1.0) and np.allclose(out_d, directions[0])


def test_kernel_compile_is_cached():
    warm_up()
    assert warm_up() < 0.5  # already compiled: a call, not a compile
