"""Irradiance cache lookups: the weight and its thresholds (each just inside and just
outside: pbrt-v2 shipped a degrees/radians bug in its angle test), first-order
interpolation, and the octree and grid against the brute-force O(n·q) lookup."""

import math

import numba
import numpy as np
import pytest

from gibake.core.irradiance_grid import IrradianceGrid
from gibake.core.irradiance_octree import IrradianceOctree
from gibake.core.irradiance_records import IrradianceRecords
from gibake.core.irradiance_weights import (
    BEHIND_TOLERANCE_FRACTION, MAX_NORMAL_ANGLE_DEGREES, behind_epsilons, influence_radii,
    interpolate_brute_force, record_weight_radii, record_weights,
)

UP = np.array([0.0, 0.0, 1.0])


def one_record(normal=UP, weight_radius=1.0, irradiance=(1.0, 2.0, 3.0), rotational=None, translational=None):
    zero = np.zeros((1, 3, 3))
    return IrradianceRecords(np.zeros((1, 3)), np.asarray(normal, float)[None], np.asarray(irradiance)[None],
                             zero if rotational is None else rotational[None],
                             zero if translational is None else translational[None], [weight_radius])


def tilted(degrees, axis=0):
    """UP turned by `degrees` about x (axis 0) or y."""
    a = math.radians(degrees)
    return np.array([0.0, math.sin(a), math.cos(a)]) if axis == 0 else np.array([math.sin(a), 0.0, math.cos(a)])


def covered(records, kappa, point, normal, epsilon=0.0):
    _, weight_sums, _ = interpolate_brute_force(records, kappa, np.array([point]), np.array([normal]), epsilon)
    return weight_sums[0] > 0


def lookups(records, kappa):
    return (lambda *a, **k: interpolate_brute_force(records, kappa, *a, **k),
            IrradianceOctree(records, kappa).query, IrradianceGrid(records, kappa).query)


def test_normal_limit_is_10_degrees_just_inside_and_outside():
    # κ = 1: the normal term reaches 1 at exactly 10°.
    records = one_record()
    assert MAX_NORMAL_ANGLE_DEGREES == 10.0
    for query in lookups(records, 1.0):
        for axis in (0, 1):
            inside = query(np.zeros((1, 3)), tilted(9.9, axis)[None], 0.0)[1][0]
            outside = query(np.zeros((1, 3)), tilted(10.1, axis)[None], 0.0)[1][0]
            assert inside > 0 and outside == 0, (inside, outside)
    # κ = 2 halves the term's reach: sqrt(1 − cos θ) = ½ sqrt(1 − cos 10°) at θ ≈ 4.998°.
    limit = math.degrees(math.acos(1 - (1 - math.cos(math.radians(10))) / 4))
    assert covered(records, 2.0, np.zeros(3), tilted(limit - 0.05)) and not covered(records, 2.0, np.zeros(3),
                                                                                     tilted(limit + 0.05))


def test_opposite_normals_are_rejected_just_past_90_degrees():
    # κ = 0.1 lets the normal term alone accept angles up to ~118°; n·n_i ≤ 0 must cut at 90°.
    records = one_record()
    assert covered(records, 0.1, np.zeros(3), tilted(89.9))
    assert not covered(records, 0.1, np.zeros(3), tilted(90.1))


def test_distance_term_reaches_zero_at_the_influence_radius():
    records = one_record(weight_radius=0.4)
    for kappa in (0.5, 1.0, 2.0):
        reach = float(influence_radii(records.weight_radii, kappa)[0])
        assert reach == pytest.approx(0.4 / kappa)
        for query in lookups(records, kappa):
            for direction in (np.array([1.0, 0, 0]), np.array([0, -0.6, 0.8])):
                inside = query((0.999 * reach * direction)[None], UP[None], 0.0)[1][0]
                outside = query((1.001 * reach * direction)[None], UP[None], 0.0)[1][0]
                assert inside > 0 and outside == 0, (kappa, direction)


