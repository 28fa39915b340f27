"""Point-based global illumination: indirect light and AO at lightmap texels, no rays.

The scene becomes a cloud of lit polygons (core.pbgi_points), clustered in an octree
(core.pbgi_tree); each receiver (core.pbgi_receivers) renders that tree into a small
hemicube with depth order and sums its pixels (core.pbgi_raster).  There is no noise: the
error is bias, set by `max_solid_angle` (how coarse a cluster may be drawn), the raster's
resolution and the receiver lattice.

Receivers are the targets' texels (edge and contact texels over their footprints, interior
ones on an adaptive lattice) and the surfels of occluders (objects without a lightmap, and
back sides of open meshes), whose light the bounces need too.

Bounces: the first render keeps, per receiver, the weight of every element (cluster or
surfel) it saw; a bounce then only re-aggregates the tree's radiance from the new light
(core.pbgi_tree.node_radiance) and re-reads E = Σ w L per receiver.  When the weights
would not fit in `record_budget_bytes` every bounce renders again.

Contacts: a texel partly under another object bakes its footprint's mean with the covered
part counting 0 (as every estimator does), but its surfels radiate what the free part
receives (value / free share); texels (almost) wholly under another object are hidden
from the clusters and their surfels, which can stick out from under the object by half a
texel, radiate their uncovered neighbours' light.

Typical use (the pipeline's):

    scene = PbgiScene.build(geometry, targets, surfaces, settings, contact_states, probes)
    scene.progress = <callable(done, total) per render>          # optional
    light_at_occluders = <direct light (E/π) at scene.occluder_points()>
    direct = scene.light_vector([per-target (k, 3) direct E/π], light_at_occluders)
    indirect = scene.indirect(direct, bounces)            # (rows, 3) E/π
    per_target = scene.split_rows(indirect)               # [(k, 3) float32 per target]
"""

import math
import time
from dataclasses import dataclass, field
from functools import partial

import numpy as np
from numba import njit

from .dilate import dilate
from .pbgi_points import TargetTexels, build_surfel_cloud, texel_spacing
from .pbgi_raster import (DEFAULT_MAX_SOLID_ANGLE, DEFAULT_NEAR_RADII, DEFAULT_NEAR_SOLID_ANGLE, DEFAULT_RESOLUTION,
                          micro_buffer, radiance_table, render_range, reread_range, world_table)
from .pbgi_receivers import (MIN_FREE_SHARE, Receivers, TexelLattice, concat_receivers, flat_footprints,
                             interior_texels, occluder_receivers, texel_receivers)
from .pbgi_tree import DEFAULT_LEAF_SIZE, DEFAULT_MODE, build_tree, kernel_arrays, node_colours
from .scheduler import WorkItem, WorkPool, default_thread_count, run_work

# Receivers per work item: a few milliseconds each, many items per core for balance.
RECEIVERS_PER_ITEM = 256
# Receivers between progress steps (a fraction of a second of rendering on two cores).
STEP_RECEIVERS = 4096
# Texels under another object take their uncovered neighbours' light from this far.
COVERED_FILL_TEXELS = 2
# Weights kept for re-reading bounces at most this many bytes (8 per element seen).
DEFAULT_RECORD_BUDGET = 2 << 30
# Rec. 709 luminance, for the lattice's agreement test.
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


