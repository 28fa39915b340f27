"""Point-based global illumination: indirect light and AO at lightmap texels, no rays.

The scene becomes a cloud of lit polygons (core.pbgi_points), clustered in an octree
(core.pbgi_tree); each receiver renders that tree into a small hemicube with depth order
and sums its pixels (core.pbgi_raster).  There is no noise: the error is bias, set by
`max_solid_angle` (how coarse a cluster may be drawn) and the raster's resolution.

Receivers are the targets' texels and the surfels of occluders (objects without a
lightmap, and back sides of open meshes), whose light the bounces need too.  A texel
wholly inside its triangle is one receiver at its centre; one across its triangle's edge
or a contact outline averages points on a grid over its footprint's part inside the
triangle (`edge_points` per side), points touching another object counting as 0 and
texels under an object getting 0, as the other estimators bake them.

Bounces: the first render keeps, per receiver, the weight of every element (cluster or
surfel) it saw; a bounce then only re-aggregates the tree's radiance from the new light
(core.pbgi_tree.node_radiance) and re-reads E = Σ w L per receiver (`record`).  When the
weights would not fit in `record_budget_bytes` every bounce renders again.

Typical use (the pipeline's):

    scene = PbgiScene.build(geometry, targets, surfaces, settings, contact_states)
    light_at_occluders = <direct light (E/π) at scene.occluder_points()>
    direct = scene.light_vector([per-target (k, 3) direct E/π], light_at_occluders)
    indirect = scene.indirect(direct, bounces)            # (rows, 3) E/π
    per_target = scene.split_rows(indirect)               # [(k, 3) float32 per target]
"""

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .dilate import dilate
from .contact import FREE, FULL, PARTIAL, points_in_contact
from .pbgi_points import TargetTexels, build_surfel_cloud, texel_spacing
from .pbgi_raster import (DEFAULT_MAX_SOLID_ANGLE, DEFAULT_NEAR_RADII, DEFAULT_NEAR_SOLID_ANGLE, DEFAULT_RESOLUTION,
                          micro_buffer, render_range, reread_range, world_table)
from .pbgi_tree import DEFAULT_LEAF_SIZE, DEFAULT_MODE, build_tree, node_radiance, tree_surfel_radiance
from .texels import FOOTPRINT_HALF
from .tracer import default_thread_count

# Receivers per work item: a few milliseconds each, many items per core for balance.
RECEIVERS_PER_ITEM = 512
# Texels under another object take their uncovered neighbours' light from this far.
COVERED_FILL_TEXELS = 2
# Texels with less of their footprint free than this count as covered (see build).
MIN_FREE_SHARE = 0.25
# Contact probes per footprint side estimating a partly covered texel's free share.
CONTACT_SHARE_POINTS = 6
# Footprint points nearer than this (in texels) to their triangle's edge are not used.
EDGE_INSET = 0.01
# Weights kept for re-reading bounces at most this many bytes (8 per element seen).
DEFAULT_RECORD_BUDGET = 2 << 30


@dataclass
class PbgiSettings:
    """max_solid_angle: sr a cluster's bounding sphere may subtend and be drawn whole;
    raster_resolution: hemicube pixels per face side (even); surfel_density: occluder
    surfels per texel edge (spacing = the targets' texel size / density); cluster_mode:
    core.pbgi_tree's 'bins', 'sh' or 'mean'; leaf_size: surfels per octree leaf;
    near_solid_angle, near_radii: when a surfel is drawn as its exact polygon;
    edge_points: footprint grid per side for texels across an edge or contact."""

    max_solid_angle: float = DEFAULT_MAX_SOLID_ANGLE
    raster_resolution: int = DEFAULT_RESOLUTION
    surfel_density: float = 1.0
    cluster_mode: str = DEFAULT_MODE
    leaf_size: int = DEFAULT_LEAF_SIZE
    near_solid_angle: float = DEFAULT_NEAR_SOLID_ANGLE
    near_radii: float = DEFAULT_NEAR_RADII
    edge_points: int = 2
    two_sided_targets: bool = False
    record_budget_bytes: int = DEFAULT_RECORD_BUDGET

    def validate(self):
        """Raises ValueError with one line naming the bad setting."""
        if not (np.isfinite(self.max_solid_angle) and 0.0 < self.max_solid_angle <= 4.0 * math.pi):
            raise ValueError(f"max solid angle must be in (0, 4π] sr (got {self.max_solid_angle})")
        if int(self.raster_resolution) < 2 or int(self.raster_resolution) % 2:
            raise ValueError(f"raster resolution must be an even number ≥ 2 (got {self.raster_resolution})")
        if not (np.isfinite(self.surfel_density) and self.surfel_density > 0.0):
            raise ValueError(f"surfel density must be > 0 (got {self.surfel_density})")
        if int(self.leaf_size) < 1:
            raise ValueError(f"leaf size must be ≥ 1 (got {self.leaf_size})")
        if int(self.edge_points) < 1:
            raise ValueError(f"edge points must be ≥ 1 (got {self.edge_points})")


