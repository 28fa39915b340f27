"""Brute-force ambient occlusion at texels: the reference estimator for AO.

AO(p) = 1/π ∫ V(p, ω) cos θ dω over the hemisphere of the shading normal, with V = 1 when
no geometry lies within the AO distance (Cycles' AO semantics: 1 = unoccluded).  With
cosine-weighted directions the estimator is the unoccluded fraction of the rays.

As in Cycles, a direction below the geometric surface (ω·Ng ≤ 0, possible when the shading
normal tilts away from the face) counts as occluded: such a ray would leave through the
surface itself.
"""

import numpy as np

from .contact import FREE, FULL, PARTIAL, points_in_contact, texel_contact_states
from .errors import BakeCancelled
from .ray_offset import offset_ray_origin
from .ray_kernels import fill_footprint_rays
from .sampling import (
    DIRECTION_POOL_SIZE, footprint_jitter_pool, randomly_rotated_frames, stratified_cosine_hemisphere_local,
)
from .texels import FOOTPRINT_WIDTH, footprint_points

# Texels per work item: fixed (never derived from the thread count) so that the random
# streams, and therefore the image, are the same for any number of threads.
TEXELS_PER_WORK_ITEM = 2048
# Shading and face normals closer than this cosine (0.26°) count as the same direction.
FLAT_COSINE = np.float32(1.0 - 1e-5)
# Rays per yielded step: about 0.05–0.2 s on two cores, so a UI driving the steps stays
# responsive and a cancel lands quickly.
GROUP_RAYS = 2_000_000


def fix_edge_origins(surface, texels, jitter_pool, jitter_choice, ray_origins):
    """Footprint points that left their triangle, mirrored back inside and offset.

    For texels whose footprint crosses a triangle edge, the in-plane move of the kernel can
    leave the triangle; those rays get the point Cycles uses (mirror-repeat of the
    barycentrics), offset on its own.  jitter_pool[jitter_choice]: (n, s, 2) the texels'
    footprint offsets; ray_origins: (n, s, 3) float32, updated in place.
    """
    if surface.footprint_inside is None:
        return
    edge = np.flatnonzero(~surface.footprint_inside[texels])
    if not len(edge):
        return
    index = edge + texels.start
    jitter = jitter_pool[jitter_choice[edge]]
    bary_axes = np.stack([surface.bary_dx[index], surface.bary_dy[index]], axis=1).astype(np.float32)
    bary = np.matmul(jitter, bary_axes) + surface.barycentrics[index, None, :].astype(np.float32)
    outside = np.flatnonzero((bary < 0.0).any(axis=2).any(axis=1))
    if len(outside):
        rows = edge[outside]
        points = footprint_points(surface, index[outside], jitter[outside])
        normals = np.broadcast_to(surface.geometric_normals[index[outside], None, :], points.shape)
        ray_origins[rows] = offset_ray_origin(points.reshape(-1, 3), normals.reshape(-1, 3)).reshape(points.shape)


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


def ao_brute_force_steps(tracer, surface, samples: int, distance: float, seed: int = 0,
                         stream: int = 0, contact_tracer=None, should_stop=None):
    """AO per texel by tracing `samples` stratified cosine rays each, as steps.

    A generator: yields the fraction done after each group of work items (one group is
    ~2 M rays, a fraction of a second) and returns the (k,) float32 AO in [0, 1].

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
    items = [slice(s, min(s + TEXELS_PER_WORK_ITEM, count)) for s in range(0, count, TEXELS_PER_WORK_ITEM)]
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
    else:
        axes = np.stack([surface.position_dx, surface.position_dy], axis=1)  # (k, 2, 3)

    def bake_item(index):
        if should_stop is not None and should_stop():
            return None
        texels = items[index]
        rng = work_item_rng(seed, stream, index)
        n = texels.stop - texels.start
        direction_pool = stratified_cosine_hemisphere_local(DIRECTION_POOL_SIZE, samples, rng)
        frames = randomly_rotated_frames(surface.shading_normals[texels], rng)
        direction_choice = rng.integers(0, DIRECTION_POOL_SIZE, n)
        jitter_pool = footprint_jitter_pool(samples, rng, FOOTPRINT_WIDTH)
        jitter_choice = rng.integers(0, len(jitter_pool), n)
        ray_origins = np.empty((n * samples, 3), np.float32)
        directions = np.empty((n * samples, 3), np.float32)
        valid = np.empty(n * samples, np.bool_)
        fill_footprint_rays(origins[texels], axes[texels], frames, surface.geometric_normals[texels],
                            tilted[texels], direction_pool, jitter_pool, direction_choice, jitter_choice,
                            ray_origins, directions, valid)
        ray_origins = ray_origins.reshape(n, samples, 3)
        fix_edge_origins(surface, texels, jitter_pool, jitter_choice, ray_origins)
        # Rays known blocked are not traced: below the geometric surface, or starting on
        # another object (see core.contact).
        state = contact[texels]
        trace = valid.reshape(n, samples) if tilted[texels].any() else None
        if (state != FREE).any():
            if trace is None:
                trace = np.ones((n, samples), dtype=bool)
            trace[state == FULL] = False
            partial = np.flatnonzero(state == PARTIAL)
            if len(partial):
                rows = partial + texels.start
                offset = (origins[rows] - surface.positions[rows])[:, None, :]
                points = (ray_origins[partial] - offset).reshape(-1, 3)
                normals = np.repeat(surface.geometric_normals[rows], samples, axis=0)
                trace[partial] &= ~points_in_contact(contact_tracer, points, normals).reshape(-1, samples)
        if distance <= 0.0:
            blocked = np.zeros((n, samples), dtype=bool) if trace is None else ~trace
        elif trace is None:
            blocked = tracer.occluded(ray_origins.reshape(-1, 3), directions, distance,
                                      parallel=False).reshape(n, samples)
        else:
            blocked = ~trace
            flat = trace.reshape(-1)
            blocked.reshape(-1)[flat] = tracer.occluded(
                ray_origins.reshape(-1, 3)[flat], directions[flat], distance, parallel=False)
        return 1.0 - blocked.mean(axis=1, dtype=np.float64)

    done = 0
    # Submit in groups so progress and the stop flag are checked often, yet both threads
    # always have work.
    group = max(tracer.threads, (GROUP_RAYS // (TEXELS_PER_WORK_ITEM * max(1, samples))) // tracer.threads * tracer.threads)
    for first in range(0, len(items), group):
        if should_stop is not None and should_stop():
            raise BakeCancelled("bake cancelled")
        indices = list(range(first, min(first + group, len(items))))
        for index, value in zip(indices, tracer.map_in_order(bake_item, indices)):
            if value is None:
                raise BakeCancelled("bake cancelled")
            ao[items[index]] = value
        done += len(indices)
        yield done / len(items)
    return ao
