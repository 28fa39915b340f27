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
from .ray_offset import offset_ray_origin
from .sampling import local_to_world, stratified_cosine_hemisphere_local

# Texels per work item: fixed (never derived from the thread count) so that the random
# streams, and therefore the image, are the same for any number of threads.
TEXELS_PER_WORK_ITEM = 2048


def work_item_rng(seed: int, stream: int, item: int):
    """The random generator of one work item: independent streams by (seed, stream, item)."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, stream, item])))


def ao_brute_force(tracer, surface, samples: int, distance: float, seed: int = 0,
                   stream: int = 0, contact_tracer=None, progress=None, should_stop=None):
    """AO per texel by tracing `samples` stratified cosine rays each.

    tracer: core.tracer.Tracer over every occluder.
    surface: core.texels.TexelSurface with k texels.
    contact_tracer: Tracer over the *other* objects near this one, used to find texels that
        lie on another surface (see core.contact); None skips the test.
    progress: callable(fraction) called after each work item, from the calling thread.
    should_stop: callable() → bool, checked between work items.
    Returns (k,) float32 AO in [0, 1].
    """
    count = len(surface.positions)
    ao = np.ones(count, dtype=np.float32)
    if count == 0:
        return ao
    distance = np.float32(max(float(distance), 0.0))
    origins = offset_ray_origin(surface.positions, surface.geometric_normals)
    items = [slice(s, min(s + TEXELS_PER_WORK_ITEM, count)) for s in range(0, count, TEXELS_PER_WORK_ITEM)]

    def bake_item(index):
        if should_stop is not None and should_stop():
            return None
        texels = items[index]
        rng = work_item_rng(seed, stream, index)
        n = texels.stop - texels.start
        local = stratified_cosine_hemisphere_local(n, samples, rng)
        directions = local_to_world(local, surface.shading_normals[texels])
        above = np.einsum("nsk,nk->ns", directions, surface.geometric_normals[texels]) > 0.0
        ray_origins = np.broadcast_to(origins[texels, None, :], directions.shape)
        flat_above = above.reshape(-1)
        blocked = np.ones(flat_above.shape, dtype=bool)
        if distance > 0.0:
            blocked[flat_above] = tracer.occluded(
                ray_origins.reshape(-1, 3)[flat_above],
                directions.reshape(-1, 3)[flat_above],
                distance,
                parallel=False,
            )
        else:
            blocked[:] = ~flat_above
        return 1.0 - blocked.reshape(n, samples).mean(axis=1, dtype=np.float64)

    done = 0
    # Submit in groups so progress and the stop flag are checked often, yet both threads
    # always have work.
    group = max(1, tracer.threads * 2)
    for first in range(0, len(items), group):
        if should_stop is not None and should_stop():
            from .errors import BakeCancelled
            raise BakeCancelled("bake cancelled")
        indices = list(range(first, min(first + group, len(items))))
        for index, value in zip(indices, tracer.map_in_order(bake_item, indices)):
            if value is None:
                from .errors import BakeCancelled
                raise BakeCancelled("bake cancelled")
            ao[items[index]] = value
        done += len(indices)
        if progress is not None:
            progress(done / len(items))

    if contact_tracer is not None:
        touching = contact_mask(contact_tracer, surface)
        ao[touching] = 0.0
    return ao