@dataclass
class Receivers:
    """Points where PBGI is evaluated: positions, shading normals, geometric normals (r, 3)
    float32; row (r,) int64 the light row each serves and weight (r,) float32 its share of
    that row's value (a texel's footprint points share it)."""

    positions: np.ndarray
    normals: np.ndarray
    geometric: np.ndarray
    row: np.ndarray
    weight: np.ndarray

    @property
    def count(self) -> int:
        return len(self.positions)


def texel_receivers(surface, row_offset=0, contact_states=None, contact_probe=None, edge_points=2):
    """Receivers of a target's texels (core.texels.TexelSurface with k texels), serving
    rows row_offset + texel, and (k,) float32 each texel's free share of its footprint (1
    unless part of it touches another object).

    contact_states: (k,) int8 core.contact states (FREE / PARTIAL / FULL) or None (all
    free); contact_probe: the core.contact.ContactProbe that gave them (for the footprint
    points of PARTIAL texels).
    """
    k = len(surface.positions)
    states = np.full(k, FREE, np.int8) if contact_states is None else np.asarray(contact_states, np.int8)
    free_share = np.where(states == FULL, 0.0, 1.0).astype(np.float32)
    if surface.position_dx is None:
        grid = np.zeros(k, bool)
    else:
        grid = (~surface.footprint_inside | (states == PARTIAL)) & (states != FULL)
    single = np.flatnonzero(~grid & (states != FULL))
    parts = [(surface.positions[single], surface.shading_normals[single], surface.geometric_normals[single],
              single, np.ones(len(single), np.float32))]
    rows = np.flatnonzero(grid)
    if len(rows):
        n = int(edge_points)
        offsets = (np.arange(n) + 0.5) / n * (2.0 * FOOTPRINT_HALF) - FOOTPRINT_HALF
        sx, sy = np.meshgrid(offsets, offsets, indexing="ij")
        sx, sy = sx.reshape(-1), sy.reshape(-1)
        base, bdx, bdy = surface.barycentrics[rows], surface.bary_dx[rows], surface.bary_dy[rows]
        bary = base[:, None, :] + sx[None, :, None] * bdx[:, None, :] + sy[None, :, None] * bdy[:, None, :]
        # Points on the triangle's boundary (a room's corner line) would lie in the plane of
        # the face meeting it there, which they then could not see: only points at least
        # EDGE_INSET texels inside count (the footprint's inside part is open).
        gradient = np.sqrt(bdx ** 2 + bdy ** 2)[:, None, :]
        inside = np.all(bary >= EDGE_INSET * gradient, axis=2)
        # A footprint whose inside part holds no grid point (a sliver, a triangle's corner)
        # is represented by that part's centroid.
        lone = np.flatnonzero(~inside.any(axis=1))
        if len(lone):
            bary[lone, 0] = _inside_centroids(base[lone], bdx[lone], bdy[lone])
            inside[lone, 0] = True
        inside_count = inside.sum(axis=1)
        texel_of = np.repeat(np.arange(len(rows)), n * n).reshape(len(rows), n * n)
        b = np.clip(bary[inside], 0.0, None)
        b /= b.sum(axis=1, keepdims=True)
        owner = texel_of[inside]
        corners = surface.corners[rows].astype(np.float64)[owner]
        points = np.einsum("pc,pcj->pj", b, corners)
        weight = (1.0 / inside_count)[owner].astype(np.float32)
        normal = _interpolated_normals(surface.corner_normals[rows][owner], b, surface.geometric_normals[rows][owner])
        geometric = surface.geometric_normals[rows][owner]
        if contact_probe is not None:
            partial = states[rows][owner] == PARTIAL
            touching = np.zeros(len(owner), bool)
            if partial.any():
                touching[partial] = points_in_contact(contact_probe, points[partial].astype(np.float32),
                                                      geometric[partial])
            free = ~touching
            points, normal, geometric, owner, weight = (x[free] for x in (points, normal, geometric, owner, weight))
            partial_rows = rows[states[rows] == PARTIAL]
            free_share[partial_rows] = _free_shares(surface, partial_rows, contact_probe)
        parts.append((points.astype(np.float32), normal, geometric, rows[owner], weight))
    positions, normals, geometric, row, weight = (np.concatenate([p[i] for p in parts]) for i in range(5))
    order = np.argsort(row, kind="stable")
    receivers = Receivers(positions[order].astype(np.float32), normals[order].astype(np.float32),
                          geometric[order].astype(np.float32), row[order].astype(np.int64) + int(row_offset),
                          weight[order].astype(np.float32))
    return receivers, free_share


