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
from .direct import UNBOUNDED, HemisphereLight, irradiance_from_lights, luminance, mean_variance, windowed_values
from .hits import hit_frames
from .lights import as_world_light
from .random_streams import refinement_stream, work_item_rng
from .ray_offset import offset_ray_origin
from .sampling import sample_cosine_directions
from .texel_rays import TexelPass, TexelRays

# Rays per yielded step of a gather pass (core.passes).
STEP_RAYS = 1_000_000
# Texels of dilation past chart borders in the lookup images: a bilinear tap at a chart's
# edge reads one texel outside it, and xatlas packs charts `margin` texels apart.
LOOKUP_MARGIN = 2
# Hits nearer than this many of the hit surface's texels are evaluated on the spot instead
# of looked up: the lookup blurs B over about a texel, which a receiver that close sees
# as a wide smear (the underside of a ball over its own shadow).  But every evaluated hit
# costs light samples and an onward ray, and a single sample is noisier than a texel mean,
# so a larger threshold evaluates many more hits for little less blur: 2 texels gave the
# lowest error at equal time (docs/design_notes.md, Final gathering).
NEAR_HIT_TEXELS = 2.0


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


def _texel_world_size(geometry, start, stop, triangle_uvs, resolution):
    """(t,) float32 edge length of a texel on each triangle, from its world and UV areas."""
    corners = geometry.vertices[geometry.triangles[start:stop]].astype(np.float64)
    world_area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    uv = triangle_uvs.astype(np.float64) * resolution
    e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    texel_area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    with np.errstate(divide="ignore"):
        return np.sqrt(np.where(texel_area > 1e-12, world_area / np.maximum(texel_area, 1e-300), np.inf)).astype(np.float32)


@njit(nogil=True, cache=True, inline="always")
def _bilinear_texel(triangle_uvs, t, a, b, res):
    """Where a hit at barycentric (a, b) of triangle t falls on a res² lightmap: the
    texel (x0, y0) below and left of it among the texel centres ((i + ½)/res, clamped at
    the borders: lightmaps are dilated past their charts) and its fractions (fx, fy)
    towards x0 + 1 and y0 + 1, 0 at the last column or row."""
    w = 1.0 - a - b
    uv_x = w * triangle_uvs[t, 0, 0] + a * triangle_uvs[t, 1, 0] + b * triangle_uvs[t, 2, 0]
    uv_y = w * triangle_uvs[t, 0, 1] + a * triangle_uvs[t, 1, 1] + b * triangle_uvs[t, 2, 1]
    x = min(max(uv_x * res - 0.5, 0.0), res - 1.0)
    y = min(max(uv_y * res - 0.5, 0.0), res - 1.0)
    x0, y0 = min(int(x), res - 1), min(int(y), res - 1)
    return x0, y0, x - x0, y - y0


