"""Direct light at texels by next-event estimation and MIS: light = E_direct / π.

For every footprint ray of a texel (core.texel_rays), each light is sampled once and a
shadow ray traced toward the sample: point and spot lights with a radius uniformly over
the disk facing the receiver, the sun's disk uniformly in the cone it subtends, area
lights and emissive triangles uniformly over their area (triangles picked by power), an
environment-texture world by its luminance (core.environment).  A texel's samples of a
light form one Owen-scrambled Sobol set over its rays (core.sampling,
stratified_light_uniforms), so they spread evenly over the light.  The texel's own
cosine-distributed ray is the second strategy: where it finds an area light, an emitter
or the sky, that light counts too, and the two are combined by multiple importance
sampling with the power heuristic (Veach 1995), so neither the 1/d² tail of area samples
next to an emitter's edge nor a small bright patch of sky turns into noise.  A uniform
world is found by the cosine rays alone (its direct light is L · the unoccluded
cosine-weighted fraction, exact for a constant sky).  The estimate per ray is the
irradiance the samples give, E = Σ w · L · cos θ / pdf; a texel stores their mean over π,
the convention of Cycles' Diffuse bake with Direct and no Color.

Shading uses the shading normal (cos θ clamped at 0); a light direction below the
geometric surface, or a ray starting on another object (contact), gives nothing.
"""

import math

import numpy as np

from .environment import environment_pdf, sample_environment
from .lights import (
    AreaLight, EmissiveTriangles, PointLight, SpotLight, SunLight, as_world_light, intersect_area_light,
    point_radiant_intensity, sample_area_light, sample_cone_about, sample_emissive_triangles, sample_facing_disk,
    spot_attenuation,
)
from .shadow_terminator import terminator_offset_amount
from .random_streams import direction_pool_item, light_sample_stream, work_item_rng
from .sampling import draw_light_sample_sets, light_sample_pool, stratified_light_uniforms
from .texel_rays import TexelPass, TexelRays, fill_passes
from .vectors import dot

# Rays per yielded step (core.passes): footprint rays with their light samples.
STEP_RAYS = 1_000_000
# Shadow rays stop this fraction short of the light sample, so a light's own surface (or
# geometry exactly at the sample) does not shadow it.
SHADOW_SHORTEN = 1e-4
UNBOUNDED = np.float32(1e30)


def power_heuristic(pdf_taken, pdf_other):
    """MIS weight (m,) of a sample drawn with pdf_taken against one other strategy of
    pdf_other, one sample each (Veach's power heuristic, β = 2)."""
    a = np.asarray(pdf_taken, dtype=np.float64) ** 2
    b = np.asarray(pdf_other, dtype=np.float64) ** 2
    with np.errstate(invalid="ignore", over="ignore"):
        weight = a / (a + b)
    return np.where(np.isfinite(a) & (a + b > 0.0), weight, np.where(np.isinf(a), 1.0, 0.0))