def _free_shares(surface, rows, probe, n=CONTACT_SHARE_POINTS):
    """(g,) float32 share of each texel's footprint part inside its triangle (rows (g,))
    that touches no other object, from an n × n grid of contact probes."""
    offsets = (np.arange(n) + 0.5) / n * (2.0 * FOOTPRINT_HALF) - FOOTPRINT_HALF
    sx, sy = (x.reshape(-1) for x in np.meshgrid(offsets, offsets, indexing="ij"))
    bary = (surface.barycentrics[rows][:, None, :] + sx[None, :, None] * surface.bary_dx[rows][:, None, :]
            + sy[None, :, None] * surface.bary_dy[rows][:, None, :])
    inside = np.all(bary >= 0.0, axis=2)
    owner = np.repeat(np.arange(len(rows)), n * n).reshape(len(rows), n * n)[inside]
    b = bary[inside]
    points = np.einsum("pc,pcj->pj", b, surface.corners[rows].astype(np.float64)[owner]).astype(np.float32)
    touching = points_in_contact(probe, points, surface.geometric_normals[rows][owner])
    total = np.bincount(owner, minlength=len(rows))
    free = np.bincount(owner, weights=~touching, minlength=len(rows))
    share = np.where(total > 0, free / np.maximum(total, 1), 0.0)
    return share.astype(np.float32)


def _inside_centroids(base, bdx, bdy):
    """(g, 3) barycentrics of the centroid of each footprint's part inside its triangle:
    the square of FOOTPRINT_HALF about the texel's point (base (g, 3), per-texel steps
    bdx, bdy (g, 3)) clipped to barycentrics ≥ 0."""
    out = np.empty_like(base)
    h = FOOTPRINT_HALF
    for g in range(len(base)):
        poly = [(-h, -h), (h, -h), (h, h), (-h, h)]
        for corner in range(3):
            def value(p):
                return base[g, corner] + p[0] * bdx[g, corner] + p[1] * bdy[g, corner]
            clipped = []
            for i in range(len(poly)):
                a, b = poly[i], poly[(i + 1) % len(poly)]
                va, vb = value(a), value(b)
                if va >= 0.0:
                    clipped.append(a)
                if (va >= 0.0) != (vb >= 0.0):
                    t = va / (va - vb)
                    clipped.append((a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])))
            poly = clipped
        if len(poly) >= 3:
            p = np.array(poly)
            cross = p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]
            area = cross.sum()
            if abs(area) > 1e-18:
                cx = ((p[:, 0] + np.roll(p[:, 0], -1)) * cross).sum() / (3.0 * area)
                cy = ((p[:, 1] + np.roll(p[:, 1], -1)) * cross).sum() / (3.0 * area)
            else:
                cx, cy = p.mean(axis=0)
        else:
            cx = cy = 0.0
        out[g] = base[g] + cx * bdx[g] + cy * bdy[g]
    return out


def _interpolated_normals(corner_normals, bary, fallback):
    n = np.einsum("pc,pcj->pj", bary, corner_normals.astype(np.float64))
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(length > 1e-6, n / np.maximum(length, 1e-300), fallback).astype(np.float32)


