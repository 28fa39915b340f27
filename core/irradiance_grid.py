"""A uniform grid over the irradiance cache records: the fast lookup for the same queries
as core.irradiance_octree (which stays the tested reference).

Each record's sphere (p_i, R_w,i/κ) is stored in every grid cell it overlaps; a query
finds the one cell holding p (in a dense cell table, or by binary search among the
occupied cells' sorted keys when the table would be mostly empty) and tests that cell's
records only.  A cell's list is in ascending record index, so S(p) is
summed in the same order as the octree and the brute-force lookup: identical results,
without the octree's root → leaf walk or its per-query sort.

The cell edge is GRID_CELL_FACTOR × the median sphere radius: larger cells test more
records per query, smaller ones store each record in more cells.  Irradiance cache radii
span [R_min, R_max] = a factor of 10 by default; the largest spheres then sit in ~10³
cells, which MAX_CELLS_PER_RECORD caps by growing the cell.
"""

import math
import time

import numpy as np
from numba import njit, prange

from .irradiance_records import IrradianceRecords
from .irradiance_weights import accumulate, empty_results, influence_radii, prepare_queries, record_weight
from .parallel_kernels import one_at_a_time

# Smaller cells test fewer records per query but store each record in more cells and take
# longer to build, and the wavefront rebuilds the grid after every batch: 1.5 is near the
# fastest queries at about half the memory and build time of 1.0 (docs/design_notes.md,
# Irradiance cache lookups).
GRID_CELL_FACTOR = 1.5
# Mean cells per record allowed before the cell grows (memory: 4 bytes per entry).
MAX_CELLS_PER_RECORD = 64
QUERY_CHUNK = 256
# A dense cell table (8 bytes a cell) when it is at most this many cells per stored entry
# (or small anyway); beyond, the occupied cells' sorted keys and a binary search per query.
DENSE_CELLS_PER_ENTRY = 4
DENSE_CELLS_ALWAYS = 1 << 16


@njit(cache=True)
def _cell_pairs(positions, radii, origin, cell, dims, count_only, out_keys, out_records):
    pairs = 0
    for i in range(positions.shape[0]):
        cx, cy, cz = positions[i, 0], positions[i, 1], positions[i, 2]
        radius = radii[i]
        x0 = max(0, int(math.floor((cx - radius - origin[0]) / cell)))
        y0 = max(0, int(math.floor((cy - radius - origin[1]) / cell)))
        z0 = max(0, int(math.floor((cz - radius - origin[2]) / cell)))
        x1 = min(dims[0] - 1, int(math.floor((cx + radius - origin[0]) / cell)))
        y1 = min(dims[1] - 1, int(math.floor((cy + radius - origin[1]) / cell)))
        z1 = min(dims[2] - 1, int(math.floor((cz + radius - origin[2]) / cell)))
        for ix in range(x0, x1 + 1):
            bx = origin[0] + ix * cell
            dx = max(bx - cx, 0.0, cx - bx - cell)
            for iy in range(y0, y1 + 1):
                by = origin[1] + iy * cell
                dy = max(by - cy, 0.0, cy - by - cell)
                for iz in range(z0, z1 + 1):
                    bz = origin[2] + iz * cell
                    dz = max(bz - cz, 0.0, cz - bz - cell)
                    if dx * dx + dy * dy + dz * dz <= radius * radius:
                        if not count_only:
                            out_keys[pairs] = (ix * dims[1] + iy) * dims[2] + iz
                            out_records[pairs] = i
                        pairs += 1
    return pairs


@njit(cache=True)
def _counting_sort(keys, owners, cells):
    """Dense CSR: starts (cells + 1,) and the owners grouped by cell, stable (ascending
    record index within a cell, as the pairs come in record order)."""
    starts = np.zeros(cells + 1, np.int64)
    for p in range(keys.shape[0]):
        starts[keys[p] + 1] += 1
    for c in range(cells):
        starts[c + 1] += starts[c]
    fill = starts[:-1].copy()
    grouped = np.empty(keys.shape[0], np.int32)
    for p in range(keys.shape[0]):
        grouped[fill[keys[p]]] = owners[p]
        fill[keys[p]] += 1
    return starts, grouped


