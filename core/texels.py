"""Lightmap texels: rasterize a target's UV triangles and find each texel's surface point.

Texel (col, row) covers UV square [col, col+1]/W × [row, row+1]/H and its centre is the
sample point when a UV triangle covers it.  Row 0 is v = 0 (Blender's image convention:
pixel rows start at the bottom); images.py flips rows when writing files.

A texel's value is the average over a square footprint around its sample point, where
it lies in the texel's triangle (a box filter, as Cycles bakes: each sample jitters
within the footprint width, drawn again while it falls outside the triangle); the
per-texel derivatives below make those footprint points cheap to find.  The width is
the bake's to choose (rasterize_texels), because Cycles' own changed with Blender 5.2.1.

Texels that a triangle touches without covering the centre (thin charts, chart borders)
still bake: their sample point is the point of the triangle closest to the texel centre,
pulled a hair toward the triangle's centroid so it lies strictly inside.  This is what
lets a one-texel-wide chart bake at all (conservative rasterization).
"""

from dataclasses import dataclass

import numpy as np
from numba import njit

from .shadow_terminator import DEFAULT_GEOMETRY_OFFSET

# Barycentric pull toward the centroid for touched (not centre-covered) texels.
EDGE_PULL = 1e-4
# Width of a texel's footprint, in texels, by default.  Blender's bake up to 5.2.0 sets up
# its sub-pixel differentials with a factor 0.5 (RE_bake's bake_differentials:
# `A = 0.5f / A`), so Cycles jitters its samples over the central half of each texel,
# ±0.25 texel; from 5.2.1 on over the whole texel (WHOLE_TEXEL_FOOTPRINT).  gibake bakes with
# the width of the Blender it runs in (addon.compat): the same texel values, texel by
# texel, as that Blender's Cycles bake on the same UV map.
FOOTPRINT_WIDTH = 0.5
WHOLE_TEXEL_FOOTPRINT = 1.0
# Float32 ULPs a sample point moves off the triangle's edges (see texel_surface).
EDGE_NUDGE_ULPS = 64.0
# UV triangles with less doubled area than this (in texels²) cannot be rasterized.
MIN_UV_DOUBLE_AREA = 1e-12


@dataclass
class TexelSet:
    """The baked texels of one target at one resolution.

    width, height: image size in texels.
    texel_index: (k,) int64 flat index row * width + col.
    triangle: (k,) int32 index into the target's triangles.
    barycentrics: (k, 3) float64 weights of the triangle's corners.
    centre_covered: (k,) bool, False for texels baked through conservative coverage.
    bary_dx, bary_dy: (k, 3) float64 change of the barycentrics per texel step in x, y.
    footprint_inside: (k,) bool, True when the texel's whole footprint (footprint_width
        square) lies in its triangle.
    footprint_width: the footprint's side in texels.
    """

    width: int
    height: int
    texel_index: np.ndarray
    triangle: np.ndarray
    barycentrics: np.ndarray
    centre_covered: np.ndarray
    bary_dx: np.ndarray = None
    bary_dy: np.ndarray = None
    footprint_inside: np.ndarray = None
    footprint_width: float = FOOTPRINT_WIDTH

    @property
    def count(self) -> int:
        return len(self.texel_index)

    def coverage_mask(self):
        """(height, width) bool: texels baked from the object's UV triangles."""
        mask = np.zeros(self.width * self.height, dtype=bool)
        mask[self.texel_index] = True
        return mask.reshape(self.height, self.width)


# Blender's RE_bake_pixels_populate moves UVs by −(0.5 + 0.001, 0.5 + 0.002) texels before
# scan-converting them: the half texel puts centres on integers, the rest breaks ties.
CYCLES_PIXEL_BIAS = np.array([0.001, 0.002])


