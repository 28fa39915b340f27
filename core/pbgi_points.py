"""Point-based GI, the point cloud: the scene's surfaces cut into small lit polygons.

A surfel is one convex planar polygon of surface (3 to 7 corners) with its centroid,
normal, area, albedo and emission, and the row of the light vector its radiance is read
from (radiance leaving a surfel = albedo × light[row] + emission, light as E/π).

* Targets: one surfel per piece of a texel's square (in UV space) inside one of the
  target's triangles, mapped to world space.  The pieces tile every triangle exactly, so
  the cloud has no gaps (no light leaks between surfels) and no overlaps (no double
  occlusion), and a surfel's area is the world area its texel stands for.  A texel split
  by a triangle edge (a quad's diagonal, a chart's outline) gives one surfel per side;
  all read that texel's light.
* Occluders (instances without a lightmap) and target triangles whose UVs do not cover
  them (outside [0, 1]², degenerate): triangles cut by longest-edge bisection until every
  piece's longest edge is below the local spacing, each piece its own surfel and its own
  light row (the caller gathers light there, as at texels).  The spacing grows with the
  distance to the nearest target, since far surfels are only ever seen clustered.
* Sides: a surfel radiates from its front (its triangle's face normal).  Meshes that are
  not closed (a single plane as a wall) get a second surfel back to back, facing the other
  way with its own light row, so they occlude and radiate from both sides; a closed
  mesh's back faces are never seen.  Targets are one-sided unless asked otherwise: their
  lightmap holds the front's light only.

Nothing here is random: the same scene gives the same cloud.
"""

from dataclasses import dataclass

import numpy as np
from numba import njit

# Corners of a texel square clipped by a triangle: 4 + 3.
MAX_POLYGON_CORNERS = 7
# A triangle counts as covered by its texels when their pieces hold this share of its area;
# below it (UVs outside [0, 1]², overlapping or degenerate UVs) it is sampled as an occluder.
COVERED_AREA_SHARE = 0.999
# Pieces smaller than this share of a texel's world area carry no light worth a surfel.
MIN_PIECE_SHARE = 1e-6
# Occluder spacing grows by this fraction of the distance to the nearest target: a surfel
# d away from every receiver is seen under about spacing/d, far below any cut's solid angle.
SPACING_DISTANCE_SLOPE = 0.25
# Bisection depth limit (a sliver 2^-24 of a spacing wide cannot need more).
MAX_BISECTION_DEPTH = 48


@dataclass
class SurfelCloud:
    """n surfels.

    positions: (n, 3) float32 centroids (scene space); normals: (n, 3) float32 unit front
    normals; areas: (n,) float32 world areas; radii: (n,) float32 largest distance from
    the centroid to a corner.
    polygon_offsets: (n + 1,) int64, corners of surfel i are
        polygon_vertices[polygon_offsets[i]:polygon_offsets[i + 1]] ((V, 3) float32,
        counter-clockwise seen from the front).
    albedo, emission: (n, 3) float32 diffuse albedo and emitted radiance.
    light_row: (n,) int32 row of the light vector (see module doc).
    two_sided: (n,) bool, the surfel has a twin back to back (open meshes).
    scene_triangle: (n,) int32 the scene triangle it lies on.
    row_count: length of the light vector: target texels first (target_row_offsets), then
        one row per occluder surfel.
    target_row_offsets: (targets + 1,) int64, rows of target j are
        [target_row_offsets[j], target_row_offsets[j + 1]) in its TexelSet's order.
    occluder_rows: (m,) int64 surfel indices whose light is their own row (occluder and
        back-side surfels), in row order: rows target_row_offsets[-1] + arange(m).
    """

    positions: np.ndarray
    normals: np.ndarray
    areas: np.ndarray
    radii: np.ndarray
    polygon_offsets: np.ndarray
    polygon_vertices: np.ndarray
    albedo: np.ndarray
    emission: np.ndarray
    light_row: np.ndarray
    two_sided: np.ndarray
    scene_triangle: np.ndarray
    row_count: int
    target_row_offsets: np.ndarray
    occluder_rows: np.ndarray

    @property
    def count(self) -> int:
        return len(self.positions)

    @property
    def nbytes(self) -> int:
        return sum(getattr(self, f).nbytes for f in ("positions", "normals", "areas", "radii", "polygon_offsets",
                                                    "polygon_vertices", "albedo", "emission", "light_row",
                                                    "two_sided", "scene_triangle", "occluder_rows"))

    def radiance(self, light, with_emission=False):
        """(n, 3) float32 radiance leaving each surfel: albedo × light[light_row] (+ emission).

        light: (row_count, 3) E/π per row (a texel's lightmap value, an occluder surfel's own)."""
        out = self.albedo * np.asarray(light, np.float32)[self.light_row]
        if with_emission:
            out += self.emission
        return out