@njit(nogil=True, cache=True, inline="always")
def _bilinear_rgb(image, t00, fx, fy, row):
    """The bilinear blend (r, g, b) of `image`'s texels t00, t00 + 1, t00 + row and
    t00 + row + 1 (row: the lightmap's width) with _bilinear_texel's fractions; a
    fraction is 0 at a lightmap's last column or row, and the texel beyond it is then not
    read (it would be the next row's, or the next lightmap's)."""
    t01 = t00 + 1 if fx > 0.0 else t00
    t10 = t00 + row if fy > 0.0 else t00
    t11 = t10 + (t01 - t00)
    w00, w01, w10, w11 = (1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy
    return (w00 * image[t00, 0] + w01 * image[t01, 0] + w10 * image[t10, 0] + w11 * image[t11, 0],
            w00 * image[t00, 1] + w01 * image[t01, 1] + w10 * image[t10, 1] + w11 * image[t11, 1],
            w00 * image[t00, 2] + w01 * image[t01, 2] + w10 * image[t10, 2] + w11 * image[t11, 2])


@njit(nogil=True, cache=True)
def _lookup_hits(triangle, u, v, distance, directions, rows, triangle_target, triangle_uvs, texel_size,
                 geometric_normals, resolutions, image_offsets, near_texels, image, albedo, hit_albedo, check, add,
                 out):
    """Which hits are read from lightmaps, and what they read, in one pass without the GIL.

    triangle (m,) int32 (−1: a miss, skipped), Embree u, v (m,) float32, distance (m,)
    float32, arriving directions (m, 3) float32: the hits; triangle_target, triangle_uvs,
    texel_size: LightmapLookup's; geometric_normals (T, 3) float32; resolutions,
    image_offsets (targets,) int64; image (Σ res², 3) float32 (HitLight.levels).
    check: test each hit as HitLight._is_looked_up says (else every hit counts: prepared
    ones, already tested; distance and directions are then not read).
    add: out[rows[i]] += ρ · the bilinear lookup of `image` at each looked-up hit (texel
    centres at (i + ½)/res, clamped at the borders: lightmaps are dilated past their
    charts), ρ = albedo (T, 3) per triangle, or hit_albedo (m, 3) per hit where it is given
    (textured scenes; else (0, 3)); rows (m,) int64, out (·, 3) float64.
    Returns (m,) bool: looked up.

    One kernel whose helpers are inlined and take whole arrays with indices, never views:
    in Numba every array view a call takes (directions[i], albedo[t]) costs reference
    counting, which costs more than the arithmetic of a hit (docs/design_notes.md, Final
    gathering).
    """
    m = triangle.shape[0]
    per_hit = hit_albedo.shape[0] == m
    looked = np.zeros(m, np.bool_)
    for i in range(m):
        t = triangle[i]
        if t < 0:
            continue
        number = triangle_target[t]
        if check:
            if number < 0 or distance[i] < near_texels * texel_size[t]:
                continue
            # Back faces are the far side of a wall: their light is not the lightmap's.
            if (geometric_normals[t, 0] * directions[i, 0] + geometric_normals[t, 1] * directions[i, 1]
                    + geometric_normals[t, 2] * directions[i, 2]) >= 0.0:
                continue
        looked[i] = True
        if not add:
            continue
        res = resolutions[number]
        x0, y0, fx, fy = _bilinear_texel(triangle_uvs, t, np.float64(u[i]), np.float64(v[i]), res)
        blend = _bilinear_rgb(image, image_offsets[number] + y0 * res + x0, fx, fy, res)
        r = rows[i]
        for k in range(3):
            rho = hit_albedo[i, k] if per_hit else albedo[t, k]
            out[r, k] += rho * blend[k]
    return looked


_NO_ROWS = np.zeros(0, np.int64)
_NO_LIGHT = np.zeros((0, 3))
# outgoing_prepared's rows when none are given: int32 as the cache's, so that its
# kernels compile once for both.
_OWN_ROWS = np.zeros(0, np.int32)


@njit(nogil=True, cache=True)
def _prepared_texels(triangle, u, v, triangle_target, triangle_uvs, resolutions, image_offsets, texel, fraction):
    """For hits that are read from lightmaps at every level (triangle (a,) int32 on a
    target, Embree u, v (a,) float32): texel (a,) int32 the index in the levels' arrays
    of the texel below and left of the hit (_bilinear_texel), fraction (a, 2) float32
    its fx, fy.  Worked out once, so that a level's lookup reads only the image."""
    for i in range(triangle.shape[0]):
        t = triangle[i]
        number = triangle_target[t]
        res = resolutions[number]
        x0, y0, fx, fy = _bilinear_texel(triangle_uvs, t, np.float64(u[i]), np.float64(v[i]), res)
        texel[i] = image_offsets[number] + y0 * res + x0
        fraction[i, 0] = fx
        fraction[i, 1] = fy


@njit(nogil=True, cache=True)
def _prepared_lookups(looked_up, triangle, texel, fraction, looked_albedo, rows, triangle_target, resolutions, image,
                      albedo, out):
    """out[rows[looked_up[i]]] += ρ · the bilinear lookup of `image` at prepared hits
    (PreparedHits' looked_up, triangle, texel, fraction, looked_albedo; ρ per hit where
    looked_albedo is (a, 3), else albedo (T, 3) per triangle); rows (count,) int32, or
    empty: out's rows are the hits'.  out (·, 3) float32 or float64."""
    per_hit = looked_albedo.shape[0] == looked_up.shape[0]
    through = rows.shape[0] > 0
    for i in range(looked_up.shape[0]):
        t = triangle[i]
        blend = _bilinear_rgb(image, texel[i], np.float64(fraction[i, 0]), np.float64(fraction[i, 1]),
                              resolutions[triangle_target[t]])
        r = rows[looked_up[i]] if through else looked_up[i]
        for k in range(3):
            rho = looked_albedo[i, k] if per_hit else albedo[t, k]
            out[r, k] += rho * blend[k]


@njit(nogil=True, cache=True)
def _evaluated_light(evaluated, direct, albedo, onward_rows, onward, rows, out):
    """out[rows[evaluated[i]]] += ρ_i · (direct_i + what the hit's onward ray brings
    back) for the hits evaluated on the spot (PreparedHits.evaluated (b,), direct (b, 3)
    float64, albedo (b, 3) float32; onward (c, 3) float64 at the ascending rows
    onward_rows (c,) of them, or empty; rows as _prepared_lookups'), in one pass without
    the GIL: run at every level for every stratum chunk, the array operations it
    replaces cost more than the lookups beside it."""
    through = rows.shape[0] > 0
    j = 0
    for i in range(evaluated.shape[0]):
        x0, x1, x2 = direct[i, 0], direct[i, 1], direct[i, 2]
        if j < onward_rows.shape[0] and onward_rows[j] == i:
            x0, x1, x2 = x0 + onward[j, 0], x1 + onward[j, 1], x2 + onward[j, 2]
            j += 1
        r = rows[evaluated[i]] if through else evaluated[i]
        out[r, 0] += x0 * albedo[i, 0]
        out[r, 1] += x1 * albedo[i, 1]
        out[r, 2] += x2 * albedo[i, 2]


def bilinear_lookup(image, uv):
    """(m, 3) float64 bilinear samples of one (res, res, 3) float32 image at (m, 2) UVs, as
    the gather reads lightmaps (_lookup_hits, through one triangle whose barycentric u, v
    are the UV)."""
    m, res = len(uv), image.shape[0]
    out = np.zeros((m, 3))
    triangle_uvs = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]], np.float32)
    _lookup_hits(np.zeros(m, np.int32), np.asarray(uv[:, 0], np.float32), np.asarray(uv[:, 1], np.float32),
                 np.zeros(m, np.float32), np.zeros((m, 3), np.float32), np.arange(m), np.zeros(1, np.int32),
                 triangle_uvs, np.zeros(1, np.float32), np.zeros((1, 3), np.float32), np.array([res]),
                 np.array([0, res * res]), 0.0, np.ascontiguousarray(image.reshape(-1, 3), np.float32),
                 np.ones((1, 3), np.float32), np.zeros((0, 3), np.float32), False, True, out)
    return out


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

    looked_up: (a,) int32 rows of hits read from lightmaps, on `triangle` (a,) int32,
    where they fall on the lightmap: `texel` (a,) int32 (in HitLight.levels' arrays) and
    `fraction` (a, 2) float32 (20 B a hit: the cache keeps one per stratum), with
    looked_albedo (a, 3) float32 where albedo is textured, else (0, 3) (per triangle).
    evaluated: (b,) rows evaluated on the spot, their albedo (b, 3) float32 and direct
    (b, 3) float64, their B_0 (light samples and what one cosine ray from them finds of
    the world, emitters and area lights); onward: the PreparedHits of that ray's hits (or
    None: no level above 0 was prepared), at rows onward_rows (c,) of `evaluated`.
    B_level there is direct + ρ · B_{level−1} onward.
    """

    count: int
    looked_up: np.ndarray
    triangle: np.ndarray
    texel: np.ndarray
    fraction: np.ndarray
    looked_albedo: np.ndarray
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
        self.resolutions = np.asarray(lookup.resolutions, dtype=np.int64)
        self.textured = geometry.triangle_albedo_texture is not None and bool(geometry.textures)

    def add_level(self, images):
        """Append B_j: per target, (res, res, 3) float32 lookup images, kept as one
        (Σ res², 3) array (offsets: image_offsets)."""
        self.levels.append(np.concatenate([image.reshape(-1, 3) for image in images]))

    def _is_looked_up(self, triangle, distance, directions, near_texels=None):
        """(m,) bool: hits read from a lightmap.  Not those on objects without one, nor near
        hits (nearer than near_texels texels; None: NEAR_HIT_TEXELS), nor hits on a face's
        back: a lightmap holds the light on its front side, and a back-face hit is on the
        far side of a wall (a ray starting inside coincident or intersecting parts of one
        object), where the light is the back side's own."""
        if distance is None:
            distance = np.full(len(triangle), np.inf, np.float32)
        return self._lookup(triangle, None, None, distance, directions, None, None, None, check=True,
                            near_texels=near_texels)

    def _lookup(self, triangle, u, v, distance, directions, rows, level, hit_albedo, check, out=None,
                near_texels=None):
        """_lookup_hits over these hits; arguments it does not read may be None (u, v, rows,
        level and out without `out`: the check alone; distance, directions without check)."""
        def given(x, dtype, columns=0):
            shape = (0, columns) if columns else (0,)
            return np.zeros(shape, dtype) if x is None else np.ascontiguousarray(x, dtype)

        add = out is not None
        lookup = self.lookup
        return _lookup_hits(
            given(triangle, np.int32), given(u, np.float32), given(v, np.float32), given(distance, np.float32),
            given(directions, np.float32, 3), given(rows, np.int64), lookup.triangle_target, lookup.triangle_uvs,
            lookup.texel_size, self.geometry.geometric_normals, self.resolutions, self.image_offsets,
            NEAR_HIT_TEXELS if near_texels is None else near_texels,
            self.levels[level] if add else np.zeros((0, 3), np.float32),
            self.geometry.triangle_albedo, given(hit_albedo, np.float32, 3), check, add,
            out if add else np.zeros((0, 3)))

    def _hit_albedo(self, triangle, u, v):
        """(m, 3) float32 albedo at hits where it is textured, else (0, 3) (_lookup_hits
        then reads it per triangle)."""
        if not self.textured:
            return np.zeros((0, 3), np.float32)
        return self.geometry.albedo_at(triangle, u, v).astype(np.float32)

    def add_looked_up(self, triangle, u, v, distance, directions, level: int, rows, out):
        """out[rows[i]] += ρ · B_level at the hits that are read from lightmaps, checked and
        read in one compiled pass (arguments as outgoing, but triangle −1 where a ray
        missed; rows (m,) int into out (·, 3) float64); returns which those were: (m,)
        bool.  The other hits are left to the caller."""
        hit_albedo = np.zeros((0, 3), np.float32)
        if self.textured:
            hit = np.flatnonzero(triangle >= 0)
            hit_albedo = np.zeros((len(triangle), 3), np.float32)
            hit_albedo[hit] = self._hit_albedo(triangle[hit], u[hit], v[hit])
        return self._lookup(triangle, u, v, distance, directions, rows, level, hit_albedo, check=True, out=out)

    def prepare(self, triangle, u, v, directions, distance, depth: int, rng, chain: int = None):
        """PreparedHits for hits (triangle (m,) ≥ 0, u, v, distance (m,), directions (m, 3))
        whose light will be asked for at levels up to `depth`.

        Hits evaluated on the spot get their light samples and one onward cosine ray now
        (rng), so that every level reuses them: a level then costs lookups only.
        chain: how many generations of evaluated hits may still bounce on (None: as many
        as `depth` asks).  Past it (chain 0) near hits are read from their lightmap, and
        the hits still evaluated (back faces, objects without a lightmap) keep their B_0
        at every level.
        """
        looked = self._is_looked_up(triangle, distance, directions, None if chain is None or chain > 0 else 0.0)
        rows = np.flatnonzero(looked).astype(np.int32)
        other = np.flatnonzero(~looked)
        looked_triangle = triangle[rows].astype(np.int32)
        lu, lv = np.asarray(u[rows], np.float32), np.asarray(v[rows], np.float32)
        texel, fraction = np.zeros(len(rows), np.int32), np.zeros((len(rows), 2), np.float32)
        lookup = self.lookup
        _prepared_texels(looked_triangle, lu, lv, lookup.triangle_target, lookup.triangle_uvs, self.resolutions,
                         self.image_offsets, texel, fraction)
        hits = PreparedHits(len(triangle), rows, looked_triangle, texel, fraction,
                            self._hit_albedo(looked_triangle, lu, lv), other,
                            self.geometry.albedo_at(triangle[other], u[other], v[other]).astype(np.float32),
                            np.zeros((len(other), 3)))
        if len(other):
            self._prepare_evaluated(hits, triangle[other], np.asarray(u[other], np.float64),
                                    np.asarray(v[other], np.float64), directions[other], depth, rng, chain)
        return hits

    def _prepare_evaluated(self, hits, triangle, u, v, directions, depth, rng, chain=None):
        """The evaluated hits' B_0 (direct light by next-event estimation, MIS-weighted
        against one cosine ray that finds the world, emitters and area lights) and, for
        depth ≥ 1 (and chain None or ≥ 1), that ray's own hits prepared to depth − 1."""
        if chain is not None:
            depth, chain = (depth, chain - 1) if chain >= 1 else (0, None)
        points, ground, shading, lifts = hit_frames(self.geometry, triangle, u, v, directions, with_lifts=True)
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
                                       rng, chain)

    def outgoing_prepared(self, hits: PreparedHits, level: int, out=None, rows=None):
        """ρ · B_level at prepared hits (prepared to a depth ≥ level): (m, 3) float64; or
        added into out[rows[i]] for hit i (out (·, 3) float32 or float64, rows (m,) int32:
        the cache's strata, written in place) and out returned."""
        if out is None:
            out, rows = np.zeros((hits.count, 3)), None
        rows = _OWN_ROWS if rows is None else rows
        if len(hits.evaluated):
            onward_rows, onward = _NO_ROWS, _NO_LIGHT
            if level >= 1 and hits.onward is not None and hits.onward.count:
                onward_rows, onward = hits.onward_rows, self.outgoing_prepared(hits.onward, level - 1)
            _evaluated_light(hits.evaluated, hits.direct, hits.albedo, onward_rows, onward, rows, out)
        if len(hits.looked_up):
            _prepared_lookups(hits.looked_up, hits.triangle, hits.texel, hits.fraction, hits.looked_albedo, rows,
                              self.lookup.triangle_target, self.resolutions, self.levels[level],
                              self.geometry.triangle_albedo, out)
        return out

    def outgoing(self, triangle, u, v, directions, level: int, rng, distance=None):
        """(m, 3) float64 ρ(h) · B_level(h) at hits (triangle (m,) ≥ 0, u, v (m,),
        arriving directions (m, 3) float32, hit distances (m,) or None)."""
        return self.outgoing_prepared(self.prepare(triangle, u, v, directions, distance, level, rng), level)