def _light_sample(light, origins, rng, u=None):
    """One sample of `light` per origin.

    origins: (m, 3) float64; u: (m, 2) float uniforms for the samples (None: drawn from
    rng).  Returns (directions (m, 3) unit, shadow lengths (m,),
    irradiance at normal incidence before visibility and cos θ (m, 3), and for lights that
    cosine rays can hit (area lights, emitters) the sample's solid-angle pdf (m,), else
    None).
    """
    m = len(origins)
    u1, u2 = (rng.random(m), rng.random(m)) if u is None else (u[:, 0], u[:, 1])
    if isinstance(light, SunLight):
        toward = -np.asarray(light.direction, dtype=np.float64)
        half = 0.5 * max(light.angle, 0.0)
        if half > 0.0:
            directions = sample_cone_about(toward, math.cos(half), u1, u2)
        else:
            directions = np.array(np.broadcast_to(toward, (m, 3)))
        return directions, np.full(m, UNBOUNDED), np.broadcast_to(light.strength, (m, 3)), None
    if isinstance(light, PointLight):
        centre = np.asarray(light.position, dtype=np.float64)
        intensity = point_radiant_intensity(light.power)
        if light.radius > 0.0:
            points, disk_normals = sample_facing_disk(centre, light.radius, origins, u1, u2)
            to_point = points - origins
            lengths = np.linalg.norm(to_point, axis=1)
            directions = to_point / np.maximum(lengths, 1e-30)[:, None]
            cos_disk = np.maximum(-np.einsum("mk,mk->m", directions, disk_normals), 0.0)
            disk_area = math.pi * light.radius ** 2
            radiance = intensity / disk_area
            irradiance = radiance[None, :] * (cos_disk * disk_area / np.maximum(lengths ** 2, 1e-30))[:, None]
        else:
            to_centre = centre - origins
            lengths = np.linalg.norm(to_centre, axis=1)
            directions = to_centre / np.maximum(lengths, 1e-30)[:, None]
            irradiance = intensity[None, :] / np.maximum(lengths * lengths, 1e-30)[:, None]
        if isinstance(light, SpotLight):
            irradiance = irradiance * spot_attenuation(light, -directions)[:, None]
        return directions, lengths, irradiance, None
    if isinstance(light, EmissiveTriangles):
        if u is None:
            points, index, w1, w2 = sample_emissive_triangles(light, rng.random(m), u1, u2)
        else:
            # One stratified number picks the triangle and, rescaled within the triangle's
            # share of the CDF, the point's first coordinate, keeping both stratified.
            points, index, w1, w2 = sample_emissive_triangles(light, u1, None, u2)
        to_light = points - origins
        distance = np.linalg.norm(to_light, axis=1)
        directions = to_light / np.maximum(distance, 1e-30)[:, None]
        # Two-sided emitters; pdf per area = probability / area of the picked triangle.
        cos_light = np.abs(np.einsum("mk,mk->m", directions, light.normals[index]))
        squared = np.maximum(distance ** 2, 1e-30)
        weight = cos_light / np.maximum(light.area_pdf(index), 1e-300)
        irradiance = light.radiance_at(index, w1, w2) * (weight / squared)[:, None]
        with np.errstate(divide="ignore"):
            pdf = light.area_pdf(index) * squared / cos_light
        return directions, distance, irradiance, pdf
    if isinstance(light, AreaLight):
        points = sample_area_light(light, u1, u2)
        to_light = points - origins
        distance = np.linalg.norm(to_light, axis=1)
        directions = to_light / np.maximum(distance, 1e-30)[:, None]
        cos_light = np.maximum(-dot(directions, np.asarray(light.normal, dtype=np.float64)), 0.0)
        squared = np.maximum(distance ** 2, 1e-30)
        irradiance = light.radiance[None, :] * (cos_light * light.area / squared)[:, None]
        with np.errstate(divide="ignore"):
            pdf = squared / (max(light.area, 1e-300) * cos_light)
        return directions, distance, irradiance, pdf
    raise TypeError(f"unknown light type {type(light).__name__}")


