"""An octree over irradiance cache records: the tested reference lookup (docs/algorithms.md,
The octree and the grid).

Each record is a sphere (p_i, its influence radius R_w,i/κ, where its weight reaches 0).
It is stored in every node it overlaps at the depth whose cell size matches the sphere:
the deepest depth whose cells are at least the sphere's diameter, so it overlaps at most
2 × 2 × 2 of them.  A lookup walks root → leaf along the cells containing p and tests the
records of each node on the way; a sphere that contains p overlaps the cell of p's path at
its own depth, so the walk sees every record of S(p), each once.

Flat arrays, built and queried by numba kernels.  Queries run in parallel over chunks of
points; each point's S(p) is summed in ascending record index (core.irradiance_weights),
so results do not depend on the thread count and equal the brute-force lookup's bit for bit.
"""

import math
import time

import numpy as np
from numba import njit, prange

from .irradiance_records import IrradianceRecords
from .irradiance_weights import (
    accumulate, empty_results, influence_radii, prepare_queries, record_weight, sort_by_index,
)
from .parallel_kernels import one_at_a_time

# Depth limit: cells of 2^-20 of the scene, far below any texel footprint the cache uses.
MAX_DEPTH = 20
# Queries per parallel work item: enough to amortise the scratch allocation.
QUERY_CHUNK = 256
# The root cube is the records' bounding box grown by this fraction, so a sphere touching
# the box boundary is not lost to rounding in the cell coordinates.
ROOT_MARGIN = 1e-4
DEPTH_SLACK = 1e-6


@njit(cache=True, inline="always")
def _sphere_box_overlap(cx, cy, cz, radius, x0, y0, z0, size):
    dx = max(x0 - cx, 0.0, cx - x0 - size)
    dy = max(y0 - cy, 0.0, cy - y0 - size)
    dz = max(z0 - cz, 0.0, cz - z0 - size)
    return dx * dx + dy * dy + dz * dz <= radius * radius


@njit(cache=True)
def _record_depths(radii, root_size):
    depths = np.empty(radii.shape[0], np.int64)
    for i in range(radii.shape[0]):
        if radii[i] <= 0.0:
            depths[i] = MAX_DEPTH
        else:
            # The diameter grown by DEPTH_SLACK: the sphere spans at most two cells per axis
            # even after rounding in the cell coordinates.
            ratio = root_size / (2.0 * radii[i] * (1.0 + DEPTH_SLACK))
            depths[i] = min(MAX_DEPTH, max(0, int(math.floor(math.log2(ratio)))))
    return depths


