"""Irradiance caching: hemisphere gathers at a few record texels, interpolated elsewhere.

The cache itself is core.irradiance_cache (placement, interpolation) on
core.irradiance_records, core.irradiance_weights and the lookup structures; this module
drives it for a bake.  Direct light stays per texel (brute force's); indirect light and
AO are cached.  Records are placed once the direct light is known, so their radii follow
how fast the first bounce changes; their strata are traced once and re-shaded for every
bounce from the previous bounce's lightmaps.
"""

import math
import os

from ..adaptive_bounces import BounceControl
from ..errors import BakeInputError
from ..estimator import Estimator
from ..schema import Choice, Setting

GROUP = "ic"


def _setting(name, kind, default, help, **kwargs):
    return Setting(name, kind, default, help, group=GROUP, methods=(GROUP,), panel=GROUP, **kwargs)


SETTINGS = (
    _setting("record_rays", "int", 512, "hemisphere rays of each cache record (M × N strata, N ≈ 3M)",
             minimum=16, maximum=1 << 16, soft_min=64, soft_max=8192, unit="rays", label="Rays per Record",
             metavar="N", lightings=("ao", "indirect", "full")),
    _setting("kappa", "float", 4.0, "κ of the record weight: larger means smaller records, more of them",
             minimum=0.0, exclusive_minimum=True, maximum=100.0, soft_max=8.0, metavar="K",
             lightings=("ao", "indirect", "full")),
    _setting("min_radius", "float", 1.5, "smallest record radius (for indirect light never below 1 % of the "
             "square root of the object's area)", minimum=0.0, exclusive_minimum=True, soft_max=16.0,
             unit="texels", metavar="R", label="Radius Min", lightings=("ao", "indirect", "full")),
    _setting("max_radius", "float", 0.0, "largest record radius", minimum=0.0, soft_max=256.0, unit="texels",
             metavar="R", label="Radius Max",
             zero="automatic: 10 % of the object's diagonal, at least 10 × min radius",
             lightings=("ao", "indirect", "full")),
    _setting("gradients", "bool", True, "first-order interpolation with rotational and translational gradients",
             lightings=("ao", "indirect", "full")),
    _setting("lookup", "choice", "grid", "how records are found: the hashed grid, or the octree (the tested "
             "reference, slower)", choices=(
                 Choice("grid", "Grid", "Records in a hashed grid of cells sized to their reach"),
                 Choice("octree", "Octree", "Records in an octree at the depth matching their reach")),
             lightings=("ao", "indirect", "full")),
    _setting("record_gather", "choice", "rays", "what computes each record's indirect light: its hemisphere rays "
             "re-shaded per bounce, or point-based GI at the record (placement still traces the rays that size the "
             "records; --method pbgi's settings apply)", choices=(
                 Choice("rays", "Rays", "Each record's strata re-shaded from the previous bounce's lightmaps"),
                 Choice("pbgi", "Point-Based GI", "Each record's irradiance rendered from the surfel cloud")),
             label="Record Gather", lightings=("indirect", "full")),
    _setting("debug_records", "text", "", "a PNG per object into this folder: record texels red, each "
             "record's reach shaded by size", metavar="PATH", ui=False, lightings=("ao", "indirect", "full")),
)


def cache_settings(settings):
    """core.irradiance_cache.CacheSettings of a bake's settings."""
    from ..irradiance_cache import AUTO_MIN_RADIUS_FRACTION, CacheSettings

    # AO keeps R_min in texels: it changes within the AO distance of every contact, where
    # the size-relative floor made records too coarse (docs/design_notes.md).
    fraction = 0.0 if settings.lighting == "ao" else AUTO_MIN_RADIUS_FRACTION
    return CacheSettings(rays_per_record=int(settings.record_rays), kappa=float(settings.kappa),
                         min_radius_texels=float(settings.min_radius), min_radius_fraction=fraction,
                         max_radius_texels=float(settings.max_radius), gradients=bool(settings.gradients),
                         lookup=settings.lookup)


