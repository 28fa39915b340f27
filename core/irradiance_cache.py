"""Irradiance caching at lightmap texels: gather at a few texels, interpolate everywhere else.

Indirect light (and AO) changes slowly over a surface, so a hemisphere gather of hundreds
of rays is made only at *record* texels, and every texel interpolates the records around
it with the Tabellion–Lamorlette weight and Ward–Heckbert / Křivánek gradients
(core.irradiance_records, core.irradiance_weights; docs/algorithms.md, Irradiance caching).

The lazy scheme ("interpolate if valid records cover p, else make a record at p") depends
on the order texels are visited, which would make the image depend on thread timing.  It
runs here as a wavefront instead, coarse to fine: query every texel; among the uncovered
ones on a lattice of `spacing` texels, choose records greedily in a fixed priority order,
at least `spacing` texel footprints apart; trace all their strata in one parallel batch;
insert; halve the spacing; repeat until every texel is covered.  Each record covers its
own texel (w = 1 there), so this ends, and the records depend only on the seed.

Record placement depends on geometry only (hit distances fix the radii), so the strata are
traced once and kept: each bounce of indirect light re-evaluates the radiance at the same
hits from the previous bounce's lightmaps (core.gather.HitLight) and re-interpolates, and
N bounces cost one set of record rays.

An iteration's records are cut into record chunks (RecordChunk: whole records, about
CHUNK_STRATA strata), the unit of the heavy work: tracing the strata, preparing and
shading their hits, each bounce's re-shading and the records' irradiance and gradients.
A chunk's random numbers depend only on its place in the iteration (its share of the
iteration's stream, and a stream of its own for its hits), so a chunk gives the same
values on this machine's pool or as a cluster's task (`remote`: core.cluster.CacheStrata,
whose workers keep the strata they traced).  Choosing the records, coverage and the
radii's clamping stay here: they are cheap.
"""

import math
import time
from concurrent.futures import Future
from dataclasses import dataclass

import numpy as np
from numba import njit
from numba import types as numba_types
from numba.typed import Dict

from .contact import FREE, FULL, points_in_contact
from .irradiance_grid import IrradianceGrid
from .irradiance_records import (
    IrradianceRecords, clamp_added_radii_to_neighbours, clamp_validity_radii, gradients_to_world,
    guard_translational_gradients, record_strata_directions, record_sums, record_validity_radii,
    strata_shape, strata_to_world,
)
from .irradiance_weights import behind_epsilons, record_weight_radii
from .irradiance_octree import IrradianceOctree
from .random_streams import record_hits_item, record_placement_item, work_item_rng, work_item_rng_at
from .ray_offset import offset_ray_origin
from .sampling import randomly_rotated_frames
from .texel_rays import contact_states
from .timing import Stopwatch
from .vectors import dot

# Generations of hits evaluated on the spot that trace an onward ray from a stratum's
# hit.  The next hit of such a ray is read from its lightmap even when it is near, and is
# evaluated (keeping only its own B_0) only on a back face or an object without a
# lightmap.  Longer chains are rays trapped behind faces (inside a mesh) or between near
# surfaces, where little light is, and each generation costs every chunk a round of small
# array operations whatever its number of hits (docs/design_notes.md, The cache's chains
# of evaluated hits end after one generation).
EVALUATED_CHAIN = 1

UNBOUNDED = np.float32(1e30)
# The automatic R_max: a fraction of the object's bounding-box diagonal (but never below
# 10 R_min, MIN_MAX_RADIUS_FACTOR, so the radii keep a decade to adapt in where R_min is
# large).  A cap in texels would tie the record count of a flat, open wall to the
# resolution (4× the records at 2× the resolution); one in the object's size ties it to
# the geometry, which is what the light follows.
AUTO_MAX_RADIUS_FRACTION = 0.1
MIN_MAX_RADIUS_FACTOR = 10.0
# The automatic R_min: never below this fraction of the square root of the area the
# object's lightmap covers (covered_area; nor below min_radius_texels footprints).  R_min
# in texels alone lets the records crowd every edge and contact ever more densely as the
# resolution grows, although the light there does not change faster.  The area, not the
# bounding box, sets the floor: a fraction of the diagonal large enough to spare a room's
# records blurred the light of a small curved object (Suzanne), and the diagonal of a
# long, thin object says nothing of the detail across it.  With the area, the records
# held at the floor number at most about area / R_min² (times a factor set by κ), the
# same on every object whatever its size or shape (docs/design_notes.md, Irradiance
# cache).
AUTO_MIN_RADIUS_FRACTION = 0.01
# The weight's distance term divides by this × the validity radius (published choices
# range from 0.5 to 2: docs/algorithms.md, Irradiance caching).  With harmonic-mean radii,
# 1 gave the lowest error of the scales and radius rules compared, and with it κ = 4 (a
# record reaches a quarter of its radius, Ward's accuracy a = 0.25) beats a smaller κ with
# more rays per record in both time and error (docs/design_notes.md, Irradiance cache).
WEIGHT_RADIUS_SCALE = 1.0
# Strata per record chunk (whole records; the work item of placement and of every bounce,
# on the tracer's pool or as a cluster's task, one random stream for its hits).  Preparing
# a chunk's hits runs a chain of ever smaller ray batches, one per bounce depth, each with
# fixed costs of its own: chunks must be large enough to outweigh them, and small enough
# that an iteration of a few hundred records still spreads over a pool or a cluster.
CHUNK_STRATA = 65_536
# Hit distances below R_min are raised to it in the translational gradient: its 1/d
# terms then stay bounded near walls and corners, where noisy strata an R_min away would
# otherwise swing every texel the record reaches (docs/design_notes.md, Irradiance cache).
GRADIENT_DISTANCE_FLOOR = 1.0
# Footprint points per side for texels across a triangle's edge or a contact outline,
# and how far (barycentric) they stay inside the triangle.
FOOTPRINT_GRID = 4
EDGE_INSET = 1e-5


# The record lookup structures (`lookup`): both give bit-identical results; the grid is
# the faster, the simpler octree stays as the reference the grid is tested against.
LOOKUPS = {"grid": IrradianceGrid, "octree": IrradianceOctree}