def rasterize_texels(corner_uvs, width: int, height: int, footprint_width: float = FOOTPRINT_WIDTH) -> TexelSet:
    """Find the texels a set of UV triangles bakes, and their sample points.

    corner_uvs: (t, 3, 2) float32 UVs per triangle corner.  Where triangles overlap in UV
    space, a texel whose centre is covered goes to the lowest triangle index covering it;
    a touched texel goes to the nearest triangle.  footprint_width: the side of each
    texel's footprint in texels (FOOTPRINT_WIDTH, or WHOLE_TEXEL_FOOTPRINT for Blender 5.2.1+).
    """
    texel, tri, bary, rank, key, pix = _candidates(corner_uvs, width, height)
    a_all, b_all, c_all = pix[:, 0], pix[:, 1], pix[:, 2]
    if not len(texel):
        empty = np.zeros(0, np.int64)
        return TexelSet(width, height, empty, empty.astype(np.int32), np.zeros((0, 3)), empty.astype(bool),
                        np.zeros((0, 3)), np.zeros((0, 3)), empty.astype(bool), footprint_width)
    order = np.lexsort((tri, key, rank, texel))
    texel, tri, bary, rank = texel[order], tri[order], bary[order], rank[order]
    unique_texel, first = np.unique(texel, return_index=True)
    bary = bary[first]
    bary /= bary.sum(axis=1, keepdims=True)
    tri = tri[first]
    centre_covered = rank[first] <= 1

    # Barycentric derivatives per texel step: with p − a = s (b − a) + t (c − a) and
    # weights (1 − s − t, s, t), d(s, t)/dp is the inverse of the edge matrix.
    edge1 = (b_all - a_all)[tri]
    edge2 = (c_all - a_all)[tri]
    det = edge1[:, 0] * edge2[:, 1] - edge1[:, 1] * edge2[:, 0]
    ds = np.stack([edge2[:, 1], -edge2[:, 0]], axis=1) / det[:, None]   # (ds/dx, ds/dy)
    dt = np.stack([-edge1[:, 1], edge1[:, 0]], axis=1) / det[:, None]   # (dt/dx, dt/dy)
    bary_dx = np.stack([-(ds[:, 0] + dt[:, 0]), ds[:, 0], dt[:, 0]], axis=1)
    bary_dy = np.stack([-(ds[:, 1] + dt[:, 1]), ds[:, 1], dt[:, 1]], axis=1)
    # The square is inside the (convex) triangle when its four corners are.
    inside = centre_covered.copy()
    half = 0.5 * footprint_width
    for sx in (-half, half):
        for sy in (-half, half):
            corner = bary + sx * bary_dx + sy * bary_dy
            inside &= np.all(corner >= 1e-9, axis=1)
    return TexelSet(
        width=width,
        height=height,
        texel_index=unique_texel,
        triangle=tri.astype(np.int32),
        barycentrics=bary,
        centre_covered=centre_covered,
        bary_dx=bary_dx,
        bary_dy=bary_dy,
        footprint_inside=inside,
        footprint_width=footprint_width,
    )


def _candidates(corner_uvs, width, height):
    """Every (texel, triangle) pair a UV triangle set touches, from _texel_candidates, and
    the UVs in texel units (t, 3, 2) float64."""
    uv = np.asarray(corner_uvs, dtype=np.float64).reshape(-1, 3, 2)
    scale = np.array([width, height], dtype=np.float64)
    pix = uv * scale
    finite = np.all(np.isfinite(pix.reshape(-1, 6)), axis=1)
    pix = np.where(finite[:, None, None], pix, 0.0)
    a_all, b_all, c_all = pix[:, 0], pix[:, 1], pix[:, 2]
    double_area = (b_all[:, 0] - a_all[:, 0]) * (c_all[:, 1] - a_all[:, 1]) - (
        b_all[:, 1] - a_all[:, 1]
    ) * (c_all[:, 0] - a_all[:, 0])
    usable = np.flatnonzero(finite & (np.abs(double_area) > MIN_UV_DOUBLE_AREA))

    lo = np.floor(pix.min(axis=1)).astype(np.int64)
    hi = np.floor(pix.max(axis=1)).astype(np.int64)
    lo = np.clip(lo, 0, [width - 1, height - 1])
    hi = np.clip(hi, 0, [width - 1, height - 1])
    # Triangles entirely outside [0, 1]² contribute nothing.
    inside_image = np.all(pix.max(axis=1) >= 0.0, axis=1) & np.all(pix.min(axis=1) <= scale, axis=1)
    usable = usable[inside_image[usable]]
    texel, tri, bary, rank, key = _texel_candidates(
        np.ascontiguousarray(pix), double_area, usable.astype(np.int64), lo, hi, int(width),
        float(CYCLES_PIXEL_BIAS[0]), float(CYCLES_PIXEL_BIAS[1]), EDGE_PULL)
    return texel, tri, bary, rank, key, pix