class IrradianceCacheMethod(Estimator):
    name = GROUP
    label = "Irradiance Cache"
    description = ("Hemisphere gathers at a few record texels, interpolated everywhere else (indirect light and "
                   "AO; direct light stays per texel)")
    settings = SETTINGS
    summary = "the irradiance cache (indirect light and AO; direct light stays per texel)"
    menu_order = 20

    def check(self, settings):
        if settings.max_radius and settings.max_radius < settings.min_radius:
            raise BakeInputError(f"max radius must be 0 (automatic) or ≥ min radius (got {settings.max_radius})")

    def estimate(self, job):
        s = job.settings
        if s.lighting == "direct":
            return (yield from job.run_direct_light())
        caches, bounces = [], {}
        try:
            if s.lighting == "ao":
                return (yield from self._ao(job, caches))
            return (yield from self._gathered(job, caches, bounces))
        finally:
            if job.cluster is not None:
                job.cluster.release_cache_strata()
            job.statistics[self.name] = cache_statistics(caches)
            if bounces and caches:
                job.statistics[self.name]["bounces"] = bounces

    def merge_statistics(self, total, part):
        if not total:
            return part
        if not part:
            return total
        objects = {**total["objects"], **part["objects"]}
        records = total["records"] + part["records"]
        texels = sum(o["texels"] for o in objects.values())
        seconds = {name: round(total["seconds"].get(name, 0.0) + part["seconds"].get(name, 0.0), 6)
                   for name in {**total["seconds"], **part["seconds"]}}
        merged = {"objects": objects, "records": records, "record_rays": total["record_rays"] + part["record_rays"],
                  "hit_rate": round(1.0 - records / max(texels, 1), 6), "seconds": seconds}
        if "bounces" in total or "bounces" in part:
            merged["bounces"] = total.get("bounces", part.get("bounces"))
        return merged

    def _placed_caches(self, job, caches, hit_light=None, with_hemisphere=False, keep=True):
        """Every target's cache with its records placed (steps), appended to `caches` as
        (name, cache), the targets placed together (core.irradiance_cache.place_together:
        on a cluster, one round of tasks per iteration for all of them); hit_light: the
        core.gather.HitLight with the direct light as level 0, or None for AO.
        with_hemisphere: the strata also find the world's, emitters' and area lights'
        share of the direct light (full light whose records interpolate it: `shared` in
        _gathered).  keep: the strata are evaluated again (not when PBGI gathers the
        records).  Placement counts for one pass over the texels in the progress."""
        from ..images import safe_file_stem, write_image
        from ..irradiance_cache import place_overlapped, place_together, record_debug_image

        s = job.settings
        placed = []
        for order, target in enumerate(job.targets):
            with job.timer.part("trace"):
                cache = target_cache(job, order)
            if job.cluster is not None:
                # The strata live on the workers, freed when the bake ends (estimate's finally).
                cache.remote = job.cluster.cache_strata(job, order)
            caches.append((target.lightmap.name, cache))
            placed.append(cache)
        placement = dict(hit_light=hit_light, depth=max(0, int(s.bounces) - 1), ao_distance=s.ao_distance,
                         with_hemisphere=with_hemisphere, keep=keep)
        if job.cluster is not None:
            from ..cluster import place_round

            def place(requests):
                return _timed_round(requests, "trace", place_round)

            steps = place_together(placed, place, **placement)
        else:
            steps = place_overlapped(placed, **placement)
        yield from job.follow(steps, f"placing records on {job.targets_label}", job.texel_count)
        if s.debug_records:
            with job.timer.part("write"):
                os.makedirs(s.debug_records, exist_ok=True)
                for target, cache in zip(job.targets, placed):
                    write_image(os.path.join(s.debug_records,
                                             f"{safe_file_stem(target.lightmap.name, set())}_records.png"),
                                record_debug_image(cache))
        return placed

    def _ao(self, job, caches):
        import numpy as np

        job.plan(1)
        yield job.done(0, f"tracing {job.targets_label}")
        placed = yield from self._placed_caches(job, caches)
        with job.timer.part("trace"):
            # The AO of the strata is what placement shaded them with.
            irradiance = interpolated(job, placed, None)
        return [np.minimum((ao[:, 0] / math.pi).astype(np.float32), 1.0) for ao in irradiance]

    def _gathered(self, job, caches, bounces):
        """Direct light, then per bounce every target's cache re-shaded and interpolated,
        until core.adaptive_bounces says the rest add too little (its report goes into
        `bounces`)."""
        import numpy as np

        from ..settings import pass_samples

        s = job.settings
        passes = 1 + int(s.bounces)
        job.plan(passes + 1)  # and placement, which counts for one pass over the texels
        # Full light: what a texel's cosine rays find of the world, emitters and area
        # lights is left to the records' strata, which trace such rays anyway, and is
        # interpolated with the indirect light; the direct pass keeps its light samples
        # for the texel and finds that part with a few rays only for level 0's lookups
        # (as brute force's direct pass does for its gathers).
        with_pbgi = s.record_gather == "pbgi"
        shared = s.lighting == "full" and passes > 1 and not with_pbgi
        hemisphere_samples = pass_samples(s.texel_samples, 0, -1) if shared else None
        parts = yield from job.run_everywhere("direct", "direct light on", samples=s.texel_samples, split=shared,
                                              hemisphere_samples=hemisphere_samples)
        direct = [p.sum(axis=1) if shared else p for p in parts]
        sampled = [p[:, 0] if shared else p for p in parts]
        levels = job.start_levels()
        light = list(direct)
        indirect = [np.zeros_like(d) for d in direct]
        control = BounceControl(passes - 1)
        scene = occluders = None
        if with_pbgi:
            from .pbgi import occluder_light, pbgi_scene

            scene = yield from pbgi_scene(job)
            occluders = yield from occluder_light(job, scene)
        for bounce in range(1, passes):
            if bounce > control.last:
                break
            levels.add(light)
            if not caches:
                yield from self._placed_caches(job, caches, levels.hit_light, with_hemisphere=shared,
                                               keep=not with_pbgi)
            irradiance = None
            if with_pbgi:
                # Objects without a lightmap keep their direct light: only records gather.
                rows = scene.light_vector(light, occluders)
            elif job.cluster is not None:
                # Every target's records in one round of tasks; here, target by target
                # below (progress and cancel between them).
                with job.timer.part("trace"):
                    irradiance = interpolated(job, [cache for _, cache in caches], bounce - 1, levels.hit_light,
                                              with_hemisphere=shared)
            indirect = []
            for order, ((_, cache), target) in enumerate(zip(caches, job.targets)):
                if with_pbgi:
                    values = yield from job.follow(
                        scene.texel_irradiance_steps(order, cache.record_texels, rows, should_stop=job.should_stop),
                        f"bounce {bounce} at the records of {target.lightmap.name}", target.texels.count)
                    with job.timer.part("trace"):
                        indirect.append((cache.interpolate_irradiance(math.pi * values) / math.pi).astype(np.float32))
                    continue
                with job.timer.part("trace"):
                    values = (irradiance[order] if irradiance is not None else
                              cache.interpolate_at(bounce - 1, levels.hit_light, with_hemisphere=shared))
                    indirect.append((values / math.pi).astype(np.float32))
                yield job.done(target.texels.count, f"bounce {bounce} on {target.lightmap.name}")
            # With `shared`, `indirect` holds the strata's share of the direct light too.
            before, light = light, [d + i for d, i in zip(sampled if shared else direct, indirect)]
            control.add(bounce, before, light, light if s.lighting == "full" else indirect)
        bounces.update(control.report())
        return light if s.lighting == "full" else indirect


