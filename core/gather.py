"""Final gathering: indirect light from the previous bounce's lightmaps, one bounce per pass.

With direct light D (E_direct/π, core.direct) baked at every target texel, the light after
k bounces is B_k = D + I_k, where the indirect part is the cosine-weighted mean over the
hemisphere of the light leaving the surfaces seen:

    I_k(x) = E_ω[ ρ(h) · B_{k−1}(h) ],   h = the first hit along ω,   B_0 = D.

So N bounces cost N gathers of closest-hit rays (each texel's rays looked up in the
lightmaps of the pass before), not paths whose cost grows with N.  Rays that escape add
nothing (the world is direct light, in D), nor do emitters hit (next-event estimation
counted them in D).  Hits on objects that are not baked have no lightmap: there B is
evaluated on the spot, by next-event estimation plus one continuing cosine ray whose hit
is evaluated the same way one level down (a path, but only across non-target surfaces).

The bias of the lookup: B at a hit is the bilinear interpolation of texel means (each
averaged over its footprint, as Cycles bakes), dilated LOOKUP_MARGIN texels past chart
borders, instead of B at the exact point.  Where B varies within a texel (a shadow edge,
a contact line) the gathered value is blurred by about a texel of the hit surface;
tests/test_final_gather.py measures it against the path-traced reference (core.indirect).
"""

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .dilate import dilate
from .direct import UNBOUNDED, HemisphereLight, irradiance_from_lights
from .indirect import _hit_frames
from .lights import as_world_light
from .ray_offset import offset_ray_origin
from .sampling import sample_cosine_directions
from .texel_rays import TexelRays, fill_items

STEP_RAYS = 1_000_000
# Texels of dilation past chart borders in the lookup images: a bilinear tap at a chart's
# edge reads one texel outside it, and xatlas packs charts `margin` texels apart.
LOOKUP_MARGIN = 2
# Hits nearer than this many of the hit surface's texels are evaluated on the spot instead
# of looked up: the lookup blurs B over about a texel, which a receiver that close sees
# as a wide smear (the underside of a ball over its own shadow).
# Measured on a ball resting on a floor at 32² (blurred relative RMSE vs Cycles, path
# tracer 1.2 %): 0 → 8 %, 2 → 1.8 %, 4 → 1.25 %, 8 → 1.3 % with the floor noisier.
NEAR_HIT_TEXELS = 4.0


class LightmapLookup:
    """Where each scene triangle lands in a target's lightmap.

    triangle_target: (T,) int32 target number (order of `targets`) or −1 for triangles of
    objects that are not baked; triangle_uvs: (T, 3, 2) float32 bake-UV corners;
    resolutions: texels per side per target.
    """

    def __init__(self, geometry, target_indices, corner_uvs, resolutions):
        """corner_uvs: per target, (t, 3, 2) float32 UVs of the instance's local triangles."""
        count = geometry.triangle_count
        self.triangle_target = np.full(count, -1, dtype=np.int32)
        self.triangle_uvs = np.zeros((count, 3, 2), dtype=np.float32)
        self.resolutions = [int(r) for r in resolutions]
        # World size of a texel per triangle (∞ where a triangle has no UV area, so hits
        # there are always evaluated, never looked up).
        self.texel_size = np.full(count, np.inf, dtype=np.float32)
        for number, (index, uvs) in enumerate(zip(target_indices, corner_uvs)):
            start, stop = geometry.instance_triangle_ranges[index]
            self.triangle_target[start:stop] = number
            self.triangle_uvs[start:stop] = np.asarray(uvs, dtype=np.float32)[geometry.kept_local_triangles[index]]
            self.texel_size[start:stop] = _texel_world_size(geometry, start, stop, self.triangle_uvs[start:stop],
                                                            self.resolutions[number])

    def hit_uvs(self, triangle, u, v):
        """Bake UVs at hits: (m, 2) float64 (Embree's u, v weight corners 1 and 2)."""
        corners = self.triangle_uvs[triangle].astype(np.float64)
        return corners[:, 0] * (1.0 - u - v)[:, None] + corners[:, 1] * u[:, None] + corners[:, 2] * v[:, None]


