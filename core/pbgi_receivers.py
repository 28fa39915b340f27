"""Point-based GI, the receivers: where the micro-buffers are rendered, and how texels
read them.

A texel wholly inside its triangle is one receiver at its centre; one across its
triangle's edge or a contact outline averages points on a grid over its footprint's part
inside the triangle (`edge_points` per side), points touching another object counting as
0 and texels under an object getting 0, as the other estimators bake them.  Surfels that
own their light rows (occluders, back sides) are receivers at their centroids.

Adaptive lattice (`lattice_stride` S > 1): PBGI has no noise, and away from edges and
contacts indirect light changes smoothly over a few texels, so interior texels are first
rendered on the lattice of every S-th texel only.  Each finer lattice (S/2, …, 1) then
takes its texels' values by bilinear interpolation from the coarser one's where the
bracketing corners lie on the texel's plane at the expected distance and agree within
`lattice_tolerance` (relative luminance spread), and renders the others.  Decisions are
made once, on the first bounce's light; later bounces re-apply the same interpolation.
"""

import math
from dataclasses import dataclass

import numpy as np

from .contact import FREE, FULL, PARTIAL, points_in_contact

# Texels with less of their footprint free than this count as covered (core.pbgi).
MIN_FREE_SHARE = 0.25
# Contact probes per footprint side estimating a partly covered texel's free share.
CONTACT_SHARE_POINTS = 6
# Footprint points nearer than this (in texels) to their triangle's edge are not used.
EDGE_INSET = 0.01
# Lattice corners must share the texel's plane (normals to this cosine, offsets to this
# fraction of a texel) and lie within this factor of their expected distance.
LATTICE_COSINE = 0.9999
LATTICE_PLANE_TEXELS = 0.01
LATTICE_DISTANCE_SLACK = 1.25
# The spread test's floor, as E/π: below it differences are too dark to matter.
LATTICE_ABSOLUTE = 1e-4


@dataclass
class Receivers:
    """Points where PBGI is evaluated: positions, shading normals, geometric normals (r, 3)
    float32; row (r,) int64 the light row each serves and weight (r,) float32 its share of
    that row's value (a texel's footprint points share it)."""

    positions: np.ndarray
    normals: np.ndarray
    geometric: np.ndarray
    row: np.ndarray
    weight: np.ndarray

    @property
    def count(self) -> int:
        return len(self.positions)