def irradiance_from_lights(tracer, lights, origins, shading, ground, rng, blocked=None, mis=False,
                           environment=None, lifts=None, geometry_offset=0.0, uniforms=None):
    """Irradiance E from the lights, one sample of each per origin: (m, 3) float64.

    origins: (m, 3) float32 offset ray origins; shading, ground: (m, 3) float64 shading
    and geometric normals; blocked: optional (m,) bool, origins that receive nothing.
    mis: weight the samples of area lights and emitters (and of `environment`, a
    core.environment.EnvironmentMap also sampled here) by the power heuristic against a
    cosine-distributed ray about `shading`; the caller then counts what such a ray finds
    with HemisphereLight (weights of the two sum to one).  Without mis the light samples
    carry everything and the caller must not count hits of cosine rays on emitters.
    lifts: optional (m, 3) shadow-terminator lifts of smooth-shaded origins (zero rows on
    flat faces) and geometry_offset their objects' Geometry Offset, scalar or (m,): as in
    Cycles, a smooth origin's shadow rays leave from the lifted point, and lights below
    its face's plane (but above the shading horizon) are traced, not dropped
    (core.shadow_terminator).
    uniforms: optional callable(k) → (m, 2) uniforms for the samples of the k-th of
    `lights` (then `environment` last), e.g. stratified per texel; None: drawn from rng.
    """
    start = origins.astype(np.float64)
    total = np.zeros((len(origins), 3))
    samplers = [(light, _light_sample) for light in lights]
    if environment is not None:
        samplers.append((environment, _environment_sample))
    smooth = None
    if lifts is not None:
        smooth = np.any(lifts != 0.0, axis=1) & (np.asarray(geometry_offset) > 0.0)
        if not smooth.any():
            smooth = None
    for k, (light, sampler) in enumerate(samplers):
        to_light, length, irradiance, pdf = sampler(light, start, rng, None if uniforms is None else uniforms(k))
        cosine = np.einsum("mk,mk->m", to_light, shading)
        if mis and pdf is not None:
            irradiance = irradiance * power_heuristic(pdf, np.maximum(cosine, 0.0) / math.pi)[:, None]
        face_cosine = np.einsum("mk,mk->m", to_light, ground)
        above_face = face_cosine > 0.0 if smooth is None else (face_cosine > 0.0) | smooth
        lit = (cosine > 0.0) & above_face & np.any(irradiance > 0.0, axis=1)
        if blocked is not None:
            lit &= ~blocked
        rows = np.flatnonzero(lit)
        if not len(rows):
            continue
        if getattr(light, "casts_shadow", True):
            ray_o, ray_d, ray_t = origins[rows], to_light[rows], length[rows]
            if smooth is not None:
                ray_o, ray_d, ray_t = _lifted_shadow_rays(start[rows], ray_d, ray_t, lifts[rows], cosine[rows],
                                                          face_cosine[rows], smooth[rows],
                                                          np.broadcast_to(geometry_offset, len(origins))[rows])
            shadow_length = (ray_t * (1.0 - SHADOW_SHORTEN)).astype(np.float32)
            visible = ~tracer.occluded(ray_o.astype(np.float32), ray_d.astype(np.float32), shadow_length,
                                       parallel=False)
            rows = rows[visible]
        total[rows] += irradiance[rows] * cosine[rows, None]
    return total


def _lifted_shadow_rays(start, to_light, length, lifts, cosine, face_cosine, smooth, geometry_offset):
    """Shadow rays (origins (m, 3), unit directions (m, 3), lengths (m,), float64) from
    origins moved by their share of the terminator lift; a ray toward a light at a finite
    distance is re-aimed at the same light sample, as Cycles does."""
    amount = np.where(smooth, terminator_offset_amount(cosine, face_cosine, geometry_offset), 0.0)
    moved = start + lifts * amount[:, None]
    finite = length < UNBOUNDED
    target = start + to_light * np.where(finite, length, 0.0)[:, None]
    aim = target - moved
    aim_length = np.sqrt((aim * aim).sum(axis=1))
    re_aim = finite & (amount > 0.0) & (aim_length > 0.0)
    directions = np.where(re_aim[:, None], aim / np.maximum(aim_length, 1e-300)[:, None], to_light)
    return moved, directions, np.where(re_aim, aim_length, length)


def _environment_sample(environment, origins, rng, u=None):
    """One direction toward the environment per origin, by its luminance (as _light_sample)."""
    m = len(origins)
    u1, u2 = (rng.random(m), rng.random(m)) if u is None else (u[:, 0], u[:, 1])
    directions, pdf = sample_environment(environment, u1, u2)
    with np.errstate(divide="ignore", invalid="ignore"):
        irradiance = environment.radiance(directions) / pdf[:, None]
    irradiance = np.where(pdf[:, None] > 0.0, irradiance, 0.0)
    return directions, np.full(m, UNBOUNDED), irradiance, pdf