@one_at_a_time
@njit(parallel=True, cache=True)
def _gather_entries(cell_records, positions, normals, radii, entry_positions, entry_normals, entry_radii):
    """The records' positions, normals and radii per stored entry: NumPy's row gathers
    took half of every rebuild, which the wavefront makes after each iteration."""
    for e in prange(cell_records.shape[0]):
        i = cell_records[e]
        for k in range(3):
            entry_positions[e, k] = positions[i, k]
            entry_normals[e, k] = normals[i, k]
        entry_radii[e] = radii[i]


@one_at_a_time
@njit(parallel=True, cache=True)
def _query(dense, cell_keys, starts, cell_records, entry_positions, entry_normals, entry_radii, origin, cell, dims,
           points, query_normals, epsilons, kappa, use_gradients, positions, normals, irradiance, rotational, translational, weight_radii,
           out_irradiance, out_weight_sums, out_counts):
    q_count = points.shape[0]
    chunks = (q_count + QUERY_CHUNK - 1) // QUERY_CHUNK
    most = 1
    for c in range(starts.shape[0] - 1):
        most = max(most, starts[c + 1] - starts[c])
    for chunk in prange(chunks):
        ids = np.empty(most, np.int64)
        weights = np.empty(most, np.float64)
        scratch = np.empty(3, np.float64)
        for q in range(chunk * QUERY_CHUNK, min(q_count, (chunk + 1) * QUERY_CHUNK)):
            px, py, pz = points[q, 0], points[q, 1], points[q, 2]
            nx, ny, nz = query_normals[q, 0], query_normals[q, 1], query_normals[q, 2]
            count = 0
            fx = math.floor((px - origin[0]) / cell)
            fy = math.floor((py - origin[1]) / cell)
            fz = math.floor((pz - origin[2]) / cell)
            if 0 <= fx < dims[0] and 0 <= fy < dims[1] and 0 <= fz < dims[2]:
                key = (int(fx) * dims[1] + int(fy)) * dims[2] + int(fz)
                if dense:
                    slot = key
                else:
                    slot = np.searchsorted(cell_keys, key)
                    if slot >= cell_keys.shape[0] or cell_keys[slot] != key:
                        slot = -1
                if slot >= 0:
                    for s in range(starts[slot], starts[slot + 1]):
                        w = record_weight(s, px, py, pz, nx, ny, nz, epsilons[q], kappa, entry_positions,
                                          entry_normals, entry_radii)
                        if w > 0.0:
                            ids[count] = cell_records[s]
                            weights[count] = w
                            count += 1
            accumulate(q, ids, weights, count, px, py, pz, nx, ny, nz, use_gradients, positions, normals,
                       irradiance, rotational, translational, scratch, out_irradiance, out_weight_sums,
                       out_counts)


@one_at_a_time
@njit(parallel=True, cache=True)
def _neighbours(dense, cell_keys, starts, cell_records, entry_positions, entry_normals, entry_radii, origin, cell,
                dims, points, query_normals, epsilons, kappa, fill, counts, out_ids, out_weights, offsets):
    """S(p) of every query as _query finds it: with fill False the counts (q,) only; with
    fill True the records (ascending) and weights into out_ids, out_weights at offsets
    (q,) (the counts' running sums)."""
    q_count = points.shape[0]
    for q in prange(q_count):
        px, py, pz = points[q, 0], points[q, 1], points[q, 2]
        nx, ny, nz = query_normals[q, 0], query_normals[q, 1], query_normals[q, 2]
        count = 0
        fx = math.floor((px - origin[0]) / cell)
        fy = math.floor((py - origin[1]) / cell)
        fz = math.floor((pz - origin[2]) / cell)
        if 0 <= fx < dims[0] and 0 <= fy < dims[1] and 0 <= fz < dims[2]:
            key = (int(fx) * dims[1] + int(fy)) * dims[2] + int(fz)
            if dense:
                slot = key
            else:
                slot = np.searchsorted(cell_keys, key)
                if slot >= cell_keys.shape[0] or cell_keys[slot] != key:
                    slot = -1
            if slot >= 0:
                for s in range(starts[slot], starts[slot + 1]):
                    w = record_weight(s, px, py, pz, nx, ny, nz, epsilons[q], kappa, entry_positions,
                                      entry_normals, entry_radii)
                    if w > 0.0:
                        if fill:
                            out_ids[offsets[q] + count] = cell_records[s]
                            out_weights[offsets[q] + count] = w
                        count += 1
        if not fill:
            counts[q] = count


