"""Rays from texels: footprint origins, stratified cosine directions, known-blocked marks.

Shared by every estimator that starts rays at lightmap texels (AO, direct light, gathers):
origins spread over each texel's footprint (Cycles' box filter, see core.texels), cosine
directions around the shading normal from Owen-scrambled Sobol sets in randomly rotated
frames, and
SKIP_DISTANCE on rays known to be blocked (below the geometric surface, or starting on
another object: see core.contact).  Work is cut into items of ~RAYS_PER_WORK_ITEM rays,
each with its own random stream, so results do not depend on the thread count.
"""

import threading
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .contact import FREE, FULL, PARTIAL, points_in_contact
from .geometry import FLAT_COSINE
from .ray_kernels import SKIP_DISTANCE, fill_footprint_rays
from .random_streams import direction_pool_item, work_item_rng
from .ray_offset import offset_ray_origin
from .sampling import DIRECTION_POOL_SIZE, footprint_jitter_pool, randomly_rotated_frames, sobol_cosine_hemisphere_local
from .scheduler import WorkItem, run_work

# Rays per work item (one random stream each): enough that per-item set-up is negligible,
# few enough that two threads share even a small object.
RAYS_PER_WORK_ITEM = 262_144
# Items an object's texels are cut into at least (when it has enough texels), so every
# core gets work on small objects, which would otherwise be one item each
# (docs/design_notes.md, Texel rays and work items).
MIN_WORK_ITEMS = 4
MIN_TEXELS_PER_ITEM = 16
# ... but never fewer rays than this per item: each item costs a fixed overhead of NumPy
# calls that hold the GIL, and more where near hits are evaluated on the spot (small
# arrays, many calls).  Since every object's items run as one stream (fill_passes), few
# large items do not leave a core idle (docs/design_notes.md, Texel rays and work items).
MIN_RAYS_PER_ITEM = 65_536