def uv_overlap(corner_uvs, width: int, height: int):
    """(overlapping, covered) texel counts: of the texels whose centre a UV triangle covers
    (`covered`; texels on an edge two triangles share count once), those whose centre
    more than one triangle covers."""
    texel, _, _, rank, _, _ = _candidates(corner_uvs, width, height)
    owned = texel[rank == 0]
    if not len(owned):
        return 0, 0
    _, counts = np.unique(owned, return_counts=True)
    return int(np.count_nonzero(counts > 1)), int(len(counts))


@dataclass
class TexelSurface:
    """World-space surface samples of a TexelSet.

    positions: (k, 3) float32 (scene space: world minus origin_shift), nudged a few ULPs
        off the triangle's edges toward its interior (see texel_surface).
    shading_normals: (k, 3) float32 unit, interpolated split normals.
    geometric_normals: (k, 3) float32 unit face normals.
    (Both, and corner_normals, turned over at back-facing texels, whose shading normal
    points behind the face: see texel_surface.)
    scene_triangle: (k,) int32 index into SceneGeometry's triangles.
    position_dx, position_dy: (k, 3) float32 world-space change per texel step in x, y
        (the texel's footprint), or None for point samples.
    footprint_inside: (k,) bool, the footprint lies in the triangle (see TexelSet).
    barycentrics, bary_dx, bary_dy: (k, 3) float64, for footprint points of edge texels.
    corners: (k, 3, 3) float32 the texel triangle's corner positions.
    corner_normals: (k, 3, 3) float32 its split normals at those corners.
    terminator_offset: the object's Shadow Terminator Geometry Offset (core.shadow_terminator).
    footprint_width: the footprint's side in texels (see TexelSet).
    """

    positions: np.ndarray
    shading_normals: np.ndarray
    geometric_normals: np.ndarray
    scene_triangle: np.ndarray
    position_dx: np.ndarray = None
    position_dy: np.ndarray = None
    footprint_inside: np.ndarray = None
    barycentrics: np.ndarray = None
    bary_dx: np.ndarray = None
    bary_dy: np.ndarray = None
    corners: np.ndarray = None
    corner_normals: np.ndarray = None
    terminator_offset: float = DEFAULT_GEOMETRY_OFFSET
    footprint_width: float = FOOTPRINT_WIDTH