@njit(cache=True)
def _build(positions, radii, origin, root_size):
    """Nodes (children (nodes, 8) int32, −1 none) and per-node record lists (CSR)."""
    r_count = positions.shape[0]
    depths = _record_depths(radii, root_size)
    # Pass 1: the (node cell, record) pairs.
    pair_cells = np.empty((max(8 * r_count, 1), 4), np.int64)  # depth, ix, iy, iz
    pair_records = np.empty(max(8 * r_count, 1), np.int64)
    pairs = 0
    for i in range(r_count):
        depth = depths[i]
        cells = 1 << depth
        size = root_size / cells
        lo = np.empty(3, np.int64)
        hi = np.empty(3, np.int64)
        for a in range(3):
            lo[a] = min(cells - 1, max(0, int(math.floor((positions[i, a] - radii[i] - origin[a]) / size))))
            hi[a] = min(cells - 1, lo[a] + 1, int(math.floor((positions[i, a] + radii[i] - origin[a]) / size)))
        for ix in range(lo[0], hi[0] + 1):
            for iy in range(lo[1], hi[1] + 1):
                for iz in range(lo[2], hi[2] + 1):
                    if _sphere_box_overlap(positions[i, 0], positions[i, 1], positions[i, 2], radii[i],
                                           origin[0] + ix * size, origin[1] + iy * size, origin[2] + iz * size,
                                           size):
                        pair_cells[pairs, 0] = depth
                        pair_cells[pairs, 1] = ix
                        pair_cells[pairs, 2] = iy
                        pair_cells[pairs, 3] = iz
                        pair_records[pairs] = i
                        pairs += 1
    # Pass 2: the nodes on the way to each pair's cell, created in pair order.
    capacity = 1024
    children = np.full((capacity, 8), -1, np.int32)
    parents = np.full(capacity, -1, np.int64)
    nodes = 1
    pair_nodes = np.empty(pairs, np.int64)
    for p in range(pairs):
        depth = pair_cells[p, 0]
        node = 0
        for level in range(1, depth + 1):
            shift = depth - level
            octant = (((pair_cells[p, 1] >> shift) & 1) << 2) | (((pair_cells[p, 2] >> shift) & 1) << 1) \
                | ((pair_cells[p, 3] >> shift) & 1)
            child = children[node, octant]
            if child < 0:
                if nodes == capacity:
                    capacity *= 2
                    grown = np.full((capacity, 8), -1, np.int32)
                    grown[:nodes] = children[:nodes]
                    children = grown
                    grown_parents = np.full(capacity, -1, np.int64)
                    grown_parents[:nodes] = parents[:nodes]
                    parents = grown_parents
                child = nodes
                children[node, octant] = child
                parents[child] = node
                nodes += 1
            node = child
        pair_nodes[p] = node
    # Pass 3: per-node lists in pair order, that is in ascending record index.
    starts = np.zeros(nodes + 1, np.int64)
    for p in range(pairs):
        starts[pair_nodes[p] + 1] += 1
    for n in range(nodes):
        starts[n + 1] += starts[n]
    fill = starts[:-1].copy()
    node_records = np.empty(pairs, np.int32)
    for p in range(pairs):
        node_records[fill[pair_nodes[p]]] = pair_records[p]
        fill[pair_nodes[p]] += 1
    # The most records a root → leaf walk can meet (scratch size of a query); parents have
    # smaller indices than their children.
    path = np.zeros(nodes, np.int64)
    most = 0
    for n in range(nodes):
        path[n] = starts[n + 1] - starts[n] + (path[parents[n]] if n > 0 else 0)
        most = max(most, path[n])
    return children[:nodes].copy(), starts, node_records, most


@one_at_a_time
@njit(parallel=True, cache=True)
def _query(children, starts, node_records, most, origin, root_size, points, query_normals, epsilons, kappa,
           use_gradients, positions, normals, irradiance, rotational, translational, weight_radii,
           out_irradiance, out_weight_sums, out_counts):
    q_count = points.shape[0]
    chunks = (q_count + QUERY_CHUNK - 1) // QUERY_CHUNK
    full = 1 << MAX_DEPTH
    for chunk in prange(chunks):
        ids = np.empty(max(most, 1), np.int64)
        weights = np.empty(max(most, 1), np.float64)
        scratch = np.empty(3, np.float64)
        for q in range(chunk * QUERY_CHUNK, min(q_count, (chunk + 1) * QUERY_CHUNK)):
            px, py, pz = points[q, 0], points[q, 1], points[q, 2]
            nx, ny, nz = query_normals[q, 0], query_normals[q, 1], query_normals[q, 2]
            fx = (px - origin[0]) / root_size * full
            fy = (py - origin[1]) / root_size * full
            fz = (pz - origin[2]) / root_size * full
            count = 0
            # Every sphere lies inside the root cube: a point outside it has S(p) empty.
            if 0.0 <= fx < full and 0.0 <= fy < full and 0.0 <= fz < full:
                ix, iy, iz = int(fx), int(fy), int(fz)
                node = 0
                level = 0
                while True:
                    for s in range(starts[node], starts[node + 1]):
                        i = node_records[s]
                        w = record_weight(i, px, py, pz, nx, ny, nz, epsilons[q], kappa, positions, normals,
                                          weight_radii)
                        if w > 0.0:
                            ids[count] = i
                            weights[count] = w
                            count += 1
                    if level == MAX_DEPTH:
                        break
                    shift = MAX_DEPTH - level - 1
                    octant = (((ix >> shift) & 1) << 2) | (((iy >> shift) & 1) << 1) | ((iz >> shift) & 1)
                    node = children[node, octant]
                    if node < 0:
                        break
                    level += 1
                sort_by_index(ids, weights, count)
            accumulate(q, ids, weights, count, px, py, pz, nx, ny, nz, use_gradients, positions, normals,
                       irradiance, rotational, translational, scratch, out_irradiance, out_weight_sums,
                       out_counts)