@dataclass
class PbgiSettings:
    """max_solid_angle: sr a cluster's bounding sphere may subtend and be drawn whole;
    raster_resolution: hemicube pixels per face side (even); surfel_density: occluder
    surfels per texel edge (spacing = the targets' texel size / density); cluster_mode:
    core.pbgi_tree's 'bins', 'sh' or 'mean'; leaf_size: surfels per octree leaf; tree_bits:
    3 an octree, 1 a binary tree over the same Morton codes;
    near_solid_angle, near_radii: when a surfel is drawn as its exact polygon (0: always);
    edge_points: footprint grid per side for texels across an edge or contact;
    lattice_stride, lattice_tolerance: the receivers' adaptive lattice (1: every texel);
    two_sided_targets: open target meshes radiate from their backs too;
    occluder_receivers: gather bounce light at occluder surfels too (off: their rows keep
    the light given, their direct light);
    record_budget_bytes: at most this for the weights bounces re-read."""

    max_solid_angle: float = DEFAULT_MAX_SOLID_ANGLE
    raster_resolution: int = DEFAULT_RESOLUTION
    surfel_density: float = 1.0
    cluster_mode: str = DEFAULT_MODE
    leaf_size: int = DEFAULT_LEAF_SIZE
    tree_bits: int = 3
    near_solid_angle: float = DEFAULT_NEAR_SOLID_ANGLE
    near_radii: float = DEFAULT_NEAR_RADII
    edge_points: int = 2
    lattice_stride: int = 4
    lattice_tolerance: float = 0.15
    two_sided_targets: bool = False
    occluder_receivers: bool = True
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
        if int(self.tree_bits) not in (1, 3):
            raise ValueError(f"tree bits must be 1 (binary) or 3 (octree) (got {self.tree_bits})")
        if int(self.edge_points) < 1:
            raise ValueError(f"edge points must be ≥ 1 (got {self.edge_points})")
        stride = int(self.lattice_stride)
        if stride < 1 or stride & (stride - 1):
            raise ValueError(f"lattice stride must be a power of 2 (got {self.lattice_stride})")
        if not (np.isfinite(self.lattice_tolerance) and self.lattice_tolerance >= 0.0):
            raise ValueError(f"lattice tolerance must be ≥ 0 (got {self.lattice_tolerance})")


@dataclass
class PbgiStats:
    """What a PbgiScene cost: seconds per part, counts, bytes."""

    seconds: dict = field(default_factory=dict)
    surfels: int = 0
    nodes: int = 0
    receivers: int = 0
    interpolated_texels: int = 0
    elements_seen: int = 0
    cloud_bytes: int = 0
    tree_bytes: int = 0
    record_bytes: int = 0
    renders: int = 0


@dataclass
class CoveredFill:
    """How surfel_light fills one target's covered texels: dilation by COVERED_FILL_TEXELS
    from its free texels, within the window of the texels it reads (a covered texel's value
    depends on no texel farther than COVERED_FILL_TEXELS from it, so the window's result
    there is the whole image's).

    window: (y0, y1, x0, x1) of the texel image; mask (y1 − y0, x1 − x0) bool, its free
    texels; source_pixels / source_rows (s,) int64: the free texels in it (flat index in
    the window, light row); covered_pixels / covered_rows (c,) int64 the same for the
    covered texels."""

    window: tuple
    mask: np.ndarray
    source_pixels: np.ndarray
    source_rows: np.ndarray
    covered_pixels: np.ndarray
    covered_rows: np.ndarray

    @classmethod
    def of(cls, texels, free, start):
        """texels: core.texels.TexelSet; free (k,) bool; start: its first light row."""
        y, x = np.divmod(np.asarray(texels.texel_index, np.int64), texels.width)
        covered = np.flatnonzero(~free)
        margin = COVERED_FILL_TEXELS
        y0, y1 = max(int(y[covered].min()) - margin, 0), min(int(y[covered].max()) + margin + 1, texels.height)
        x0, x1 = max(int(x[covered].min()) - margin, 0), min(int(x[covered].max()) + margin + 1, texels.width)
        inside = (y >= y0) & (y < y1) & (x >= x0) & (x < x1)
        source = np.flatnonzero(free & inside)
        pixel = (y - y0) * (x1 - x0) + (x - x0)
        mask = np.zeros((y1 - y0) * (x1 - x0), bool)
        mask[pixel[source]] = True
        return cls((y0, y1, x0, x1), mask.reshape(y1 - y0, x1 - x0), pixel[source], start + source, pixel[covered],
                   start + covered)

    def apply(self, out):
        """Fill the covered rows of out (rows, 3) float32 in place."""
        y0, y1, x0, x1 = self.window
        image = np.zeros(((y1 - y0) * (x1 - x0), 3), np.float32)
        image[self.source_pixels] = out[self.source_rows]
        image, _ = dilate(image.reshape(y1 - y0, x1 - x0, 3), self.mask, COVERED_FILL_TEXELS)
        out[self.covered_rows] = image.reshape(-1, 3)[self.covered_pixels]