@dataclass
class TargetTexels:
    """What the cloud needs of one target: its instance index, bake-UV corners of the
    instance's local triangles (t, 3, 2), resolution and core.texels.TexelSet."""

    instance_index: int
    corner_uvs: np.ndarray
    resolution: int
    texels: object


def build_surfel_cloud(geometry, targets, spacing: float, two_sided_targets=False) -> SurfelCloud:
    """The surfel cloud of a scene (see the module doc).

    geometry: core.geometry.SceneGeometry; targets: list of TargetTexels; spacing: longest
    edge of occluder surfels next to targets (world units; typically the targets' texel
    size, see texel_spacing); two_sided_targets: open target meshes also radiate (and
    occlude) from their back, with their own light rows.
    """
    parts = []
    uncovered_triangles = []
    row_offsets = [0]
    for target in targets:
        start, stop = geometry.instance_triangle_ranges[target.instance_index]
        kept = geometry.kept_local_triangles[target.instance_index]
        uvs = np.asarray(target.corner_uvs, np.float64)[kept]
        piece = _target_pieces(geometry, start, stop, uvs, target.resolution, target.texels)
        piece["light_row"] += row_offsets[-1]
        parts.append(piece)
        uncovered_triangles.append(piece.pop("uncovered") + start)
        row_offsets.append(row_offsets[-1] + target.texels.count)
    target_instances = {t.instance_index for t in targets}
    open_instances = np.array([not _is_closed(geometry, i) for i in range(len(geometry.instances))], bool)
    boxes = np.array([_instance_box(geometry, t.instance_index) for t in targets], np.float64).reshape(-1, 2, 3)
    owner = geometry.triangle_instance
    occluder_triangles = [np.arange(*geometry.instance_triangle_ranges[i]) for i in range(len(geometry.instances))
                          if i not in target_instances] + uncovered_triangles
    occluder_triangles = np.concatenate(occluder_triangles).astype(np.int64) if occluder_triangles else \
        np.zeros(0, np.int64)
    occluders = _occluder_pieces(geometry, occluder_triangles, spacing, boxes)
    # Open occluder meshes radiate and occlude from both sides; so do open targets when asked
    # (their fronts keep the lightmap's texels, their backs are sampled like occluders).
    is_open = open_instances[owner[occluders["scene_triangle"]]]
    own = [_take(occluders, ~is_open), _with(_take(occluders, is_open), two_sided=True),
           _with(_flipped(_take(occluders, is_open)), two_sided=True)]
    if two_sided_targets:
        tris = [np.arange(*geometry.instance_triangle_ranges[t.instance_index]) for t in targets
                if open_instances[t.instance_index]]
        if tris:
            back = _occluder_pieces(geometry, np.concatenate(tris).astype(np.int64), spacing, boxes)
            own.append(_with(_flipped(back), two_sided=True))
            open_rows = open_instances[owner[np.concatenate([p["scene_triangle"] for p in parts])]] \
                if parts else np.zeros(0, bool)
            offset = 0
            for p in parts:
                p["two_sided"] = open_rows[offset:offset + len(p["area"])]
                offset += len(p["area"])
    next_row = row_offsets[-1]
    for p in own:
        p["light_row"] = np.arange(next_row, next_row + len(p["area"]), dtype=np.int64)
        next_row += len(p["area"])
    return _assemble(geometry, parts + own, next_row, np.array(row_offsets, np.int64))