def _texel_world_size(geometry, start, stop, triangle_uvs, resolution):
    """(t,) float32 edge length of a texel on each triangle, from its world and UV areas."""
    corners = geometry.vertices[geometry.triangles[start:stop]].astype(np.float64)
    world_area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    uv = triangle_uvs.astype(np.float64) * resolution
    e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    texel_area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    with np.errstate(divide="ignore"):
        return np.sqrt(np.where(texel_area > 1e-12, world_area / np.maximum(texel_area, 1e-300), np.inf)).astype(np.float32)


def bilinear_taps(uv, width, height):
    """The 4 texels and weights of a bilinear sample at (m, 2) UVs (texel centres at
    (i + ½)/w, clamped at the borders): (flat indices (m, 4) int64, weights (m, 4) float32)."""
    x = np.clip(uv[:, 0] * width - 0.5, 0.0, width - 1.0)
    y = np.clip(uv[:, 1] * height - 0.5, 0.0, height - 1.0)
    x0 = np.minimum(x.astype(np.int64), width - 1)
    y0 = np.minimum(y.astype(np.int64), height - 1)
    x1, y1 = np.minimum(x0 + 1, width - 1), np.minimum(y0 + 1, height - 1)
    fx, fy = x - x0, y - y0
    taps = np.stack([y0 * width + x0, y0 * width + x1, y1 * width + x0, y1 * width + x1], axis=1)
    weights = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=1)
    return taps, weights.astype(np.float32)


@njit(nogil=True, cache=True)
def _weighted_taps(weights, taps, image, rows, albedo, out):
    """out[rows] = albedo[rows] · Σ_k weights[:, k] image[taps[:, k]] in one pass (no (a, 4, 3)
    gather of the taps): weights (a, 4) float32, taps (a, 4) int32 or int64 into image
    (p, 3) float32, rows (a,) int32, albedo (m, 3) float32, out (m, 3) float64."""
    for i in range(rows.shape[0]):
        r = rows[i]
        for c in range(3):
            total = 0.0
            for k in range(4):
                total += weights[i, k] * image[taps[i, k], c]
            out[r, c] = total * albedo[r, c]


def lookup_image(texels, values, resolution: int):
    """A target's per-texel values as a lookup image: (res, res, 3) float32, dilated.

    texels: core.texels.TexelSet; values: (k, 3) float32.
    """
    image = np.zeros((resolution * resolution, 3), dtype=np.float32)
    image[texels.texel_index] = values
    image, _ = dilate(image.reshape(resolution, resolution, 3), texels.coverage_mask(), LOOKUP_MARGIN)
    return image


@dataclass
class PreparedHits:
    """Hits whose light is wanted at several levels (the strata of cache records): what
    does not change between levels is worked out once.

    looked_up: (a,) int32 rows of hits read from lightmaps, through `taps` (a, 4) int32
    (int64 past 2³¹ texels) into the targets' concatenated flattened images and `weights`
    (a, 4) float32; evaluated: (b,) rows evaluated on the spot; albedo: (m, 3) float32 at
    every hit.
    For the evaluated hits: direct (b, 3) float64, their B_0 (light samples and what one
    cosine ray from them finds of the world, emitters and area lights); onward: the
    PreparedHits of that ray's hits (or None: no level above 0 was prepared), at rows
    onward_rows (c,) of `evaluated`.  B_level there is direct + ρ · B_{level−1} onward.
    """

    count: int
    looked_up: np.ndarray
    taps: np.ndarray
    weights: np.ndarray
    evaluated: np.ndarray
    albedo: np.ndarray
    direct: np.ndarray
    onward: "PreparedHits" = None
    onward_rows: np.ndarray = None