def texel_receivers(surface, row_offset=0, contact_states=None, contact_probe=None, edge_points=2, texel_rows=None,
                    flat=None):
    """Receivers of a target's texels (core.texels.TexelSurface with k texels), serving
    rows row_offset + texel, and (k,) float32 each texel's free share of its footprint (1
    unless part of it touches another object).  texel_rows: (k,) bool, which texels get
    receivers at all (None: every one; the lattice defers the others).

    contact_states: (k,) int8 core.contact states (FREE / PARTIAL / FULL) or None (all
    free); contact_probe: the core.contact.ContactProbe that gave them (for the footprint
    points of PARTIAL texels).
    """
    k = len(surface.positions)
    states = np.full(k, FREE, np.int8) if contact_states is None else np.asarray(contact_states, np.int8)
    free_share = np.where(states == FULL, 0.0, 1.0).astype(np.float32)
    if surface.position_dx is None:
        grid = np.zeros(k, bool)
    else:
        inside = surface.footprint_inside if flat is None else np.asarray(flat, bool)
        grid = (~inside | (states == PARTIAL)) & (states != FULL)
    wanted = np.ones(k, bool) if texel_rows is None else np.asarray(texel_rows, bool)
    grid &= wanted
    single = np.flatnonzero(~grid & (states != FULL) & wanted)
    parts = [(surface.positions[single], surface.shading_normals[single], surface.geometric_normals[single],
              single, np.ones(len(single), np.float32))]
    rows = np.flatnonzero(grid)
    if len(rows):
        n = int(edge_points)
        half = 0.5 * float(surface.footprint_width)
        offsets = (np.arange(n) + 0.5) / n * (2.0 * half) - half
        sx, sy = np.meshgrid(offsets, offsets, indexing="ij")
        sx, sy = sx.reshape(-1), sy.reshape(-1)
        base, bdx, bdy = surface.barycentrics[rows], surface.bary_dx[rows], surface.bary_dy[rows]
        bary = base[:, None, :] + sx[None, :, None] * bdx[:, None, :] + sy[None, :, None] * bdy[:, None, :]
        # Points on the triangle's boundary (a room's corner line) would lie in the plane of
        # the face meeting it there, which they then could not see: only points at least
        # EDGE_INSET texels inside count (the footprint's inside part is open).
        gradient = np.sqrt(bdx ** 2 + bdy ** 2)[:, None, :]
        inside = np.all(bary >= EDGE_INSET * gradient, axis=2)
        # A footprint whose inside part holds no grid point (a sliver, a triangle's corner)
        # is represented by that part's centroid.
        lone = np.flatnonzero(~inside.any(axis=1))
        if len(lone):
            bary[lone, 0] = _inside_centroids(base[lone], bdx[lone], bdy[lone], half)
            inside[lone, 0] = True
        inside_count = inside.sum(axis=1)
        texel_of = np.repeat(np.arange(len(rows)), n * n).reshape(len(rows), n * n)
        b = np.clip(bary[inside], 0.0, None)
        b /= b.sum(axis=1, keepdims=True)
        owner = texel_of[inside]
        corners = surface.corners[rows].astype(np.float64)[owner]
        points = np.einsum("pc,pcj->pj", b, corners)
        weight = (1.0 / inside_count)[owner].astype(np.float32)
        normal = _interpolated_normals(surface.corner_normals[rows][owner], b, surface.geometric_normals[rows][owner])
        geometric = surface.geometric_normals[rows][owner]
        if contact_probe is not None:
            partial = states[rows][owner] == PARTIAL
            touching = np.zeros(len(owner), bool)
            if partial.any():
                touching[partial] = points_in_contact(contact_probe, points[partial].astype(np.float32),
                                                      geometric[partial])
            free = ~touching
            points, normal, geometric, owner, weight = (x[free] for x in (points, normal, geometric, owner, weight))
            partial_rows = rows[states[rows] == PARTIAL]
            free_share[partial_rows] = _free_shares(surface, partial_rows, contact_probe)
            # A texel across a contact outline bakes its free share × the light of its free
            # part, as brute force's footprint mean does: the share from the finer probe grid,
            # the light from the free grid points (their count alone would round the share
            # to quarters, and the surfels' light, divided by the probed share, would no
            # longer be the free part's).
            counts = np.bincount(owner, minlength=len(rows))
            partial = states[rows][owner] == PARTIAL
            weight = np.where(partial, free_share[rows][owner] / np.maximum(counts[owner], 1), weight)
            weight = weight.astype(np.float32)
        parts.append((points.astype(np.float32), normal, geometric, rows[owner], weight))
    positions, normals, geometric, row, weight = (np.concatenate([p[i] for p in parts]) for i in range(5))
    order = np.argsort(row, kind="stable")
    receivers = Receivers(positions[order].astype(np.float32), normals[order].astype(np.float32),
                          geometric[order].astype(np.float32), row[order].astype(np.int64) + int(row_offset),
                          weight[order].astype(np.float32))
    return receivers, free_share