def texel_spacing(geometry, targets) -> float:
    """The median world edge of a texel over all targets' triangles, weighted by area: the
    default spacing of occluder surfels."""
    sizes, weights = [], []
    for target in targets:
        start, stop = geometry.instance_triangle_ranges[target.instance_index]
        kept = geometry.kept_local_triangles[target.instance_index]
        uv = np.asarray(target.corner_uvs, np.float64)[kept] * target.resolution
        corners = geometry.vertices[geometry.triangles[start:stop]].astype(np.float64)
        world = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
        e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
        texel_area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        ok = texel_area > 1e-9
        sizes.append(np.sqrt(world[ok] / texel_area[ok]))
        weights.append(world[ok])
    if not sizes or not sum(len(s) for s in sizes):
        extent = float(np.ptp(geometry.vertices, axis=0).max()) if len(geometry.vertices) else 1.0
        return max(extent / 256.0, 1e-6)
    sizes, weights = np.concatenate(sizes), np.concatenate(weights)
    order = np.argsort(sizes)
    cumulative = np.cumsum(weights[order])
    return float(sizes[order][np.searchsorted(cumulative, 0.5 * cumulative[-1])])


# --------------------------------------------------------------------------- targets

def _target_pieces(geometry, start, stop, uvs, resolution, texels):
    """Surfel pieces of one target: dict of arrays (see _assemble), plus 'uncovered': local
    triangles whose pieces miss part of their area."""
    corners = geometry.vertices[geometry.triangles[start:stop]].astype(np.float64)
    pix = np.ascontiguousarray(uvs * float(resolution))
    texel, tri, count, verts, bary = _texel_pieces(pix, np.ascontiguousarray(corners), int(resolution))
    area = _polygon_areas(verts, count)
    world_area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    row = np.searchsorted(texels.texel_index, texel)
    row = np.minimum(row, max(texels.count - 1, 0))
    found = (texels.count > 0) & (texels.texel_index[row] == texel) if len(texel) else np.zeros(0, bool)
    covered = np.bincount(tri[found], weights=area[found], minlength=stop - start)
    uncovered = np.flatnonzero(covered < COVERED_AREA_SHARE * world_area)
    # A piece smaller than a sliver of its triangle's texel is dropped; the triangle's share
    # test above already counted it.
    texel_world = world_area[tri] / np.maximum(_uv_areas(pix)[tri], 1e-300)
    keep = found & ~np.isin(tri, uncovered) & (area > MIN_PIECE_SHARE * texel_world)
    return {"scene_triangle": (tri[keep] + start).astype(np.int64), "count": count[keep], "vertices": verts[keep],
            "bary": bary[keep], "area": area[keep], "light_row": row[keep].astype(np.int64), "flip": False,
            "two_sided": False, "uncovered": uncovered.astype(np.int64)}


def _uv_areas(pix):
    e1, e2 = pix[:, 1] - pix[:, 0], pix[:, 2] - pix[:, 0]
    return 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


@njit(cache=True)
def _clip_half_plane(px, py, n, ax, ay, bx, by, sign, ox, oy):
    """Sutherland–Hodgman: the part of polygon (px, py)[:n] left of a → b (times sign),
    written to (ox, oy); returns its corner count."""
    m = 0
    for i in range(n):
        j = (i + 1) % n
        di = sign * ((bx - ax) * (py[i] - ay) - (by - ay) * (px[i] - ax))
        dj = sign * ((bx - ax) * (py[j] - ay) - (by - ay) * (px[j] - ax))
        if di >= 0.0:
            ox[m], oy[m] = px[i], py[i]
            m += 1
        if (di >= 0.0) != (dj >= 0.0):
            t = di / (di - dj)
            ox[m] = px[i] + t * (px[j] - px[i])
            oy[m] = py[i] + t * (py[j] - py[i])
            m += 1
    return m


