"""Brute-force ambient occlusion at texels: the reference estimator for AO.

AO(p) = 1/π ∫ V(p, ω) cos θ dω over the hemisphere of the shading normal, with V = 1 when
no geometry lies within the AO distance (Cycles' AO semantics: 1 = unoccluded).  With
cosine-weighted directions the estimator is the unoccluded fraction of the rays.

As in Cycles, a direction below the geometric surface (ω·Ng ≤ 0, possible when the shading
normal tilts away from the face) counts as occluded: such a ray would leave through the
surface itself.
"""

import threading

import numpy as np

from .contact import FREE, FULL, PARTIAL, points_in_contact, texel_contact_states
from .errors import BakeCancelled
from .ray_offset import offset_ray_origin
from .ray_kernels import SKIP_DISTANCE, fill_footprint_rays
from .sampling import (
    DIRECTION_POOL_SIZE, footprint_jitter_pool, randomly_rotated_frames, stratified_cosine_hemisphere_local,
)
from .texels import FOOTPRINT_WIDTH

# Rays per work item (one random stream each): enough that per-item set-up is negligible,
# few enough that two threads share even a small object.
RAYS_PER_WORK_ITEM = 262_144
# Shading and face normals closer than this cosine (0.26°) count as the same direction.
FLAT_COSINE = np.float32(1.0 - 1e-5)
# Rays per yielded step: about 0.05–0.2 s on two cores, so a UI driving the steps stays
# responsive and a cancel lands quickly.
STEP_RAYS = 2_000_000