@one_at_a_time
@njit(parallel=True, cache=True)
def _accumulate_neighbours(offsets, ids, weights, points, query_normals, use_gradients, positions, normals,
                           irradiance, rotational, translational, out_irradiance, out_weight_sums, out_counts):
    q_count = points.shape[0]
    chunks = (q_count + QUERY_CHUNK - 1) // QUERY_CHUNK
    for chunk in prange(chunks):
        scratch = np.empty(3, np.float64)
        for q in range(chunk * QUERY_CHUNK, min(q_count, (chunk + 1) * QUERY_CHUNK)):
            start = offsets[q]
            accumulate(q, ids[start:], weights[start:], offsets[q + 1] - start, points[q, 0], points[q, 1],
                       points[q, 2], query_normals[q, 0], query_normals[q, 1], query_normals[q, 2], use_gradients,
                       positions, normals, irradiance, rotational, translational, scratch, out_irradiance,
                       out_weight_sums, out_counts)


class InterpolationPlan:
    """S(p) and the weights of a fixed set of queries against a fixed set of records,
    found once (IrradianceGrid.plan): every bounce of the cache interpolates new
    irradiance and gradients of the same records at the same texels, and `interpolate`
    gives the same results as IrradianceGrid.query, bit for bit."""

    def __init__(self, offsets, ids, weights, points, query_normals):
        self.offsets, self.ids, self.weights = offsets, ids, weights
        self.points, self.query_normals = points, query_normals

    def interpolate(self, records: IrradianceRecords, use_gradients=True):
        """As IrradianceGrid.query, for these records' current irradiance and gradients."""
        out = empty_results(len(self.points))
        _accumulate_neighbours(self.offsets, self.ids, self.weights, self.points, self.query_normals,
                               bool(use_gradients), records.positions, records.normals, records.irradiance,
                               records.rotational_gradients, records.translational_gradients, *out)
        return out