class PbgiScene:
    """Cloud, tree, hemicube and receivers of one bake (see the module doc); build it with
    PbgiScene.build."""

    def __init__(self, cloud, tree, buffer, receivers, settings, threads=None, pool=None):
        self.cloud = cloud
        self.tree = tree
        self._tree_surfels = None  # (rows, albedo, emission) of the surfels in tree order, once asked for
        self.buffer = buffer
        self.receivers = receivers
        self.settings = settings
        self.pool = pool  # core.scheduler.WorkPool the renders run on (None: one of their own)
        self.threads = int(pool.threads if pool is not None else (threads or default_thread_count()))
        self.row_scale = np.ones(cloud.row_count, np.float32)  # radiance per unit of a row's value
        self.covered_fill = []  # CoveredFill per target with covered texels
        self.lattices = []  # (target number, TexelLattice, TexelSurface, ContactProbe) still to refine
        self.lattice_steps = []  # core.pbgi_receivers.LatticeStep, in order
        self._record_parts = None  # [(counts, ids, weights)] of each render work item kept, in order
        self._records = None  # the parts joined (records)
        self.occluder_count = 0  # receivers [0, occluder_count) are occluder surfels
        self.target_surfaces = []  # per target: (TexelSurface, contact states or None, ContactProbe or None)
        self.progress = None  # callable(done receivers, receivers of this render), or None
        # Renders elsewhere (core.cluster.PbgiRenderer: receiver chunks on a cluster's
        # workers), or None for this machine's pool.
        self.remote = None
        self.stats = PbgiStats(surfels=cloud.count, nodes=tree.node_count, receivers=receivers.count,
                               cloud_bytes=cloud.nbytes, tree_bytes=tree.nbytes)

    @classmethod
    def build(cls, geometry, targets, surfaces, settings: PbgiSettings = None, contact_states=None,
              contact_probes=None, threads=None, pool=None):
        """targets: list of core.pbgi_points.TargetTexels; surfaces: their
        core.texels.TexelSurface; contact_states / contact_probes: per target, (k,) int8
        core.contact states and ContactProbe, or None.  pool: the core.scheduler.WorkPool
        to render on (None: a pool of `threads` for each render)."""
        settings = settings or PbgiSettings()
        settings.validate()
        t0 = time.perf_counter()
        spacing = texel_spacing(geometry, targets) / float(settings.surfel_density)
        cloud = build_surfel_cloud(geometry, targets, spacing, settings.two_sided_targets)
        t1 = time.perf_counter()
        occluders = occluder_receivers(cloud)
        if not settings.occluder_receivers:
            occluders = _none_of(occluders)
        # Occluder receivers come first: AO, which never needs their rows, skips them.
        parts, lattices = [occluders], []
        row_scale = np.ones(cloud.row_count, np.float32)
        covered_rows = np.zeros(cloud.row_count, bool)
        covered_fill = []
        for number, surface in enumerate(surfaces):
            states = None if contact_states is None else contact_states[number]
            probe = None if contact_probes is None else contact_probes[number]
            start = int(cloud.target_row_offsets[number])
            first = None
            flat = flat_footprints(targets[number].texels, surface)
            if int(settings.lattice_stride) > 1:
                lattice = TexelLattice(targets[number].texels, surface, interior_texels(surface, states, flat), start,
                                       int(settings.lattice_stride))
                lattice.flat = flat
                first = lattice.first_texels()
                lattices.append((number, lattice, surface, probe, states))
            receivers, free_share = texel_receivers(surface, start, states, probe, settings.edge_points, first, flat)
            parts.append(receivers)
            # Mostly covered texels (their value, a mean over few free points, is noisy or 0)
            # count as covered: hidden from afar, lit like their free neighbours.
            free = free_share >= MIN_FREE_SHARE
            row_scale[start:start + len(free_share)] = np.where(free, 1.0 / np.maximum(free_share, 1e-6), 1.0)
            covered_rows[start:start + len(free_share)] = ~free
            if not free.all():
                covered_fill.append(CoveredFill.of(targets[number].texels, free, start))
        t2 = time.perf_counter()
        tree = build_tree(cloud, settings.cluster_mode, settings.leaf_size, int(settings.tree_bits),
                          hidden=covered_rows[cloud.light_row])
        t3 = time.perf_counter()
        scene = cls(cloud, tree, micro_buffer(settings.raster_resolution), concat_receivers(parts), settings,
                    threads, pool)
        scene.row_scale = row_scale
        scene.target_surfaces = [(surface, None if contact_states is None else contact_states[number],
                                  None if contact_probes is None else contact_probes[number])
                                 for number, surface in enumerate(surfaces)]
        scene.covered_fill = covered_fill
        scene.lattices = lattices
        scene.occluder_count = occluders.count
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
        """Per target (k, …) float32 slices of a (rows, …) array."""
        offsets = self.cloud.target_row_offsets
        return [np.asarray(values[offsets[j]:offsets[j + 1]], np.float32) for j in range(len(offsets) - 1)]

    def surfel_light(self, light):
        """(rows, 3) float32 the light surfels of each row radiate with (× albedo): a
        texel's value over its free share where another object covers part of it, and for
        texels wholly under another object (whose surfels can still stick out from under
        it by up to half a texel) the mean of their uncovered neighbours'."""
        out = np.asarray(light, np.float32) * self.row_scale[:, None]
        for fill in self.covered_fill:
            fill.apply(out)
        return out

    # ----------------------------------------------------------------- gathering

    def gather_steps(self, light, with_emission=False, world=None, should_stop=None):
        """(rows, 3) float32 E/π at every row from surfels radiating albedo × light[row]
        (+ their emission), plus `world` (core.lights.WorldLight or None) through what no
        surfel covers, as steps yielding the fraction done.  The first call renders
        (refining the lattice, and keeping the weights when they fit and no world is asked
        for); later ones re-read."""
        colours, surfel = self._radiance(light, with_emission)
        if self.records is not None and world is None:
            values = yield from self._reread(colours, surfel, should_stop)
        else:
            values = yield from self._evaluate(
                lambda rec: self._render(rec, colours, surfel, world, should_stop,
                                         record=world is None and self._records_fit()), should_stop)
        return self._rows(values)

    def gather(self, light, with_emission=False, world=None, should_stop=None):
        """gather_steps run to the end: (rows, 3) float32 E/π."""
        return drain(self.gather_steps(light, with_emission, world, should_stop))

    def ambient_occlusion_steps(self, distance, should_stop=None):
        """(rows,) float32 AO (1 = unoccluded) within `distance` (≤ 0 or inf: unbounded), as
        steps yielding the fraction done."""
        distance = float(distance) if distance and 0 < distance < np.inf else 1e30

        def render(rec):
            # Occluder rows are not asked for: their receivers (first) are skipped.
            skip = self.occluder_count if rec is self.receivers else 0
            ao = np.ones((rec.count, 1))
            covered = yield from self._render(_tail(rec, skip), None, None, None, should_stop, ao_distance=distance)
            ao[skip:, 0] = np.clip(1.0 - covered / math.pi, 0.0, 1.0)
            return ao

        values = yield from self._evaluate(render, should_stop)
        return self._rows(values)[:, 0]

    def ambient_occlusion(self, distance, should_stop=None):
        """ambient_occlusion_steps run to the end: (rows,) float32."""
        return drain(self.ambient_occlusion_steps(distance, should_stop))

    def irradiance_at_steps(self, positions, normals, light, with_emission=False, world=None, geometric=None,
                            should_stop=None):
        """(p, 3) float32 E/π at arbitrary points (p, 3) float32 scene space with unit
        shading normals (p, 3) (geometric: their face normals, default the same): what a
        cache record computes with PBGI.  Light and world as gather; nothing is kept.
        Steps yield the fraction done."""
        positions = np.ascontiguousarray(positions, np.float32)
        normals = np.ascontiguousarray(normals, np.float32)
        geometric = normals if geometric is None else np.ascontiguousarray(geometric, np.float32)
        points = Receivers(positions, normals, geometric, np.zeros(len(positions), np.int64),
                           np.ones(len(positions), np.float32))
        values = yield from self._render(points, *self._radiance(light, with_emission), world, should_stop)
        return values.astype(np.float32)

    def texel_irradiance_steps(self, number, texels, light, with_emission=False, world=None, should_stop=None):
        """(t, 3) float32 E/π at texels (t,) int64 of target `number`, each rendered as a
        texel receiver is (its footprint's free points where it crosses an edge or a
        contact): what a cache record on that texel computes with PBGI.  Light and world as
        gather; nothing is kept.  Steps yield the fraction done."""
        surface, states, probe = self.target_surfaces[number]
        texels = np.asarray(texels, np.int64)
        wanted = np.zeros(len(surface.positions), bool)
        wanted[texels] = True
        points, _ = texel_receivers(surface, 0, states, probe, self.settings.edge_points, wanted)
        values = yield from self._render(points, *self._radiance(light, with_emission), world, should_stop)
        out = np.zeros((len(surface.positions), 3))
        _add_weighted_rows(points.row, points.weight, np.ascontiguousarray(values, np.float64), out)
        return out[texels].astype(np.float32)

    def irradiance_at(self, positions, normals, light, with_emission=False, world=None, geometric=None,
                      should_stop=None):
        """irradiance_at_steps run to the end: (p, 3) float32 E/π."""
        return drain(self.irradiance_at_steps(positions, normals, light, with_emission, world, geometric,
                                              should_stop))

    def indirect(self, direct, bounces: int, should_stop=None):
        """(rows, 3) float32 indirect light I_bounces (E/π) from the direct light B_0 =
        direct (rows, 3): B_k = direct + I_k, I_k = gather(B_{k−1})."""
        light = np.asarray(direct, np.float32)
        indirect = np.zeros_like(light)
        for _ in range(int(bounces)):
            indirect = self.gather(light, should_stop=should_stop)
            light = direct + indirect
        return indirect

    # ----------------------------------------------------------------- internals

    def _evaluate(self, render, should_stop):
        """Per-receiver values (r, c) of `render(receivers)` (a generator of fractions) for
        all receivers, as steps yielding the fraction done; on the first call the lattice
        is refined level by level, adding receivers (the fraction counts the most they
        can add)."""
        expected = self.receivers.count + sum(len(lattice.interior) for _, lattice, *_ in self.lattices)
        done = 0

        def steps(rec):
            rendering = render(rec)
            while True:
                try:
                    fraction = next(rendering)
                except StopIteration as finished:
                    return finished.value
                yield min(1.0, (done + fraction * rec.count) / max(expected, 1))

        values = yield from steps(self.receivers)
        done += self.receivers.count
        if not self.lattices:
            return values
        lattices, self.lattices = self.lattices, []
        stride = int(self.settings.lattice_stride) // 2
        while stride >= 1:
            rows_now = self._rows(values)
            luminance = rows_now @ LUMINANCE if rows_now.shape[1] == 3 else rows_now[:, 0]
            added = []
            for number, lattice, surface, probe, states in lattices:
                start = lattice.row_offset
                # Interpolated texels of coarser levels already hold their values here.
                local = luminance[start:start + len(lattice.interior)].astype(np.float64)
                render_texels, step = lattice.refine(stride, local, float(self.settings.lattice_tolerance))
                self.lattice_steps.append(step)
                self.stats.interpolated_texels += len(step.rows)
                if len(render_texels):
                    mask = np.zeros(len(lattice.interior), bool)
                    mask[render_texels] = True
                    receivers, _ = texel_receivers(surface, start, states, probe, self.settings.edge_points, mask,
                                                   lattice.flat)
                    added.append(receivers)
            if added:
                new = concat_receivers(added)
                more = yield from steps(new)
                done += new.count
                self.receivers = concat_receivers([self.receivers, new])
                values = np.concatenate([values, more])
            stride //= 2
        self.stats.receivers = self.receivers.count
        yield 1.0
        return values

    def _radiance(self, light, with_emission):
        """(node colours, surfel radiance in tree order) of surfels radiating albedo ×
        light[row] (+ their emission): what a render or a re-read shades with."""
        if self._tree_surfels is None:
            order = self.tree.order
            self._tree_surfels = (self.cloud.light_row[order], self.cloud.albedo[order], self.cloud.emission[order])
        rows, albedo, emission = self._tree_surfels
        # SurfelCloud.radiance, in tree order.
        surfel = albedo * self.surfel_light(light)[rows]
        if with_emission:
            surfel += emission
        return node_colours(self.tree, surfel), surfel

    def _rows(self, values):
        """Per-receiver (r, c) values → (rows, c) float32 by the receivers' weights, then
        the lattice's interpolation."""
        values = np.ascontiguousarray(values, np.float64)
        out = np.zeros((self.cloud.row_count, values.shape[1]))
        count = min(len(values), self.receivers.count)
        _add_weighted_rows(self.receivers.row[:count], self.receivers.weight[:count], values[:count], out)
        for step in self.lattice_steps:
            _interpolate_rows(step.rows, step.corners, step.weights, out)
        return out.astype(np.float32)

    def _items(self, count):
        return [(s, min(s + RECEIVERS_PER_ITEM, count)) for s in range(0, count, RECEIVERS_PER_ITEM)]

    def _map(self, func, count, should_stop):
        """func(start, stop) over receiver ranges of `count` on the pool (core.scheduler),
        as steps yielding the fraction done; returns the results in range order."""
        items = self._items(count)
        results = [None] * len(items)
        work = [WorkItem(stop - start, partial(func, start, stop), partial(results.__setitem__, index))
                for index, (start, stop) in enumerate(items)]
        pool = self.pool if self.pool is not None else WorkPool(self.threads)
        try:
            for fraction in run_work(pool, work, should_stop, STEP_RECEIVERS):
                if self.progress is not None:
                    self.progress(int(fraction * count), count)
                yield fraction
        finally:
            if pool is not self.pool:
                pool.close()
        return results

    def _render(self, rec, colours, surfel, world, should_stop, ao_distance=np.inf, record=False):
        """Render receivers `rec`: (r, 3) float64 E/π (shading) or, without colours, (r,)
        float64 covered cos-weighted solid angle.  record: append their weights."""
        t0 = time.perf_counter()
        tree, buffer, s = self.tree, self.buffer, self.settings
        r = rec.count
        light = np.zeros((r, 3))
        world_e = np.zeros((r, 3))
        covered = np.zeros(r)
        shade = colours is not None
        table = world_table(world) if world is not None else np.zeros((0, 3), np.float32)
        table_size = int(round(math.sqrt(len(table) / 6))) if len(table) else 1
        nodes, surfels, polygons = kernel_arrays(tree)
        empty_colours = np.zeros((0, 1, 3), np.float32)
        fixed = (nodes, surfels, polygons, tree.mode, buffer.resolution, buffer.face_offset, buffer.pixel_direction,
                 buffer.pixel_weight, float(s.max_solid_angle), float(s.near_solid_angle), float(s.near_radii))
        per_render = (float(ao_distance), colours if shade else empty_colours,
                      surfel if shade else np.zeros((0, 3), np.float32), table, table_size, record)
        points = (rec.positions, rec.normals, rec.geometric)

        if self.remote is not None:
            results = yield from self.remote.render(self, points, fixed, per_render, self._items(r),
                                                    (light, world_e, covered), should_stop)
        else:
            def item(start, stop):
                return render_range(start, stop, *points, *fixed, *per_render, light, world_e, covered)

            results = yield from self._map(item, r, should_stop)
        self.stats.renders += 1
        if record:
            self._append_records(results)
        self.stats.seconds["render"] = self.stats.seconds.get("render", 0.0) + time.perf_counter() - t0
        if not shade:
            return covered
        return (light + world_e) / math.pi

    def _append_records(self, results):
        # Kept as parts and joined once, when first re-read: each render round would
        # otherwise copy every round's weights before it again.
        if self._record_parts is None:
            self._record_parts = []
        self._record_parts.extend(results)
        self.stats.elements_seen += sum(len(ids) for _, ids, _ in results)
        self.stats.record_bytes = int(8 * (sum(len(c) for c, _, _ in self._record_parts) + 1)
                                      + 8 * self.stats.elements_seen)

    @property
    def records(self):
        """What each receiver saw: (offsets (r + 1,) int64, ids (e,) int32, weights (e,)
        float32), receiver i's elements at [offsets[i], offsets[i + 1]); None until a
        render keeps them."""
        if self._record_parts is None:
            return None
        if len(self._record_parts) > 1 or self._records is None:
            parts = self._record_parts
            counts, ids, weights = (np.concatenate([part[k] for part in parts]) for k in range(3))
            self._record_parts = [(counts, ids, weights)]  # the parts' memory goes
            self._records = (np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), ids, weights)
        return self._records

    def _records_fit(self):
        """Whether the receivers' weights are likely to fit in the budget, from a bound on
        the elements one hemicube can take (clusters of max_solid_angle filling it four
        times over, plus a surfel per pixel)."""
        budget = int(self.settings.record_budget_bytes)
        if budget <= 0:
            return False
        per = 8 * (4.0 * 2.0 * math.pi / self.settings.max_solid_angle + 3 * self.buffer.resolution ** 2)
        return per * self.receivers.count <= budget

    def _reread(self, colours, surfel, should_stop):
        t0 = time.perf_counter()
        offsets, ids, weights = self.records
        tree, rec = self.tree, self.receivers
        light = np.zeros((rec.count, 3))
        nodes, _, _ = kernel_arrays(tree)
        table = radiance_table(colours, surfel)

        def item(start, stop):
            reread_range(start, stop, offsets, ids, weights, rec.positions, nodes, tree.mode, colours, table, light)

        yield from self._map(item, rec.count, should_stop)
        self.stats.seconds["reread"] = self.stats.seconds.get("reread", 0.0) + time.perf_counter() - t0
        return light / math.pi