def texels_per_work_item(samples: int, count: int = 1 << 62) -> int:
    """Texels per work item: about RAYS_PER_WORK_ITEM rays, and at most a
    MIN_WORK_ITEMS-th of the `count` texels (but at least MIN_RAYS_PER_ITEM rays), so that
    a small object still keeps every core busy.  From the sample count and the texel count
    only: the random streams (one per item), and the image, are the same for any thread
    count."""
    by_rays = RAYS_PER_WORK_ITEM // max(1, samples)
    by_count = -(-int(count) // MIN_WORK_ITEMS)
    at_least = max(MIN_TEXELS_PER_ITEM, MIN_RAYS_PER_ITEM // max(1, samples))
    return int(np.clip(min(by_rays, by_count), at_least, 16384))


def contact_states(contact_probe, surface):
    """(k,) int8 core.contact states of a surface's texels (all FREE without a probe)."""
    if contact_probe is None:
        return np.full(len(surface.positions), FREE, dtype=np.int8)
    return contact_probe.texel_states(surface)


class TexelRays:
    """Ray generation for the k texels of one TexelSurface, `samples` rays per texel.

    contact_probe: core.contact.ContactProbe over the other objects near this one, or None.
    stream: distinguishes objects (and estimators) in the random streams.
    """

    def __init__(self, surface, samples: int, seed: int = 0, stream: int = 0, contact_probe=None):
        self.surface = surface
        self.samples = int(samples)
        self.seed = seed
        self.stream = stream
        self.contact_probe = contact_probe
        count = len(surface.positions)
        self.count = count
        per_item = texels_per_work_item(self.samples, count)
        self.items = [slice(s, min(s + per_item, count)) for s in range(0, count, per_item)]
        self.origins = offset_ray_origin(surface.positions, surface.geometric_normals)
        # Directions below the geometric surface are only possible where the shading normal
        # tilts away from the face normal (smooth shading, custom normals).  Flat faces
        # differ by float rounding only, which tilts no sampled ray measurably.
        self.tilted = np.einsum("nk,nk->n", surface.shading_normals, surface.geometric_normals) < FLAT_COSINE
        self.contact = contact_states(contact_probe, surface)
        if surface.position_dx is None:  # point samples (no footprint): the analytic tests
            self.axes = np.zeros((count, 2, 3), np.float32)
            self.inside = np.ones(count, dtype=bool)
            self.barycentrics = np.zeros((count, 3))
            self.bary_axes = np.zeros((count, 2, 3))
            self.corners = np.zeros((count, 3, 3), np.float32)
            self.corner_normals = np.repeat(surface.shading_normals[:, None, :], 3, axis=1)
        else:
            self.axes = np.stack([surface.position_dx, surface.position_dy], axis=1)
            self.inside = surface.footprint_inside
            self.barycentrics = surface.barycentrics
            self.bary_axes = np.stack([surface.bary_dx, surface.bary_dy], axis=1)
            self.corners = surface.corners
            self.corner_normals = surface.corner_normals
        # The stratified direction sets and footprint patterns are drawn once per object;
        # each texel picks one of each at random and sees its directions through a randomly
        # rotated frame, so its estimate is unbiased and neighbours never share a pattern.
        pool_rng = work_item_rng(seed, stream, direction_pool_item(len(self.items)))
        # Owen-scrambled Sobol sets: less variance than an M × N jittered grid at
        # visibility edges, at no cost per ray (docs/algorithms.md, Low-discrepancy sets in
        # rotated frames; docs/design_notes.md, Texel rays and work items).
        self.direction_pool = sobol_cosine_hemisphere_local(DIRECTION_POOL_SIZE, self.samples, pool_rng)
        self.jitter_pool = footprint_jitter_pool(self.samples, pool_rng, surface.footprint_width)
        # Ray buffers are reused per thread: fresh arrays of this size cost as much in page
        # faults as the kernel that fills them.
        self._scratch = threading.local()

    def _buffers(self, size):
        scratch = self._scratch
        if getattr(scratch, "size", -1) < size:
            scratch.origins = np.empty((size, 3), np.float32)
            scratch.directions = np.empty((size, 3), np.float32)
            scratch.lengths = np.empty(size, np.float32)
            scratch.normals = np.empty((size, 3), np.float32)
            scratch.lifts = np.empty((size, 3), np.float32)
            scratch.size = size
        return (scratch.origins[:size], scratch.directions[:size], scratch.lengths[:size], scratch.normals[:size],
                scratch.lifts[:size])

    def item_rays(self, index, distance, with_normals=False, with_lifts=False, with_contact=False, window=None):
        """Rays of work item `index`: (texels slice, origins (n·s, 3), directions (n·s, 3),
        lengths (n·s,) = distance or SKIP_DISTANCE, rng for any further sampling), then with
        `with_normals` each ray's shading normal (n·s, 3), with `with_lifts` each ray's
        shadow-terminator lift (n·s, 3) (core.shadow_terminator; zero on flat texels), and
        with `with_contact` (n·s,) bool: the ray's footprint point touches another object.
        With a RayWindow, only its rays of its texels (window.local_rows): m · window.count
        rows instead of n · s, the same rays as those rows of the whole item's.

        SKIP_DISTANCE marks both a direction below the geometric surface and a start in
        contact: the first blocks only that ray, the second every light at that point.

        The arrays are per-thread scratch space, valid until this thread's next call.
        """
        surface, samples = self.surface, self.samples
        texels = self.items[index]
        rng = work_item_rng(self.seed, self.stream, index)
        n = texels.stop - texels.start
        frames, rotations = randomly_rotated_frames(surface.shading_normals[texels], rng, return_rotations=True)
        direction_choice = rng.integers(0, DIRECTION_POOL_SIZE, n)
        jitter_choice = rng.integers(0, len(self.jitter_pool), n)
        if window is None:
            local, first, stop = np.arange(n), 0, samples
        else:
            local, first, stop = window.local_rows(index, texels), window.first, window.stop
        m, count = len(local), stop - first
        origins, directions, lengths, normals, lifts = self._buffers(m * count)
        fill_footprint_rays(self.origins[texels], self.axes[texels], frames, surface.geometric_normals[texels],
                            self.tilted[texels], self.inside[texels], self.barycentrics[texels],
                            self.bary_axes[texels], self.corners[texels], self.corner_normals[texels], rotations,
                            self.direction_pool, self.jitter_pool, direction_choice, jitter_choice,
                            np.float32(distance), origins, directions, lengths,
                            normals if with_normals else normals[:0], lifts if with_lifts else lifts[:0],
                            local.astype(np.int64), first, stop)
        state = self.contact[texels][local]
        in_contact = np.zeros((m, count), dtype=bool)
        in_contact[state == FULL] = True
        partial = np.flatnonzero(state == PARTIAL)
        if len(partial):
            rows = local[partial] + texels.start
            shift = np.repeat(self.origins[rows] - surface.positions[rows], count, axis=0)
            starts = origins.reshape(m, count, 3)[partial].reshape(-1, 3) - shift
            faces = np.repeat(surface.geometric_normals[rows], count, axis=0)
            in_contact[partial] = points_in_contact(self.contact_probe, starts, faces).reshape(-1, count)
        lengths[in_contact.reshape(-1)] = SKIP_DISTANCE
        extra = ((normals,) if with_normals else ()) + ((lifts,) if with_lifts else ())
        if with_contact:
            extra += (in_contact.reshape(-1),)
        return (texels, origins, directions, lengths, rng) + extra


class RayWindow:
    """Adaptive sampling's view of a work item (core.adaptive): the rays [first, stop) of
    each of some of its texels, out of the `samples` of the TexelRays' set.
    A pass over window [0, S₁) and a later one over [S₁, S) at the texels left
    unconverged trace exactly the rays of one pass of S, so those texels keep the whole
    Owen-scrambled set's stratification.

    rows_of_item: callable(index, texels slice) → (m,) int rows within the item (None:
    all of them)."""

    def __init__(self, first: int, stop: int, rows_of_item=None):
        self.first, self.stop = int(first), int(stop)
        self.rows_of_item = rows_of_item

    @property
    def count(self) -> int:
        return self.stop - self.first

    def local_rows(self, index, texels):
        """(m,) int64 rows within work item `index` (over `texels`, a slice) of its texels in
        the window; TexelRays.item_rays(window=self) makes just their rays."""
        n = texels.stop - texels.start
        return np.arange(n) if self.rows_of_item is None else np.asarray(self.rows_of_item(index, texels), np.int64)


def refine_rows_of_item(rows):
    """RayWindow.rows_of_item for the sorted texel rows (m,) int of a whole pass."""
    rows = np.asarray(rows, np.int64)

    def of_item(index, texels):
        lo, hi = np.searchsorted(rows, [texels.start, texels.stop])
        return rows[lo:hi] - texels.start

    return of_item


@dataclass
class TexelPass:
    """One estimator's work over one object's texels: `bake_item(index)` returns the
    values of work item `index` of `rays`, written into `values` (k, …) at its texels.
    rays None: nothing to trace (`values` is the answer as it is, `variances` 0)."""

    rays: TexelRays = None
    bake_item: Callable = None
    values: np.ndarray = None
    # With adaptive sampling (core.adaptive): (k,) float32 variance of each texel's mean
    # luminance; bake_item then returns (values, variances).
    variances: np.ndarray = None

    @property
    def items(self):
        return [] if self.rays is None else self.rays.items


def pass_work_items(passes):
    """core.scheduler.WorkItems of every work item of several passes (e.g. one per
    object): each traces its rays and writes its values into its pass's `values`."""
    items = []
    for texel_pass in passes:
        for index, texels in enumerate(texel_pass.items):
            def store(value, texel_pass=texel_pass, texels=texels):
                if texel_pass.variances is not None:
                    value, variance = value
                    texel_pass.variances[texels] = variance
                texel_pass.values[texels] = value

            items.append(WorkItem((texels.stop - texels.start) * texel_pass.rays.samples,
                                  lambda texel_pass=texel_pass, index=index: texel_pass.bake_item(index), store))
    return items


def fill_passes(pool, passes, should_stop=None, step_rays=2_000_000):
    """Run every work item of several passes on the pool (a core.scheduler.WorkPool, or a
    Tracer's) as one stream (core.scheduler.run_work), writing the results into each
    pass's `values`.  A generator yielding the fraction of rays done about every
    `step_rays` rays; returns the list of the passes' values."""
    pool = getattr(pool, "pool", pool)
    yield from run_work(pool, pass_work_items(passes), should_stop, step_rays)
    return [p.values for p in passes]


def fill_items(pool, rays: TexelRays, bake_item, values, should_stop=None, step_rays=2_000_000):
    """fill_passes for a single pass: a generator yielding the fraction done, returning
    `values` (k, …) with each item's result at its texels."""
    return (yield from fill_passes(pool, [TexelPass(rays, bake_item, values)], should_stop, step_rays))[0]