class IrradianceGrid:
    """Records in a uniform grid; the same interface and results as IrradianceOctree.

    records: core.irradiance_records.IrradianceRecords; kappa > 0; cell_size: the cell
    edge in scene units (default GRID_CELL_FACTOR × the median sphere radius).
    """

    def __init__(self, records: IrradianceRecords, kappa: float, cell_size: float = None):
        self.kappa = float(kappa)
        self.records = records
        self.requested_cell_size = cell_size
        self._build()

    def _build(self):
        start = time.perf_counter()
        r = self.records
        radii = influence_radii(r.weight_radii, self.kappa).astype(np.float64)
        positions = r.positions.astype(np.float64)
        if len(r) == 0:
            radii = np.ones(1)
            positions = np.zeros((1, 3))
        lo = (positions - radii[:, None]).min(axis=0)
        hi = (positions + radii[:, None]).max(axis=0)
        cell = self.requested_cell_size or GRID_CELL_FACTOR * float(np.median(radii))
        cell = max(cell, float((hi - lo).max()) * 2.0 ** -20, 1e-30)
        none = np.zeros(0, np.int64)
        while True:
            dims = np.maximum(1, np.ceil((hi - lo) / cell).astype(np.int64) + 1)
            pairs = _cell_pairs(positions, radii, lo, cell, dims, True, none, none)
            if pairs <= MAX_CELLS_PER_RECORD * max(1, len(r)) or self.requested_cell_size:
                break
            cell *= 1.5
        keys = np.empty(pairs, np.int64)
        owners = np.empty(pairs, np.int64)
        if len(r):
            _cell_pairs(positions, radii, lo, cell, dims, False, keys, owners)
        else:
            keys, owners = keys[:0], owners[:0]
        cells = int(np.prod(dims))
        self.dense = cells <= DENSE_CELLS_PER_ENTRY * pairs + DENSE_CELLS_ALWAYS
        if self.dense:
            # Every cell has its slot: a query indexes it directly, the build is a counting sort.
            self.cell_keys = np.zeros(0, np.int64)
            self.starts, self.cell_records = _counting_sort(keys, owners, cells)
        else:
            # Occupied cells only, found by binary search.  Stable: within a cell, records
            # stay in ascending index.
            order = np.argsort(keys, kind="stable")
            keys = keys[order]
            self.cell_keys, first = np.unique(keys, return_index=True)
            self.starts = np.append(first, len(keys)).astype(np.int64)
            self.cell_records = owners[order].astype(np.int32)
        # What the weight reads, copied per entry: a cell's candidates are then contiguous
        # in memory (records themselves lie in insertion order, scattered over the scene);
        # only the few of S(p) are read from the record arrays.
        self.entry_positions = np.empty((len(self.cell_records), 3), np.float32)
        self.entry_normals = np.empty((len(self.cell_records), 3), np.float32)
        self.entry_radii = np.empty(len(self.cell_records), np.float32)
        _gather_entries(self.cell_records, r.positions, r.normals, r.weight_radii, self.entry_positions,
                        self.entry_normals, self.entry_radii)
        self.origin, self.cell_size, self.dims = lo, cell, dims
        self.build_seconds = time.perf_counter() - start

    def __len__(self):
        return len(self.records)

    @property
    def entries(self):
        """Stored (cell, record) pairs."""
        return len(self.cell_records)

    def insert(self, records: IrradianceRecords):
        """Append a batch of records (their indices follow the existing ones); rebuilds."""
        self.records = self.records.concatenate(records)
        self._build()

    def plan(self, points, query_normals, epsilons):
        """The InterpolationPlan of these queries against the grid's records."""
        points, query_normals, epsilons = prepare_queries(points, query_normals, epsilons)
        counts = np.zeros(len(points), np.int64)
        args = (self.dense, self.cell_keys, self.starts, self.cell_records, self.entry_positions, self.entry_normals,
                self.entry_radii, self.origin, self.cell_size, self.dims, points, query_normals, epsilons, self.kappa)
        nothing_i, nothing_f = np.zeros(0, np.int64), np.zeros(0, np.float64)
        _neighbours(*args, False, counts, nothing_i, nothing_f, counts)
        offsets = np.zeros(len(points) + 1, np.int64)
        np.cumsum(counts, out=offsets[1:])
        ids = np.empty(int(offsets[-1]), np.int64)
        weights = np.empty(int(offsets[-1]), np.float64)
        _neighbours(*args, True, counts, ids, weights, offsets)
        return InterpolationPlan(offsets, ids, weights, points, query_normals)

    def query(self, points, query_normals, epsilons, use_gradients=True):
        """As IrradianceOctree.query: (irradiance (q, 3) float32, weight_sums (q,) float32,
        counts (q,) int32)."""
        points, query_normals, epsilons = prepare_queries(points, query_normals, epsilons)
        out = empty_results(len(points))
        r = self.records
        _query(self.dense, self.cell_keys, self.starts, self.cell_records, self.entry_positions, self.entry_normals,
               self.entry_radii, self.origin, self.cell_size, self.dims, points,
               query_normals, epsilons, self.kappa, bool(use_gradients), r.positions, r.normals, r.irradiance,
               r.rotational_gradients, r.translational_gradients, r.weight_radii, *out)
        return out