@njit(cache=True, nogil=True)
def _add_weighted_rows(rows, weights, values, out):
    """out[rows[i]] += weights[i] · values[i] (rows (r,) int64, weights (r,) float32,
    values (r, c) float64), in receiver order: a texel's points add up the same way
    whatever the thread count."""
    for i in range(rows.shape[0]):
        w = np.float64(weights[i])
        for k in range(values.shape[1]):
            out[rows[i], k] += values[i, k] * w


@njit(cache=True, nogil=True)
def _interpolate_rows(rows, corners, weights, out):
    """One core.pbgi_receivers.LatticeStep: out[rows[i]] = Σ_c weights[i, c] ·
    out[corners[i, c]], every corner read before any row of the step is written."""
    k, c = corners.shape
    values = np.zeros((k, out.shape[1]))
    for i in range(k):
        for j in range(c):
            w = np.float64(weights[i, j])
            if w != 0.0:
                for ch in range(out.shape[1]):
                    values[i, ch] += w * out[corners[i, j], ch]
    for i in range(k):
        for ch in range(out.shape[1]):
            out[rows[i], ch] = values[i, ch]


def drain(steps):
    """The value a generator of steps returns, its steps ignored."""
    while True:
        try:
            next(steps)
        except StopIteration as finished:
            return finished.value


def _tail(receivers, start):
    """The receivers from `start` on."""
    if start == 0:
        return receivers
    return Receivers(*(getattr(receivers, f)[start:] for f in ("positions", "normals", "geometric", "row", "weight")))


def _none_of(receivers):
    return _tail(receivers, receivers.count)


def targets_of(target_indices, corner_uvs, resolutions, texel_sets):
    """TargetTexels per target from the pipeline's per-target lists."""
    return [TargetTexels(i, uv, int(r), t) for i, uv, r, t in zip(target_indices, corner_uvs, resolutions, texel_sets)]


__all__ = ["PbgiScene", "PbgiSettings", "PbgiStats", "Receivers", "targets_of"]