@njit(cache=True)
def _texel_pieces(pix, corners, res):
    """Every (texel, triangle) piece: the texel square [col, col+1] × [row, row+1] clipped to
    the UV triangle (pix (t, 3, 2) float64 in texels), mapped to world (corners (t, 3, 3)).

    Returns texel (p,) int64 flat index, triangle (p,) int64, corner count (p,) int64,
    world corners (p, 7, 3) float64 and the centroid's barycentrics (p, 3) float64 (weights
    of the triangle's corners; by area, so the piece's mean albedo is read there).
    Two passes (count, then fill)."""
    t_count = pix.shape[0]
    px = np.empty(16)
    py = np.empty(16)
    qx = np.empty(16)
    qy = np.empty(16)
    total = 0
    out_texel = np.empty(0, np.int64)
    out_tri = np.empty(0, np.int64)
    out_count = np.empty(0, np.int64)
    out_verts = np.empty((0, 7, 3))
    out_bary = np.empty((0, 3))
    for fill in range(2):
        if fill == 1:
            out_texel = np.empty(total, np.int64)
            out_tri = np.empty(total, np.int64)
            out_count = np.empty(total, np.int64)
            out_verts = np.zeros((total, 7, 3))
            out_bary = np.empty((total, 3))
            total = 0
        for t in range(t_count):
            ax, ay = pix[t, 0, 0], pix[t, 0, 1]
            bx, by = pix[t, 1, 0], pix[t, 1, 1]
            cx, cy = pix[t, 2, 0], pix[t, 2, 1]
            if not (np.isfinite(ax) and np.isfinite(ay) and np.isfinite(bx) and np.isfinite(by)
                    and np.isfinite(cx) and np.isfinite(cy)):
                continue
            double = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
            if abs(double) < 1e-12:
                continue
            sign = 1.0 if double > 0.0 else -1.0
            lo_x = max(int(np.floor(min(ax, bx, cx))), 0)
            hi_x = min(int(np.floor(max(ax, bx, cx))), res - 1)
            lo_y = max(int(np.floor(min(ay, by, cy))), 0)
            hi_y = min(int(np.floor(max(ay, by, cy))), res - 1)
            for row in range(lo_y, hi_y + 1):
                for col in range(lo_x, hi_x + 1):
                    px[0], py[0] = col, row
                    px[1], py[1] = col + 1.0, row
                    px[2], py[2] = col + 1.0, row + 1.0
                    px[3], py[3] = col, row + 1.0
                    n = _clip_half_plane(px, py, 4, ax, ay, bx, by, sign, qx, qy)
                    n = _clip_half_plane(qx, qy, n, bx, by, cx, cy, sign, px, py)
                    n = _clip_half_plane(px, py, n, cx, cy, ax, ay, sign, qx, qy)
                    if n < 3:
                        continue
                    area2 = 0.0
                    for i in range(n):
                        j = (i + 1) % n
                        area2 += qx[i] * qy[j] - qx[j] * qy[i]
                    if abs(area2) <= 1e-14:
                        continue
                    if fill == 1:
                        out_texel[total] = row * res + col
                        out_tri[total] = t
                        out_count[total] = n
                        # Area centroid of the UV polygon (fan of triangles from corner 0).
                        sx, sy, sa = 0.0, 0.0, 0.0
                        for i in range(1, n - 1):
                            a = (qx[i] - qx[0]) * (qy[i + 1] - qy[0]) - (qy[i] - qy[0]) * (qx[i + 1] - qx[0])
                            sx += a * (qx[0] + qx[i] + qx[i + 1]) / 3.0
                            sy += a * (qy[0] + qy[i] + qy[i + 1]) / 3.0
                            sa += a
                        points_x = sx / sa
                        points_y = sy / sa
                        for i in range(n + 1):
                            if i < n:
                                ux, uy = qx[i], qy[i]
                            else:
                                ux, uy = points_x, points_y
                            w1 = ((ux - ax) * (cy - ay) - (uy - ay) * (cx - ax)) / double
                            w2 = ((bx - ax) * (uy - ay) - (by - ay) * (ux - ax)) / double
                            w0 = 1.0 - w1 - w2
                            if i < n:
                                # Counter-clockwise seen from the front: flip a mirrored UV map.
                                k = i if sign > 0.0 else n - 1 - i
                                for d in range(3):
                                    out_verts[total, k, d] = (w0 * corners[t, 0, d] + w1 * corners[t, 1, d]
                                                              + w2 * corners[t, 2, d])
                            else:
                                out_bary[total, 0], out_bary[total, 1], out_bary[total, 2] = w0, w1, w2
                    total += 1
    return out_texel, out_tri, out_count, out_verts, out_bary