@dataclass
class CacheSettings:
    """rays_per_record: M·N strata per record; kappa: the weight's κ (larger: smaller
    records, more of them); min_radius_texels: R_min in texel footprints;
    min_radius_fraction: R_min's floor as a fraction of √(the area the object's lightmap
    covers) (see AUTO_MIN_RADIUS_FRACTION; 0: texels only); max_radius_texels: R_max in
    texel footprints, 0 for automatic (see AUTO_MAX_RADIUS_FRACTION); gradients:
    first-order interpolation; lookup: a LOOKUPS key."""

    rays_per_record: int = 512
    kappa: float = 4.0
    min_radius_texels: float = 1.5
    min_radius_fraction: float = AUTO_MIN_RADIUS_FRACTION
    max_radius_texels: float = 0.0
    gradients: bool = True
    lookup: str = "grid"


class _GrowingArray:
    """Rows appended in batches with amortized doubling: `data` is a view of the rows so
    far (the wavefront appends a batch per pass; concatenating would copy every pass)."""

    def __init__(self, row_shape, dtype):
        self._buffer = np.zeros((0, *row_shape), dtype)
        self._count = 0

    @property
    def data(self):
        return self._buffer[:self._count]

    def append(self, rows):
        rows = np.asarray(rows, dtype=self._buffer.dtype)
        need = self._count + len(rows)
        if need > len(self._buffer):
            # Uninitialised: only the first _count rows are ever read (zeros cost page faults
            # over the whole doubled buffer).
            grown = np.empty((max(need, 2 * len(self._buffer)), *self._buffer.shape[1:]), self._buffer.dtype)
            grown[:self._count] = self.data
            self._buffer = grown
        self._buffer[self._count:need] = rows
        self._count = need


@dataclass
class RecordChunk:
    """A work item of placement: the cache's records `records` (b of them) of placement
    iteration `iteration`, which made `iteration_records` records from record
    `iteration_first` on; number: the chunk's place among the iteration's chunks.  rows:
    (b,) int64 their texels; frames: (b, 3, 3) float32; turns: (b,) int64 how far the
    order of a record's footprint points is turned (records on edge texels; 0 elsewhere).
    With the cache's target and seed, all it takes to trace and shade them anywhere."""

    iteration: int
    iteration_first: int
    iteration_records: int
    number: int
    records: slice
    rows: np.ndarray
    frames: np.ndarray
    turns: np.ndarray


@dataclass
class StrataShading:
    """What placement's strata carry: gathered, ρ · B_0 at their hits, prepared for levels
    up to `depth` (core.gather.PreparedHits); else AO within `ao_distance`.
    with_hemisphere: they also keep what they find of the world, emitters and area lights.
    keep: the strata are kept for records_at (not when only their radii are wanted)."""

    gathered: bool
    depth: int = 0
    ao_distance: float = 0.0
    with_hemisphere: bool = False
    keep: bool = True


@dataclass
class _StrataBatch:
    """The strata of a RecordChunk's b records (records: their slice of the cache's; rows,
    frames as the chunk's; start_offsets (b, 3) float32: see TexelIrradianceCache).

    local_directions (b, M, N, 3) float32; hit_triangles (b, M, N) int32 (−1: miss or
    dead), hit_u, hit_v (b, M, N) float32 (Embree's) and directions (b·M·N, 3) float32
    world, both dropped once shaded; hit_distances (b, M, N) float32 (inf: miss), dead
    (b, M, N) bool (below the geometric surface); distance_radii (b,) float32 the raw
    radii of the hit distances; after shading, placement_radiance (b, M, N, 3) float32
    and, for irradiance, the rows (hit_rows (h,) int32) of the hit strata and their
    core.gather.PreparedHits (prepared); hemisphere_radiance as with_hemisphere asks.
    Once placed, hit_distances give way to gradient_distances (b, M, N) float32, all
    that the records read of them afterwards.
    """

    records: slice
    rows: np.ndarray
    frames: np.ndarray
    start_offsets: np.ndarray
    local_directions: np.ndarray
    hit_triangles: np.ndarray
    hit_u: np.ndarray
    hit_v: np.ndarray
    directions: np.ndarray
    hit_distances: np.ndarray
    dead: np.ndarray
    distance_radii: np.ndarray = None
    placement_radiance: np.ndarray = None
    hit_rows: np.ndarray = None
    prepared: object = None
    hemisphere_radiance: np.ndarray = None
    origins: np.ndarray = None
    gradient_distances: np.ndarray = None


def covered_area(surface) -> float:
    """World area (float) of the triangles that hold a texel of the surface: the area the
    lightmap covers, what R_min's floor is measured against (the texel footprints' sum
    where the surface keeps no triangle corners)."""
    if surface.corners is None or not len(surface.positions):
        return float(np.sum(texel_footprints(surface) ** 2))
    _, first = np.unique(surface.scene_triangle, return_index=True)
    corners = surface.corners[first].astype(np.float64)
    return float(0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]),
                                      axis=1).sum())


def texel_footprints(surface):
    """World edge length of each texel: (k,) float64 sqrt(|∂p/∂x × ∂p/∂y|)."""
    if surface.position_dx is None:
        return np.full(len(surface.positions), 1e-3)
    area = np.linalg.norm(np.cross(surface.position_dx.astype(np.float64), surface.position_dy.astype(np.float64)),
                          axis=1)
    return np.sqrt(np.maximum(area, 1e-30))


@njit(cache=True)
def _choose_separated(points, separation, cell):
    """Greedy, in the given order: keep a point unless a kept one lies within its separation.
    points: (c, 3) float64; separation: (c,) float64 ≤ cell.  Returns (c,) bool."""
    count = points.shape[0]
    keep = np.zeros(count, np.bool_)
    heads = Dict.empty(key_type=numba_types.int64, value_type=numba_types.int64)
    chain = np.full(count, -1, np.int64)
    for i in range(count):
        cx = int(math.floor(points[i, 0] / cell))
        cy = int(math.floor(points[i, 1] / cell))
        cz = int(math.floor(points[i, 2] / cell))
        near = False
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                for dz in range(-1, 2):
                    key = ((cx + dx) * 73856093) ^ ((cy + dy) * 19349663) ^ ((cz + dz) * 83492791)
                    j = heads[key] if key in heads else np.int64(-1)
                    while j >= 0 and not near:
                        ex = points[j, 0] - points[i, 0]
                        ey = points[j, 1] - points[i, 1]
                        ez = points[j, 2] - points[i, 2]
                        if ex * ex + ey * ey + ez * ez < separation[i] * separation[i]:
                            near = True
                        j = chain[j]
        if near:
            continue
        keep[i] = True
        key = (cx * 73856093) ^ (cy * 19349663) ^ (cz * 83492791)
        chain[i] = heads[key] if key in heads else np.int64(-1)
        heads[key] = np.int64(i)
    return keep


