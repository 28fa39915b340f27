"""Point-based GI, the micro-buffer: each receiver renders the surfel tree into a hemicube.

The hemicube sits on the receiver's shading normal: a top face of R × R pixels and four
half side faces of R × R/2 (R even), 3R² pixels covering the hemisphere exactly.  Each
pixel p has its cosine-weighted solid angle W_p (Σ W_p = π), so

    E = Σ_p W_p L_p        and        AO = 1 − (Σ_p W_p c_p) / π

for pixel radiance L_p and coverage c_p.  Per receiver:

1. *Cut*: the tree is walked from the root.  A node whose bounding sphere lies below the
   receiver's tangent plane is skipped; one whose bounding sphere subtends less than
   `max_solid_angle` (π r² / d²) is kept whole; a leaf whose sphere is larger gives its
   surfels one by one; otherwise its children are visited.  Surfels facing away (or seen
   edge-on: the receiver's own plane) are culled.
2. The cut is sorted by distance (a counting sort on log depth) and drawn front to back.
   * A whole node draws each of its flat normal bins as an exact polygon (the convex hull
     of the bin's pieces, core.pbgi_tree), and its curved bins as one square of their
     projected area toward the receiver / d², box-filtered against the pixels (squares
     crossing a face's edge are drawn on the faces they reach, each clipped to its own).
   * A surfel is drawn as its exact polygon (or, beyond `near_solid_angle` and
     `near_radii`, as a square).
   Exact polygons are clipped to each face's pyramid and projected onto its plane
   (straight edges stay straight); each pixel takes its exactly covered fraction, clamped
   so that no pixel is covered more than once and nearer polygons hide farther ones.  The
   pieces of a surface tile it, so a near wall has neither gaps (leaks) nor overlaps (no
   enlarged disks: no over-occlusion at convex edges).  Squares do not tile, so a pixel's
   first *layer* of touching squares sums unclamped (see _deposit).
3. Each drawn element's weight w = Σ_p its share of p × W_p is what the receiver saw of
   it: E = Σ w L(element) + the world through what is left open.  Kept per receiver
   (`record`), later bounces re-read E from new radiance without drawing again.

Directions below a tilted shading normal's geometric plane are covered from the start
(they would leave through the surface, as for the other estimators).

The kernels work on a receiver range [start, stop) and hold no GIL, so a thread pool can
run chunks in parallel; every receiver is independent, so the result is the same for any
chunking.
"""

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .geometry import FLAT_COSINE
from .pbgi_tree import MODE_BINS, MODE_MEAN, MEAN_NORMAL_FLOOR

