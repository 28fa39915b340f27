"""Brute-force ambient occlusion at texels: the reference estimator for AO.

AO(p) = 1/π ∫ V(p, ω) cos θ dω over the hemisphere of the shading normal, with V = 1 when
no geometry lies within the AO distance (Cycles' AO semantics: 1 = unoccluded).  With
cosine-weighted directions the estimator is the unoccluded fraction of the rays.

As in Cycles, a direction below the geometric surface (ω·Ng ≤ 0, possible when the shading
normal tilts away from the face) counts as occluded: such a ray would leave through the
surface itself.
"""

import numpy as np

from .contact import contact_mask
from .errors import BakeCancelled
from .ray_offset import offset_ray_origin
from .sampling import stratified_cosine_directions

# Texels per work item: fixed (never derived from the thread count) so that the random
# streams, and therefore the image, are the same for any number of threads.
TEXELS_PER_WORK_ITEM = 2048
# Shading and face normals closer than this cosine (0.26°) count as the same direction.
FLAT_COSINE = np.float32(1.0 - 1e-5)
# Rays per yielded step: about 0.05–0.2 s on two cores, so a UI driving the steps stays
# responsive and a cancel lands quickly.
GROUP_RAYS = 2_000_000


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
    ~1 M rays, a fraction of a second) and returns the (k,) float32 AO in [0, 1].

    tracer: core.tracer.Tracer over every occluder.
    surface: core.texels.TexelSurface with k texels.
    contact_tracer: Tracer over the *other* objects near this one, used to find texels that
        lie on another surface (see core.contact); None skips the test.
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

    def bake_item(index):
        if should_stop is not None and should_stop():
            return None
        texels = items[index]
        rng = work_item_rng(seed, stream, index)
        n = texels.stop - texels.start
        directions = stratified_cosine_directions(surface.shading_normals[texels], samples, rng)
        ray_origins = np.repeat(origins[texels], samples, axis=0)
        ray_directions = directions.reshape(-1, 3)
        if tilted[texels].any():
            above = np.einsum("nsk,nk->ns", directions, surface.geometric_normals[texels]).reshape(-1) > 0.0
            ray_origins, ray_directions = ray_origins[above], ray_directions[above]
        else:
            above = slice(None)
        blocked = np.ones(n * samples, dtype=bool)
        if distance > 0.0:
            blocked[above] = tracer.occluded(ray_origins, ray_directions, distance, parallel=False)
        else:
            blocked[above] = False
        return 1.0 - blocked.reshape(n, samples).mean(axis=1, dtype=np.float64)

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

    if contact_tracer is not None:
        touching = contact_mask(contact_tracer, surface)
        ao[touching] = 0.0
    return ao