class HemisphereLight:
    """The light that cosine-distributed rays find: the world where they escape, area
    lights and emissive triangles where they meet them, MIS-weighted against the light
    samples of irradiance_from_lights(..., mis=True) (a uniform world, which is not light
    sampled, counts in full).

    lights: list of core.lights lights; world: core.lights.WorldLight or None.
    """

    def __init__(self, lights, world):
        self.world = world
        self.area_lights = [light for light in lights if isinstance(light, AreaLight) and np.any(light.power > 0)]
        self.emitters = [light for light in lights
                         if isinstance(light, EmissiveTriangles) and light.row_of_triangle is not None]
        self.environment = None if world is None else world.environment

    @property
    def needs_closest_hit(self) -> bool:
        """Whether rays must find what they hit (emitters, area lights behind geometry),
        not only whether they escape."""
        return bool(self.area_lights or self.emitters)

    @property
    def is_empty(self) -> bool:
        return self.world is None and not self.needs_closest_hit

    def incoming_radiance(self, origins, directions, cosine_pdf, triangle, distance, u, v):
        """MIS-weighted radiance (m, 3) float64 arriving along rays.

        origins, directions: (m, 3) float32 rays (unit directions); cosine_pdf: (m,) the
        solid-angle pdf each direction was drawn with (cos θ / π); triangle, distance, u, v:
        (m,) the rays' closest hits (Tracer.intersect; triangle −1 where they escaped).
        """
        radiance = np.zeros((len(triangle), 3))
        escaped = np.flatnonzero(triangle < 0)
        if self.world is not None and len(escaped):
            sky = np.array(self.world.radiance_toward(directions[escaped]))
            if self.environment is not None:
                pdf = environment_pdf(self.environment, directions[escaped])
                sky *= power_heuristic(cosine_pdf[escaped], pdf)[:, None]
            radiance[escaped] += sky
        for emitters in self.emitters:
            rows = np.flatnonzero(triangle >= 0)
            emitter_rows = emitters.row_of_triangle[triangle[rows]]
            rows, emitter_rows = rows[emitter_rows >= 0], emitter_rows[emitter_rows >= 0]
            if not len(rows):
                continue
            d = directions[rows].astype(np.float64)
            cos_light = np.abs(np.einsum("mk,mk->m", d, emitters.normals[emitter_rows]))
            with np.errstate(divide="ignore"):
                pdf = emitters.area_pdf(emitter_rows) * distance[rows].astype(np.float64) ** 2 / cos_light
            emitted = emitters.radiance_at(emitter_rows, u[rows].astype(np.float64), v[rows].astype(np.float64))
            radiance[rows] += emitted * power_heuristic(cosine_pdf[rows], pdf)[:, None]
        for light in self.area_lights:
            along = intersect_area_light(light, origins, directions)
            seen = np.isfinite(along)
            if light.casts_shadow:
                seen &= (triangle < 0) | (along < distance)
            rows = np.flatnonzero(seen)
            if not len(rows):
                continue
            cos_light = -dot(directions[rows].astype(np.float64), np.asarray(light.normal, dtype=np.float64))
            with np.errstate(divide="ignore"):
                pdf = along[rows] ** 2 / (max(light.area, 1e-300) * cos_light)
            radiance[rows] += light.radiance[None, :] * power_heuristic(cosine_pdf[rows], pdf)[:, None]
        return radiance

    def along_rays(self, tracer, origins, directions, cosine_pdf, lengths=UNBOUNDED):
        """Trace rays and return incoming_radiance for them: (m, 3) float64.

        Rays with lengths < 0 (known blocked) get nothing.  Only escaping matters for a
        world without emitters or area lights, so those trace occlusion rays only.
        """
        m = len(origins)
        lengths = np.broadcast_to(np.asarray(lengths, dtype=np.float32), (m,))
        live = np.flatnonzero(lengths > 0.0)
        radiance = np.zeros((m, 3))
        if not len(live) or self.is_empty:
            return radiance
        o, d = origins[live], directions[live]
        if self.needs_closest_hit:
            triangle, distance, u, v = tracer.intersect(o, d, UNBOUNDED, parallel=False)
        else:
            triangle = np.where(tracer.occluded(o, d, UNBOUNDED, parallel=False), 0, -1)
            distance = u = v = None
        radiance[live] = self.incoming_radiance(o, d, cosine_pdf[live], triangle, distance, u, v)
        return radiance