DEFAULT_RESOLUTION = 8
DEFAULT_MAX_SOLID_ANGLE = 0.3
# Surfels drawn as exact polygons: solid angle above this (sr), or nearer than
# NEAR_RADII × their radius.
DEFAULT_NEAR_SOLID_ANGLE = 0.0
DEFAULT_NEAR_RADII = 3.0
# Sub-samples per pixel side when integrating W_p.
WEIGHT_SUBSAMPLES = 16
# Surfels seen within this angle of edge-on (as a sine) are culled: the receiver's own
# plane, where float rounding decides the side.
EDGE_ON_SINE = 1e-4
# ... or within this many float32 ULPs of the receiver's largest coordinate off its plane
# (a receiver lies in its own surfels' planes up to the rounding of both points).
PLANE_SLACK_ULPS = 16.0
# Clusters nearer than this many radii are always opened (the receiver is inside or at them).
OPEN_NODE_RADII = 1.0
# Face axes (major, tangent, bitangent) of the hemicube: top, +x, −x, +y, −y (local frame).
FACE_AXES = np.array([
    [[0, 0, 1], [1, 0, 0], [0, 1, 0]],
    [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
    [[-1, 0, 0], [0, -1, 0], [0, 0, 1]],
    [[0, 1, 0], [-1, 0, 0], [0, 0, 1]],
    [[0, -1, 0], [1, 0, 0], [0, 0, 1]],
], np.float64)
# Squares are drawn on faces whose plane holds their centre within this coordinate (the
# face spans [−1, 1]): a square centred at 2 reaches the face only above ~0.36 sr, the size
# of a near-field surfel, which is drawn as a polygon instead.
SPILL_REACH = 2.0
# The face across each edge of a face (a > 1, a < −1, b > 1, b < −1; −1: none, the
# horizon), for the axes in FACE_AXES.
_NEIGHBOUR = np.array([[1, 2, 3, 4], [3, 4, 0, -1], [4, 3, 0, -1], [2, 1, 0, -1], [1, 2, 0, -1]], np.int64)
# Buckets of the per-receiver depth sort (log depth): a bucket spans ~0.3 % of depth on a
# room-sized range, far below what layers (element extents) resolve.
SORT_BUCKETS = 4096
# ... sorted in two passes of this many buckets (SORT_RADIX² = SORT_BUCKETS).
SORT_RADIX_BITS = 6
SORT_RADIX = 1 << SORT_RADIX_BITS
# Elements continue a pixel's first layer when their bounds touch the layer's, with a gap
# allowed of this fraction of both boxes' sizes per axis (float rounding, and the bounds of
# a surface's neighbouring pieces that only touch at a corner).
ADJACENT_SLACK = 0.05
# World cube map of the environment: texels per face side, sub-samples per texel side.
WORLD_TABLE_SIZE = 32
WORLD_TABLE_SUBSAMPLES = 4
# What _render_receivers stopped for (render_range grows it and goes on).
GROW_NONE, GROW_CUT, GROW_STACK, GROW_RECORD = 0, 1, 2, 3


@dataclass
class MicroBuffer:
    """The hemicube layout at resolution R: pixel_direction (3R², 3) float64 local unit
    directions of pixel centres, pixel_weight (3R²,) float64 cos-weighted solid angles
    summing to π, face_offset (5,) int64 first pixel of each face."""

    resolution: int
    pixel_direction: np.ndarray
    pixel_weight: np.ndarray
    face_offset: np.ndarray


def micro_buffer(resolution: int = DEFAULT_RESOLUTION) -> MicroBuffer:
    """The hemicube of `resolution` pixels per face side (even, ≥ 2)."""
    r = int(resolution)
    if r < 2 or r % 2:
        raise ValueError(f"PBGI raster resolution must be even and at least 2 (got {resolution})")
    directions, weights, offsets = [], [], []
    sub = (np.arange(WEIGHT_SUBSAMPLES) + 0.5) / WEIGHT_SUBSAMPLES
    for face in range(5):
        offsets.append(sum(len(w) for w in weights))
        rows = r if face == 0 else r // 2
        b_lo = -1.0 if face == 0 else 0.0
        m, t, s = FACE_AXES[face]
        j, i = np.meshgrid(np.arange(rows), np.arange(r), indexing="ij")
        a0 = -1.0 + 2.0 * i.reshape(-1) / r
        b0 = b_lo + 2.0 * j.reshape(-1) / r
        centre = (m[None] + (a0 + 1.0 / r)[:, None] * t[None] + (b0 + 1.0 / r)[:, None] * s[None])
        directions.append(centre / np.linalg.norm(centre, axis=1, keepdims=True))
        # ∫ cos θ dω over the pixel: on the plane at unit distance, dω = dA / |v|³ and
        # cos θ = v_z / |v|.
        sa, sb = np.meshgrid(sub, sub, indexing="ij")
        a = a0[:, None] + (2.0 / r) * sa.reshape(1, -1)
        b = b0[:, None] + (2.0 / r) * sb.reshape(1, -1)
        v = m[None, None] + a[..., None] * t[None, None] + b[..., None] * s[None, None]
        length = np.linalg.norm(v, axis=2)
        integrand = v[..., 2] / length ** 4
        weights.append(integrand.mean(axis=1) * (2.0 / r) ** 2)
    weight = np.concatenate(weights)
    # The sub-sampled integral is within 1e-5 of π; scaling to π exactly makes a fully
    # covered uniform hemisphere give exactly its radiance.
    weight *= math.pi / weight.sum()
    return MicroBuffer(r, np.concatenate(directions), weight, np.array(offsets, np.int64))


def world_table(world, size: int = WORLD_TABLE_SIZE):
    """(6·size², 3) float32 world radiance on a world-aligned cube map (faces +x, −x, +y,
    −y, +z, −z; texels averaged over sub-samples), for pixels that see no surfel; a
    uniform world gives a 1-texel table.  world: core.lights.WorldLight or None (black)."""
    if world is None:
        return np.zeros((6, 3), np.float32)
    if world.environment is None:
        return np.tile(np.asarray(world.radiance, np.float32), (6, 1))
    n = int(size)
    sub = (np.arange(WORLD_TABLE_SUBSAMPLES) + 0.5) / WORLD_TABLE_SUBSAMPLES
    u = (np.arange(n)[:, None] + sub[None]).reshape(-1) / n * 2.0 - 1.0  # (n·s,)
    a, b = np.meshgrid(u, u, indexing="ij")
    faces = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            v = np.zeros(a.shape + (3,))
            v[..., axis] = sign
            v[..., (axis + 1) % 3] = a
            v[..., (axis + 2) % 3] = b
            v /= np.linalg.norm(v, axis=2, keepdims=True)
            radiance = np.asarray(world.radiance_toward(v.reshape(-1, 3)), np.float64).reshape(
                n, WORLD_TABLE_SUBSAMPLES, n, WORLD_TABLE_SUBSAMPLES, 3)
            faces.append(radiance.mean(axis=(1, 3)).reshape(-1, 3))
    return np.concatenate(faces).astype(np.float32)


# --------------------------------------------------------------------------- helpers

@njit(inline="always")
def _frame(nx, ny, nz):
    """Duff et al.'s orthonormal basis: tangent, bitangent for unit normal (nx, ny, nz)."""
    sign = 1.0 if nz >= 0.0 else -1.0
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    return (1.0 + sign * nx * nx * a, sign * b, -sign * nx), (b, sign + ny * ny * a, -ny)


@njit(inline="always")
def _deposit(p, f, box, clamped, layer, taken):
    """Add coverage f of an element with world bounds `box` (lo, hi) to pixel p; returns
    the share of the pixel it takes (times W_p: its weight there).

    A pixel's first layer sums unclamped: neighbouring pieces of one surface overlap and
    leave gaps at the scale of a pixel (equal-area squares do not tile), and summing keeps
    their energy exact over the pixels, where clamping would keep every deficit and drop
    every excess.  An element continues that layer when its bounds touch the layer's
    (layer[p]: lo, hi, grown by each element taken) — the next piece of a surface, or of
    the surface meeting it at a corner; one apart from it (a wall behind a box), or an
    exact polygon, makes the pixel `clamped`: everything after adds at most what is left
    of 1."""
    if not clamped[p]:
        if taken[p] > 0.0:
            for q in range(3):
                slack = ADJACENT_SLACK * (box[q + 3] - box[q] + layer[p, q + 3] - layer[p, q])
                if box[q] > layer[p, q + 3] + slack or box[q + 3] < layer[p, q] - slack:
                    clamped[p] = True
                    break
            if not clamped[p]:
                for q in range(3):
                    layer[p, q] = min(layer[p, q], box[q])
                    layer[p, q + 3] = max(layer[p, q + 3], box[q + 3])
        else:
            for q in range(6):
                layer[p, q] = box[q]
        if not clamped[p]:
            taken[p] += f
            return f
    return _take_clamped(p, f, taken)


@njit(inline="always")
def _deposit_exact(p, f, clamped, taken):
    """Add coverage f of an exact polygon to pixel p, clamped: polygons tile their
    surfaces, so they never need a layer's sum, and one in front of another surface (a box
    wall before the floor it stands on, at the same depth) must hide it."""
    clamped[p] = True
    return _take_clamped(p, f, taken)


@njit(inline="always")
def _take_clamped(p, f, taken):
    """Pixel p's share of coverage f once what nearer elements took is out (at most what
    is left of it); returns the share taken."""
    share = min(f, 1.0 - taken[p])
    if share <= 0.0:
        return 0.0
    taken[p] += share
    return share


@njit(inline="always")
def _face_coords(face, lx, ly, lz):
    """(major, tangent, bitangent) components of a local direction on a hemicube face."""
    if face == 0:
        return lz, lx, ly
    if face == 1:
        return lx, ly, lz
    if face == 2:
        return -lx, -ly, lz
    if face == 3:
        return ly, -lx, lz
    return -ly, lx, lz


@njit(inline="always")
def _splat_face(face, lx, ly, lz, solid_angle, box, above, res, face_offset, pixel_weight, clamped, layer, taken):
    """The part of a square on one face: (weight taken, edges crossed: bit 0 a > 1, bit 1
    a < −1, bit 2 b > 1)."""
    dm, dt, ds = _face_coords(face, lx, ly, lz)
    if dm <= 1e-9:
        return 0.0, 0
    a = dt / dm
    b = ds / dm
    # A square centred well inside another face cannot reach this one; projected this far
    # off axis its linearised size would be meaningless (it blows up as 1/dm³).
    if abs(a) > SPILL_REACH or abs(b) > SPILL_REACH:
        return 0.0, 0
    q = 1.0 + a * a + b * b
    half = 0.5 * math.sqrt(solid_angle * q * math.sqrt(q))
    b_lo = -1.0 if face == 0 else 0.0
    if face != 0 and above and b - half < 0.0:
        # An element wholly above the horizon (a wall's foot seen from the floor) keeps
        # its whole square there: clipping it would drop area it does not have below.
        b = half
    crossed = (1 if a + half > 1.0 else 0) | (2 if a - half < -1.0 else 0) | (4 if b + half > 1.0 else 0)
    if face == 0 and b - half < -1.0:
        crossed |= 8
    a0, a1 = max(a - half, -1.0), min(a + half, 1.0)
    b0, b1 = max(b - half, b_lo), min(b + half, 1.0)
    if a0 >= a1 or b0 >= b1:
        return 0.0, crossed
    pixel = 2.0 / res
    scale = 1.0 / (pixel * pixel)
    i0 = min(int((a0 + 1.0) / pixel), res - 1)
    i1 = min(int((a1 + 1.0) / pixel), res - 1)
    rows = res if face == 0 else res // 2
    j0 = min(int((b0 - b_lo) / pixel), rows - 1)
    j1 = min(int((b1 - b_lo) / pixel), rows - 1)
    base = face_offset[face]
    weight = 0.0
    for j in range(j0, j1 + 1):
        pb0 = b_lo + j * pixel
        ob = min(b1, pb0 + pixel) - max(b0, pb0)
        if ob <= 0.0:
            continue
        for i in range(i0, i1 + 1):
            pa0 = -1.0 + i * pixel
            oa = min(a1, pa0 + pixel) - max(a0, pa0)
            if oa <= 0.0:
                continue
            p = base + j * res + i
            weight += _deposit(p, oa * ob * scale, box, clamped, layer, taken) * pixel_weight[p]
    return weight, crossed


@njit(inline="always")
def _splat_square(lx, ly, lz, solid_angle, box, above, res, face_offset, pixel_weight, clamped, layer, taken):
    """Draw a square of `solid_angle` about local direction (lx, ly, lz); returns the
    weight it takes (Σ its share of each pixel × W_p).  It is drawn on the face holding
    its centre and on the faces across the edges it crosses, each part clipped to its
    own face."""
    if lz >= abs(lx) and lz >= abs(ly):
        face = 0
    elif abs(lx) >= abs(ly):
        face = 1 if lx > 0.0 else 2
    else:
        face = 3 if ly > 0.0 else 4
    weight, crossed = _splat_face(face, lx, ly, lz, solid_angle, box, above, res, face_offset, pixel_weight,
                                  clamped, layer, taken)
    if crossed == 0:
        return weight
    # Neighbours across the edges a > 1, a < −1, b > 1 (and b < −1 on the top face).
    for bit in range(4):
        if not (crossed >> bit) & 1:
            continue
        other = _NEIGHBOUR[face, bit]
        if other < 0:
            continue
        w, _ = _splat_face(other, lx, ly, lz, solid_angle, box, above, res, face_offset, pixel_weight, clamped,
                           layer, taken)
        weight += w
    return weight


@njit(inline="always")
def _clip_plane(src, n, nx, ny, nz, dst):
    """Clip polygon src[:n] (local 3D) to the half-space (nx, ny, nz) · v ≥ 0 into dst."""
    m = 0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        di = nx * src[i, 0] + ny * src[i, 1] + nz * src[i, 2]
        dj = nx * src[j, 0] + ny * src[j, 1] + nz * src[j, 2]
        if di >= 0.0:
            dst[m, 0], dst[m, 1], dst[m, 2] = src[i, 0], src[i, 1], src[i, 2]
            m += 1
        if (di >= 0.0) != (dj >= 0.0):
            t = di / (di - dj)
            dst[m, 0] = src[i, 0] + t * (src[j, 0] - src[i, 0])
            dst[m, 1] = src[i, 1] + t * (src[j, 1] - src[i, 1])
            dst[m, 2] = src[i, 2] + t * (src[j, 2] - src[i, 2])
            m += 1
    return m


@njit(inline="always")
def _clip_axis(sa, sb, n, axis, value, keep_above, da, db):
    """Clip 2D polygon (sa, sb)[:n] to coordinate `axis` (0: a, 1: b) ≥ value (keep_above)
    or ≤ value, into (da, db)."""
    m = 0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        vi = (sa[i] if axis == 0 else sb[i]) - value
        vj = (sa[j] if axis == 0 else sb[j]) - value
        if not keep_above:
            vi, vj = -vi, -vj
        if vi >= 0.0:
            da[m], db[m] = sa[i], sb[i]
            m += 1
        if (vi >= 0.0) != (vj >= 0.0):
            t = vi / (vi - vj)
            da[m] = sa[i] + t * (sa[j] - sa[i])
            db[m] = sb[i] + t * (sb[j] - sb[i])
            m += 1
    return m


@njit(inline="always")
def _area2(sa, sb, n):
    s = 0.0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        s += sa[i] * sb[j] - sa[j] * sb[i]
    return abs(0.5 * s)


@njit(inline="always")
def _face_of(x, y, z):
    """The hemicube face whose pyramid holds local direction (x, y, z), or −1 (below the
    horizon)."""
    if z >= abs(x) and z >= abs(y):
        return 0
    if z < 0.0:
        return -1
    if abs(x) >= abs(y):
        return 1 if x > 0.0 else 2
    return 3 if y > 0.0 else 4


@njit(cache=True, nogil=True)
def _splat_polygon(local, n, res, face_offset, pixel_weight, clamped, taken, poly0, poly1, pa, pb, qa, qb, ra, rb,
                   sa, sb):
    """Draw the exact polygon local[:n] (receiver-local 3D corners); returns the weight it
    takes.  A polygon whose corners all lie in one face's pyramid lies wholly in it
    (pyramids are convex) and is projected as it is; others are clipped to each face."""
    weight = 0.0
    first = _face_of(local[0, 0], local[0, 1], local[0, 2])
    single = first >= 0
    for k in range(1, n):
        if _face_of(local[k, 0], local[k, 1], local[k, 2]) != first:
            single = False
            break
    for face in range(5):
        if single and face != first:
            continue
        if face == 0:
            mx, my, mz, tx, ty, tz, sx, sy, sz = 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0
        elif face == 1:
            mx, my, mz, tx, ty, tz, sx, sy, sz = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
        elif face == 2:
            mx, my, mz, tx, ty, tz, sx, sy, sz = -1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0
        elif face == 3:
            mx, my, mz, tx, ty, tz, sx, sy, sz = 0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0
        else:
            mx, my, mz, tx, ty, tz, sx, sy, sz = 0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0
        if single:
            m = n
            for k in range(n):
                poly1[k, 0], poly1[k, 1], poly1[k, 2] = local[k, 0], local[k, 1], local[k, 2]
        else:
            # The face's pyramid: |a| ≤ 1, b ≤ 1, and b ≥ −1 (top) or b ≥ 0 (sides).
            m = _clip_plane(local, n, mx - tx, my - ty, mz - tz, poly0)
            m = _clip_plane(poly0, m, mx + tx, my + ty, mz + tz, poly1)
            m = _clip_plane(poly1, m, mx - sx, my - sy, mz - sz, poly0)
            if face == 0:
                m = _clip_plane(poly0, m, mx + sx, my + sy, mz + sz, poly1)
            else:
                m = _clip_plane(poly0, m, sx, sy, sz, poly1)
            if m < 3:
                continue
        ok = True
        for k in range(m):
            dm = mx * poly1[k, 0] + my * poly1[k, 1] + mz * poly1[k, 2]
            if dm <= 1e-12:
                ok = False
                break
            pa[k] = (tx * poly1[k, 0] + ty * poly1[k, 1] + tz * poly1[k, 2]) / dm
            pb[k] = (sx * poly1[k, 0] + sy * poly1[k, 1] + sz * poly1[k, 2]) / dm
        if ok:
            weight += _cover_pixels(face, pa, pb, m, res, face_offset, pixel_weight, clamped, taken, qa, qb, ra, rb,
                                    sa, sb)
    return weight


@njit(inline="always")
def _cover_pixels(face, pa, pb, m, res, face_offset, pixel_weight, clamped, taken, qa, qb, ra, rb, sa, sb):
    """Deposit a convex polygon (pa, pb)[:m] in face coordinates on the face's pixels with
    its exact covered fraction of each; returns the weight taken."""
    pixel = 2.0 / res
    inv_pixel_area = 1.0 / (pixel * pixel)
    lo_a, hi_a, lo_b, hi_b = 1e30, -1e30, 1e30, -1e30
    for k in range(m):
        lo_a, hi_a = min(lo_a, pa[k]), max(hi_a, pa[k])
        lo_b, hi_b = min(lo_b, pb[k]), max(hi_b, pb[k])
    b_lo = -1.0 if face == 0 else 0.0
    rows = res if face == 0 else res // 2
    i0 = max(min(int((lo_a + 1.0) / pixel), res - 1), 0)
    i1 = max(min(int((hi_a + 1.0) / pixel), res - 1), 0)
    j0 = max(min(int((lo_b - b_lo) / pixel), rows - 1), 0)
    j1 = max(min(int((hi_b - b_lo) / pixel), rows - 1), 0)
    base = face_offset[face]
    if i0 == i1 and j0 == j1:
        # Within one pixel (clamped to the face): its whole area.
        p = base + j0 * res + i0
        area, ca, cb = _area_centroid(pa, pb, m)
        f = area * inv_pixel_area
        share = _deposit_exact(p, f, clamped, taken)
        return share * _partial_weight(face, area, ca, cb, f, pixel_weight[p])
    weight = 0.0
    for i in range(i0, i1 + 1):
        x0 = -1.0 + i * pixel
        x1 = x0 + pixel
        c = _clip_axis(pa, pb, m, 0, x0, True, qa, qb)
        c = _clip_axis(qa, qb, c, 0, x1, False, ra, rb)
        if c < 3:
            continue
        # The column's strip of the polygon: its rows, and the rows it covers wholly.  A
        # convex polygon's lower edge is convex and its upper one concave along the strip,
        # so their extremes over it are at its two sides.
        strip_lo, strip_hi = 1e30, -1e30
        for k in range(c):
            strip_lo, strip_hi = min(strip_lo, rb[k]), max(strip_hi, rb[k])
        ja = max(min(int((strip_lo - b_lo) / pixel), rows - 1), j0)
        jb = min(max(min(int((strip_hi - b_lo) / pixel), rows - 1), 0), j1)
        full_lo, full_hi = 1e30, -1e30
        if lo_a <= x0 and hi_a >= x1:
            l0, h0 = _span_at(pa, pb, m, x0)
            l1, h1 = _span_at(pa, pb, m, x1)
            full_lo, full_hi = max(l0, l1), min(h0, h1)
        for j in range(ja, jb + 1):
            p = base + j * res + i
            if taken[p] >= 1.0:
                # Nothing is left of the pixel (what is drawn later adds nothing there).
                clamped[p] = True
                continue
            y0 = b_lo + j * pixel
            if y0 >= full_lo and y0 + pixel <= full_hi:
                weight += _deposit_exact(p, 1.0, clamped, taken) * pixel_weight[p]
                continue
            d = _clip_axis(ra, rb, c, 1, y0, True, qa, qb)
            d = _clip_axis(qa, qb, d, 1, y0 + pixel, False, sa, sb)
            if d < 3:
                continue
            area, ca, cb = _area_centroid(sa, sb, d)
            f = area * inv_pixel_area
            share = _deposit_exact(p, f, clamped, taken)
            weight += share * _partial_weight(face, area, ca, cb, f, pixel_weight[p])
    return weight


@njit(inline="always")
def _span_at(pa, pb, m, x):
    """(lowest, highest) b where the vertical line a = x meets convex polygon (pa, pb)[:m]
    ((1e30, −1e30) when it misses it)."""
    lo, hi = 1e30, -1e30
    for k in range(m):
        kk = k + 1 if k + 1 < m else 0
        a0, a1 = pa[k], pa[kk]
        if (a0 - x) * (a1 - x) > 0.0:
            continue
        if a0 == a1:
            lo, hi = min(lo, pb[k], pb[kk]), max(hi, pb[k], pb[kk])
            continue
        y = pb[k] + (x - a0) / (a1 - a0) * (pb[kk] - pb[k])
        lo, hi = min(lo, y), max(hi, y)
    return lo, hi


@njit(inline="always")
def _area_centroid(sa, sb, n):
    """Area and centroid of a convex polygon (sa, sb)[:n]."""
    s, cx, cy = 0.0, 0.0, 0.0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        cross = sa[i] * sb[j] - sa[j] * sb[i]
        s += cross
        cx += (sa[i] + sa[j]) * cross
        cy += (sb[i] + sb[j]) * cross
    if abs(s) <= 1e-300:
        return 0.0, sa[0], sb[0]
    return abs(0.5 * s), cx / (3.0 * s), cy / (3.0 * s)


@njit(inline="always")
def _partial_weight(face, area, ca, cb, fraction, full_weight):
    """Weight per unit of pixel coverage for the part of a pixel an exact polygon covers:
    the cos-weighted solid angle at that part's centroid (cos θ dω = da db / q² on the top
    face, b da db / q² on the sides, q = 1 + a² + b²), where the pixel's mean would favour
    the part of a rim pixel the polygon does not reach."""
    if fraction >= 1.0 - 1e-9 or fraction <= 0.0:
        return full_weight
    q = 1.0 + ca * ca + cb * cb
    density = (1.0 if face == 0 else max(cb, 0.0)) / (q * q)
    return density * area / fraction


@njit(inline="always")
def _node_area(mode, coeffs, node, area, wx, wy, wz, skip):
    """Projected area of a node toward unit direction w (from the node to the viewer),
    without the bins whose bits are set in `skip` ('bins' mode: those drawn as polygons)."""
    if mode == MODE_BINS:
        s = 0.0
        for b in range(6):
            if (skip >> b) & 1:
                continue
            d = coeffs[node, 3 * b] * wx + coeffs[node, 3 * b + 1] * wy + coeffs[node, 3 * b + 2] * wz
            if d > 0.0:
                s += d
        return s
    if mode == MODE_MEAN:
        nx, ny, nz = coeffs[node, 0], coeffs[node, 1], coeffs[node, 2]
        length = math.sqrt(nx * nx + ny * ny + nz * nz)
        total = area[node]
        if total <= 0.0:
            return 0.0
        t = length / total
        disk = 0.0
        if t > MEAN_NORMAL_FLOOR:
            disk = max(0.0, (nx * wx + ny * wy + nz * wz) / length) * total
        # Σ a n near zero (thin two-sided sheets, closed boxes): the mean projected area.
        blend = min(max((t - MEAN_NORMAL_FLOOR) / (1.0 - MEAN_NORMAL_FLOOR), 0.0), 1.0)
        return blend * disk + (1.0 - blend) * 0.25 * total
    x, y, z = wx, wy, wz
    s = coeffs[node, 0] * 0.282095
    s += 0.488603 * (coeffs[node, 1] * y + coeffs[node, 2] * z + coeffs[node, 3] * x)
    s += 1.092548 * (coeffs[node, 4] * x * y + coeffs[node, 5] * y * z + coeffs[node, 7] * x * z)
    s += 0.315392 * coeffs[node, 6] * (3.0 * z * z - 1.0) + 0.546274 * coeffs[node, 8] * (x * x - y * y)
    return max(s, 0.0)


@njit(inline="always")
def _node_radiance(mode, coeffs, colours, node, area, wx, wy, wz, skip):
    """RGB radiance a node sends toward unit w (from the node to the viewer), without the
    bins in `skip` (as _node_area)."""
    if mode == MODE_MEAN:
        return colours[node, 0, 0], colours[node, 0, 1], colours[node, 0, 2]
    if mode == MODE_BINS:
        r, g, b, total = 0.0, 0.0, 0.0, 0.0
        for k in range(6):
            if (skip >> k) & 1:
                continue
            d = coeffs[node, 3 * k] * wx + coeffs[node, 3 * k + 1] * wy + coeffs[node, 3 * k + 2] * wz
            if d > 0.0:
                r += d * colours[node, k, 0]
                g += d * colours[node, k, 1]
                b += d * colours[node, k, 2]
                total += d
        if total <= 0.0:
            return 0.0, 0.0, 0.0
        return r / total, g / total, b / total
    a = _node_area(mode, coeffs, node, area, wx, wy, wz, 0)
    if a <= 1e-30:
        return 0.0, 0.0, 0.0
    y0, y1, y2, y3 = 0.282095, 0.488603 * wy, 0.488603 * wz, 0.488603 * wx
    y4, y5, y7 = 1.092548 * wx * wy, 1.092548 * wy * wz, 1.092548 * wx * wz
    y6, y8 = 0.315392 * (3.0 * wz * wz - 1.0), 0.546274 * (wx * wx - wy * wy)
    out = np.empty(3)
    for ch in range(3):
        c = colours
        p = (c[node, 0, ch] * y0 + c[node, 1, ch] * y1 + c[node, 2, ch] * y2 + c[node, 3, ch] * y3
             + c[node, 4, ch] * y4 + c[node, 5, ch] * y5 + c[node, 6, ch] * y6 + c[node, 7, ch] * y7
             + c[node, 8, ch] * y8)
        out[ch] = max(p, 0.0) / a
    return out[0], out[1], out[2]


# --------------------------------------------------------------------------- the kernel

# What a cut element is: a node's curved bins as one square, a node's flat bin as its
# polygon, a surfel as a square, a surfel as its exact polygon.
KIND_NODE_SQUARE, KIND_NODE_POLYGON, KIND_SURFEL_SQUARE, KIND_SURFEL_POLYGON = 0, 1, 2, 3
# Element ids in records index a per-bounce radiance table (radiance_table): 6 · node +
# bin for a node's flat bin, 6 · nodes + surfel for a surfel; ids from 6 · nodes + surfels
# on are a node's square (node = id − 6 · nodes − surfels), whose radiance depends on the
# direction it is seen from.
NODE_SLOTS = 6


@njit(cache=True, nogil=True)
def render_range(start, stop, rec_pos, rec_normal, rec_geometric, tree_nodes, tree_surfels, tree_polygons, mode,
                 res, face_offset, pixel_direction, pixel_weight, max_solid_angle, near_solid_angle, near_radii,
                 ao_distance, colours, surfel_radiance, world_radiance, world_size, record, out_light, out_world,
                 out_covered):
    """Render receivers [start, stop) (see the module doc).

    rec_pos, rec_normal, rec_geometric: (k, 3) float32 receiver points, shading and
    geometric normals.  tree_nodes, tree_surfels, tree_polygons: the tuples of
    core.pbgi_tree.SurfelTree arrays that kernel_arrays() gives; mode its cluster mode.
    Buffer: res, face_offset, pixel_direction, pixel_weight (MicroBuffer).
    ao_distance: AO mode when finite (only elements nearer than it are drawn, nothing is
    shaded); np.inf renders everything.
    colours (m, C, 3) float32 node radiance (core.pbgi_tree.node_radiance) and
    surfel_radiance (n, 3) float32 in tree order, or empty arrays: no shading.
    world_radiance (6·world_size², 3) float32 (world_table), or empty: black world.
    record: keep what each receiver saw.
    Outputs for rows [start, stop): out_light (k, 3) float64 Σ w L, out_world (k, 3)
    float64 the world's E through uncovered pixels, out_covered (k,) float64 the
    cos-weighted solid angle covered (Σ w, and the blocked directions).
    Returns (counts (stop − start,) int64, ids (e,) int32, weights (e,) float32): per
    receiver in order, the elements it saw (see NODE_SLOTS) with weight > 0; empty
    unless record.
    """
    stack = np.empty(4096, np.int64)
    cut_i = np.empty((1024, 3), np.int64)  # kind, index, id
    cut_f = np.empty((1024, 6))  # depth, direction (3, local), solid angle, above (0/1)
    order = np.empty(1024, np.int64)
    spare = np.empty(1024, np.int64)
    keys = np.empty(1024, np.int64)
    rec_ids = np.empty(1 << 16 if record else 0, np.int32)
    rec_w = np.empty(1 << 16 if record else 0, np.float32)
    counts = np.zeros(stop - start, np.int64)
    r, filled = start, 0
    while True:
        r, filled, grow = _render_receivers(
            r, start, stop, filled, rec_pos, rec_normal, rec_geometric, tree_nodes, tree_surfels, tree_polygons, mode,
            res, face_offset, pixel_direction, pixel_weight, max_solid_angle, near_solid_angle, near_radii,
            ao_distance, colours, surfel_radiance, world_radiance, world_size, record, out_light, out_world,
            out_covered, stack, cut_i, cut_f, order, spare, keys, counts, rec_ids, rec_w)
        if grow == GROW_NONE:
            break
        if grow == GROW_CUT:
            cap = 2 * cut_i.shape[0]
            cut_i = np.empty((cap, 3), np.int64)
            cut_f = np.empty((cap, 6))
            order = np.empty(cap, np.int64)
            spare = np.empty(cap, np.int64)
            keys = np.empty(cap, np.int64)
        elif grow == GROW_STACK:
            stack = np.empty(2 * stack.shape[0], np.int64)
        else:
            size = 2 * rec_ids.shape[0]
            while size < filled + cut_i.shape[0]:
                size *= 2
            rec_ids = _grow_i32(rec_ids, size)
            rec_w = _grow_f32(rec_w, size)
    return counts, rec_ids[:filled].copy(), rec_w[:filled].copy()


@njit(cache=True, nogil=True)
def _render_receivers(first, start, stop, filled, rec_pos, rec_normal, rec_geometric, tree_nodes, tree_surfels,
                      tree_polygons, mode, res, face_offset, pixel_direction, pixel_weight, max_solid_angle,
                      near_solid_angle, near_radii, ao_distance, colours, surfel_radiance, world_radiance, world_size,
                      record, out_light, out_world, out_covered, stack, cut_i, cut_f, order, spare, keys, counts,
                      rec_ids, rec_w):
    """render_range's receivers [first, stop) of its range [start, stop), with its scratch
    arrays (the cut's stack, cut_i, cut_f, order, spare, keys) and its record (counts per
    receiver of the range, rec_ids / rec_w filled up to `filled`).

    Returns (r, filled, grow): where it stopped and what must grow before it goes on from
    r (GROW_NONE once r == stop).  No array is reassigned here, so none is growing inside
    the receiver loop: numba counts references (atomic updates) at every use of an array
    variable that a loop may reassign, and those uses are per pixel and per element.
    """
    (first_child, child_count, node_start, node_count, centroid, radius, node_area, coeffs, box_lo, box_hi,
     flat_bins) = tree_nodes
    s_pos, s_normal, s_area, s_radius, poly_offsets, poly_vertices = tree_surfels
    node_polygons, polygon_bin, corner_offsets, corners = tree_polygons
    m_nodes = first_child.shape[0]
    square_base = NODE_SLOTS * m_nodes + s_pos.shape[0]
    pixels = pixel_weight.shape[0]
    clamped = np.zeros(pixels, np.bool_)
    taken = np.zeros(pixels)
    layer = np.zeros((pixels, 6))
    element_box = np.empty(6)
    cap = cut_i.shape[0]
    bucket_count = np.zeros(SORT_RADIX + 1, np.int64)
    local = np.empty((16, 3))
    poly0 = np.empty((32, 3))
    poly1 = np.empty((32, 3))
    pa = np.empty(32)
    pb = np.empty(32)
    qa = np.empty(32)
    qb = np.empty(32)
    ra = np.empty(32)
    rb = np.empty(32)
    sa = np.empty(32)
    sb = np.empty(32)
    shade = colours.shape[0] > 0
    has_world = world_radiance.shape[0] > 0
    ao = ao_distance < np.inf
    for r in range(first, stop):
        px, py, pz = np.float64(rec_pos[r, 0]), np.float64(rec_pos[r, 1]), np.float64(rec_pos[r, 2])
        nx, ny, nz = np.float64(rec_normal[r, 0]), np.float64(rec_normal[r, 1]), np.float64(rec_normal[r, 2])
        (tx, ty, tz), (bx, by, bz) = _frame(nx, ny, nz)
        # How far off its own surfel's plane rounding can put the receiver (float32 points).
        plane_slack = PLANE_SLACK_ULPS * 2.0 ** -23 * max(abs(px), abs(py), abs(pz), 1.0 / 32.0)
        clamped[:] = False
        taken[:] = 0.0
        blocked = 0.0
        # Directions below the geometric plane of a tilted shading normal are blocked.
        gx, gy, gz = rec_geometric[r, 0], rec_geometric[r, 1], rec_geometric[r, 2]
        if nx * gx + ny * gy + nz * gz < FLAT_COSINE:
            for p in range(pixels):
                dx, dy, dz = pixel_direction[p, 0], pixel_direction[p, 1], pixel_direction[p, 2]
                wx = tx * dx + bx * dy + nx * dz
                wy = ty * dx + by * dy + ny * dz
                wz = tz * dx + bz * dy + nz * dz
                if wx * gx + wy * gy + wz * gz <= 0.0:
                    clamped[p] = True
                    taken[p] = 1.0
                    blocked += pixel_weight[p]
        # 1. The cut.
        cut = 0
        stack[0] = 0
        top = 1 if m_nodes > 0 else 0
        while top > 0:
            top -= 1
            node = stack[top]
            cx = centroid[node, 0] - px
            cy = centroid[node, 1] - py
            cz = centroid[node, 2] - pz
            rad = np.float64(radius[node])
            height = cx * nx + cy * ny + cz * nz
            if height < -rad:
                continue
            dist2 = cx * cx + cy * cy + cz * cz
            if ao and dist2 > (ao_distance + rad) * (ao_distance + rad):
                continue
            whole = (dist2 > OPEN_NODE_RADII * OPEN_NODE_RADII * rad * rad
                     and math.pi * rad * rad < max_solid_angle * dist2)
            if whole and ao and (rad >= ao_distance or dist2 > (ao_distance - rad) * (ao_distance - rad)):
                whole = False  # straddles the AO distance: resolve its surfels
            if whole:
                dist = math.sqrt(dist2)
                inv = 1.0 / dist
                wx, wy, wz = -cx * inv, -cy * inv, -cz * inv
                lx = (cx * tx + cy * ty + cz * tz) * inv
                ly = (cx * bx + cy * by + cz * bz) * inv
                lz = height * inv
                if cut + 7 > cap:
                    return r, filled, GROW_CUT
                for q in range(node_polygons[node], node_polygons[node + 1]):
                    c0 = corner_offsets[q]
                    b = polygon_bin[q]
                    facing = (coeffs[node, 3 * b] * (px - corners[c0, 0]) + coeffs[node, 3 * b + 1] * (py - corners[c0, 1])
                              + coeffs[node, 3 * b + 2] * (pz - corners[c0, 2]))
                    if facing <= plane_slack * node_area[node]:
                        continue
                    cut_i[cut, 0], cut_i[cut, 1], cut_i[cut, 2] = KIND_NODE_POLYGON, q, NODE_SLOTS * node + b
                    cut_f[cut, 0] = dist
                    cut += 1
                mask = flat_bins[node]
                solid = _node_area(mode, coeffs, node, node_area, wx, wy, wz, mask) / dist2
                if solid > 0.0:
                    # The lowest corner of the node's box above the receiver's plane.
                    low = 0.0
                    for q in range(3):
                        n_q = nx if q == 0 else (ny if q == 1 else nz)
                        p_q = px if q == 0 else (py if q == 1 else pz)
                        low += (0.5 * (box_lo[node, q] + box_hi[node, q]) - p_q) * n_q
                        low -= 0.5 * (box_hi[node, q] - box_lo[node, q]) * abs(n_q)
                    cut_i[cut, 0], cut_i[cut, 1], cut_i[cut, 2] = KIND_NODE_SQUARE, node, square_base + node
                    cut_f[cut, 0], cut_f[cut, 1], cut_f[cut, 2], cut_f[cut, 3] = dist, lx, ly, lz
                    cut_f[cut, 4] = solid
                    cut_f[cut, 5] = 1.0 if low >= -plane_slack else 0.0
                    cut += 1
                continue
            if first_child[node] >= 0:
                if top + child_count[node] > stack.shape[0]:
                    return r, filled, GROW_STACK
                for c in range(first_child[node], first_child[node] + child_count[node]):
                    stack[top] = c
                    top += 1
                continue
            for i in range(node_start[node], node_start[node] + node_count[node]):
                vx = s_pos[i, 0] - px
                vy = s_pos[i, 1] - py
                vz = s_pos[i, 2] - pz
                d2 = vx * vx + vy * vy + vz * vz
                d = math.sqrt(d2)
                if d <= 0.0:
                    continue
                facing = -(s_normal[i, 0] * vx + s_normal[i, 1] * vy + s_normal[i, 2] * vz)
                sr = np.float64(s_radius[i])
                if facing <= EDGE_ON_SINE * max(d, sr) + plane_slack:
                    continue
                h = vx * nx + vy * ny + vz * nz
                if h < -sr:
                    continue
                if ao and d > ao_distance:
                    continue
                solid = s_area[i] * facing / (d2 * d)
                near = solid > near_solid_angle or d < near_radii * sr
                if cut + 1 > cap:
                    return r, filled, GROW_CUT
                inv = 1.0 / d
                cut_i[cut, 1], cut_i[cut, 2] = i, NODE_SLOTS * m_nodes + i
                cut_f[cut, 0] = d
                if near:
                    cut_i[cut, 0] = KIND_SURFEL_POLYGON
                else:
                    above = h >= sr
                    if not above:
                        low = np.inf
                        for q in range(poly_offsets[i], poly_offsets[i + 1]):
                            low = min(low, (poly_vertices[q, 0] - px) * nx + (poly_vertices[q, 1] - py) * ny
                                      + (poly_vertices[q, 2] - pz) * nz)
                        above = low >= -plane_slack
                    cut_i[cut, 0] = KIND_SURFEL_SQUARE
                    cut_f[cut, 1] = (vx * tx + vy * ty + vz * tz) * inv
                    cut_f[cut, 2] = (vx * bx + vy * by + vz * bz) * inv
                    cut_f[cut, 3] = h * inv
                    cut_f[cut, 4] = solid
                    cut_f[cut, 5] = 1.0 if above else 0.0
                cut += 1
        if record and filled + cut > rec_ids.shape[0]:
            return r, filled, GROW_RECORD  # every element of the cut may be seen
        # 2. Front to back.
        _depth_order(cut_f, cut, bucket_count, order, keys, spare)
        light_r, light_g, light_b = 0.0, 0.0, 0.0
        saw = 0
        seen = 0.0
        for e in range(cut):
            k = order[e]
            kind, index, element = cut_i[k, 0], cut_i[k, 1], cut_i[k, 2]
            if kind == KIND_NODE_SQUARE or kind == KIND_SURFEL_SQUARE:
                if kind == KIND_NODE_SQUARE:
                    for q in range(3):
                        element_box[q] = box_lo[index, q]
                        element_box[q + 3] = box_hi[index, q]
                else:
                    for q in range(3):
                        element_box[q] = s_pos[index, q] - s_radius[index]
                        element_box[q + 3] = s_pos[index, q] + s_radius[index]
                w = _splat_square(cut_f[k, 1], cut_f[k, 2], cut_f[k, 3], cut_f[k, 4], element_box, cut_f[k, 5] > 0.5,
                                  res, face_offset, pixel_weight, clamped, layer, taken)
            else:
                if kind == KIND_NODE_POLYGON:
                    q0, q1 = corner_offsets[index], corner_offsets[index + 1]
                    for q in range(q0, q1):
                        vx, vy, vz = corners[q, 0] - px, corners[q, 1] - py, corners[q, 2] - pz
                        local[q - q0, 0] = vx * tx + vy * ty + vz * tz
                        local[q - q0, 1] = vx * bx + vy * by + vz * bz
                        local[q - q0, 2] = vx * nx + vy * ny + vz * nz
                else:
                    q0, q1 = poly_offsets[index], poly_offsets[index + 1]
                    for q in range(q0, q1):
                        vx, vy, vz = poly_vertices[q, 0] - px, poly_vertices[q, 1] - py, poly_vertices[q, 2] - pz
                        local[q - q0, 0] = vx * tx + vy * ty + vz * tz
                        local[q - q0, 1] = vx * bx + vy * by + vz * bz
                        local[q - q0, 2] = vx * nx + vy * ny + vz * nz
                w = _splat_polygon(local, q1 - q0, res, face_offset, pixel_weight, clamped, taken, poly0, poly1, pa, pb,
                                   qa, qb, ra, rb, sa, sb)
            if w <= 0.0:
                continue
            seen += w
            if shade:
                cr, cg, cb = _element_radiance(element, m_nodes, mode, coeffs, colours, node_area, flat_bins,
                                               surfel_radiance, centroid, px, py, pz)
                light_r += w * cr
                light_g += w * cg
                light_b += w * cb
            if record:
                rec_ids[filled] = element
                rec_w[filled] = w
                filled += 1
                saw += 1
        counts[r - start] = saw
        # What the elements took (weighted as they were drawn) and the blocked directions.
        covered = seen + blocked
        open_sum = 0.0
        for p in range(pixels):
            open_sum += max(0.0, 1.0 - taken[p]) * pixel_weight[p]
        wr, wg, wb = 0.0, 0.0, 0.0
        if has_world and open_sum > 0.0:
            # Pixels short of a layer's coverage and pixels over it balance out within a
            # surface; the world gets what the whole hemicube leaves open.
            scale = max(0.0, math.pi - covered) / open_sum
            for p in range(pixels):
                if taken[p] < 1.0:
                    dx, dy, dz = pixel_direction[p, 0], pixel_direction[p, 1], pixel_direction[p, 2]
                    wx = tx * dx + bx * dy + nx * dz
                    wy = ty * dx + by * dy + ny * dz
                    wz = tz * dx + bz * dy + nz * dz
                    t = _world_texel(wx, wy, wz, world_size)
                    open_weight = scale * (1.0 - taken[p]) * pixel_weight[p]
                    wr += open_weight * world_radiance[t, 0]
                    wg += open_weight * world_radiance[t, 1]
                    wb += open_weight * world_radiance[t, 2]
        out_covered[r] = covered
        out_light[r, 0], out_light[r, 1], out_light[r, 2] = light_r, light_g, light_b
        out_world[r, 0], out_world[r, 1], out_world[r, 2] = wr, wg, wb
    return stop, filled, GROW_NONE


@njit(inline="always")
def _element_radiance(element, m_nodes, mode, coeffs, colours, node_area, flat_bins, surfel_radiance, centroid, px,
                      py, pz):
    """RGB radiance of a recorded element (see NODE_SLOTS) toward the receiver at p."""
    n_surfels = surfel_radiance.shape[0]
    if element < NODE_SLOTS * m_nodes:
        node = element // NODE_SLOTS
        slot = element - NODE_SLOTS * node
        return colours[node, slot, 0], colours[node, slot, 1], colours[node, slot, 2]
    if element < NODE_SLOTS * m_nodes + n_surfels:
        i = element - NODE_SLOTS * m_nodes
        return surfel_radiance[i, 0], surfel_radiance[i, 1], surfel_radiance[i, 2]
    return _square_radiance(element - NODE_SLOTS * m_nodes - n_surfels, mode, coeffs, colours, node_area, flat_bins,
                            centroid, px, py, pz)


@njit(inline="always")
def _square_radiance(node, mode, coeffs, colours, node_area, flat_bins, centroid, px, py, pz):
    """Radiance of a node's square (its curved bins) toward the receiver at p."""
    ux = px - centroid[node, 0]
    uy = py - centroid[node, 1]
    uz = pz - centroid[node, 2]
    inv = 1.0 / math.sqrt(ux * ux + uy * uy + uz * uz)
    return _node_radiance(mode, coeffs, colours, node, node_area, ux * inv, uy * inv, uz * inv, flat_bins[node])


def radiance_table(colours, surfel_radiance):
    """(6 · nodes + surfels, 3) float32: the radiance of every recorded element but the
    squares, for reread_range (colours of flat bins, then surfels)."""
    nodes = colours.shape[0]
    flat = np.zeros((nodes, NODE_SLOTS, 3), np.float32)
    slots = min(NODE_SLOTS, colours.shape[1])
    flat[:, :slots] = colours[:, :slots]
    return np.concatenate([flat.reshape(-1, 3), np.asarray(surfel_radiance, np.float32)])


@njit(inline="always")
def _depth_order(cut_f, n, count, order, keys, spare):
    """order[:n] = indices of the elements nearest first (depth cut_f[:n, 0]): each takes
    one of SORT_BUCKETS buckets of log depth over this range, and a stable radix sort on
    those (two digits of SORT_RADIX) orders them; ties keep traversal order, so it is
    deterministic.  Linear in n, and with few buckets per digit cheap for small cuts."""
    if n == 0:
        return
    lo, hi = 1e300, -1e300
    for i in range(n):
        v = math.log(max(cut_f[i, 0], 1e-30))
        lo = min(lo, v)
        hi = max(hi, v)
    scale = (SORT_BUCKETS - 1) / (hi - lo) if hi > lo else 0.0
    for i in range(n):
        keys[i] = int((math.log(max(cut_f[i, 0], 1e-30)) - lo) * scale)
        order[i] = i
    _radix_pass(keys, order, spare, n, count, 0)
    _radix_pass(keys, spare, order, n, count, 1)


@njit(inline="always")
def _radix_pass(keys, src, dst, n, count, digit):
    """Stable counting sort of src[:n] (element indices) by digit `digit` (SORT_RADIX
    wide) of keys[element], into dst."""
    shift = SORT_RADIX_BITS * digit
    mask = SORT_RADIX - 1
    count[:] = 0
    for i in range(n):
        count[((keys[src[i]] >> shift) & mask) + 1] += 1
    for k in range(SORT_RADIX):
        count[k + 1] += count[k]
    for i in range(n):
        k = (keys[src[i]] >> shift) & mask
        dst[count[k]] = src[i]
        count[k] += 1


@njit(inline="always")
def _world_texel(x, y, z, size):
    """Texel of world_table's cube map holding direction (x, y, z)."""
    ax, ay, az = abs(x), abs(y), abs(z)
    if ax >= ay and ax >= az:
        face, major, u, v = (0 if x >= 0.0 else 1), ax, y, z
    elif ay >= az:
        face, major, u, v = (2 if y >= 0.0 else 3), ay, z, x
    else:
        face, major, u, v = (4 if z >= 0.0 else 5), az, x, y
    i = min(int((u / major + 1.0) * 0.5 * size), size - 1)
    j = min(int((v / major + 1.0) * 0.5 * size), size - 1)
    return face * size * size + i * size + j


@njit(cache=True)
def _grow_i32(a, size):
    out = np.empty(size, np.int32)
    out[:a.shape[0]] = a
    return out


@njit(cache=True)
def _grow_f32(a, size):
    out = np.empty(size, np.float32)
    out[:a.shape[0]] = a
    return out


@njit(cache=True, nogil=True)
def reread_range(start, stop, offsets, ids, weights, rec_pos, tree_nodes, mode, colours, table, out_light):
    """E = Σ w L per receiver [start, stop) from recorded elements (offsets (k + 1,) int64
    into ids (e,) int32 / weights (e,) float32), with this bounce's radiance table
    (radiance_table) and node colours (for squares): out_light (k, 3) float64."""
    (first_child, child_count, node_start, node_count, centroid, radius, node_area, coeffs, box_lo, box_hi,
     flat_bins) = tree_nodes
    rows = table.shape[0]
    for r in range(start, stop):
        lr, lg, lb = 0.0, 0.0, 0.0
        px, py, pz = np.float64(rec_pos[r, 0]), np.float64(rec_pos[r, 1]), np.float64(rec_pos[r, 2])
        for e in range(offsets[r], offsets[r + 1]):
            w = np.float64(weights[e])
            element = ids[e]
            if element < rows:
                lr += w * table[element, 0]
                lg += w * table[element, 1]
                lb += w * table[element, 2]
            else:
                cr, cg, cb = _square_radiance(element - rows, mode, coeffs, colours, node_area, flat_bins, centroid,
                                              px, py, pz)
                lr += w * cr
                lg += w * cg
                lb += w * cb
        out_light[r, 0], out_light[r, 1], out_light[r, 2] = lr, lg, lb
