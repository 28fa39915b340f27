"""Direct light at texels by next-event estimation: light = E_direct / π.

For every footprint ray of a texel (core.texel_rays), each light is sampled once and a
shadow ray traced toward the sample: point and spot lights with a radius uniformly over
the disk facing the receiver, the sun's disk uniformly in the cone it subtends, area
lights uniformly over their area, and
a uniform world through the texel's own cosine-distributed rays (its direct light is
L · (unoccluded cosine-weighted fraction), unbounded).  The estimate per ray is the
irradiance the sample would give, E = L · cos θ / pdf; a texel stores their mean over π,
the convention of Cycles' Diffuse bake with Direct and no Color.

Shading uses the shading normal (cos θ clamped at 0); a light direction below the
geometric surface, or a ray starting on another object (contact), gives nothing.
"""

import math

import numpy as np

from .lights import (
    AreaLight, EmissiveTriangles, PointLight, SpotLight, SunLight, point_radiant_intensity, sample_area_light,
    sample_emissive_triangles, sample_facing_disk, sample_sphere_cone, spot_attenuation,
)
from .texel_rays import TexelRays, run_items

STEP_RAYS = 1_000_000
# Shadow rays stop this fraction short of the light sample, so a light's own surface (or
# geometry exactly at the sample) does not shadow it.
SHADOW_SHORTEN = 1e-4
UNBOUNDED = np.float32(1e30)


def _light_sample(light, origins, rng):
    """One sample of `light` per origin.

    origins: (m, 3) float64.  Returns (directions (m, 3) unit, shadow lengths (m,),
    irradiance at normal incidence before visibility and cos θ (m, 3)).
    """
    m = len(origins)
    u1, u2 = rng.random(m), rng.random(m)
    if isinstance(light, SunLight):
        toward = -np.asarray(light.direction, dtype=np.float64)
        half = 0.5 * max(light.angle, 0.0)
        axis = np.broadcast_to(toward, (m, 3))
        if half > 0.0:
            sin_half = math.sin(half)
            directions, _, _ = sample_sphere_cone(axis, np.ones(m), sin_half, u1, u2)
        else:
            directions = np.array(axis)
        return directions, np.full(m, UNBOUNDED), np.broadcast_to(light.strength, (m, 3))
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
        return directions, lengths, irradiance
    if isinstance(light, EmissiveTriangles):
        points, index = sample_emissive_triangles(light, rng.random(m), u1, u2)
        to_light = points - origins
        distance = np.linalg.norm(to_light, axis=1)
        directions = to_light / np.maximum(distance, 1e-30)[:, None]
        # Two-sided emitters; pdf per area = probability / area of the picked triangle.
        cos_light = np.abs(np.einsum("mk,mk->m", directions, light.normals[index]))
        weight = cos_light * light.areas[index] / np.maximum(light.probabilities[index], 1e-300)
        irradiance = light.radiance[index] * (weight / np.maximum(distance ** 2, 1e-30))[:, None]
        return directions, distance, irradiance
    if isinstance(light, AreaLight):
        points = sample_area_light(light, u1, u2)
        to_light = points - origins
        distance = np.linalg.norm(to_light, axis=1)
        directions = to_light / np.maximum(distance, 1e-30)[:, None]
        cos_light = np.maximum(-(directions @ np.asarray(light.normal, dtype=np.float64)), 0.0)
        irradiance = light.radiance[None, :] * (cos_light * light.area / np.maximum(distance ** 2, 1e-30))[:, None]
        return directions, distance, irradiance
    raise TypeError(f"unknown light type {type(light).__name__}")


def irradiance_from_lights(tracer, lights, origins, shading, ground, rng, blocked=None):
    """Irradiance E from the lights, one sample of each per origin: (m, 3) float64.

    origins: (m, 3) float32 offset ray origins; shading, ground: (m, 3) float64 shading
    and geometric normals; blocked: optional (m,) bool, origins that receive nothing.
    """
    start = origins.astype(np.float64)
    total = np.zeros((len(origins), 3))
    for light in lights:
        to_light, length, irradiance = _light_sample(light, start, rng)
        cosine = np.einsum("mk,mk->m", to_light, shading)
        lit = (cosine > 0.0) & (np.einsum("mk,mk->m", to_light, ground) > 0.0) & np.any(irradiance > 0.0, axis=1)
        if blocked is not None:
            lit &= ~blocked
        rows = np.flatnonzero(lit)
        if not len(rows):
            continue
        if light.casts_shadow:
            shadow_length = (length[rows] * (1.0 - SHADOW_SHORTEN)).astype(np.float32)
            visible = ~tracer.occluded(origins[rows], to_light[rows].astype(np.float32), shadow_length,
                                       parallel=False)
            rows = rows[visible]
        total[rows] += irradiance[rows] * cosine[rows, None]
    return total


def direct_light_steps(tracer, surface, lights, world_radiance, samples: int, seed: int = 0, stream: int = 0,
                       contact_probe=None, should_stop=None):
    """Direct light per texel, as steps (fraction yielded); returns (k, 3) float32 E/π.

    lights: list of core.lights lights; world_radiance: (3,) radiance of a uniform sky, or
    None.  samples: footprint rays per texel, each sampling every light once.
    """
    count = len(surface.positions)
    light_values = np.zeros((count, 3), dtype=np.float32)
    world = None if world_radiance is None else np.asarray(world_radiance, dtype=np.float64)
    if count == 0 or (not lights and (world is None or not world.any())):
        return light_values
    rays = TexelRays(surface, samples, seed, stream, contact_probe)

    def bake_item(index):
        texels, origins, directions, lengths, rng, ray_normals = rays.item_rays(index, UNBOUNDED, with_normals=True)
        n = texels.stop - texels.start
        blocked_start = lengths < 0.0  # contact: no light reaches these footprint points
        total = np.zeros((n * samples, 3))
        if world is not None and world.any():
            # Cosine-weighted rays: E/π of a uniform sky is L · the unoccluded fraction.
            open_sky = ~tracer.occluded(origins, directions, lengths, parallel=False)
            total += open_sky[:, None] * (math.pi * world)[None, :]
        shading = ray_normals.astype(np.float64)  # each footprint point's own shading normal
        ground = np.repeat(surface.geometric_normals[texels], samples, axis=0).astype(np.float64)
        total += irradiance_from_lights(tracer, lights, origins, shading, ground, rng, blocked_start)
        return (total.reshape(n, samples, 3).mean(axis=1) / math.pi).astype(np.float32)

    for fraction, results in run_items(tracer, rays, bake_item, should_stop, STEP_RAYS):
        for texels, value in results:
            light_values[texels] = value
        yield fraction
    return light_values