def _root_cube(positions, radii):
    """(origin (3,) float64, size) of a cube holding every sphere."""
    if len(positions) == 0:
        return np.zeros(3), 1.0
    lo = (positions - radii[:, None]).min(axis=0).astype(np.float64)
    hi = (positions + radii[:, None]).max(axis=0).astype(np.float64)
    size = float((hi - lo).max())
    size = max(size, 1e-30) * (1.0 + 2.0 * ROOT_MARGIN)
    centre = (lo + hi) / 2.0
    return centre - size / 2.0, size


class IrradianceOctree:
    """Records in an octree; batched lookups of E(p).

    records: core.irradiance_records.IrradianceRecords; kappa: the weight's κ > 0 (fixes
    the spheres' radii R_w/κ).  `insert` adds a batch of records (rebuilding, which is
    cheap next to tracing the batch: bench/ic_lookup_bench.py times it); `query`
    interpolates.
    """

    def __init__(self, records: IrradianceRecords, kappa: float):
        self.kappa = float(kappa)
        self.records = records
        self._build()

    def _build(self):
        start = time.perf_counter()
        r = self.records
        radii = influence_radii(r.weight_radii, self.kappa).astype(np.float64)
        positions = r.positions.astype(np.float64)
        self.origin, self.root_size = _root_cube(positions, radii)
        self.children, self.starts, self.node_records, self.most_per_path = _build(
            positions, radii, self.origin, self.root_size)
        self.build_seconds = time.perf_counter() - start

    def __len__(self):
        return len(self.records)

    @property
    def node_count(self):
        return len(self.children)

    def insert(self, records: IrradianceRecords):
        """Append a batch of records (their indices follow the existing ones)."""
        self.records = self.records.concatenate(records)
        self._build()

    def query(self, points, query_normals, epsilons, use_gradients=True):
        """E(p) at q points.

        points, query_normals: (q, 3) float32 (unit normals); epsilons: (q,) float32 or a
        scalar, the behind-test tolerance (core.irradiance_weights.behind_epsilons).
        Returns irradiance (q, 3) float32 (0 where uncovered), weight_sums (q,) float32
        (Σ w_i over S(p); 0 = uncovered), counts (q,) int32 (|S(p)|).
        """
        points, query_normals, epsilons = prepare_queries(points, query_normals, epsilons)
        out = empty_results(len(points))
        r = self.records
        _query(self.children, self.starts, self.node_records, self.most_per_path, self.origin, self.root_size,
               points, query_normals, epsilons, self.kappa, bool(use_gradients), r.positions, r.normals,
               r.irradiance, r.rotational_gradients, r.translational_gradients, r.weight_radii, *out)
        return out


def warm_up():
    """Compile (or load from the cache) every irradiance cache kernel: records' gradients
    and neighbour clamping, the brute-force, octree and grid lookups.  Returns seconds."""
    from .irradiance_grid import IrradianceGrid
    from .irradiance_records import (
        RADIUS_METHODS, clamp_radii_to_neighbours, record_irradiance, record_strata_directions, record_validity_radii,
        rotational_gradient_local, translational_gradient_local,
    )
    from .irradiance_weights import interpolate_brute_force

    start = time.perf_counter()
    rng = np.random.default_rng(0)
    records = IrradianceRecords(rng.random((4, 3)), np.tile([0.0, 0.0, 1.0], (4, 1)), np.ones((4, 3)),
                                np.zeros((4, 3, 3)), np.zeros((4, 3, 3)), np.full(4, 0.5))
    points = rng.random((4, 3)).astype(np.float32)
    normals = records.normals
    IrradianceOctree(records, 1.0).query(points, normals, 0.0)
    IrradianceGrid(records, 1.0).query(points, normals, 0.0)
    interpolate_brute_force(records, 1.0, points, normals, 0.0)
    clamp_radii_to_neighbours(records.positions, records.weight_radii)
    local = record_strata_directions(1, 2, 3, rng)
    for channels in (1, 3):
        radiance = np.ones((1, 2, 3, channels), np.float32)
        record_irradiance(radiance)
        rotational_gradient_local(local, radiance)
        translational_gradient_local(radiance, np.ones((1, 2, 3), np.float32))
    for method in RADIUS_METHODS:
        record_validity_radii(local, np.ones((1, 2, 3), np.float32), method)
    return time.perf_counter() - start