# --------------------------------------------------------------------------- occluders

def _occluder_pieces(geometry, triangles, spacing, boxes):
    """Surfel pieces of whole triangles (scene indices (m,)) by longest-edge bisection."""
    corners = geometry.vertices[geometry.triangles[triangles]].astype(np.float64).reshape(-1, 3, 3)
    tri, verts, bary = _bisect(np.ascontiguousarray(corners), float(max(spacing, 1e-12)),
                               np.ascontiguousarray(boxes), SPACING_DISTANCE_SLOPE)
    count = np.full(len(tri), 3, np.int64)
    padded = np.zeros((len(tri), MAX_POLYGON_CORNERS, 3))
    padded[:, :3] = verts
    # The triangles' own winding gives the front (geometry's face normals follow it, but
    # mirrored instances flip it: take the winding that agrees with the face normal).
    scene_tri = triangles[tri] if len(tri) else np.zeros(0, np.int64)
    normal = np.cross(verts[:, 1] - verts[:, 0], verts[:, 2] - verts[:, 0]) if len(tri) else np.zeros((0, 3))
    flip = np.einsum("pk,pk->p", normal, geometry.geometric_normals[scene_tri]) < 0.0
    padded[flip, :3] = verts[flip][:, ::-1]
    return {"scene_triangle": scene_tri.astype(np.int64), "count": count, "vertices": padded, "bary": bary,
            "area": _polygon_areas(padded, count), "light_row": np.zeros(len(tri), np.int64), "flip": False,
            "two_sided": False}


@njit(cache=True)
def _box_distance(x, y, z, boxes):
    best = np.inf
    for b in range(boxes.shape[0]):
        dx = max(boxes[b, 0, 0] - x, 0.0, x - boxes[b, 1, 0])
        dy = max(boxes[b, 0, 1] - y, 0.0, y - boxes[b, 1, 1])
        dz = max(boxes[b, 0, 2] - z, 0.0, z - boxes[b, 1, 2])
        best = min(best, np.sqrt(dx * dx + dy * dy + dz * dz))
    return best


@njit(cache=True)
def _bisect(corners, spacing, boxes, slope):
    """Longest-edge bisection of triangles (m, 3, 3) until each piece's longest edge is at
    most max(spacing, slope × its distance to the nearest target box (b, 2, 3)) (no boxes:
    spacing everywhere).  Returns source triangle (p,) int64, piece corners (p, 3, 3) and
    their centroids' barycentrics in the source triangle (p, 3).  Two passes."""
    m = corners.shape[0]
    stack_b = np.empty((MAX_BISECTION_DEPTH + 2, 3, 3))  # barycentric corners of pending pieces
    stack_d = np.empty(MAX_BISECTION_DEPTH + 2, np.int64)
    total = 0
    out_tri = np.empty(0, np.int64)
    out_verts = np.empty((0, 3, 3))
    out_bary = np.empty((0, 3))
    for fill in range(2):
        if fill == 1:
            out_tri = np.empty(total, np.int64)
            out_verts = np.empty((total, 3, 3))
            out_bary = np.empty((total, 3))
            total = 0
        for t in range(m):
            top = 0
            for i in range(3):
                for k in range(3):
                    stack_b[0, i, k] = 1.0 if i == k else 0.0
            stack_d[0] = 0
            top = 1
            while top > 0:
                top -= 1
                depth = stack_d[top]
                w = stack_b[top].copy()
                p = np.empty((3, 3))
                for i in range(3):
                    for d in range(3):
                        p[i, d] = w[i, 0] * corners[t, 0, d] + w[i, 1] * corners[t, 1, d] + w[i, 2] * corners[t, 2, d]
                longest, which = -1.0, 0
                for i in range(3):
                    j = (i + 1) % 3
                    e = 0.0
                    for d in range(3):
                        e += (p[j, d] - p[i, d]) ** 2
                    if e > longest:
                        longest, which = e, i
                cx = (p[0, 0] + p[1, 0] + p[2, 0]) / 3.0
                cy = (p[0, 1] + p[1, 1] + p[2, 1]) / 3.0
                cz = (p[0, 2] + p[1, 2] + p[2, 2]) / 3.0
                limit = spacing
                if boxes.shape[0] > 0:
                    limit = max(spacing, slope * _box_distance(cx, cy, cz, boxes))
                if np.sqrt(longest) <= limit or depth >= MAX_BISECTION_DEPTH:
                    if fill == 1:
                        out_tri[total] = t
                        for i in range(3):
                            for d in range(3):
                                out_verts[total, i, d] = p[i, d]
                        for k in range(3):
                            out_bary[total, k] = (w[0, k] + w[1, k] + w[2, k]) / 3.0
                    total += 1
                    continue
                # Split edge which → which+1 at its midpoint: two children, same winding.
                i, j, k = which, (which + 1) % 3, (which + 2) % 3
                mid = 0.5 * (w[i] + w[j])
                stack_b[top, 0], stack_b[top, 1], stack_b[top, 2] = w[i], mid, w[k]
                stack_d[top] = depth + 1
                stack_b[top + 1, 0], stack_b[top + 1, 1], stack_b[top + 1, 2] = mid, w[j], w[k]
                stack_d[top + 1] = depth + 1
                top += 2
    return out_tri, out_verts, out_bary