def work_item_rng(seed: int, stream: int, item: int):
    """The random generator of one work item: independent streams by (seed, stream, item)."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, stream, item])))


def ao_brute_force(tracer, surface, samples: int, distance: float, seed: int = 0,
                   stream: int = 0, contact_tracer=None, should_stop=None):
    """AO per texel: runs `ao_brute_force_steps` to the end and returns its (k,) AO."""
    steps = ao_brute_force_steps(tracer, surface, samples, distance, seed, stream, contact_tracer, should_stop)
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def texels_per_work_item(samples: int) -> int:
    """Texels per work item: about RAYS_PER_WORK_ITEM rays, from the sample count only, so
    the random streams (one per item), and the image, are the same for any thread count."""
    return int(np.clip(RAYS_PER_WORK_ITEM // max(1, samples), 16, 16384))


def ao_brute_force_steps(tracer, surface, samples: int, distance: float, seed: int = 0,
                         stream: int = 0, contact_tracer=None, should_stop=None):
    """AO per texel by tracing `samples` stratified cosine rays each, as steps.

    A generator: yields the fraction done every ~STEP_RAYS rays (a fraction of a second)
    and returns the (k,) float32 AO in [0, 1].

    tracer: core.tracer.Tracer over every occluder.
    surface: core.texels.TexelSurface with k texels; rays start over each texel's footprint.
    contact_tracer: Tracer over the *other* objects near this one, used to find rays that
        start on another surface (see core.contact); None skips the test.
    should_stop: callable() → bool, checked between work items (raises BakeCancelled).
    """
    count = len(surface.positions)
    ao = np.ones(count, dtype=np.float32)
    if count == 0:
        return ao
    distance = np.float32(max(float(distance), 0.0))
    origins = offset_ray_origin(surface.positions, surface.geometric_normals)
    per_item = texels_per_work_item(samples)
    items = [slice(s, min(s + per_item, count)) for s in range(0, count, per_item)]
    # Directions below the geometric surface are only possible where the shading normal
    # tilts away from the face normal (smooth shading, custom normals); elsewhere skip the
    # test.  Flat faces differ by float rounding only, which tilts no sampled ray measurably.
    tilted = np.einsum("nk,nk->n", surface.shading_normals, surface.geometric_normals) < FLAT_COSINE
    if contact_tracer is not None:
        contact = texel_contact_states(contact_tracer, surface)
    else:
        contact = np.full(count, FREE, dtype=np.int8)
    if surface.position_dx is None:  # point samples (no footprint): the analytic tests
        axes = np.zeros((count, 2, 3), np.float32)
        inside = np.ones(count, dtype=bool)
        barycentrics = np.zeros((count, 3))
        bary_axes = np.zeros((count, 2, 3))
        corners = np.zeros((count, 3, 3), np.float32)
    else:
        axes = np.stack([surface.position_dx, surface.position_dy], axis=1)
        inside = surface.footprint_inside
        barycentrics = surface.barycentrics
        bary_axes = np.stack([surface.bary_dx, surface.bary_dy], axis=1)
        corners = surface.corners

    # The stratified direction sets and footprint patterns are drawn once per object; each
    # texel picks one of each at random and sees its directions through a randomly rotated
    # frame, so its estimate is unbiased and neighbours never share a pattern.
    pool_rng = work_item_rng(seed, stream, len(items))
    direction_pool = stratified_cosine_hemisphere_local(DIRECTION_POOL_SIZE, samples, pool_rng)
    jitter_pool = footprint_jitter_pool(samples, pool_rng, FOOTPRINT_WIDTH)
    # Ray buffers are reused per thread: fresh arrays of this size cost as much in page
    # faults as the kernel that fills them.
    scratch = threading.local()

    def ray_buffers(size):
        if getattr(scratch, "size", 0) < size:
            scratch.origins = np.empty((size, 3), np.float32)
            scratch.directions = np.empty((size, 3), np.float32)
            scratch.lengths = np.empty(size, np.float32)
            scratch.size = size
        return scratch.origins[:size], scratch.directions[:size], scratch.lengths[:size]

    def bake_item(index):
        if should_stop is not None and should_stop():
            return None
        texels = items[index]
        rng = work_item_rng(seed, stream, index)
        n = texels.stop - texels.start
        frames = randomly_rotated_frames(surface.shading_normals[texels], rng)
        direction_choice = rng.integers(0, DIRECTION_POOL_SIZE, n)
        jitter_choice = rng.integers(0, len(jitter_pool), n)
        ray_origins, directions, lengths = ray_buffers(n * samples)
        fill_footprint_rays(origins[texels], axes[texels], frames, surface.geometric_normals[texels],
                            tilted[texels], inside[texels], barycentrics[texels], bary_axes[texels],
                            corners[texels], direction_pool, jitter_pool, direction_choice, jitter_choice,
                            distance, ray_origins, directions, lengths)
        # Rays known blocked (starting on another object, see core.contact) are marked with
        # SKIP_DISTANCE, which Embree reports as occluded without a traversal.
        state = contact[texels]
        lengths = lengths.reshape(n, samples)
        lengths[state == FULL] = SKIP_DISTANCE
        partial = np.flatnonzero(state == PARTIAL)
        if len(partial):
            rows = partial + texels.start
            shift = np.repeat(origins[rows] - surface.positions[rows], samples, axis=0)
            starts = ray_origins.reshape(n, samples, 3)[partial].reshape(-1, 3) - shift
            normals = np.repeat(surface.geometric_normals[rows], samples, axis=0)
            touching = points_in_contact(contact_tracer, starts, normals).reshape(-1, samples)
            lengths[partial] = np.where(touching, SKIP_DISTANCE, lengths[partial])
        if distance <= 0.0:
            blocked = lengths < 0.0
        else:
            blocked = tracer.occluded(ray_origins, directions, lengths.reshape(-1), parallel=False)
        return 1.0 - blocked.reshape(n, samples).mean(axis=1, dtype=np.float64)

    # A sliding window of 2 items per thread keeps every thread busy (no barrier between
    # groups); results are taken in item order, so the output does not depend on timing.
    window = 2 * tracer.threads
    done_rays = 0
    next_report = STEP_RAYS
    for index, value in tracer.imap_in_order(bake_item, range(len(items)), window):
        if value is None:
            raise BakeCancelled("bake cancelled")
        ao[items[index]] = value
        done_rays += (items[index].stop - items[index].start) * samples
        if done_rays >= next_report or index == len(items) - 1:
            next_report = done_rays + STEP_RAYS
            yield (index + 1) / len(items)
        if should_stop is not None and should_stop():
            raise BakeCancelled("bake cancelled")
    return ao