def _free_shares(surface, rows, probe, n=CONTACT_SHARE_POINTS):
    """(g,) float32 share of each texel's footprint part inside its triangle (rows (g,))
    that touches no other object, from an n × n grid of contact probes."""
    half = 0.5 * float(surface.footprint_width)
    offsets = (np.arange(n) + 0.5) / n * (2.0 * half) - half
    sx, sy = (x.reshape(-1) for x in np.meshgrid(offsets, offsets, indexing="ij"))
    bary = (surface.barycentrics[rows][:, None, :] + sx[None, :, None] * surface.bary_dx[rows][:, None, :]
            + sy[None, :, None] * surface.bary_dy[rows][:, None, :])
    inside = np.all(bary >= 0.0, axis=2)
    owner = np.repeat(np.arange(len(rows)), n * n).reshape(len(rows), n * n)[inside]
    b = bary[inside]
    points = np.einsum("pc,pcj->pj", b, surface.corners[rows].astype(np.float64)[owner]).astype(np.float32)
    touching = points_in_contact(probe, points, surface.geometric_normals[rows][owner])
    total = np.bincount(owner, minlength=len(rows))
    free = np.bincount(owner, weights=~touching, minlength=len(rows))
    share = np.where(total > 0, free / np.maximum(total, 1), 0.0)
    return share.astype(np.float32)


def _inside_centroids(base, bdx, bdy, h):
    """(g, 3) barycentrics of the centroid of each footprint's part inside its triangle:
    the square of half side h texels about the texel's point (base (g, 3), per-texel steps
    bdx, bdy (g, 3)) clipped to barycentrics ≥ 0."""
    out = np.empty_like(base)
    for g in range(len(base)):
        poly = [(-h, -h), (h, -h), (h, h), (-h, h)]
        for corner in range(3):
            def value(p):
                return base[g, corner] + p[0] * bdx[g, corner] + p[1] * bdy[g, corner]
            clipped = []
            for i in range(len(poly)):
                a, b = poly[i], poly[(i + 1) % len(poly)]
                va, vb = value(a), value(b)
                if va >= 0.0:
                    clipped.append(a)
                if (va >= 0.0) != (vb >= 0.0):
                    t = va / (va - vb)
                    clipped.append((a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])))
            poly = clipped
        if len(poly) >= 3:
            p = np.array(poly)
            cross = p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]
            area = cross.sum()
            if abs(area) > 1e-18:
                cx = ((p[:, 0] + np.roll(p[:, 0], -1)) * cross).sum() / (3.0 * area)
                cy = ((p[:, 1] + np.roll(p[:, 1], -1)) * cross).sum() / (3.0 * area)
            else:
                cx, cy = p.mean(axis=0)
        else:
            cx = cy = 0.0
        out[g] = base[g] + cx * bdx[g] + cy * bdy[g]
    return out


def _interpolated_normals(corner_normals, bary, fallback):
    n = np.einsum("pc,pcj->pj", bary, corner_normals.astype(np.float64))
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(length > 1e-6, n / np.maximum(length, 1e-300), fallback).astype(np.float32)


def occluder_receivers(cloud) -> Receivers:
    """Receivers at the centroids of the surfels that own their light rows."""
    rows = cloud.occluder_rows
    return Receivers(cloud.positions[rows], cloud.normals[rows], cloud.normals[rows],
                     cloud.light_row[rows].astype(np.int64), np.ones(len(rows), np.float32))


def concat_receivers(parts):
    """One Receivers of several."""
    return Receivers(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                       ("positions", "normals", "geometric", "row", "weight")))


def on_texel_plane(positions, normals, t, q, size, expected):
    """(n,) bool: texels q lie on texels t's plane (normals to LATTICE_COSINE, offsets
    within LATTICE_PLANE_TEXELS × size) within LATTICE_DISTANCE_SLACK × `expected` of
    them.  positions, normals: (k, 3) float64; t, q: (n,) int64; size, expected: (n,)."""
    n = normals[t]
    d = positions[q] - positions[t]
    return ((np.einsum("ij,ij->i", n, normals[q]) >= LATTICE_COSINE)
            & (np.abs(np.einsum("ij,ij->i", n, d)) <= LATTICE_PLANE_TEXELS * size)
            & (np.linalg.norm(d, axis=1) <= LATTICE_DISTANCE_SLACK * expected))


