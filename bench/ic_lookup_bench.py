"""Irradiance cache lookups: the seed's octree against the uniform grid, same queries.

    python -m gibake.bench.ic_lookup_bench [--records 2000 10000 50000] [--queries 100000 1000000]

Record sets like a bake's: records on the six faces of a 10 × 10 × 3 room, validity radii
log-uniform in [R_min, 10 R_min] (more small ones, as near walls), weight radius 2R clamped
to R_max (the seed), κ = 1, R_min chosen so that the records just cover the surfaces.
Queries are texel-like points on the same faces with their face normals, a little jitter,
in texel-like order (sorted by R_min-sized cells, as texels come chart by chart) unless
--shuffled.  Prints the kernels' compile time (cold, in a fresh numba cache) and, per
record and query count, build and query times (best of 3), queries per second on all
threads, |S(p)| and the covered fraction, and checks that both structures return the same
bits.  --cpu: one thread, thread CPU time (other processes sharing the cores then
matter less).
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from gibake.core.irradiance_grid import IrradianceGrid
from gibake.core.irradiance_octree import IrradianceOctree, warm_up
from gibake.core.irradiance_records import (
    IrradianceRecords, clamp_radii_to_neighbours, record_irradiance, record_strata_directions, record_validity_radii,
    rotational_gradient_local, strata_shape, translational_gradient_local,
)
from gibake.core.irradiance_weights import behind_epsilons, record_weight_radii

ROOM = np.array([10.0, 10.0, 3.0])
FACES = [(axis, side) for axis in range(3) for side in (0, 1)]


def surface_points(rng, count):
    """(count, 3) points and (count, 3) inward normals on the room's faces, by area."""
    areas = np.array([np.prod(np.delete(ROOM, axis)) for axis, _ in FACES])
    face = rng.choice(len(FACES), count, p=areas / areas.sum())
    points = rng.random((count, 3)) * ROOM
    normals = np.zeros((count, 3))
    for f, (axis, side) in enumerate(FACES):
        mine = face == f
        points[mine, axis] = side * ROOM[axis]
        normals[mine, axis] = 1.0 if side == 0 else -1.0
    return points, normals


def room_records(rng, count):
    points, normals = surface_points(rng, count)
    area = 2 * (ROOM[0] * ROOM[1] + ROOM[0] * ROOM[2] + ROOM[1] * ROOM[2])
    # Mean weight-radius disc area ≈ 2× the area per record: the surfaces are just covered.
    r_min = np.sqrt(2 * area / count / np.pi) / 4.0
    radii = r_min * 10.0 ** rng.random(count)
    radii = clamp_radii_to_neighbours(points, radii)
    irradiance = rng.random((count, 3))
    gradients = rng.normal(0, 0.1, (count, 3, 3))
    records = IrradianceRecords(points, normals, irradiance, gradients, gradients,
                                record_weight_radii(radii, r_min, 10 * r_min))
    return records, r_min


def timed(func, *args, repeat=3, clock=time.perf_counter):
    best = np.inf
    for _ in range(repeat):
        start = clock()
        out = func(*args)
        best = min(best, clock() - start)
    return best, out


def cold_compile_seconds():
    """warm_up() in a fresh process with an empty numba cache: the first-ever compile."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        code = "from gibake.core.irradiance_octree import warm_up; print(warm_up())"
        done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        return float(done.stdout.split()[-1])


def texel_order(points, cell):
    key = np.floor(points / cell).astype(np.int64)
    return np.lexsort((key[:, 2], key[:, 1], key[:, 0]))


def record_costs(rng, records=1000, rays=2000):
    """Microseconds per record of each step of a record's computation from its strata."""
    m, n = strata_shape(rays)
    local = record_strata_directions(records, m, n, rng)
    radiance = rng.random((records, m, n, 3), dtype=np.float32)
    distances = rng.uniform(0.1, 5.0, (records, m, n)).astype(np.float32)
    distances[rng.random((records, m, n)) < 0.3] = np.inf
    steps = [("strata directions", record_strata_directions, (records, m, n, rng)),
             ("irradiance", record_irradiance, (radiance,)),
             ("rotational gradient", rotational_gradient_local, (local, radiance)),
             ("translational gradient", translational_gradient_local, (radiance, distances)),
             ("validity radius", record_validity_radii, (local, distances))]
    print(f"record computation, {records} records of {m} x {n} strata (us per record):")
    for name, func, args in steps:
        seconds, _ = timed(func, *args)
        print(f"  {name:<24} {seconds / records * 1e6:8.1f}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--records", type=int, nargs="+", default=[2000, 10000, 50000])
    parser.add_argument("--queries", type=int, nargs="+", default=[100000, 1000000])
    parser.add_argument("--kappa", type=float, default=1.0)
    parser.add_argument("--shuffled", action="store_true", help="queries in random order")
    parser.add_argument("--cpu", action="store_true",
                        help="one thread, timed in thread CPU time (steadier on a shared machine)")
    parser.add_argument("--no-cold-compile", action="store_true", help="skip the fresh-cache compile timing")
    args = parser.parse_args(argv)
    clock = time.perf_counter
    if args.cpu:
        import numba

        numba.set_num_threads(1)
        clock = time.thread_time
    if not args.no_cold_compile:
        print(f"kernels compiled from scratch in {cold_compile_seconds():.1f} s")
    print(f"kernels loaded from the cache in {warm_up():.2f} s")
    rng = np.random.default_rng(0)
    record_costs(rng)
    header = (f"{'records':>8} {'queries':>8} | {'oct build':>9} {'oct query':>9} {'oct Mq/s':>8} | "
              f"{'grid build':>10} {'grid query':>10} {'grid Mq/s':>9} | {'speed-up':>8} {'|S(p)|':>6} "
              f"{'covered':>7} same")
    print(header)
    print("-" * len(header))
    for count in args.records:
        records, r_min = room_records(rng, count)
        octree_build, octree = timed(IrradianceOctree, records, args.kappa)
        grid_build, grid = timed(IrradianceGrid, records, args.kappa)
        for queries in args.queries:
            points, normals = surface_points(rng, queries)
            points += rng.normal(0, 0.01 * r_min, points.shape)
            if not args.shuffled:
                order = texel_order(points, r_min)
                points, normals = points[order], normals[order]
            points = points.astype(np.float32)
            normals = normals.astype(np.float32)
            eps = behind_epsilons(r_min)
            octree_time, a = timed(octree.query, points, normals, eps, clock=clock)
            grid_time, b = timed(grid.query, points, normals, eps, clock=clock)
            same = all(np.array_equal(x, y) for x, y in zip(a, b))
            print(f"{count:>8} {queries:>8} | {octree_build * 1e3:>7.1f}ms {octree_time * 1e3:>7.1f}ms "
                  f"{queries / octree_time / 1e6:>8.2f} | {grid_build * 1e3:>8.1f}ms {grid_time * 1e3:>8.1f}ms "
                  f"{queries / grid_time / 1e6:>9.2f} | {octree_time / grid_time:>7.2f}x {a[2].mean():>6.1f} "
                  f"{(a[1] > 0).mean():>7.1%} {same}")


if __name__ == "__main__":
    main()