def direct_light_steps(tracer, surface, lights, world, samples: int, seed: int = 0, stream: int = 0,
                       contact_probe=None, should_stop=None, split=False):
    """Direct light per texel, as steps (fraction yielded); returns (k, 3) float32 E/π.
    Arguments as direct_light_pass."""
    texel_pass = direct_light_pass(tracer, surface, lights, world, samples, seed, stream, contact_probe, split)
    return (yield from fill_passes(tracer, [texel_pass], should_stop, STEP_RAYS))[0]


def direct_light_pass(tracer, surface, lights, world, samples: int, seed: int = 0, stream: int = 0,
                      contact_probe=None, split=False, hemisphere_samples=None, with_variance=False, window=None):
    """Direct light per texel as a core.texel_rays.TexelPass, whose values become (k, 3)
    float32 E/π.

    lights: list of core.lights lights; world: core.lights.WorldLight, a (3,) radiance of a
    uniform sky, or None.  samples: footprint rays per texel, each sampling every light
    once and finding what its own cosine ray meets (MIS).
    split: return (k, 2, 3) instead: [:, 0] what the light samples found, [:, 1] what the
    cosine rays found (the world, and MIS's share of emitters and area lights); their sum
    is the direct light.  A final gather can then find the second part with its own rays
    (core.gather.final_gather_pass, `hemisphere`).
    hemisphere_samples: with split, how many of each texel's rays (the first ones: a prefix
    of a Sobol set of 2^k points is itself stratified) also find what their cosine rays
    meet; None: all.  When a gather finds that part itself, [:, 1] only feeds the first
    gather's lookups, where each texel is averaged with many others.
    with_variance: also estimate each texel's variance of its mean luminance (the
    pass's `variances`, for adaptive sampling: core.adaptive).
    window: a core.texel_rays.RayWindow: only those rays of those texels (the others'
    values stay 0), with the light samples of those rays of each texel's set.
    """
    count = len(surface.positions)
    light_values = np.zeros((count, 2, 3) if split else (count, 3), dtype=np.float32)
    variances = np.zeros(count, np.float32) if with_variance else None
    world = as_world_light(world)
    if count == 0 or (not lights and world is None):
        return TexelPass(values=light_values, variances=variances)
    rays = TexelRays(surface, samples, seed, stream, contact_probe)
    hemisphere = HemisphereLight(lights, world)
    environment = None if world is None else world.environment
    uniform_sky = world is not None and environment is None and not hemisphere.needs_closest_hit
    smooth_shaded = bool(rays.tilted.any()) and surface.terminator_offset > 0.0
    cosine_samples = samples if not split or hemisphere_samples is None else max(1, min(samples, hemisphere_samples))
    # Each texel's samples of each light: one Owen-scrambled Sobol set, so they cover the
    # light's area (or cone, or the environment) evenly instead of clumping at random.
    sampled_count = len(lights) + (environment is not None)
    light_pool = light_sample_pool(samples, work_item_rng(seed, light_sample_stream(stream),
                                                          direction_pool_item(len(rays.items))))

    def bake_item(index):
        item = rays.item_rays(index, UNBOUNDED, with_normals=True, with_lifts=smooth_shaded, with_contact=True,
                              window=window)
        texels, origins, directions, lengths, rng, ray_normals = item[:6]
        lifts = item[6] if smooth_shaded else None
        n = texels.stop - texels.start
        # Contact: no light reaches these footprint points.  (A cosine direction below the
        # face, on smooth shading, blocks only that ray, not the point's light samples.)
        blocked_start = item[-1]
        per, cosine_here, first = samples, cosine_samples, 0
        rows, local = texels, slice(None)
        if window is not None:
            local = window.local_rows(index, texels)
            rows = texels.start + local
            n, per, first = len(local), window.count, window.first
            cosine_here = max(0, min(per, cosine_samples - first))
            if n == 0:
                return windowed_values(light_values, texels, local, None, None)
        shading = ray_normals.astype(np.float64)  # each footprint point's own shading normal
        if cosine_here < per:
            pick = (np.arange(n)[:, None] * per + np.arange(cosine_here)[None, :]).reshape(-1)
            o, d, t, normal = origins[pick], directions[pick], lengths[pick], ray_normals[pick]
        else:
            o, d, t, normal = origins, directions, lengths, ray_normals
        found = np.zeros((n * cosine_here, 3))
        if uniform_sky:
            # Cosine-weighted rays: E/π of a uniform sky is L · the unoccluded fraction.
            open_sky = ~tracer.occluded(o, d, t, parallel=False)
            found += open_sky[:, None] * (math.pi * world.radiance)[None, :]
        elif not hemisphere.is_empty:
            # What the texel's own cosine ray finds: E = π L for pdf cos θ / π.
            cosine_pdf = np.einsum("mk,mk->m", d, normal).astype(np.float64) / math.pi
            found += math.pi * hemisphere.along_rays(tracer, o, d, cosine_pdf, t)
        ground = np.repeat(surface.geometric_normals[rows], per, axis=0).astype(np.float64)
        # Per texel of the whole item, whatever the window, so a later window continues
        # the same sets.
        light_rng = work_item_rng(seed, light_sample_stream(stream), index)
        sets = [draw_light_sample_sets(texels.stop - texels.start, light_rng) for _ in range(sampled_count)]

        def uniforms(k):
            choice, shift = sets[k]
            return stratified_light_uniforms(light_pool, choice[local], shift[local], first, first + per)

        sampled = irradiance_from_lights(tracer, lights, origins, shading, ground, rng, blocked_start, mis=True,
                                         environment=environment, lifts=lifts,
                                         geometry_offset=surface.terminator_offset, uniforms=uniforms)
        per_ray_sampled = sampled.reshape(n, per, 3)
        per_ray_found = found.reshape(n, cosine_here, 3)
        sampled = per_ray_sampled.mean(axis=1) / math.pi
        found = per_ray_found.mean(axis=1) / math.pi if cosine_here else np.zeros((n, 3))
        value = np.stack([sampled, found], axis=1).astype(np.float32) if split else (sampled + found).astype(np.float32)
        variance = None
        if with_variance:
            if cosine_here == per:
                variance = mean_variance(luminance(per_ray_sampled + per_ray_found) / math.pi)
            else:
                variance = mean_variance(luminance(per_ray_sampled) / math.pi)
                if cosine_here:
                    variance = variance + mean_variance(luminance(per_ray_found) / math.pi)
        if window is not None:
            return windowed_values(light_values, texels, local, value, variance)
        return (value, variance) if with_variance else value

    if window is not None and not with_variance:
        # _windowed returns (values, variances): keep a variances array to store them in.
        variances = np.zeros(count, np.float32)
    return TexelPass(rays, bake_item, light_values, variances)


def windowed_values(values, texels, local, value, variance):
    """A windowed work item's (values, variances) over its whole slice: the window's
    texels hold theirs, the others 0."""
    n = texels.stop - texels.start
    full = np.zeros((n, *values.shape[1:]), np.float32)
    spread = np.zeros(n, np.float32)
    if value is not None:
        full[local] = value
        if variance is not None:
            spread[local] = variance
    return full, spread


def luminance(rgb):
    """(…,) the mean of the RGB channels of (…, 3): what adaptive sampling measures noise
    of (core.adaptive)."""
    return rgb.mean(axis=-1)


def mean_variance(per_ray):
    """(n,) float32 variance of the mean of each row of (n, s) per-ray values (the
    unbiased sample variance / s; 0 for s = 1)."""
    s = per_ray.shape[1]
    if s < 2:
        return np.zeros(per_ray.shape[0], np.float32)
    return (per_ray.var(axis=1, ddof=1) / s).astype(np.float32)