class HitLight:
    """ρ · B_level at ray hits: the radiance (as E/π) leaving the surfaces rays find.

    levels: B_j per level j (j = 0: direct), every target's lookup image flattened into one
    (Σ res², 3) float32 array.
    lights, world: as core.direct (world: a core.lights.WorldLight, a (3,) radiance or
    None); used only at hits evaluated on the spot (other objects, near hits).
    """

    def __init__(self, tracer, geometry, lookup: LightmapLookup, lights, world):
        self.tracer = tracer
        self.geometry = geometry
        self.lookup = lookup
        self.lights = lights
        self.world = as_world_light(world)
        self.hemisphere = HemisphereLight(lights, self.world)
        self.levels = []
        sizes = [r * r for r in lookup.resolutions]
        self.image_offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        # Prepared taps are kept for every stratum of a cache: 16 B a hit less as int32.
        self.tap_dtype = np.int32 if self.image_offsets[-1] < 2 ** 31 else np.int64

    def add_level(self, images):
        """Append B_j: per target, (res, res, 3) float32 lookup images, kept as one
        (Σ res², 3) array that prepared taps index (offsets: image_offsets)."""
        self.levels.append(np.concatenate([image.reshape(-1, 3) for image in images]))

    def _is_looked_up(self, triangle, distance, directions):
        """(m,) bool: hits read from a lightmap.  Not those on objects without one, nor near
        hits, nor hits on a face's back: a lightmap holds the light on its front side, and a
        back-face hit is on the far side of a wall (a ray starting inside coincident or
        intersecting parts of one object), where the light is the back side's own."""
        on_target = self.lookup.triangle_target[triangle] >= 0
        if distance is not None:
            on_target &= distance >= NEAR_HIT_TEXELS * self.lookup.texel_size[triangle]
        front = (self.geometry.geometric_normals[triangle] * directions).sum(axis=1) < 0.0
        return on_target & front

    def prepare(self, triangle, u, v, directions, distance, depth: int, rng):
        """PreparedHits for hits (triangle (m,) ≥ 0, u, v, distance (m,), directions (m, 3))
        whose light will be asked for at levels up to `depth`.

        Hits evaluated on the spot get their light samples and one onward cosine ray now
        (rng), so that every level reuses them: a level then costs lookups only.
        """
        looked = self._is_looked_up(triangle, distance, directions)
        rows = np.flatnonzero(looked).astype(np.int32)
        taps = np.zeros((len(rows), 4), self.tap_dtype)
        weights = np.zeros((len(rows), 4), np.float32)
        target = self.lookup.triangle_target[triangle[rows]]
        uv = self.lookup.hit_uvs(triangle[rows], u[rows], v[rows])
        for number in np.unique(target):
            part = np.flatnonzero(target == number)
            res = self.lookup.resolutions[number]
            taps[part], weights[part] = bilinear_taps(uv[part], res, res)
            taps[part] += self.image_offsets[number].astype(self.tap_dtype)
        other = np.flatnonzero(~looked)
        hits = PreparedHits(len(triangle), rows, taps, weights, other,
                            self.geometry.albedo_at(triangle, u, v).astype(np.float32), np.zeros((len(other), 3)))
        if len(other):
            self._prepare_evaluated(hits, triangle[other], u[other].astype(np.float64),
                                    v[other].astype(np.float64), directions[other], depth, rng)
        return hits

    def _prepare_evaluated(self, hits, triangle, u, v, directions, depth, rng):
        """The evaluated hits' B_0 (direct light by next-event estimation, MIS-weighted
        against one cosine ray that finds the world, emitters and area lights) and, for
        depth ≥ 1, that ray's own hits prepared to depth − 1."""
        points, ground, shading, lifts = _hit_frames(self.geometry, triangle, u, v, directions, with_lifts=True)
        origins = offset_ray_origin(points, ground)
        environment = None if self.world is None else self.world.environment
        if self.lights or environment is not None:
            hits.direct += irradiance_from_lights(self.tracer, self.lights, origins, shading,
                                                  ground.astype(np.float64), rng, mis=True, environment=environment,
                                                  lifts=lifts,
                                                  geometry_offset=self.geometry.terminator_offset_of(triangle)) / math.pi
        if self.hemisphere.is_empty and depth < 1:
            return  # nothing further: no light a cosine ray could find, no bounce asked for
        ray_d, local = sample_cosine_directions(shading, rng)
        above = np.einsum("mk,mk->m", ray_d, ground) > 0.0
        hit_triangle, hit_t, hu, hv = self.tracer.intersect(origins, ray_d, UNBOUNDED, parallel=False)
        rows = np.flatnonzero(above)
        if len(rows) and not self.hemisphere.is_empty:
            # A cosine sample's estimate of E/π is the radiance it finds.
            hits.direct[rows] += self.hemisphere.incoming_radiance(
                origins[rows], ray_d[rows], local[rows, 2].astype(np.float64) / math.pi, hit_triangle[rows],
                hit_t[rows], hu[rows], hv[rows])
        if depth >= 1:
            rows = np.flatnonzero(above & (hit_triangle >= 0))
            hits.onward_rows = rows
            hits.onward = self.prepare(hit_triangle[rows], hu[rows], hv[rows], ray_d[rows], hit_t[rows], depth - 1,
                                       rng)

    def outgoing_prepared(self, hits: PreparedHits, level: int):
        """(m, 3) float64 ρ · B_level at prepared hits (prepared to a depth ≥ level)."""
        values = np.zeros((hits.count, 3))
        if len(hits.evaluated):
            light = hits.direct.copy()
            if level >= 1 and hits.onward is not None and hits.onward.count:
                light[hits.onward_rows] += self.outgoing_prepared(hits.onward, level - 1)
            values[hits.evaluated] = light * hits.albedo[hits.evaluated]
        if len(hits.looked_up):
            _weighted_taps(hits.weights, hits.taps, self.levels[level], hits.looked_up, hits.albedo, values)
        return values

    def outgoing(self, triangle, u, v, directions, level: int, rng, distance=None):
        """(m, 3) float64 ρ(h) · B_level(h) at hits (triangle (m,) ≥ 0, u, v (m,),
        arriving directions (m, 3) float32, hit distances (m,) or None)."""
        return self.outgoing_prepared(self.prepare(triangle, u, v, directions, distance, level, rng), level)