def test_weight_matches_the_formula():
    records = one_record(weight_radius=0.5)
    p = np.array([[0.1, 0.05, 0.0]])
    n = tilted(4.0)[None]
    w = record_weights(records, 1.5, p, n, 0.0)[0, 0]
    expected = 1 - 1.5 * max(math.hypot(0.1, 0.05) / 0.5,
                             math.sqrt(1 - math.cos(math.radians(4))) / math.sqrt(1 - math.cos(math.radians(10))))
    # float32 normals: 1 − cos 4° carries a relative rounding of ~1e-5.
    assert w == pytest.approx(expected, rel=2e-5)
    assert interpolate_brute_force(records, 1.5, p, n, 0.0)[1][0] == pytest.approx(expected, rel=2e-5)


def test_behind_test_is_scale_aware_just_inside_and_outside_epsilon():
    for scale in (1e-3, 1.0, 1e4):
        records = one_record(weight_radius=scale)
        eps = float(behind_epsilons(scale))
        assert eps == pytest.approx(BEHIND_TOLERANCE_FRACTION * scale, rel=1e-6)
        # (p − p_i)·(n + n_i)/2 with n = n_i = up is the height below the record's plane.
        assert covered(records, 1.0, [0.1 * scale, 0, -0.99 * eps], UP, eps)
        assert not covered(records, 1.0, [0.1 * scale, 0, -1.01 * eps], UP, eps)
        assert covered(records, 1.0, [0.1 * scale, 0, 0.5 * scale], UP, eps)  # in front: fine


def test_weight_radii_follow_the_scale_and_the_clamp():
    radii = record_weight_radii([0.1, 0.3, 2.0], 0.15, 1.0, radius_scale=2.0)
    assert np.allclose(radii, [0.2, 0.6, 1.0])
    assert np.allclose(record_weight_radii([0.1], 0.15, 1.0, radius_scale=0.5), [0.15])


def test_first_order_interpolation_and_its_clamp():
    rot = np.zeros((3, 3))
    rot[1] = [0.5, -0.5, 0.0]  # ∇r about y
    trans = np.zeros((3, 3))
    trans[0] = [1.0, -10.0, 0.0]  # ∇t along x; channel 1 goes negative and is clamped
    records = one_record(weight_radius=10.0, rotational=rot, translational=trans)
    n = tilted(3.0, axis=1)  # n_i × n = (0, sin 3°, 0)
    p = np.array([0.2, 0.0, 0.0])
    e, w, count = interpolate_brute_force(records, 1.0, p[None], n[None], 0.0)
    s = math.sin(math.radians(3))
    assert np.allclose(e[0], [1 + 0.5 * s + 0.2, max(0.0, 2 - 0.5 * s - 2.0), 3.0], rtol=1e-6)
    assert count[0] == 1 and w[0] > 0
    e0, _, _ = interpolate_brute_force(records, 1.0, p[None], n[None], 0.0, use_gradients=False)
    assert np.allclose(e0[0], [1, 2, 3])


def random_records(rng, count, spread=(5.0, 5.0, 0.5), radii=(0.05, 0.6)):
    positions = rng.random((count, 3)) * spread
    normals = rng.normal(0, 0.05, (count, 3)) + UP
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    return IrradianceRecords(positions, normals, rng.random((count, 3)), rng.normal(0, 0.2, (count, 3, 3)),
                             rng.normal(0, 0.5, (count, 3, 3)), rng.uniform(*radii, count) ** 1.5)


def random_queries(rng, count, spread=(5.0, 5.0, 0.5)):
    # Some points past the records' bounds: outside the octree's root, the grid's cells.
    points = rng.random((count, 3)) * 1.2 * np.asarray(spread) - 0.1 * np.asarray(spread)
    normals = rng.normal(0, 0.05, (count, 3)) + UP
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    return points.astype(np.float32), normals.astype(np.float32)