def texel_surface(texels: TexelSet, geometry, triangle_offset: int) -> TexelSurface:
    """Interpolate position and normals at each texel's sample point.

    triangle_offset: index of the target's first triangle in `geometry`.
    """
    scene_tri = texels.triangle.astype(np.int64) + triangle_offset
    corners = geometry.vertices[geometry.triangles[scene_tri]].astype(np.float64)  # (k, 3, 3)
    bary = texels.barycentrics[:, :, None]
    positions = np.sum(corners * bary, axis=1)
    # A sample exactly on an edge shared with a face folding up (a room's corner) lies in
    # that face's plane: every ray leaving it would hit that face at t = 0.  So the point
    # moves toward the triangle's centroid, in the triangle's plane, by EDGE_NUDGE_ULPS
    # float32 ULPs of its largest coordinate (scale-aware, like the normal offset).  The
    # move is made in float64 and rounded once, so it stays in the plane to within an ULP,
    # far less than the 256-ULP normal offset the rays add later.
    inward = corners.mean(axis=1) - positions
    face = geometry.geometric_normals[scene_tri].astype(np.float64)
    inward -= np.einsum("kj,kj->k", inward, face)[:, None] * face
    length = np.linalg.norm(inward, axis=1, keepdims=True)
    magnitude = np.maximum(np.abs(positions).max(axis=1, keepdims=True), 1.0 / 32.0)
    nudge = np.minimum(EDGE_NUDGE_ULPS * np.float64(2.0 ** -23) * magnitude, 0.5 * length)
    positions += np.where(length > 0.0, inward / np.maximum(length, 1e-300), 0.0) * nudge
    normals = np.sum(geometry.corner_normals[scene_tri].astype(np.float64) * bary, axis=1)
    geometric = geometry.geometric_normals[scene_tri]
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    # Opposing corner normals can cancel; the face normal is the only sensible fallback.
    normals = np.where(length > 1e-6, normals / np.maximum(length, 1e-300), geometric)
    corner_normals = geometry.corner_normals[scene_tri]
    # Cycles' bake shades a texel as if seen from along its smooth normal, so where that
    # normal points behind the face (a fold of a smooth mesh, flipped custom normals) it
    # shades the face's back: both normals turn over, and its rays leave from the back
    # side (docs/algorithms.md, Back-facing texels).
    back = np.einsum("kj,kj->k", normals, geometric) < 0.0
    if back.any():
        normals[back] = -normals[back]
        geometric[back] = -geometric[back]  # (fancy indexing made copies of both)
        corner_normals[back] = -corner_normals[back]
    position_dx = np.einsum("kc,kcj->kj", texels.bary_dx, corners)
    position_dy = np.einsum("kc,kcj->kj", texels.bary_dy, corners)
    return TexelSurface(
        positions=positions.astype(np.float32),
        shading_normals=normals.astype(np.float32),
        geometric_normals=geometric.astype(np.float32),
        scene_triangle=scene_tri.astype(np.int32),
        position_dx=position_dx.astype(np.float32),
        position_dy=position_dy.astype(np.float32),
        footprint_inside=texels.footprint_inside,
        barycentrics=texels.barycentrics,
        bary_dx=texels.bary_dx,
        bary_dy=texels.bary_dy,
        corners=corners.astype(np.float32),
        corner_normals=corner_normals,
        terminator_offset=float(geometry.instances[geometry.triangle_instance[triangle_offset]].terminator_offset)
        if len(scene_tri) else DEFAULT_GEOMETRY_OFFSET,
        footprint_width=texels.footprint_width,
    )