def flat_footprints(texels, surface):
    """(k,) bool texels whose footprint lies on one plane: wholly inside their triangle, or
    across an edge to a coplanar triangle of the same chart (a quad's diagonal), seen from
    its 3 × 3 block of texels: all present, on the texel's plane, each at its distance.
    Their value is the plane's at the texel's centre, as for an interior texel; only a
    footprint across a fold, a chart's border or a contact needs its points' mean.
    texels: core.texels.TexelSet; surface: its core.texels.TexelSurface."""
    k = len(surface.positions)
    inside = np.ones(k, bool) if surface.footprint_inside is None else np.asarray(surface.footprint_inside, bool)
    candidates = np.flatnonzero(~inside)
    if surface.position_dx is None or not len(candidates):
        return inside.copy()
    width, height = texels.width, texels.height
    index = np.full(width * height, -1, np.int64)
    index[texels.texel_index] = np.arange(k)
    col = texels.texel_index[candidates] % width
    line = texels.texel_index[candidates] // width
    positions = surface.positions.astype(np.float64)
    normals = surface.geometric_normals.astype(np.float64)
    size = 0.5 * (np.linalg.norm(surface.position_dx[candidates], axis=1)
                  + np.linalg.norm(surface.position_dy[candidates], axis=1))
    ok = size > 0.0
    for dc in (-1, 0, 1):
        for dr in (-1, 0, 1):
            if dc == 0 and dr == 0:
                continue
            c, r = col + dc, line + dr
            q = np.full(len(candidates), -1, np.int64)
            valid = (c >= 0) & (c < width) & (r >= 0) & (r < height)
            q[valid] = index[r[valid] * width + c[valid]]
            ok &= q >= 0
            q = np.maximum(q, 0)
            ok &= on_texel_plane(positions, normals, candidates, q, size, math.hypot(dc, dr) * size)
    out = inside.copy()
    out[candidates[ok]] = True
    return out


def interior_texels(surface, contact_states=None, flat=None):
    """(k,) bool texels the lattice may interpolate: free, and wholly inside their triangle
    (or, given flat (k,) bool, those of flat_footprints)."""
    if flat is not None:
        inside = np.asarray(flat, bool)
    else:
        inside = np.ones(len(surface.positions), bool) if surface.footprint_inside is None else surface.footprint_inside
    if contact_states is not None:
        inside = inside & (np.asarray(contact_states) == FREE)
    return inside.copy()


@dataclass
class LatticeStep:
    """One interpolation step: rows (k,) int64 take Σ weights (k, 4) float32 × rows
    corners (k, 4) int64 (unused corners weigh 0)."""

    rows: np.ndarray
    corners: np.ndarray
    weights: np.ndarray