def _lattice_rank(texel_index, resolution):
    """(k,) int: the coarsest power-of-two lattice each texel lies on (bits of x | y that
    are trailing zeros), the priority of the greedy choice."""
    x = texel_index % resolution
    y = texel_index // resolution
    both = (x | y).astype(np.int64)
    rank = np.full(len(both), 31, np.int64)
    nonzero = both > 0
    rank[nonzero] = np.log2(both[nonzero] & -both[nonzero]).astype(np.int64)
    return rank


class TexelIrradianceCache:
    """The records of one target's texels, their traced strata, and interpolation.

    surface: core.texels.TexelSurface (k texels); texels: its core.texels.TexelSet;
    resolution: texels per side.  What the strata carry (irradiance or AO) is
    placement_rounds' choice; records_at and interpolate_at evaluate them.  remote:
    None, or where the strata live and their work runs instead of this machine's pool
    (core.cluster.CacheStrata, placed by core.cluster.place_round; records(cache, level,
    with_hemisphere) → each chunk's (irradiance, rotational, translational)).
    """

    def __init__(self, tracer, surface, texels, resolution: int, settings: CacheSettings, seed: int = 0,
                 stream: int = 0, contact_probe=None):
        self.tracer = tracer
        self.surface = surface
        self.texels = texels
        self.resolution = int(resolution)
        self.settings = settings
        self.seed, self.stream = seed, stream
        self.contact_probe = contact_probe
        self.m, self.n = strata_shape(settings.rays_per_record)
        count = len(surface.positions)
        self.footprints = texel_footprints(surface)
        low, high = (surface.positions.min(axis=0), surface.positions.max(axis=0)) if count else (0.0, 0.0)
        diagonal = float(np.linalg.norm(np.asarray(high, np.float64) - low))
        self.min_radii = np.maximum(settings.min_radius_texels * self.footprints,
                                    settings.min_radius_fraction * math.sqrt(covered_area(surface)))
        if settings.max_radius_texels > 0:
            self.max_radii = np.maximum(settings.max_radius_texels * self.footprints, self.min_radii)
        else:
            self.max_radii = np.maximum(MIN_MAX_RADIUS_FACTOR * self.min_radii, AUTO_MAX_RADIUS_FRACTION * diagonal)
        self.epsilons = behind_epsilons(self.min_radii)
        self.contact = contact_states(contact_probe, surface)
        self.edge_rows, self.edge_points, self.edge_normals, self.edge_free, edge_inside = self._footprints()
        self.edge_index = np.full(count, -1, np.int64)
        self.edge_index[self.edge_rows] = np.arange(len(self.edge_rows))
        # The part of each texel's footprint not touching another object: texels under an
        # object (FULL) get 0, those across its outline the light of their free points
        # times this (brute force's rays from touching points carry nothing either).
        self.free_fraction = np.where(self.contact == FULL, 0.0, 1.0).astype(np.float32)
        self.free_fraction[self.edge_rows] = np.where(self.contact[self.edge_rows] == FULL, 0.0,
                                                      self.edge_free.sum(axis=1) / edge_inside.sum(axis=1))
        self._columns = {
            "record_texels": _GrowingArray((), np.int64), "frames": _GrowingArray((3, 3), np.float32),
            "raw_radii": _GrowingArray((), np.float32), "start_offsets": _GrowingArray((3,), np.float32),
            "distance_radii": _GrowingArray((), np.float32),
        }
        self.batches = []  # _StrataBatch per record chunk, kept here (remote is None)
        self.chunks = []  # RecordChunk per record chunk, in record order
        self.remote = None
        self.radii = np.zeros(0, np.float32)
        self._neighbour_clamped = np.zeros(0, np.float32)
        self.rays_traced = 0
        self.iterations = 0
        # trace: record rays; shade: radiance at their hits; records: irradiance,
        # gradients; lookup: building the grid and querying every texel; choose: picking
        # each iteration's records and clamping the radii.  With `remote`, trace and shade
        # are the waits for the workers' tasks.
        self.stopwatch = Stopwatch(("trace", "shade", "records", "lookup", "choose"))
        self.lookup_structure = LOOKUPS[settings.lookup]
        self.pool = tracer.pool

    # Per record: texel, frame (rows tangent, bitangent, normal), raw radius and the offset
    # of its strata's mean start point from the texel (0 but across edges); its strata are
    # in `batches`.
    record_texels = property(lambda self: self._columns["record_texels"].data)
    frames = property(lambda self: self._columns["frames"].data)
    raw_radii = property(lambda self: self._columns["raw_radii"].data)
    start_offsets = property(lambda self: self._columns["start_offsets"].data)
    # The raw radius from the hit distances alone, before the gradient limit.
    distance_radii = property(lambda self: self._columns["distance_radii"].data)

    def _footprints(self):
        """Footprint points of the texels a single point cannot stand for.

        A texel's value is the mean over the part of its footprint (core.texels: ±¼ texel)
        inside its triangle, as Cycles' bake draws it (core.ray_kernels).  Two kinds of
        texels are not well represented by their centre: those across their triangle's edge,
        whose centre lies on the edge, often a room's corner where indirect light is darkest
        (interpolated at the centre alone, such a border ring bakes too dark:
        docs/design_notes.md, Irradiance cache), and those across a contact outline, part of
        whose footprint touches another object.  For them records gather from, and
        interpolation averages over, those of the FOOTPRINT_GRID² points of the footprint
        that lie in the triangle (the texel's own sample point if none does), leaving out
        the touching ones.
        Returns (rows (e,), points (e, G², 3) float32, shading normals (e, G², 3) float32,
        free (e, G²) bool: inside and not touching, inside (e, G²) bool).
        """
        s = self.surface
        g2 = FOOTPRINT_GRID * FOOTPRINT_GRID
        if s.footprint_inside is None:
            return (np.zeros(0, np.int64), np.zeros((0, g2, 3), np.float32), np.zeros((0, g2, 3), np.float32),
                    np.zeros((0, g2), bool), np.zeros((0, g2), bool))
        partial = (self.contact != FREE) & (self.contact != FULL)
        rows = np.flatnonzero(~s.footprint_inside | partial)
        steps = ((np.arange(FOOTPRINT_GRID) + 0.5) / FOOTPRINT_GRID - 0.5) * s.footprint_width
        jx, jy = (a.reshape(-1) for a in np.meshgrid(steps, steps))
        bary = (s.barycentrics[rows, None, :] + jx[None, :, None] * s.bary_dx[rows, None, :]
                + jy[None, :, None] * s.bary_dy[rows, None, :])  # (e, G², 3)
        inside = np.all(bary > 0.0, axis=2)
        none_inside = np.flatnonzero(~inside.any(axis=1))
        bary[none_inside, 0] = s.barycentrics[rows[none_inside]]
        inside[none_inside, 0] = True
        # Points on an edge (a room's corner line) would start rays in the plane of the
        # face beyond it, which they hit at t = 0; keep them a hair inside.
        bary = np.maximum(bary, EDGE_INSET)
        bary /= bary.sum(axis=2, keepdims=True)
        points = np.einsum("ekc,ecj->ekj", bary, s.corners[rows].astype(np.float64)).astype(np.float32)
        normals = np.einsum("ekc,ecj->ekj", bary, s.corner_normals[rows].astype(np.float64))
        normals /= np.maximum(np.linalg.norm(normals, axis=2, keepdims=True), 1e-30)
        free = inside.copy()
        touching_rows = np.flatnonzero(partial[rows])
        if len(touching_rows) and self.contact_probe is not None:
            faces = np.repeat(s.geometric_normals[rows[touching_rows]], g2, axis=0)
            touching = points_in_contact(self.contact_probe, points[touching_rows].reshape(-1, 3), faces)
            free[touching_rows] &= ~touching.reshape(len(touching_rows), g2)
        return rows, points, normals.astype(np.float32), free, inside

    # --- placement -------------------------------------------------------------------

    def _weight_radii(self):
        rows = self.record_texels
        return record_weight_radii(self.radii, self.min_radii[rows], self.max_radii[rows], WEIGHT_RADIUS_SCALE)

    def _coverage(self):
        """(k,) bool: texels with at least one record of positive weight."""
        count = len(self.surface.positions)
        if not len(self.record_texels):
            return np.zeros(count, bool)
        r = len(self.record_texels)
        records = IrradianceRecords(self.surface.positions[self.record_texels],
                                    self.surface.shading_normals[self.record_texels], np.zeros((r, 3)),
                                    np.zeros((r, 3, 3)), np.zeros((r, 3, 3)), self._weight_radii())
        with self.stopwatch.part("lookup"):
            grid = self.lookup_structure(records, self.settings.kappa)
            _, weight_sums, _ = grid.query(self.surface.positions, self.surface.shading_normals, self.epsilons, False)
        return (weight_sums > 0.0) | (self.free_fraction == 0.0)

    def placement_rounds(self, hit_light=None, depth: int = 0, ao_distance: float = 0.0,
                         with_hemisphere: bool = False, keep: bool = True):
        """Wavefront placement as a coroutine, so that several caches can place their
        records together (place_together): it yields each iteration's (RecordChunks,
        StrataShading, fraction of texels covered before it) and is sent back each chunk's
        (start_offsets, distance radii, raw radii), as placed_chunks returns them.

        hit_light: a core.gather.HitLight holding the direct light as level 0: the strata
        carry ρ · B_0 at their hits, which are prepared for levels up to `depth`
        (core.gather.PreparedHits).  None: the strata carry AO within `ao_distance`
        (ao_radiance).  Either radiance limits the radii by its gradient.
        with_hemisphere: also keep what each stratum finds of the world, emitters and area
        lights (hit_light.hemisphere, MIS-weighted against light samples), which
        records_at adds on request, for full light whose direct pass leaves that part to
        the cache (core.methods.ic).  keep: False when the strata are not evaluated again
        (records gathered otherwise: only their radii are wanted).
        """
        count = len(self.surface.positions)
        if count == 0:
            return
        shading = StrataShading(hit_light is not None, int(depth), float(ao_distance),
                                bool(with_hemisphere and hit_light is not None), bool(keep))
        rank = _lattice_rank(self.texels.texel_index, self.resolution)
        spacing = 1 << int(min(5, max(0, math.floor(math.log2(max(1, self.resolution // 4))))))
        order_key = np.lexsort((np.arange(count), -rank))
        while True:
            covered = self._coverage()
            if covered.all():
                break
            level = int(math.log2(spacing))
            uncovered = ~covered[order_key]
            candidates = order_key[uncovered & (rank[order_key] >= level)]
            if not len(candidates):
                spacing = max(1, spacing // 2)
                continue
            with self.stopwatch.part("choose"):
                separation = spacing * self.footprints[candidates]
                cell = float(separation.max())
                keep_point = _choose_separated(self.surface.positions[candidates].astype(np.float64), separation,
                                               cell)
                chunks = self.record_chunks(candidates[keep_point])
            summaries = yield chunks, shading, float(covered.mean())
            self._add_records(chunks, summaries)
            self.iterations += 1
            spacing = max(1, spacing // 2)

    def record_chunks(self, rows):
        """The RecordChunks of the next placement iteration's records at texels `rows` (in
        the order chosen), their frames and turns drawn from the iteration's stream: the
        frames first, then every stratum's two ξ (which each chunk draws for its own), then
        the turns."""
        item = record_placement_item(self.iterations)
        count, strata = len(rows), self.m * self.n
        rng = work_item_rng(self.seed, self.stream, item)
        frames = randomly_rotated_frames(self.surface.shading_normals[rows], rng)
        edge = self.edge_index[rows] >= 0
        turns = np.zeros(count, np.int64)
        after_strata = work_item_rng_at(self.seed, self.stream, item, count + 2 * strata * count)
        turns[edge] = after_strata.integers(0, 1 << 30, int(edge.sum()))
        first, size = self.record_count, max(1, CHUNK_STRATA // strata)
        return [RecordChunk(self.iterations, first, count, number, slice(first + start, first + min(start + size, count)),
                            rows[start:start + size], frames[start:start + size], turns[start:start + size])
                for number, start in enumerate(range(0, count, size))]

    def _add_records(self, chunks, summaries):
        """Add the records of an iteration's chunks, placed (their summaries), and fix the
        radii."""
        self.chunks.extend(chunks)
        self.rays_traced += sum(len(chunk.rows) for chunk in chunks) * self.m * self.n
        columns = self._columns
        first = len(self.raw_radii)
        for chunk, (start_offsets, distance_radii, raw_radii) in zip(chunks, summaries, strict=True):
            for name, values in (("record_texels", chunk.rows), ("frames", chunk.frames),
                                 ("start_offsets", start_offsets), ("distance_radii", distance_radii),
                                 ("raw_radii", raw_radii)):
                columns[name].append(values)
        with self.stopwatch.part("choose"):
            all_rows = self.record_texels
            radii = clamp_validity_radii(self.raw_radii, self.min_radii[all_rows], self.max_radii[all_rows])
            # The earlier records' clamped radii stay valid; only pairs with a new record are
            # compared (the same radii as clamping all of them again).
            self._neighbour_clamped = clamp_added_radii_to_neighbours(self.surface.positions[all_rows], radii,
                                                                      self._neighbour_clamped, first)
            self.radii = np.maximum(self._neighbour_clamped, self.min_radii[all_rows]).astype(np.float32)

    def placed_chunks(self, chunks, shading: StrataShading, hit_light=None):
        """RecordChunks traced and shaded (their hits prepared, the tracer's pool sharing
        the work): ([_StrataBatch], [(start_offsets (b, 3) float32, distance radii (b,)
        float32, raw radii (b,) float32: the distance radii limited by the gradient of the
        radiance)]) per chunk.  hit_light: as placement_rounds' (None for AO)."""
        start = time.perf_counter()
        if len(chunks) == 1:
            results = [self._placed_chunk(chunks[0], shading, hit_light, parallel=True)]
        else:
            results = self.pool.map_in_order(lambda chunk: self._placed_chunk(chunk, shading, hit_light), chunks)
        spent = sum(sum(seconds.values()) for _, _, seconds in results)
        self._count_placement(results, (time.perf_counter() - start) / max(spent, 1e-30))
        return [batch for batch, _, _ in results], [summary for _, summary, _ in results]

    def _count_placement(self, results, wall_per_thread_second: float):
        """Add _placed_chunk results' trace and shade thread seconds to the stopwatch as
        wall seconds (× wall_per_thread_second)."""
        for _, _, seconds in results:
            for part, thread_seconds in seconds.items():
                self.stopwatch.seconds[part] = (self.stopwatch.seconds.get(part, 0.0)
                                                + thread_seconds * wall_per_thread_second)

    def _placed_chunk(self, chunk, shading: StrataShading, hit_light, parallel=False):
        """One chunk traced and shaded (placed_chunks' work for it): (_StrataBatch,
        summary, {"trace": s, "shade": s} seconds on this thread).  A chunk whole on one
        thread: its strata stay in that core's cache from the rays to the radius limit."""
        start = time.perf_counter()
        batch = self._traced_chunk(chunk, parallel=parallel)
        traced = time.perf_counter()
        if shading.with_hemisphere and not hit_light.hemisphere.is_empty:
            batch.hemisphere_radiance = self._hemisphere_radiance(hit_light.hemisphere, batch)
        if shading.gathered:
            self._prepare_chunk(batch, chunk, hit_light, shading.depth)
            batch.placement_radiance = self._shaded(batch, hit_light, 0)
        else:
            batch.placement_radiance = self.ao_radiance(shading.ao_distance, batch)
        summary = (batch.start_offsets, batch.distance_radii, self._limited_radii(batch))
        batch.hit_u = batch.hit_v = batch.directions = batch.origins = None  # shaded: not read again
        batch.gradient_distances, batch.hit_distances = self._gradient_distances(batch), None
        return batch, summary, {"trace": traced - start, "shade": time.perf_counter() - traced}

    def _traced_chunk(self, chunk, parallel=True):
        """A RecordChunk's _StrataBatch: its strata drawn and traced (on the tracer's pool),
        those below the surface found, the raw radii of their hit distances."""
        rng = work_item_rng_at(self.seed, self.stream, record_placement_item(chunk.iteration),
                               chunk.iteration_records + 2 * self.m * self.n * (chunk.records.start
                                                                                 - chunk.iteration_first))
        surface, m, n, rows, frames = self.surface, self.m, self.n, chunk.rows, chunk.frames
        local = record_strata_directions(len(rows), m, n, rng)
        directions = strata_to_world(local, frames)
        ground = surface.geometric_normals[rows]
        origins = offset_ray_origin(surface.positions[rows], ground)
        # Strata below the geometric surface (smooth shading) carry no light; they are left
        # out of the radius too.
        dead = dot(directions.reshape(len(rows), m * n, 3), ground[:, None, :]).reshape(len(rows), m, n) <= 0.0
        flat_o = np.repeat(origins, m * n, axis=0)
        start_offsets = np.zeros((len(rows), 3), np.float32)
        edge = np.flatnonzero(self.edge_index[rows] >= 0)
        if len(edge):
            # A record on such a texel gathers over its footprint's free points, as brute
            # force does, not from the centre: its strata start at them in turn (a random
            # rotation of the order per record).
            index = self.edge_index[rows[edge]]
            points, free = self.edge_points[index], self.edge_free[index]  # (e, G², 3), (e, G²)
            order = np.argsort(~free, axis=1, kind="stable")  # free points first
            count_free = np.maximum(free.sum(axis=1), 1)
            pick = (np.arange(m * n)[None, :] + chunk.turns[edge][:, None]) % count_free[:, None]
            pick = np.take_along_axis(order, pick, axis=1)
            starts = np.take_along_axis(points, pick[..., None], axis=1).reshape(-1, 3)
            faces = np.repeat(ground[edge], m * n, axis=0)
            flat_o.reshape(len(rows), m * n, 3)[edge] = offset_ray_origin(starts, faces).reshape(len(edge), m * n, 3)
            start_offsets[edge] = (starts.reshape(len(edge), m * n, 3).astype(np.float64).mean(axis=1)
                                   - surface.positions[rows[edge]])
        flat_d = directions.reshape(-1, 3)
        triangle, distance, u, v = self.tracer.intersect(flat_o, flat_d, UNBOUNDED, parallel=parallel)
        shape = (len(rows), m, n)
        triangle = triangle.reshape(shape).astype(np.int32)
        distance = np.where(triangle >= 0, distance.reshape(shape), np.inf).astype(np.float32)
        batch = _StrataBatch(chunk.records, rows, frames, start_offsets, local, np.where(dead, -1, triangle),
                             u.reshape(shape), v.reshape(shape), flat_d, distance, dead)
        batch.distance_radii = record_validity_radii(local, np.where(dead, np.inf, distance))
        batch.origins = flat_o
        return batch

    def _limited_radii(self, batch):
        """(b,) float32: the distance radii limited by the placement radiance's gradient."""
        # Radiance's limit R ≤ E / |∇t E|: where light changes fast (a shadow's edge seen
        # across the floor, the wall beside a corner) records shrink until the first-order
        # term could at most double or cancel their value.
        counted = np.where(batch.dead, np.inf, batch.hit_distances)
        irradiance, _, gradient = record_sums(batch.placement_radiance, hit_distances=counted, parallel=False)
        irradiance, gradient = irradiance.astype(np.float64).mean(axis=1), gradient.astype(np.float64).mean(axis=2)
        magnitude = np.linalg.norm(gradient, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            limit = np.where(magnitude > 0.0, irradiance / magnitude, np.inf)
        return np.minimum(batch.distance_radii, limit).astype(np.float32)

    def _prepare_chunk(self, batch, chunk, hit_light, depth: int):
        """Prepare a batch's strata hits for levels up to `depth` (core.gather.PreparedHits,
        kept in the batch: later bounces re-use their lookups and the light samples and
        onward rays of hits evaluated on the spot), with the chunk's own stream."""
        triangle = batch.hit_triangles.reshape(-1)
        rows = np.flatnonzero(triangle >= 0)
        u, v, t = batch.hit_u.reshape(-1), batch.hit_v.reshape(-1), batch.hit_distances.reshape(-1)
        rng = work_item_rng(self.seed, self.stream, record_hits_item(chunk.iteration_first, chunk.number))
        batch.hit_rows = rows.astype(np.int32)
        batch.prepared = hit_light.prepare(triangle[rows], u[rows].astype(np.float64), v[rows].astype(np.float64),
                                           batch.directions[rows], t[rows], depth, rng, chain=EVALUATED_CHAIN)

    def _shaded(self, batch, hit_light, level: int, base=None):
        """(b, M, N, 3) float32 ρ · B_level at a batch's prepared strata hits (0 for misses
        and dead strata), plus `base` ((b, M, N, 3) float32) where given.  float32 as the
        records' irradiance and gradients: at 1024 rays per record float64 here would cost
        24 B per stratum; written in place by the lookups, since a fresh array per hit
        and a scatter cost more than the lookups themselves."""
        out = np.zeros((*batch.hit_triangles.shape, 3), np.float32) if base is None else base.copy()
        flat = out.view()
        flat.shape = (-1, 3)  # raises rather than copy: the rows must land in out
        hit_light.outgoing_prepared(batch.prepared, level, flat, batch.hit_rows)
        return out

    def radius_statistics(self):
        """Where the records go: {"weight_radius_texels": {bin: records} (R_w in texel
        footprints, power-of-two bins), "reach_texels_mean": mean R_w/κ in footprints,
        "limited_by": {rule: records}}, the rule being what set each final radius: the
        texel floor of R_min, its size-relative floor, R_max, the gradient limit E/|∇t E|,
        the neighbour clamp, or the hit distances themselves."""
        if not self.record_count:
            return {"weight_radius_texels": {}, "reach_texels_mean": 0.0, "limited_by": {}}
        rows = self.record_texels
        footprints = self.footprints[rows]
        in_texels = self._weight_radii() / footprints
        edges = [0.0, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, np.inf]
        counts, _ = np.histogram(in_texels, bins=edges)
        names = [f"{a:g}-{b:g}" if np.isfinite(b) else f"{a:g}+" for a, b in zip(edges[:-1], edges[1:])]
        low, high = self.min_radii[rows], self.max_radii[rows]
        distance, raw = self.distance_radii, self.raw_radii
        clamped = np.clip(raw, low, high)
        at_min = self.radii <= low * (1.0 + 1e-6)
        texel_floor = self.settings.min_radius_texels * footprints
        rule = np.where(at_min & (low <= texel_floor * (1.0 + 1e-6)), "min_radius_texels",
                        np.where(at_min, "min_radius_size", np.where(
                            self.radii >= high * (1.0 - 1e-6), "max_radius", np.where(
                                self.radii < clamped * (1.0 - 1e-6), "neighbours", np.where(
                                    raw < distance, "gradient", "hit_distances")))))
        kinds, numbers = np.unique(rule, return_counts=True)
        return {"weight_radius_texels": {n: int(c) for n, c in zip(names, counts) if c},
                "reach_texels_mean": round(float(np.mean(in_texels) / self.settings.kappa), 4),
                "limited_by": {str(k): int(n) for k, n in zip(kinds, numbers)}}

    # --- evaluation ------------------------------------------------------------------

    @property
    def record_count(self) -> int:
        return len(self.record_texels)

    def interpolate_at(self, level=None, hit_light=None, with_hemisphere: bool = False):
        """Texel irradiance (k, 3) float32 E interpolated from records_at(level, hit_light,
        with_hemisphere)."""
        return self._interpolated(self.records_at(level, hit_light, with_hemisphere))

    def interpolate_records(self, records):
        """Texel irradiance (k, 3) float32 E interpolated from IrradianceRecords (records_of
        the chunks' values computed elsewhere)."""
        return self._interpolated(records)

    def records_at(self, level=None, hit_light=None, with_hemisphere: bool = False):
        """core.irradiance_records.IrradianceRecords of the strata's radiance: level None
        (or 0), what placement shaded them with (AO, or ρ · B_0); else ρ · B_level at their
        hits from hit_light (a HitLight holding that level).  with_hemisphere: plus what the
        strata found of the world, emitters and area lights (placement_rounds')."""
        if self.remote is not None:
            with self.stopwatch.part("shade"):  # the workers' re-shading and records, as waited for here
                parts = self.remote.records(self, level, with_hemisphere)
        else:
            parts = self.batch_records(self.batches, [self.radii[b.records] for b in self.batches], level, hit_light,
                                       with_hemisphere)
        return self.records_of(parts)

    def records_of(self, parts):
        """IrradianceRecords of every record from each chunk's (irradiance, rotational,
        translational) in record order (batch_records')."""
        rows = self.record_texels
        if parts:
            irradiance, rotational, translational = (np.concatenate(column) for column in zip(*parts))
        else:
            irradiance = np.zeros((0, 3), np.float32)
            rotational = translational = np.zeros((0, 3, 3), np.float32)
        return IrradianceRecords(self.surface.positions[rows], self.surface.shading_normals[rows], irradiance,
                                 rotational, translational, self._weight_radii())

    def batch_records(self, batches, radii, level=None, hit_light=None, with_hemisphere: bool = False):
        """records_at's values of the batches' records, in order, as one part: [(irradiance
        (r, 3), rotational and translational gradients (r, 3, 3)) float32], or [] without
        batches; radii: their final radii (b,) per batch.  Each batch is re-shaded and
        summed on the tracer's pool."""
        gradients = self.settings.gradients

        def summed(batch):
            sky = batch.hemisphere_radiance if with_hemisphere else None
            if level:
                radiance = self._shaded(batch, hit_light, level, sky)
            else:
                radiance = batch.placement_radiance if sky is None else batch.placement_radiance + sky
            # Summed on the thread that shaded the strata, while they are in its cache; a
            # pass over every batch afterwards read them back from memory.
            return record_sums(radiance, batch.local_directions if gradients else None,
                               batch.gradient_distances if gradients else None, parallel=False)

        with self.stopwatch.part("shade"):
            sums = self.pool.map_in_order(summed, batches)
        if not batches:
            return []
        with self.stopwatch.part("records"):
            return [self._finished_records(batches, sums, radii)]

    def interpolate_irradiance(self, irradiance):
        """Texel irradiance from each record's own (r, 3) irradiance E (computed elsewhere,
        for instance by point-based GI at the record texels), interpolated
        without gradients: (k, 3) float32 E."""
        rows = self.record_texels
        zeros = np.zeros((len(rows), 3, 3), np.float32)
        records = IrradianceRecords(self.surface.positions[rows], self.surface.shading_normals[rows],
                                    np.asarray(irradiance, np.float32).reshape(-1, 3), zeros, zeros,
                                    self._weight_radii())
        return self._interpolated(records)

    def _interpolated(self, records):
        """interpolate_at's texel irradiance of core.irradiance_records.IrradianceRecords."""
        with self.stopwatch.part("lookup"):
            centre, edges = self._lookups(records)
            values, weight_sums, _ = centre(records)
            rows = self.edge_rows
            if len(rows):
                e, k = self.edge_points.shape[:2]
                at, w, _ = edges(records)
                # The mean over the free footprint points some record reaches (coverage was
                # made at texel centres); the centre's value where none does.
                seen = (w > 0.0).reshape(e, k) & self.edge_free
                total = (np.maximum(at, 0.0).reshape(e, k, 3) * seen[..., None]).sum(axis=1)
                counted = seen.sum(axis=1)
                values[rows] = np.where(counted[:, None] > 0, total / np.maximum(counted, 1)[:, None],
                                        np.maximum(values[rows], 0.0))
        if not np.all((weight_sums > 0.0) | (self.free_fraction == 0.0)):
            raise FloatingPointError("irradiance cache left texels uncovered")
        return np.maximum(values, 0.0) * self.free_fraction[:, None]

    def _lookups(self, records):
        """(centre, edges): callables records → query results (irradiance, weight sums,
        counts) at the texel centres and at the edge texels' footprint points.  With the
        grid, S(p) and the weights are found once for the final records and reused by
        every later call (each bounce): the same results as querying again."""
        gradients = self.settings.gradients
        e, k = self.edge_points.shape[:2]
        edge_queries = (self.edge_points.reshape(-1, 3), self.edge_normals.reshape(-1, 3),
                        np.repeat(self.epsilons[self.edge_rows], k))
        if self.lookup_structure is not IrradianceGrid:
            grid = self.lookup_structure(records, self.settings.kappa)
            return (lambda r: grid.query(self.surface.positions, self.surface.shading_normals, self.epsilons,
                                         gradients),
                    lambda r: grid.query(*edge_queries, gradients))
        if getattr(self, "_plans", None) is None or self._plans[0] != len(records):
            grid = IrradianceGrid(records, self.settings.kappa)
            self._plans = (len(records), grid.plan(self.surface.positions, self.surface.shading_normals,
                                                   self.epsilons), grid.plan(*edge_queries))
        _, centre, edges = self._plans
        return (lambda r: centre.interpolate(r, gradients), lambda r: edges.interpolate(r, gradients))

    def _gradient_distances(self, batch):
        """(b, M, N) float32: the strata's hit distances as the translational gradient
        takes them, inf for dead strata and raised to GRADIENT_DISTANCE_FLOOR · R_min."""
        distances = np.where(batch.dead, np.inf, batch.hit_distances)
        floor = (GRADIENT_DISTANCE_FLOOR * self.min_radii[batch.rows])[:, None, None]
        return np.maximum(distances, floor).astype(np.float32)

    def _finished_records(self, batches, sums, radii):
        """(irradiance (r, 3), rotational and translational gradients (r, 3, 3)) float32 of
        the batches' records, in order, from each batch's record_sums (local frames) and
        final radii (b,): the gradients turned to the world, ∇t guarded and E moved to the
        texel centre, for all batches at once (per batch, the array calls cost more than
        their arithmetic)."""
        irradiance, rotational, translational = (np.concatenate(column) for column in zip(*sums, strict=True))
        if not self.settings.gradients:
            zeros = np.zeros((len(irradiance), 3, 3), np.float32)
            return irradiance, zeros, zeros
        frames = np.concatenate([batch.frames for batch in batches])
        min_radii = self.min_radii[np.concatenate([batch.rows for batch in batches])]
        radii = np.concatenate(radii)
        rotational, translational = gradients_to_world(rotational, frames), gradients_to_world(translational, frames)
        # Every record's first-order term is limited, not only those raised to R_min: a
        # record near a corner meets the adjacent wall at tiny distances, and 1/d gradients
        # there would throw texels at its rim far off (raw radius 0 marks every record as
        # raised for the guard, which reads no hit distances).
        translational = guard_translational_gradients(translational, irradiance, np.zeros_like(radii), radii,
                                                      min_radii, None)
        # A record on a texel across an edge or contact outline gathered from its free
        # footprint points, so its strata's mean is the irradiance at their centroid, not
        # at the texel centre where the record stands: shift it back to the centre along
        # the gradient, or the footprint mean at interpolation would move it by the
        # gradient once more.
        start_offsets = np.concatenate([batch.start_offsets for batch in batches])
        irradiance = (irradiance - np.einsum("ra,rac->rc", start_offsets, translational))
        return irradiance.astype(np.float32), rotational, translational

    def ao_radiance(self, distance: float, batch):
        """(b, M, N, 3) float32 for a batch's strata: 1 where a stratum is open within
        `distance` (≤ 0: no occluder counts, as core.ao), else 0."""
        open_sky = ~batch.dead & ((batch.hit_triangles < 0) | (batch.hit_distances > distance) | (distance <= 0.0))
        return np.repeat(open_sky[..., None].astype(np.float32), 3, axis=-1)

    def _hemisphere_radiance(self, hemisphere, batch):
        """(b, M, N, 3) float32: what each stratum's ray finds of the world, emitters and
        area lights (hemisphere: a core.lights HemisphereLight), MIS-weighted as a texel's
        own cosine rays weigh it (core.direct); 0 for dead strata.  Strata are
        cosine-distributed: pdf cos θ / π."""
        shape = batch.hit_triangles.shape
        cosine_pdf = batch.local_directions.reshape(-1, 3)[:, 2].astype(np.float64) / math.pi
        triangle = np.where(batch.dead, -1, batch.hit_triangles).reshape(-1)
        # Embree's distances where hit (misses carry inf, which incoming_radiance ignores).
        radiance = hemisphere.incoming_radiance(batch.origins, batch.directions, cosine_pdf, triangle,
                                                batch.hit_distances.reshape(-1), batch.hit_u.reshape(-1),
                                                batch.hit_v.reshape(-1))
        radiance[batch.dead.reshape(-1)] = 0.0
        return radiance.reshape(*shape, 3).astype(np.float32)


def place_together(caches, place_round, **placement):
    """Place the records of several caches together, iteration by iteration: each
    cache's next iteration depends only on its own records, so every round sends one
    iteration of every cache still placing to place_round([(cache, chunks, shading)]) →
    [each chunk's summaries] per request (a cluster's round trips are then per iteration,
    not per cache and iteration).  placement: placement_rounds' arguments.  Yields the
    fraction of the caches' texels covered; the records are those each cache would place
    alone."""
    rounds = [cache.placement_rounds(**placement) for cache in caches]
    texels = np.array([len(cache.surface.positions) for cache in caches], np.float64)
    covered = np.zeros(len(caches))
    sent = [None] * len(caches)
    active = list(range(len(caches)))
    while active:
        requests = []
        for index in active:
            try:
                chunks, shading, fraction = rounds[index].send(sent[index])
            except StopIteration:
                covered[index] = 1.0
                continue
            covered[index] = fraction
            requests.append((index, chunks, shading))
        active = [index for index, _, _ in requests]
        if not requests:
            return
        results = place_round([(caches[index], chunks, shading) for index, chunks, shading in requests])
        for (index, _, _), summaries in zip(requests, results, strict=True):
            sent[index] = summaries
        yield float((covered * texels).sum() / max(texels.sum(), 1.0))


def place_overlapped(caches, **placement):
    """Place the records of several caches on this machine, each cache's next iteration
    worked out (its records added, its coverage found and its next records chosen, on
    this thread) while the pool still places the other caches' chunks, instead of all
    caches waiting for the slowest at every round as place_together's rounds do.  Every
    chunk is one pool task (TexelIrradianceCache._placed_chunk); each cache sees only its
    own summaries, so the records are those place_together gives.  placement:
    placement_rounds' arguments (hit_light among them).  Yields the fraction of the
    caches' texels covered after each cache's iteration."""
    hit_light = placement.get("hit_light")
    rounds = [cache.placement_rounds(**placement) for cache in caches]
    texels = np.array([len(cache.surface.positions) for cache in caches], np.float64)
    covered = np.zeros(len(caches))
    pending = {}

    placing = set(range(len(caches)))

    def start(index, summaries):
        try:
            chunks, shading, fraction = rounds[index].send(summaries)
        except StopIteration:
            covered[index] = 1.0
            placing.discard(index)
            return
        covered[index] = fraction
        cache = caches[index]
        if len(chunks) == 1 and placing == {index}:
            # Nothing else to overlap with: the lone chunk traces on the whole pool.
            done = Future()
            done.set_result(cache._placed_chunk(chunks[0], shading, hit_light, parallel=True))
            pending[index] = (shading, [done])
            return
        pending[index] = (shading, [cache.pool.submit(cache._placed_chunk, chunk, shading, hit_light)
                                    for chunk in chunks])

    try:
        for index in range(len(caches)):
            start(index, None)
        while pending:
            for index in list(pending):
                shading, futures = pending.pop(index)
                cache = caches[index]
                placed = [future.result() for future in futures]
                # Thread seconds over the pool's threads: the wall time they take while
                # the pool is busy.
                cache._count_placement(placed, 1.0 / cache.pool.threads)
                if shading.keep:
                    cache.batches.extend(batch for batch, _, _ in placed)
                start(index, [summary for _, summary, _ in placed])
                yield float((covered * texels).sum() / max(texels.sum(), 1.0))
    finally:
        # Cancelled (or failed) mid-way: no chunk may still run on the pool afterwards.
        for _, futures in pending.values():
            for future in futures:
                future.cancel()
        for _, futures in pending.values():
            for future in futures:
                if not future.cancelled():
                    future.exception()


def record_debug_image(cache: TexelIrradianceCache):
    """A picture of the records on the lightmap: (res, res, 3) float32 in [0, 1].

    Covered texels are grey, shaded by how many texel footprints the nearest record's
    reach (R_w/κ) spans (dark: small records); record texels are red.
    """
    res = cache.resolution
    image = np.zeros((res * res, 3), np.float32)
    index = cache.texels.texel_index
    image[index] = 0.25
    if cache.record_count:
        reach = cache._weight_radii() / cache.settings.kappa / cache.footprints[cache.record_texels]
        scale = np.clip(np.log2(np.maximum(reach, 1.0)) / 6.0, 0.0, 1.0)  # 1 → 64 texels
        # Each record lights the texels within its reach on the texel grid, brightest wins.
        x = index % res
        y = index // res
        rx, ry = x[cache.record_texels], y[cache.record_texels]
        image[index[cache.record_texels]] = np.stack([np.ones_like(scale), 0.3 * scale, 0.3 * scale], axis=1)
        grey = np.zeros(res * res, np.float32)
        order = np.argsort(scale)
        for i in order:  # larger records drawn last so their reach shows
            r = max(1, int(reach[i]))
            x0, x1 = max(0, rx[i] - r), min(res, rx[i] + r + 1)
            y0, y1 = max(0, ry[i] - r), min(res, ry[i] + r + 1)
            block = grey.reshape(res, res)[y0:y1, x0:x1]
            yy, xx = np.mgrid[y0:y1, x0:x1]
            inside = (xx - rx[i]) ** 2 + (yy - ry[i]) ** 2 <= r * r
            block[inside] = np.maximum(block[inside], 0.25 + 0.6 * scale[i])
        covered = np.zeros(res * res, bool)
        covered[index] = True
        covered[index[cache.record_texels]] = False
        image[covered] = grey[covered][:, None]
    return image.reshape(res, res, 3)