@njit(cache=True)
def _texel_candidates(pix, double_area, usable, lo, hi, width, bias_x, bias_y, edge_pull):
    """Every (texel, triangle) pair that bakes: centre covered, or touched (within half a
    texel of the triangle).  pix: (t, 3, 2) float64 UV corners in texels; usable (u,)
    triangles; lo, hi (t, 2) int64 their texel bounding boxes.

    Returns texel (n,) int64, triangle (n,) int64, barycentrics (n, 3) float64, rank (n,)
    int8 and key (n,) float64, which decide between triangles sharing a texel
    (rasterize_texels): rank 0 — Blender's rasterizer would bake it (the centre moved by
    CYCLES_PIXEL_BIAS is inside; the last triangle scanned wins, key −triangle); rank 1 —
    centre covered on an edge (key triangle); rank 2 — touched (key: squared distance from
    the centre, the nearest wins).  Two passes (count, then fill) so memory follows the
    texels kept, not the bounding boxes.
    """
    out_texel = np.zeros(0, np.int64)
    out_tri = np.zeros(0, np.int64)
    out_bary = np.zeros((0, 3))
    out_rank = np.zeros(0, np.int8)
    out_key = np.zeros(0)
    n = 0
    for fill in range(2):
        if fill == 1:
            out_texel = np.empty(n, np.int64)
            out_tri = np.empty(n, np.int64)
            out_bary = np.empty((n, 3))
            out_rank = np.empty(n, np.int8)
            out_key = np.empty(n)
            n = 0
        for j in range(usable.shape[0]):
            t = usable[j]
            ax, ay = pix[t, 0, 0], pix[t, 0, 1]
            bx, by = pix[t, 1, 0], pix[t, 1, 1]
            cx, cy = pix[t, 2, 0], pix[t, 2, 1]
            area = double_area[t]
            for row in range(lo[t, 1], hi[t, 1] + 1):
                for col in range(lo[t, 0], hi[t, 0] + 1):
                    px, py = col + 0.5, row + 0.5
                    w0 = ((bx - px) * (cy - py) - (by - py) * (cx - px)) / area
                    w1 = ((cx - px) * (ay - py) - (cy - py) * (ax - px)) / area
                    w2 = 1.0 - w0 - w1
                    if w0 >= -1e-9 and w1 >= -1e-9 and w2 >= -1e-9:
                        if fill == 1:
                            # Which triangle owns a texel whose centre two of them cover (the
                            # centre on their shared edge, e.g. a quad's diagonal): Blender's
                            # bake rasterizer shifts the UVs by CYCLES_PIXEL_BIAS before scan
                            # conversion, so it tests a point a hair off the centre, which
                            # only one of them contains; where triangles truly overlap the
                            # last one scanned wins.  Footprint samples stay in the owner's
                            # triangle, so the owner matters where light changes across the
                            # texel (a shadow edge crossing the diagonal).
                            qx, qy = px + bias_x, py + bias_y
                            v0 = ((bx - qx) * (cy - qy) - (by - qy) * (cx - qx)) / area
                            v1 = ((cx - qx) * (ay - qy) - (cy - qy) * (ax - qx)) / area
                            own = v0 >= 0.0 and v1 >= 0.0 and 1.0 - v0 - v1 >= 0.0
                            out_texel[n] = row * width + col
                            out_tri[n] = t
                            out_bary[n, 0] = min(max(w0, 0.0), 1.0)
                            out_bary[n, 1] = min(max(w1, 0.0), 1.0)
                            out_bary[n, 2] = min(max(w2, 0.0), 1.0)
                            out_rank[n] = 0 if own else 1
                            out_key[n] = -t if own else t
                        n += 1
                        continue
                    # The closest point on the triangle's boundary (edges a→b, b→c, c→a).
                    best, best_dx, best_dy, e0, e1, e2 = np.inf, 0.0, 0.0, 0.0, 0.0, 0.0
                    for edge in range(3):
                        if edge == 0:
                            sx, sy, ex, ey = ax, ay, bx, by
                        elif edge == 1:
                            sx, sy, ex, ey = bx, by, cx, cy
                        else:
                            sx, sy, ex, ey = cx, cy, ax, ay
                        dx, dy = ex - sx, ey - sy
                        length_sq = max(dx * dx + dy * dy, 1e-300)
                        s = min(max(((px - sx) * dx + (py - sy) * dy) / length_sq, 0.0), 1.0)
                        ox, oy = (sx + s * dx) - px, (sy + s * dy) - py
                        dist = ox * ox + oy * oy
                        if dist < best:
                            best, best_dx, best_dy = dist, ox, oy
                            if edge == 0:
                                e0, e1, e2 = 1.0 - s, s, 0.0
                            elif edge == 1:
                                e0, e1, e2 = 0.0, 1.0 - s, s
                            else:
                                e0, e1, e2 = s, 0.0, 1.0 - s
                    if abs(best_dx) > 0.5 + 1e-9 or abs(best_dy) > 0.5 + 1e-9:
                        continue
                    if fill == 1:
                        out_texel[n] = row * width + col
                        out_tri[n] = t
                        out_bary[n, 0] = (1.0 - edge_pull) * e0 + edge_pull / 3.0
                        out_bary[n, 1] = (1.0 - edge_pull) * e1 + edge_pull / 3.0
                        out_bary[n, 2] = (1.0 - edge_pull) * e2 + edge_pull / 3.0
                        out_rank[n] = 2
                        out_key[n] = best
                    n += 1
    return out_texel, out_tri, out_bary, out_rank, out_key
