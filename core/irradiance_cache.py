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
"""

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numba import types as numba_types
from numba.typed import Dict

from .contact import FREE, FULL, points_in_contact
from .irradiance_grid import IrradianceGrid
from .irradiance_records import (
    IrradianceRecords, clamp_added_radii_to_neighbours, clamp_validity_radii, gradients_to_world,
    guard_translational_gradients, record_irradiance, record_strata_directions, record_validity_radii,
    rotational_gradient_local, strata_shape, strata_to_world, translational_gradient_local,
)
from .irradiance_weights import behind_epsilons, record_weight_radii
from .irradiance_octree import IrradianceOctree
from .random_streams import record_hits_item, record_placement_item, work_item_rng
from .ray_offset import offset_ray_origin
from .sampling import randomly_rotated_frames
from .texel_rays import contact_states
from .timing import Stopwatch
from .vectors import dot

UNBOUNDED = np.float32(1e30)
# The automatic R_max: a fraction of the object's bounding-box diagonal (but never below
# 10 R_min, MIN_MAX_RADIUS_FACTOR, so the radii keep a decade to adapt in where R_min is
# large).  A cap in texels would tie the record count of a flat, open wall to the
# resolution (4× the records at 2× the resolution); one in the object's size ties it to
# the geometry, which is what the light follows.
AUTO_MAX_RADIUS_FRACTION = 0.1
MIN_MAX_RADIUS_FACTOR = 10.0
# The automatic R_min: never below this fraction of the object's bounding-box diagonal
# (nor below min_radius_texels footprints).  R_min in texels alone lets the records crowd
# every edge and contact ever more densely as the resolution grows, although the light
# there does not change faster; the best R_min at each resolution tried was about this
# fraction of the room's size (docs/design_notes.md, Irradiance cache).
AUTO_MIN_RADIUS_FRACTION = 0.015
# The weight's distance term divides by this × the validity radius (published choices
# range from 0.5 to 2: docs/algorithms.md, Irradiance caching).  With harmonic-mean radii,
# 1 gave the lowest error of the scales and radius rules compared, and with it κ = 4 (a
# record reaches a quarter of its radius, Ward's accuracy a = 0.25) beats a smaller κ with
# more rays per record in both time and error (docs/design_notes.md, Irradiance cache).
WEIGHT_RADIUS_SCALE = 1.0
# Radiance evaluations per work item on the tracer's pool (one random stream each).
SHADE_CHUNK = 65_536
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
    min_radius_fraction: R_min's floor as a fraction of the object's size (see
    AUTO_MIN_RADIUS_FRACTION; 0: texels only); max_radius_texels: R_max in texel
    footprints, 0 for automatic (see AUTO_MAX_RADIUS_FRACTION); gradients: first-order
    interpolation; lookup: a LOOKUPS key."""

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
class _StrataBatch:
    """The strata of the records one placement pass made (records: their slice of the
    cache's records, b of them).

    local_directions (b, M, N, 3) float32; hit_triangles (b, M, N) int32 (−1: miss or
    dead), hit_u, hit_v (b, M, N) float32 (Embree's; dropped once shaded), hit_distances
    (b, M, N) float32 (inf: miss), dead (b, M, N) bool (below the geometric surface);
    after shading, placement_radiance (b, M, N, 3) float32 and, for irradiance, the hit
    rows in SHADE_CHUNK pieces (chunks) with their core.gather.PreparedHits (prepared).
    """

    records: slice
    local_directions: np.ndarray
    hit_triangles: np.ndarray
    hit_u: np.ndarray
    hit_v: np.ndarray
    hit_distances: np.ndarray
    dead: np.ndarray
    placement_radiance: np.ndarray = None
    chunks: list = None
    prepared: list = None
    hemisphere_radiance: np.ndarray = None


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
    resolution: texels per side.  What the strata carry (irradiance or AO) is the caller's
    `shade` (place_records_steps) and the radiance handed to interpolate.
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
                                    settings.min_radius_fraction * diagonal)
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
        self.batches = []  # _StrataBatch per placement pass
        self.radii = np.zeros(0, np.float32)
        self._neighbour_clamped = np.zeros(0, np.float32)
        self.rays_traced = 0
        self.iterations = 0
        # trace: record rays; shade: radiance at their hits; records: irradiance,
        # gradients, radii; lookup: building the grid and querying every texel.
        self.stopwatch = Stopwatch(("trace", "shade", "records", "lookup"))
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

    @property
    def placement_radiance(self):
        """The radiance `shade` gave each batch's strata at placement (the first pass's,
        reused): one (b, M, N, 3) float32 per batch."""
        return [batch.placement_radiance for batch in self.batches]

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

    def place_records_steps(self, hit_light=None, depth: int = 0, ao_distance: float = 0.0,
                            with_hemisphere: bool = False):
        """Wavefront placement, as steps (fraction of texels covered yielded).

        hit_light: a core.gather.HitLight holding the direct light as level 0: the strata
        carry ρ · B_0 at their hits, which are prepared for levels up to `depth`
        (prepared_radiance).  None: the strata carry AO within `ao_distance`
        (ao_radiance).  Either radiance limits the radii by its gradient.
        with_hemisphere: also keep what each stratum finds of the world, emitters and area
        lights (hit_light.hemisphere, MIS-weighted against light samples) in
        hemisphere_radiance, for full light whose direct pass leaves that part to the
        cache (core.methods.ic).
        """
        self._hemisphere = hit_light.hemisphere if with_hemisphere and hit_light is not None else None
        count = len(self.surface.positions)
        if count == 0:
            return
        if hit_light is None:
            def shade(batch):
                return self.ao_radiance(ao_distance, batch)
        else:
            def shade(batch):
                return self.prepared_radiance(hit_light, depth, batch)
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
            separation = spacing * self.footprints[candidates]
            cell = float(separation.max())
            keep = _choose_separated(self.surface.positions[candidates].astype(np.float64), separation, cell)
            self._add_records(candidates[keep], shade)
            self.iterations += 1
            spacing = max(1, spacing // 2)
            yield float(covered.mean())

    def _add_records(self, rows, shade):
        """Trace the strata of new records at texels `rows` and fix their radii."""
        rng = work_item_rng(self.seed, self.stream, record_placement_item(self.iterations))
        surface, m, n = self.surface, self.m, self.n
        normals = surface.shading_normals[rows]
        frames = randomly_rotated_frames(normals, rng)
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
            turn = rng.integers(0, 1 << 30, len(edge))
            pick = (np.arange(m * n)[None, :] + turn[:, None]) % count_free[:, None]
            pick = np.take_along_axis(order, pick, axis=1)
            starts = np.take_along_axis(points, pick[..., None], axis=1).reshape(-1, 3)
            faces = np.repeat(ground[edge], m * n, axis=0)
            flat_o.reshape(len(rows), m * n, 3)[edge] = offset_ray_origin(starts, faces).reshape(len(edge), m * n, 3)
            start_offsets[edge] = (starts.reshape(len(edge), m * n, 3).astype(np.float64).mean(axis=1)
                                   - surface.positions[rows[edge]])
        flat_d = directions.reshape(-1, 3)
        with self.stopwatch.part("trace"):
            triangle, distance, u, v = self.tracer.intersect(flat_o, flat_d, UNBOUNDED, parallel=True)
        self.rays_traced += len(flat_d)
        shape = (len(rows), m, n)
        triangle = triangle.reshape(shape).astype(np.int32)
        distance = np.where(triangle >= 0, distance.reshape(shape), np.inf).astype(np.float32)
        counted = np.where(dead, np.inf, distance)
        raw = record_validity_radii(local, counted)
        columns = self._columns
        first = len(self.raw_radii)
        for name, values in (("record_texels", rows), ("frames", frames), ("start_offsets", start_offsets)):
            columns[name].append(values)
        new = slice(first, first + len(rows))
        batch = _StrataBatch(new, local, np.where(dead, -1, triangle), u.reshape(shape), v.reshape(shape), distance,
                             dead)
        self.batches.append(batch)
        if getattr(self, "_hemisphere", None) is not None and not self._hemisphere.is_empty:
            with self.stopwatch.part("shade"):
                batch.hemisphere_radiance = self._hemisphere_radiance(flat_o, flat_d, local, batch)
        # Radiance's limit R ≤ E / |∇t E|: where light changes fast (a shadow's edge seen
        # across the floor, the wall beside a corner) records shrink until the first-order
        # term could at most double or cancel their value.
        with self.stopwatch.part("shade"):
            radiance = shade(batch)
        batch.placement_radiance = radiance
        batch.hit_u = batch.hit_v = None  # shade has prepared the hits: they are not read again
        irradiance = record_irradiance(radiance).astype(np.float64).mean(axis=1)
        gradient = translational_gradient_local(radiance, counted).astype(np.float64).mean(axis=2)
        magnitude = np.linalg.norm(gradient, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            limit = np.where(magnitude > 0.0, irradiance / magnitude, np.inf)
        columns["distance_radii"].append(raw)
        raw = np.minimum(raw, limit).astype(np.float32)
        columns["raw_radii"].append(raw)
        all_rows = self.record_texels
        radii = clamp_validity_radii(self.raw_radii, self.min_radii[all_rows], self.max_radii[all_rows])
        # The earlier records' clamped radii stay valid; only pairs with a new record are
        # compared (the same radii as clamping all of them again).
        self._neighbour_clamped = clamp_added_radii_to_neighbours(self.surface.positions[all_rows], radii,
                                                                  self._neighbour_clamped, first)
        self.radii = np.maximum(self._neighbour_clamped, self.min_radii[all_rows]).astype(np.float32)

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

    def interpolate(self, radiance):
        """Texel irradiance from per-stratum radiance, one (b, M, N, 3) array per batch (as
        placement_radiance, radiance_at_level, ao_radiance give): (k, 3) float32 E.

        Misses and dead strata must carry 0 (or the world, for AO's open sky).
        """
        with self.stopwatch.part("records"):
            records = self._records_from(radiance)
        return self._interpolated(records)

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
        """interpolate's texel irradiance of core.irradiance_records.IrradianceRecords."""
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

    def _records_from(self, radiance):
        """core.irradiance_records.IrradianceRecords of this radiance (a (b, M, N, 3) array
        per batch)."""
        rows = self.record_texels
        weight_radii = self._weight_radii()
        if not self.batches:
            empty = np.zeros((0, 3), np.float32)
            return IrradianceRecords(self.surface.positions[rows], self.surface.shading_normals[rows], empty,
                                     np.zeros((0, 3, 3), np.float32), np.zeros((0, 3, 3), np.float32), weight_radii)
        # Batch by batch: every quantity is per record, and the strata stay where placement
        # put them (no columns of all strata, grown or concatenated).
        parts = [self._batch_records(batch, values) for batch, values in zip(self.batches, radiance, strict=True)]
        irradiance, rotational, translational = (np.concatenate(column) for column in zip(*parts))
        return IrradianceRecords(self.surface.positions[rows], self.surface.shading_normals[rows], irradiance,
                                 rotational, translational, weight_radii)

    def _batch_records(self, batch, radiance):
        """(irradiance (b, 3), rotational and translational gradients (b, 3, 3)) float32 of
        one batch's records from its strata's radiance (b, M, N, 3)."""
        s = self.settings
        records = batch.records
        irradiance = record_irradiance(radiance)
        if not s.gradients:
            zeros = np.zeros((len(irradiance), 3, 3), np.float32)
            return irradiance, zeros, zeros
        frames = self.frames[records]
        min_radii = self.min_radii[self.record_texels[records]]
        distances = np.where(batch.dead, np.inf, batch.hit_distances)
        distances = np.maximum(distances, (GRADIENT_DISTANCE_FLOOR * min_radii)[:, None, None])
        rotational = gradients_to_world(rotational_gradient_local(batch.local_directions, radiance), frames)
        translational = gradients_to_world(translational_gradient_local(radiance, distances), frames)
        # Every record's first-order term is limited, not only those raised to R_min: a
        # record near a corner meets the adjacent wall at tiny distances, and 1/d gradients
        # there would throw texels at its rim far off (raw radius 0 marks every record as
        # raised for the guard).
        radii = self.radii[records]
        translational = guard_translational_gradients(translational, irradiance, np.zeros_like(radii), radii,
                                                      min_radii, distances)
        # A record on a texel across an edge or contact outline gathered from its free
        # footprint points, so its strata's mean is the irradiance at their centroid, not
        # at the texel centre where the record stands: shift it back to the centre along
        # the gradient, or the footprint mean at interpolation would move it by the
        # gradient once more.
        irradiance = (irradiance - np.einsum("ra,rac->rc", self.start_offsets[records], translational))
        return irradiance.astype(np.float32), rotational, translational

    def ao_radiance(self, distance: float, batch):
        """(b, M, N, 3) float32 for a batch's strata: 1 where a stratum is open within
        `distance` (≤ 0: no occluder counts, as core.ao), else 0."""
        open_sky = ~batch.dead & ((batch.hit_triangles < 0) | (batch.hit_distances > distance) | (distance <= 0.0))
        return np.repeat(open_sky[..., None].astype(np.float32), 3, axis=-1)

    def _hemisphere_radiance(self, origins, directions, local, batch):
        """(b, M, N, 3) float32: what each stratum's ray finds of the world, emitters and
        area lights, MIS-weighted as a texel's own cosine rays weigh it (core.direct); 0
        for dead strata.  Strata are cosine-distributed: pdf cos θ / π."""
        shape = batch.hit_triangles.shape
        cosine_pdf = local.reshape(-1, 3)[:, 2].astype(np.float64) / math.pi
        triangle = np.where(batch.dead, -1, batch.hit_triangles).reshape(-1)
        # Embree's distances where hit (misses carry inf, which incoming_radiance ignores).
        radiance = self._hemisphere.incoming_radiance(origins, directions, cosine_pdf, triangle,
                                                      batch.hit_distances.reshape(-1), batch.hit_u.reshape(-1),
                                                      batch.hit_v.reshape(-1))
        radiance[batch.dead.reshape(-1)] = 0.0
        return radiance.reshape(*shape, 3).astype(np.float32)

    @property
    def hemisphere_radiance(self):
        """One (b, M, N, 3) float32 per batch: what the strata found of the world, emitters
        and area lights (place_records_steps' with_hemisphere), or None."""
        if not self.batches or getattr(self.batches[0], "hemisphere_radiance", None) is None:
            return None
        return [batch.hemisphere_radiance for batch in self.batches]

    def _shade_chunks(self, chunks, shade, out):
        """shade(number) → (p, 3) for each SHADE_CHUNK piece of hit rows, on the tracer's
        pool; the results scattered into out (b, M, N, 3) float32, zeros where nothing was
        hit (the records' irradiance and gradients are float32 too, and at 1024 rays per
        record float64 here cost 24 B per stratum).  Returns out."""
        flat = out.view()
        flat.shape = (-1, 3)  # raises rather than copy: the rows must land in out
        for part, value in zip(chunks, self.pool.map_in_order(shade, range(len(chunks)))):
            flat[part] = value
        return out

    def radiance_at_level(self, hit_light, level: int):
        """ρ · B_level at every stratum's hit (0 for misses and dead strata), one (b, M, N,
        3) float32 array per batch, from the hits prepared at placement
        (prepared_radiance), on the tracer's pool."""
        if level == 0 and all(batch.placement_radiance is not None for batch in self.batches):
            return self.placement_radiance
        with self.stopwatch.part("shade"):
            out = []
            for batch in self.batches:
                def shade(number):
                    return hit_light.outgoing_prepared(batch.prepared[number], level)

                out.append(self._shade_chunks(batch.chunks, shade,
                                              np.zeros((*batch.hit_triangles.shape, 3), np.float32)))
            return out

    def prepared_radiance(self, hit_light, depth: int, batch):
        """(b, M, N, 3) float32 ρ · B_0 at the strata hits of a batch (0 for misses and
        dead strata).  The hits are prepared for levels up to `depth` and kept in the
        batch (core.gather.PreparedHits): later bounces re-use their lookups and the light
        samples and onward rays of hits evaluated on the spot."""
        triangle = batch.hit_triangles.reshape(-1)
        rows = np.flatnonzero(triangle >= 0)
        u, v, t = batch.hit_u.reshape(-1), batch.hit_v.reshape(-1), batch.hit_distances.reshape(-1)
        directions = strata_to_world(batch.local_directions, self.frames[batch.records]).reshape(-1, 3)
        chunks = _chunks(rows)
        first = batch.records.start

        def prepare(number):
            part = chunks[number]
            rng = work_item_rng(self.seed, self.stream, record_hits_item(first, number))
            return hit_light.prepare(triangle[part], u[part].astype(np.float64), v[part].astype(np.float64),
                                     directions[part], t[part], depth, rng)

        batch.chunks = chunks
        batch.prepared = self.pool.map_in_order(prepare, range(len(chunks)))
        return self._shade_chunks(chunks, lambda number: hit_light.outgoing_prepared(batch.prepared[number], 0),
                                  np.zeros((*batch.hit_triangles.shape, 3), np.float32))


def _chunks(rows):
    """rows in pieces of SHADE_CHUNK (one random stream each)."""
    return [rows[i:i + SHADE_CHUNK] for i in range(0, len(rows), SHADE_CHUNK)]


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