def occluder_receivers(cloud) -> Receivers:
    """Receivers at the centroids of the surfels that own their light rows."""
    rows = cloud.occluder_rows
    return Receivers(cloud.positions[rows], cloud.normals[rows], cloud.normals[rows],
                     cloud.light_row[rows].astype(np.int64), np.ones(len(rows), np.float32))


def _concat_receivers(parts):
    return Receivers(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                       ("positions", "normals", "geometric", "row", "weight")))


@dataclass
class PbgiStats:
    """What a PbgiScene cost: seconds per part, element counts, bytes."""

    seconds: dict = field(default_factory=dict)
    surfels: int = 0
    nodes: int = 0
    receivers: int = 0
    elements_seen: int = 0
    cloud_bytes: int = 0
    tree_bytes: int = 0
    record_bytes: int = 0
    renders: int = 0


class PbgiScene:
    """Cloud, tree, hemicube and receivers of one bake (see the module doc)."""

    def __init__(self, cloud, tree, buffer, receivers, settings, threads=None):
        self.cloud = cloud
        self.tree = tree
        self.buffer = buffer
        self.receivers = receivers
        self.settings = settings
        self.threads = int(threads or default_thread_count())
        self.row_scale = np.ones(cloud.row_count, np.float32)  # radiance per unit of a row's value
        self.covered_fill = []  # (target number, TexelSet, (k,) bool free texels) with covered texels
        self.records = None  # (offsets (r + 1,), ids (e,) int32, weights (e,) float32)
        self.world_light = None  # (r, 3) float64 E through uncovered pixels, from the last render with a world
        self.stats = PbgiStats(surfels=cloud.count, nodes=tree.node_count, receivers=receivers.count,
                               cloud_bytes=cloud.nbytes, tree_bytes=tree.nbytes)

    @classmethod
    def build(cls, geometry, targets, surfaces, settings: PbgiSettings = None, contact_states=None,
              contact_probes=None, threads=None):
        """targets: list of core.pbgi_points.TargetTexels; surfaces: their
        core.texels.TexelSurface; contact_states / contact_probes: per target, (k,) int8 and
        ContactProbe or None."""
        import time

        settings = settings or PbgiSettings()
        settings.validate()
        t0 = time.perf_counter()
        spacing = texel_spacing(geometry, targets) / float(settings.surfel_density)
        cloud = build_surfel_cloud(geometry, targets, spacing, settings.two_sided_targets)
        t1 = time.perf_counter()
        parts = []
        row_scale = np.ones(cloud.row_count, np.float32)
        covered_rows = np.zeros(cloud.row_count, bool)
        covered_fill = []
        for number, surface in enumerate(surfaces):
            states = None if contact_states is None else contact_states[number]
            probe = None if contact_probes is None else contact_probes[number]
            receivers, free_share = texel_receivers(surface, cloud.target_row_offsets[number], states, probe,
                                                    settings.edge_points)
            parts.append(receivers)
            start = cloud.target_row_offsets[number]
            # A texel partly under another object bakes its footprint's mean, the covered
            # part counting 0; its surfel radiates what the free part receives.
            # Mostly covered texels (their value, a mean over few free points, is noisy or 0)
            # count as covered: hidden from afar, lit like their free neighbours.
            free = free_share >= MIN_FREE_SHARE
            row_scale[start:start + len(free_share)] = np.where(free, 1.0 / np.maximum(free_share, 1e-6), 1.0)
            covered_rows[start:start + len(free_share)] = ~free
            if not free.all():
                covered_fill.append((number, targets[number].texels, free))
        parts.append(occluder_receivers(cloud))
        t2 = time.perf_counter()
        tree = build_tree(cloud, settings.cluster_mode, settings.leaf_size, hidden=covered_rows[cloud.light_row])
        t3 = time.perf_counter()
        scene = cls(cloud, tree, micro_buffer(settings.raster_resolution), _concat_receivers(parts), settings,
                    threads)
        scene.row_scale = row_scale
        scene.covered_fill = covered_fill
        scene.stats.seconds.update(cloud=t1 - t0, receivers=t2 - t1, tree=t3 - t2)
        return scene

    # ----------------------------------------------------------------- light rows

    def occluder_points(self):
        """(positions (m, 3) float32, normals (m, 3) float32) of the rows after the
        targets' texels, in row order: where the caller supplies their direct light."""
        rows = self.cloud.occluder_rows
        return self.cloud.positions[rows], self.cloud.normals[rows]

    def light_vector(self, per_target, occluders=None):
        """(rows, 3) float32 from per-target (k, 3) values and the occluder rows' (m, 3)
        values (None: zeros)."""
        out = np.zeros((self.cloud.row_count, 3), np.float32)
        offsets = self.cloud.target_row_offsets
        for number, values in enumerate(per_target):
            out[offsets[number]:offsets[number + 1]] = np.asarray(values, np.float32).reshape(-1, 3)
        if occluders is not None and len(self.cloud.occluder_rows):
            out[offsets[-1]:] = np.asarray(occluders, np.float32).reshape(-1, 3)
        return out

    def split_rows(self, values):
        """Per target (k, 3) float32 views of a (rows, 3) array."""
        offsets = self.cloud.target_row_offsets
        return [np.asarray(values[offsets[j]:offsets[j + 1]], np.float32) for j in range(len(offsets) - 1)]

    # ----------------------------------------------------------------- gathering

    def gather(self, light, with_emission=False, world=None, should_stop=None):
        """(rows, 3) float32 E/π at every row from surfels radiating albedo × light[row]
        (+ their emission), plus `world` (core.lights.WorldLight or None) through what no
        surfel covers.  The first call renders (and keeps the weights when they fit and
        no world is asked for); later ones re-read."""
        radiance = self.cloud.radiance(self.surfel_light(light), with_emission)
        colours = node_radiance(self.tree, radiance)
        surfel = tree_surfel_radiance(self.tree, radiance)
        if self.records is not None and world is None:
            values = self._reread(colours, surfel, should_stop)
        else:
            values = self._render(colours, surfel, world, should_stop)
        return self._rows(values)

    def surfel_light(self, light):
        """(rows, 3) float32 the light surfels of each row radiate with (× albedo): a
        texel's value over its free share where another object covers part of it, and for
        texels wholly under another object (whose surfels can still stick out from under
        it by up to half a texel) the mean of their uncovered neighbours'."""
        out = np.asarray(light, np.float32) * self.row_scale[:, None]
        for number, texels, free in self.covered_fill:
            start = self.cloud.target_row_offsets[number]
            rows = slice(start, start + texels.count)
            res = texels.width
            image = np.zeros((res * res, 3), np.float32)
            image[texels.texel_index] = out[rows]
            mask = np.zeros(res * res, bool)
            mask[texels.texel_index[free]] = True
            image, _ = dilate(image.reshape(res, res, 3), mask.reshape(res, res), COVERED_FILL_TEXELS)
            covered = np.flatnonzero(~free)
            out[start + covered] = image.reshape(-1, 3)[texels.texel_index[covered]]
        return out

    def ambient_occlusion(self, distance, should_stop=None):
        """(rows,) float32 AO (1 = unoccluded) within `distance` (np.inf: unbounded)."""
        distance = float(distance) if distance and distance > 0 else np.inf
        if distance == np.inf:
            distance = 1e30  # AO mode (no shading) but nothing beyond reach
        covered = self._render(None, None, None, should_stop, ao_distance=distance, covered_only=True)
        ao = 1.0 - covered / math.pi
        return self._rows(np.clip(ao, 0.0, 1.0)[:, None])[:, 0]

    def indirect(self, direct, bounces: int, should_stop=None):
        """(rows, 3) float32 indirect light I_bounces (E/π) from the direct light B_0 =
        direct (rows, 3): B_k = direct + I_k, I_k = gather(B_{k−1})."""
        light = np.asarray(direct, np.float32)
        indirect = np.zeros_like(light)
        for _ in range(int(bounces)):
            indirect = self.gather(light, should_stop=should_stop)
            light = direct + indirect
        return indirect

    def _rows(self, values):
        """Per-receiver (r, c) values → (rows, c) float32 by the receivers' weights."""
        values = np.asarray(values, np.float64)
        out = np.zeros((self.cloud.row_count, values.shape[1]))
        np.add.at(out, self.receivers.row, values * self.receivers.weight[:, None])
        return out.astype(np.float32)

    def _items(self):
        r = self.receivers.count
        return [(s, min(s + RECEIVERS_PER_ITEM, r)) for s in range(0, r, RECEIVERS_PER_ITEM)]

    def _map(self, func, should_stop):
        items = self._items()
        results = [None] * len(items)

        def run(index):
            if should_stop is not None and should_stop():
                return None
            return func(*items[index])

        if self.threads > 1 and len(items) > 1:
            with ThreadPoolExecutor(self.threads) as pool:
                for index, value in enumerate(pool.map(run, range(len(items)))):
                    results[index] = value
        else:
            for index in range(len(items)):
                results[index] = run(index)
        if should_stop is not None and should_stop():
            from .errors import BakeCancelled

            raise BakeCancelled("bake cancelled")
        return results

    def _render(self, colours, surfel, world, should_stop, ao_distance=np.inf, covered_only=False):
        import time

        t0 = time.perf_counter()
        tree, buffer, rec, s = self.tree, self.buffer, self.receivers, self.settings
        r = rec.count
        light = np.zeros((r, 3))
        world_e = np.zeros((r, 3))
        covered = np.zeros(r)
        shade = colours is not None
        empty_colours = np.zeros((0, 1, 3), np.float32)
        table = world_table(world) if world is not None else np.zeros((0, 3), np.float32)
        table_size = int(round(math.sqrt(len(table) / 6))) if len(table) else 1
        record = shade and world is None and not covered_only and self._records_fit()

        def item(start, stop):
            return render_range(start, stop, rec.positions, rec.normals, rec.geometric,
                                tree.first_child, tree.child_count, tree.start, tree.count, tree.centroid,
                                tree.radius, tree.area, tree.area_coeffs, tree.mode, tree.box_lo, tree.box_hi,
                                tree.positions, tree.normals,
                                tree.areas, tree.radii, tree.polygon_offsets, tree.polygon_vertices,
                                buffer.resolution, buffer.face_offset, buffer.pixel_direction, buffer.pixel_weight,
                                float(s.max_solid_angle), float(s.near_solid_angle), float(s.near_radii),
                                float(ao_distance), colours if shade else empty_colours,
                                surfel if shade else np.zeros((0, 3), np.float32), table, table_size, record,
                                light, world_e, covered)

        results = self._map(item, should_stop)
        self.stats.renders += 1
        if record:
            counts = np.concatenate([c for c, _, _ in results])
            offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
            self.records = (offsets, np.concatenate([i for _, i, _ in results]),
                            np.concatenate([w for _, _, w in results]))
            self.stats.elements_seen = int(offsets[-1])
            self.stats.record_bytes = int(self.records[1].nbytes + self.records[2].nbytes + offsets.nbytes)
        self.stats.seconds["render"] = self.stats.seconds.get("render", 0.0) + time.perf_counter() - t0
        if covered_only:
            return covered
        if world is not None:
            self.world_light = world_e
        return (light + world_e) / math.pi

    def _records_fit(self):
        """Whether every receiver's weights are likely to fit in the budget: estimated from
        the elements a sample of receivers sees."""
        if self.records is not None:
            return False
        budget = int(self.settings.record_budget_bytes)
        if budget <= 0:
            return False
        # A bound from the cut's size: elements per receiver ≲ 2π / max_solid_angle × 4
        # (what one receiver can hold in its hemicube) plus near-field surfels.
        per = 8 * (4.0 * 2.0 * math.pi / self.settings.max_solid_angle + 3 * self.buffer.resolution ** 2)
        return per * self.receivers.count <= budget

    def _reread(self, colours, surfel, should_stop):
        import time

        t0 = time.perf_counter()
        offsets, ids, weights = self.records
        tree, rec = self.tree, self.receivers
        light = np.zeros((rec.count, 3))

        def item(start, stop):
            reread_range(start, stop, offsets, ids, weights, rec.positions, tree.centroid, tree.area_coeffs, tree.area,
                         tree.mode, colours, surfel, light)

        self._map(item, should_stop)
        self.stats.seconds["reread"] = self.stats.seconds.get("reread", 0.0) + time.perf_counter() - t0
        return light / math.pi


def targets_of(geometry, target_indices, corner_uvs, resolutions, texel_sets):
    """TargetTexels per target from the pipeline's per-target lists."""
    return [TargetTexels(i, uv, int(r), t) for i, uv, r, t in zip(target_indices, corner_uvs, resolutions, texel_sets)]