@pytest.mark.parametrize("kappa", [0.5, 1.0, 2.5])
def test_octree_and_grid_equal_the_brute_force_lookup_bit_for_bit(kappa):
    rng = np.random.default_rng(int(kappa * 10))
    records = random_records(rng, 1500)
    points, normals = random_queries(rng, 20000)
    eps = behind_epsilons(rng.uniform(0.001, 0.05, len(points)))
    expected = interpolate_brute_force(records, kappa, points, normals, eps)
    assert 0.05 < (expected[1] > 0).mean() < 1.0 and expected[2].max() > (3 if kappa < 2 else 1)  # covered and uncovered points
    for structure in (IrradianceOctree(records, kappa), IrradianceGrid(records, kappa),
                      IrradianceGrid(records, kappa, cell_size=0.05)):
        got = structure.query(points, normals, eps)
        for a, b in zip(got, expected):
            assert a.dtype == b.dtype and np.array_equal(a, b), type(structure)
    without = IrradianceOctree(records, kappa).query(points, normals, eps, use_gradients=False)
    assert np.array_equal(without[0], interpolate_brute_force(records, kappa, points, normals, eps, False)[0])


def test_radii_spanning_four_orders_of_magnitude_and_coincident_records():
    rng = np.random.default_rng(5)
    records = random_records(rng, 800, radii=(1e-3, 2.0))
    doubled = records.concatenate(records)  # every record twice, same position
    points, normals = random_queries(rng, 5000)
    for recs in (records, doubled):
        expected = interpolate_brute_force(recs, 1.0, points, normals, 1e-4)
        for structure in (IrradianceOctree(recs, 1.0), IrradianceGrid(recs, 1.0)):
            got = structure.query(points, normals, 1e-4)
            assert all(np.array_equal(a, b) for a, b in zip(got, expected))


def test_inserting_batches_equals_building_at_once():
    rng = np.random.default_rng(6)
    records = random_records(rng, 1200)
    points, normals = random_queries(rng, 4000)
    whole = IrradianceOctree(records, 1.0).query(points, normals, 0.0)
    for cls in (IrradianceOctree, IrradianceGrid):
        structure = cls(IrradianceRecords.empty(), 1.0)
        assert structure.query(points, normals, 0.0)[1].max() == 0  # empty cache covers nothing
        for start in range(0, 1200, 300):
            part = IrradianceRecords(*(getattr(records, f)[start:start + 300] for f in (
                "positions", "normals", "irradiance", "rotational_gradients", "translational_gradients",
                "weight_radii")))
            structure.insert(part)
        assert len(structure) == 1200
        assert all(np.array_equal(a, b) for a, b in zip(structure.query(points, normals, 0.0), whole))


def test_results_do_not_depend_on_the_thread_count():
    rng = np.random.default_rng(7)
    records = random_records(rng, 1000)
    points, normals = random_queries(rng, 10000)
    octree, grid = IrradianceOctree(records, 1.0), IrradianceGrid(records, 1.0)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        single = octree.query(points, normals, 0.0), grid.query(points, normals, 0.0)
        numba.set_num_threads(max(2, before) if numba.config.NUMBA_NUM_THREADS >= 2 else 1)
        multi = octree.query(points, normals, 0.0), grid.query(points, normals, 0.0)
    finally:
        numba.set_num_threads(before)
    for s, m in zip(single, multi):
        assert all(np.array_equal(a, b) for a, b in zip(s, m))


def test_uniform_records_interpolate_to_their_value_without_nan():
    # A flat floor of equal records: covered everywhere inside, exactly their value.
    g = np.stack(np.meshgrid(np.arange(20), np.arange(20)), -1).reshape(-1, 2) * 0.1
    positions = np.column_stack([g, np.zeros(len(g))])
    n = len(positions)
    records = IrradianceRecords(positions, np.tile(UP, (n, 1)), np.full((n, 3), 0.25), np.zeros((n, 3, 3)),
                                np.zeros((n, 3, 3)), np.full(n, 0.15))
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(0.1, 1.8, (3000, 2)), np.zeros(3000)]).astype(np.float32)
    e, w, _ = IrradianceGrid(records, 1.0).query(points, np.tile(UP, (3000, 1)), 0.0)
    assert np.all(w > 0) and np.allclose(e, 0.25, rtol=1e-6) and np.isfinite(e).all()