class TexelLattice:
    """The adaptive lattice of one target's interior texels (see the module doc).

    texels: core.texels.TexelSet; surface its TexelSurface; interior (k,) bool
    (interior_texels); row_offset: the target's first light row; stride: a power of 2."""

    def __init__(self, texels, surface, interior, row_offset, stride):
        self.res = texels.width
        self.row_offset = int(row_offset)
        self.stride = int(stride)
        self.col = (texels.texel_index % texels.width).astype(np.int64)
        self.line = (texels.texel_index // texels.width).astype(np.int64)
        self.interior = np.asarray(interior, bool)
        self.index = np.full(texels.width * texels.height, -1, np.int64)
        self.index[texels.texel_index] = np.arange(texels.count)
        self.positions = surface.positions.astype(np.float64)
        self.normals = surface.geometric_normals.astype(np.float64)
        if surface.position_dx is not None:
            self.texel_size = 0.5 * (np.linalg.norm(surface.position_dx, axis=1)
                                     + np.linalg.norm(surface.position_dy, axis=1)).astype(np.float64)
        else:
            self.texel_size = np.zeros(texels.count)
        self.known = ~self.interior  # values known: rendered (edge texels are, but never serve as corners)
        self.corner_ok = np.zeros(texels.count, bool)  # rendered or interpolated interior texels

    def on_lattice(self, stride):
        """(k,) bool interior texels on the lattice of `stride`."""
        return self.interior & (self.col % stride == 0) & (self.line % stride == 0)

    def first_texels(self):
        """(k,) bool texels to render first: all but the interior ones off the coarsest lattice."""
        first = ~self.interior | self.on_lattice(self.stride)
        self.known = first.copy()
        self.corner_ok = self.on_lattice(self.stride)
        return first

    def refine(self, stride, luminance, tolerance):
        """The texels of the lattice of `stride` (a power of 2 below the coarsest) not on
        the one above: (render (a,) int64 texels to render, LatticeStep of the others, in
        target rows).  luminance: (k,) float64 values known so far (any for others)."""
        big = 2 * stride
        new = self.on_lattice(stride) & ~self.on_lattice(big)
        texels = np.flatnonzero(new)
        c, r = self.col[texels], self.line[texels]
        c0, r0 = c - c % big, r - r % big
        odd_c, odd_r = (c % big) != 0, (r % big) != 0
        corners = np.full((len(texels), 4), -1, np.int64)
        weights = np.zeros((len(texels), 4), np.float32)
        options = [((c0, r0), (c0 + big, r0), None, None),   # along x
                   ((c0, r0), (c0, r0 + big), None, None),   # along y
                   ((c0, r0), (c0 + big, r0), (c0, r0 + big), (c0 + big, r0 + big))]
        kind = np.where(odd_c & odd_r, 2, np.where(odd_c, 0, 1))
        ok = np.ones(len(texels), bool)
        for slot in range(4):
            cc = np.zeros(len(texels), np.int64)
            rr = np.zeros(len(texels), np.int64)
            used = np.zeros(len(texels), bool)
            for option in range(3):
                pick = kind == option
                if options[option][slot] is None:
                    continue
                oc, orow = options[option][slot]
                cc[pick], rr[pick] = oc[pick], orow[pick]
                used |= pick
            inside = used & (cc >= 0) & (cc < self.res) & (rr >= 0) & (rr < self.res)
            index = np.full(len(texels), -1, np.int64)
            index[inside] = self.index[rr[inside] * self.res + cc[inside]]
            valid = index >= 0
            valid[valid] = self.corner_ok[index[valid]]
            ok &= valid | ~used
            corners[used & valid, slot] = index[used & valid]
        count = (corners >= 0).sum(axis=1)
        ok &= count == np.where(kind == 2, 4, 2)
        # Corners on the texel's plane, at the distance the lattice puts them.
        for slot in range(4):
            has = ok & (corners[:, slot] >= 0)
            if not has.any():
                continue
            t, q = texels[has], corners[has, slot]
            size = np.maximum(self.texel_size[t], 1e-30)
            expected = stride * size * np.where(kind[has] == 2, np.sqrt(2.0), 1.0)
            good = on_texel_plane(self.positions, self.normals, t, q, size, expected)
            ok[np.flatnonzero(has)[~good]] = False
        # Agreement of the corners' values.
        used = corners >= 0
        lum = luminance[np.maximum(corners, 0)]
        high = np.where(used, lum, -np.inf).max(axis=1)
        low = np.where(used, lum, np.inf).min(axis=1)
        mean = np.where(used, lum, 0.0).sum(axis=1) / np.maximum(used.sum(axis=1), 1)
        ok &= (high - low) <= tolerance * np.abs(mean) + LATTICE_ABSOLUTE
        weights[:] = np.where(corners >= 0, 1.0, 0.0)
        weights /= np.maximum(weights.sum(axis=1, keepdims=True), 1.0)
        render = texels[~ok]
        interpolated = texels[ok]
        self.known[texels] = True
        self.corner_ok[texels] = True
        step = LatticeStep(interpolated + self.row_offset,
                           np.where(corners[ok] >= 0, corners[ok] + self.row_offset, 0),
                           weights[ok])
        return render, step


@dataclass
class PbgiStats:
    """What a PbgiScene cost: seconds per part, element counts, bytes."""