# --------------------------------------------------------------------------- assembly

def _take(part, mask):
    return {k: (v[mask] if isinstance(v, np.ndarray) and v.ndim and len(v) == len(mask) else v)
            for k, v in part.items()}


def _with(part, **values):
    return {**part, **values}


def _flipped(part):
    """The same pieces facing the other way (their corners reversed)."""
    out = dict(part)
    verts = part["vertices"].copy()
    for n in np.unique(part["count"]):
        rows = part["count"] == n
        verts[rows, :n] = part["vertices"][rows, :n][:, ::-1]
    out["vertices"] = verts
    out["flip"] = True
    return out


def _polygon_areas(verts, count):
    """(p,) float64 areas of planar polygons (p, 7, 3) with count (p,) corners."""
    if not len(count):
        return np.zeros(0)
    return _fan_areas(np.ascontiguousarray(verts, np.float64), np.asarray(count, np.int64))


@njit(inline="always")
def _fan_cross(verts, p, i):
    """(v_i − v_0) × (v_{i+1} − v_0) of polygon p (verts (p, 7, 3)): twice the vector area
    of its fan's triangle i."""
    ax = verts[p, i, 0] - verts[p, 0, 0]
    ay = verts[p, i, 1] - verts[p, 0, 1]
    az = verts[p, i, 2] - verts[p, 0, 2]
    bx = verts[p, i + 1, 0] - verts[p, 0, 0]
    by = verts[p, i + 1, 1] - verts[p, 0, 1]
    bz = verts[p, i + 1, 2] - verts[p, 0, 2]
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True, nogil=True)
def _fan_areas(verts, count):
    """_polygon_areas: half the length of the fan's summed cross products (the vector
    area), so a polygon's area does not depend on the corner the fan starts from."""
    out = np.zeros(verts.shape[0])
    for p in range(verts.shape[0]):
        tx, ty, tz = 0.0, 0.0, 0.0
        for i in range(1, count[p] - 1):
            cx, cy, cz = _fan_cross(verts, p, i)
            tx += cx
            ty += cy
            tz += cz
        out[p] = 0.5 * np.sqrt(tx * tx + ty * ty + tz * tz)
    return out


@njit(cache=True, nogil=True)
def _centroids_and_radii(verts, count):
    """(centroids (p, 3) float64, radii (p,) float64) of planar convex polygons (p, 7, 3)
    with count (p,) corners: the area centroid (the fan's triangle centroids weighted by
    their areas; the corners' mean for a polygon of no area) and the farthest corner's
    distance from it."""
    n = verts.shape[0]
    centroid = np.zeros((n, 3))
    radii = np.zeros(n)
    for p in range(n):
        m = count[p]
        weight = 0.0
        for i in range(1, m - 1):
            cx, cy, cz = _fan_cross(verts, p, i)
            area = 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)
            for k in range(3):
                centroid[p, k] += area * (verts[p, 0, k] + verts[p, i, k] + verts[p, i + 1, k]) / 3.0
            weight += area
        if weight > 0.0:
            for k in range(3):
                centroid[p, k] /= weight
        else:
            for k in range(3):
                total = 0.0
                for i in range(m):
                    total += verts[p, i, k]
                centroid[p, k] = total / m
        far = 0.0
        for i in range(m):
            d = 0.0
            for k in range(3):
                d += (verts[p, i, k] - centroid[p, k]) ** 2
            far = max(far, d)
        radii[p] = np.sqrt(far)
    return centroid, radii


