"""Every random stream of a bake, named in one place.

All random numbers come from `work_item_rng(seed, stream, item)`: a stream per estimator
pass and target, an item per unit of work within it.  Streams and items depend only on
the settings and the scene, never on the thread count or on timing, so the same seed
gives the same image.  The numbers below only have to keep streams apart (their values
are those the images were first baked with, so that the images stay the same).
"""

import numpy as np


def work_item_rng(seed: int, stream: int, item: int):
    """The random generator of one work item: independent streams by (seed, stream, item)."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, stream, item])))


def texel_pass_stream(target_order: int) -> int:
    """A per-texel pass over target number `target_order` (AO, direct light)."""
    return target_order


def gather_stream(bounce: int, target_order: int, target_count: int) -> int:
    """Final-gather pass `bounce` (1, 2, …) over target number `target_order` of
    `target_count`: after every target's direct pass, one stream per (bounce, target)."""
    return 1 + bounce * target_count + target_order


def path_tracer_stream(target_order: int) -> int:
    """The path tracer's rays from target number `target_order`."""
    return target_order + 7919


def irradiance_cache_stream(target_order: int) -> int:
    """The irradiance cache of target number `target_order`."""
    return 100_003 + target_order


def pbgi_occluder_stream() -> int:
    """PBGI's direct light at the surfels of objects without a lightmap."""
    return 200_003


def refinement_stream(stream: int) -> int:
    """Adaptive sampling's second pass over the texels a first pass of `stream` left
    unconverged (core.adaptive): a stream of its own."""
    return stream + 50_000_017


def light_sample_stream(stream: int) -> int:
    """The light-sample sets of the texels of a direct-light pass of `stream`: drawn per
    texel apart from the pass's rays, so that adaptive sampling's later window continues
    each texel's set (core.direct)."""
    return stream + 30_000_001


def direction_pool_item(item_count: int) -> int:
    """Within a texel pass's stream: the item drawing its direction and jitter pools (one
    past its work items)."""
    return item_count


def record_placement_item(iteration: int) -> int:
    """Within a cache's stream: placement iteration `iteration`'s record frames and strata."""
    return 1_000_003 + iteration


def record_hits_item(first_record: int, chunk: int) -> int:
    """Within a cache's stream: the light samples and onward rays of the strata hits of
    record chunk `chunk` (core.irradiance_cache.RecordChunk) of the placement iteration
    starting at record `first_record`."""
    return 2_000_003 + 104_729 * first_record + chunk


def work_item_rng_at(seed: int, stream: int, item: int, draws32: int):
    """work_item_rng(seed, stream, item) as it stands after `draws32` 32-bit draws (float32
    uniforms, integers below 2³⁰: one each), without making them: a chunk of a placement
    iteration's records draws its own strata's share of the iteration's stream, wherever
    it runs.  PCG64 yields two 32-bit draws per step and can jump ahead by steps."""
    bit_generator = np.random.PCG64(np.random.SeedSequence([seed, stream, item]))
    bit_generator.advance(draws32 // 2)
    rng = np.random.Generator(bit_generator)
    if draws32 % 2:
        rng.random(1, dtype=np.float32)
    return rng