def interpolated(job, caches, level, hit_light=None, with_hemisphere=False):
    """Each cache's texel irradiance (k, 3) float32 interpolated from its records at
    `level` (TexelIrradianceCache.interpolate_at); on a cluster, all caches' records in
    one round of tasks."""
    if job.cluster is None:
        return [cache.interpolate_at(level, hit_light, with_hemisphere) for cache in caches]
    from ..cluster import records_round

    parts = _timed_round([(cache, level, with_hemisphere) for cache in caches], "shade", records_round)
    return [cache.interpolate_records(cache.records_of(part)) for cache, part in zip(caches, parts)]


def _timed_round(requests, part, run):
    """run(requests) for requests [(cache, …)], its wall seconds shared out to the caches'
    stopwatch `part` by their records (the report's cache seconds: the waits for the
    workers)."""
    import time

    start = time.perf_counter()
    results = run(requests)
    seconds = time.perf_counter() - start
    weights = [max(1, len(request[1]) if part == "trace" else request[0].record_count) for request in requests]
    for request, weight in zip(requests, weights):
        stopwatch = request[0].stopwatch
        stopwatch.seconds[part] = stopwatch.seconds.get(part, 0.0) + seconds * weight / sum(weights)
    return results


def target_cache(job, order):
    """The TexelIrradianceCache of target number `order` of a job (an EstimateJob, or a
    cluster worker's copy of it: core.cluster.WorkerContext), before placement."""
    from ..irradiance_cache import TexelIrradianceCache
    from ..random_streams import irradiance_cache_stream

    s, target = job.settings, job.targets[order]
    return TexelIrradianceCache(job.tracer, target.surface, target.texels, target.lightmap.resolution,
                                cache_settings(s), s.seed, irradiance_cache_stream(order), target.contact_probe)


def cache_statistics(caches):
    """The report's entry of [(object name, TexelIrradianceCache)]: records, record rays,
    hit rate (texels served by interpolation) and seconds per part, in all and per
    object."""
    import numpy as np

    if not caches:
        return {}
    objects = {name: {"records": c.record_count, "record_rays": int(c.rays_traced),
                      "texels": int(len(c.surface.positions)), "iterations": c.iterations,
                      "edge_records": int(np.count_nonzero(c.edge_index[c.record_texels] >= 0)),
                      **c.radius_statistics()}
               for name, c in caches}
    records = sum(o["records"] for o in objects.values())
    texels = sum(o["texels"] for o in objects.values())
    seconds = {part: round(sum(c.stopwatch.seconds[part] for _, c in caches), 6)
               for part in caches[0][1].stopwatch.seconds}
    return {"objects": objects, "records": records,
            "record_rays": sum(o["record_rays"] for o in objects.values()),
            "hit_rate": round(1.0 - records / max(texels, 1), 6), "seconds": seconds}


ESTIMATOR = IrradianceCacheMethod()