def _assemble(geometry, parts, row_count, target_row_offsets):
    parts = [p for p in parts if len(p["area"])]
    if not parts:
        empty3 = np.zeros((0, 3), np.float32)
        return SurfelCloud(empty3, empty3, np.zeros(0, np.float32), np.zeros(0, np.float32), np.zeros(1, np.int64),
                           empty3, empty3, empty3, np.zeros(0, np.int32), np.zeros(0, bool), np.zeros(0, np.int32),
                           int(row_count), target_row_offsets, np.zeros(0, np.int64))
    cat = lambda key: np.concatenate([p[key] for p in parts])  # noqa: E731
    scene_tri, count, verts, bary, area, light_row = (cat(k) for k in ("scene_triangle", "count", "vertices", "bary",
                                                                     "area", "light_row"))
    flip = np.concatenate([np.full(len(p["area"]), p["flip"]) for p in parts])
    two_sided = np.concatenate([np.broadcast_to(p["two_sided"], len(p["area"])) for p in parts])
    slot = np.arange(MAX_POLYGON_CORNERS)[None, :] < count[:, None]
    centroid, radii = _centroids_and_radii(np.ascontiguousarray(verts, np.float64), count.astype(np.int64))
    normals = geometry.geometric_normals[scene_tri].astype(np.float64)
    normals = np.where(flip[:, None], -normals, normals)
    offsets = np.concatenate([[0], np.cumsum(count)]).astype(np.int64)
    polygon_vertices = verts[slot].astype(np.float32)
    # Albedo and emission at the piece's centroid (Embree convention: weights of corners 1, 2).
    u, v = bary[:, 1], bary[:, 2]
    albedo = geometry.albedo_at(scene_tri, u, v).astype(np.float32)
    emission = geometry.emission_at(scene_tri, u, v).astype(np.float32)
    first_own = int(target_row_offsets[-1])
    own = np.flatnonzero(light_row >= first_own)
    occluder_rows = own[np.argsort(light_row[own], kind="stable")]
    return SurfelCloud(
        positions=centroid.astype(np.float32), normals=normals.astype(np.float32), areas=area.astype(np.float32),
        radii=radii.astype(np.float32), polygon_offsets=offsets, polygon_vertices=polygon_vertices,
        albedo=albedo, emission=emission, light_row=light_row.astype(np.int32), two_sided=two_sided.astype(bool),
        scene_triangle=scene_tri.astype(np.int32), row_count=int(row_count),
        target_row_offsets=target_row_offsets, occluder_rows=occluder_rows.astype(np.int64))


def _instance_box(geometry, index):
    start, stop = geometry.instance_triangle_ranges[index]
    points = geometry.vertices[geometry.triangles[start:stop].reshape(-1)].astype(np.float64)
    if not len(points):
        return np.zeros((2, 3))
    return np.stack([points.min(axis=0), points.max(axis=0)])


def _is_closed(geometry, index) -> bool:
    """Whether an instance's triangles form a closed surface: every edge (by welded
    position) shared by exactly two triangles."""
    start, stop = geometry.instance_triangle_ranges[index]
    if stop == start:
        return True
    tris = geometry.triangles[start:stop]
    positions = geometry.vertices[tris.reshape(-1)]
    _, welded = np.unique(positions, axis=0, return_inverse=True)
    welded = welded.reshape(-1, 3)
    edges = np.concatenate([welded[:, [0, 1]], welded[:, [1, 2]], welded[:, [2, 0]]])
    edges.sort(axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool(np.all(counts == 2))