def final_gather_pass(hit_light: HitLight, surface, level: int, samples: int, seed: int = 0, stream: int = 0,
                      contact_probe=None, hemisphere=None, with_variance=False, window=None):
    """One gather pass over a target's texels as a core.texel_rays.TexelPass, whose values
    become (k, 3) float32 I_{level+1}.

    Each footprint ray (core.texel_rays) takes ρ · B_level at its first hit.
    hemisphere: a core.direct.HemisphereLight, or None.  Given, each ray also counts what
    it finds of the world, emitters and area lights (MIS-weighted as the direct pass's
    cosine rays are), and the pass returns that plus I_{level+1}.  The two then come from
    the same rays: where a ray misses the wall it finds the sky, so their sum is far less
    noisy than two independent estimates (docs/design_notes.md, Final gathering).
    with_variance: also estimate each texel's variance of its mean luminance (the pass's
    `variances`, for adaptive sampling: core.adaptive).
    window: a core.texel_rays.RayWindow: only those rays of those texels (the others'
    values stay 0), evaluated hits from a random stream of their own past the first ray.
    """
    count = len(surface.positions)
    values = np.zeros((count, 3), dtype=np.float32)
    variances = np.zeros(count, np.float32) if with_variance else None
    if count == 0:
        return TexelPass(values=values, variances=variances)
    tracer = hit_light.tracer
    rays = TexelRays(surface, samples, seed, stream, contact_probe)
    with_sky = hemisphere is not None and not hemisphere.is_empty

    def bake_item(index):
        item = rays.item_rays(index, UNBOUNDED, with_normals=with_sky, window=window)
        texels, origins, directions, lengths, rng = item[:5]
        ray_normals = item[5] if with_sky else None
        n = texels.stop - texels.start
        per = samples
        if window is not None:
            local = window.local_rows(index, texels)
            n, per = len(local), window.count
            if window.first > 0:
                rng = work_item_rng(seed, refinement_stream(stream), index)
            if n == 0:
                return windowed_values(values, texels, local, None, None)
        total = np.zeros((n * per, 3))
        alive = np.flatnonzero(lengths > 0.0)  # rays below the surface or from contact carry nothing
        origins, directions = origins[alive], directions[alive]
        triangle, distance, u, v = tracer.intersect(origins, directions, UNBOUNDED, parallel=False)
        if with_sky:
            cosine_pdf = np.einsum("mk,mk->m", directions, ray_normals[alive]) / math.pi
            total[alive] = hemisphere.incoming_radiance(origins, directions, cosine_pdf, triangle, distance, u, v)
        # Most hits are read from the lightmaps in one compiled pass; the rest (near hits,
        # other objects, back faces) are evaluated on the spot.
        looked = hit_light.add_looked_up(triangle, u, v, distance, directions, level, alive, total)
        evaluated = np.flatnonzero(~looked & (triangle >= 0))
        if len(evaluated):
            total[alive[evaluated]] += hit_light.outgoing(triangle[evaluated], u[evaluated], v[evaluated],
                                                          directions[evaluated], level, rng, distance[evaluated])
        per_ray = total.reshape(n, per, 3)
        value = per_ray.mean(axis=1).astype(np.float32)
        variance = mean_variance(luminance(per_ray)) if with_variance else None
        if window is not None:
            return windowed_values(values, texels, local, value, variance)
        return (value, variance) if with_variance else value

    if window is not None and not with_variance:
        variances = np.zeros(count, np.float32)
    return TexelPass(rays, bake_item, values, variances)


class LightmapLevels:
    """The levels B_0, B_1, … that bounce passes read at their rays' hits: every target's
    light as a lookup image, and the HitLight reading them.

    job: core.estimate_job.EstimateJob (its targets, scene, tracer and timer).
    """

    def __init__(self, job):
        self.job = job
        targets = job.targets
        lookup = LightmapLookup(job.geometry, [t.lightmap.instance_index for t in targets],
                                [t.lightmap.corner_uvs for t in targets], [t.lightmap.resolution for t in targets])
        self.hit_light = HitLight(job.tracer, job.geometry, lookup, job.scene_lights.lights, job.scene_lights.world)

    def add(self, values):
        """Append the next level: [(k, 3) float32 light] per target."""
        with self.job.timer.part("post"):
            self.hit_light.add_level([lookup_image(t.texels, v, t.lightmap.resolution)
                                      for t, v in zip(self.job.targets, values)])