def final_gather_steps(hit_light: HitLight, surface, level: int, samples: int, seed: int = 0, stream: int = 0,
                       contact_probe=None, should_stop=None, hemisphere=None):
    """One gather pass over a target's texels, as steps; returns (k, 3) float32 I_{level+1}.

    Each footprint ray (core.texel_rays) takes ρ · B_level at its first hit.
    hemisphere: a core.direct.HemisphereLight, or None.  Given, each ray also counts what
    it finds of the world, emitters and area lights (MIS-weighted as the direct pass's
    cosine rays are), and the pass returns that plus I_{level+1}.  The two then come from
    the same rays: where a ray misses the wall it finds the sky, so their sum is far less
    noisy than two independent estimates (courtyard, 16 rays: 1.5× Cycles' per-texel
    noise with independent rays).
    """
    count = len(surface.positions)
    values = np.zeros((count, 3), dtype=np.float32)
    if count == 0:
        return values
    tracer = hit_light.tracer
    rays = TexelRays(surface, samples, seed, stream, contact_probe)
    with_sky = hemisphere is not None and not hemisphere.is_empty

    def bake_item(index):
        item = rays.item_rays(index, UNBOUNDED, with_normals=with_sky)
        texels, origins, directions, lengths, rng = item[:5]
        n = texels.stop - texels.start
        total = np.zeros((n * samples, 3))
        alive = np.flatnonzero(lengths > 0.0)  # rays below the surface or from contact carry nothing
        triangle, distance, u, v = tracer.intersect(origins[alive], directions[alive], UNBOUNDED, parallel=False)
        if with_sky:
            cosine_pdf = np.einsum("mk,mk->m", directions[alive], item[5][alive]) / math.pi
            total[alive] = hemisphere.incoming_radiance(origins[alive], directions[alive], cosine_pdf, triangle,
                                                        distance, u, v)
        hit = triangle >= 0
        rows = alive[hit]
        total[rows] += hit_light.outgoing(triangle[hit], u[hit], v[hit], directions[rows], level, rng, distance[hit])
        return total.reshape(n, samples, 3).mean(axis=1).astype(np.float32)

    return (yield from fill_items(tracer, rays, bake_item, values, should_stop, STEP_RAYS))