def test_sparse_grid_table_equals_the_dense_one(monkeypatch):
    import gibake.core.irradiance_grid as grid_module

    rng = np.random.default_rng(9)
    records = random_records(rng, 1000)
    points, normals = random_queries(rng, 5000)
    dense = IrradianceGrid(records, 1.0)
    monkeypatch.setattr(grid_module, "DENSE_CELLS_PER_ENTRY", 0)
    monkeypatch.setattr(grid_module, "DENSE_CELLS_ALWAYS", 0)
    sparse = IrradianceGrid(records, 1.0)
    assert dense.dense and not sparse.dense
    assert all(np.array_equal(a, b) for a, b in zip(dense.query(points, normals, 0.0),
                                                    sparse.query(points, normals, 0.0)))


def test_records_beside_a_wall_interpolate_the_analytic_irradiance():
    """The whole chain: strata traced against a wall (tests/test_irradiance_records.py),
    records_from_strata, neighbour clamping, weight radii, then the octree and the grid on a
    line of floor points from 3 to 0.2 away from a wall of height 1.

    Records 0.4 apart with weight radii 0.8 (2R clamped to R_max) blend records whose E
    differs by up to 0.3 near the wall: measured RMS error 0.040 (worst 0.16, at the end by
    the wall) without gradients, 0.038 (worst 0.074) with them; every guard gives the same
    here (no radius is raised to R_min).  Bounds: gradients must not be worse, RMS < 0.05,
    worst < 0.1 with gradients.
    """
    from test_irradiance_records import gather, wall_irradiance, wall_tracer

    from gibake.core.irradiance_records import clamp_radii_to_neighbours, records_from_strata, strata_shape

    wall = 3.0
    xs = np.arange(0.0, 2.81, 0.4)
    positions = np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)])
    m, n = strata_shape(2000)
    with wall_tracer(wall, 1.0) as tracer:
        frames, local, radiance, distances = gather(tracer, positions, np.tile(UP, (len(xs), 1)), m, n,
                                                    np.random.default_rng(3))
    records, radii = records_from_strata(positions, frames, local, radiance, distances, 0.2, 0.8)
    radii = clamp_radii_to_neighbours(positions, radii)
    records.weight_radii = record_weight_radii(radii, 0.2, 0.8)
    assert np.all(np.diff(records.translational_gradients[:, 0, 0]) < 0)  # steeper towards the wall
    points = np.column_stack([np.linspace(0, 2.8, 200), np.zeros(200), np.zeros(200)]).astype(np.float32)
    truth = np.array([wall_irradiance(wall - x, 1.0) for x in points[:, 0]])
    octree = IrradianceOctree(records, 1.0).query(points, np.tile(UP, (200, 1)), behind_epsilons(0.2))
    grid = IrradianceGrid(records, 1.0).query(points, np.tile(UP, (200, 1)), behind_epsilons(0.2))
    assert all(np.array_equal(a, b) for a, b in zip(octree, grid))
    e, w, _ = grid
    assert np.all(w > 0) and np.all(np.isfinite(e)) and np.all(e >= 0)
    flat = IrradianceGrid(records, 1.0).query(points, np.tile(UP, (200, 1)), behind_epsilons(0.2),
                                              use_gradients=False)[0]
    errors = np.abs(e[:, 0] - truth), np.abs(flat[:, 0] - truth)
    rms = [np.sqrt(np.mean(x ** 2)) for x in errors]
    assert rms[0] < 0.05 and errors[0].max() < 0.1, rms
    assert rms[0] <= rms[1] and errors[0].max() < errors[1].max()
