"""Point-based GI, the hierarchy: an octree of surfel clusters, built once per cloud.

Surfels are sorted along a Morton curve of their centroids inside a cube around the
cloud (the root bound forced to a cube, so cells at one depth have one size); a node is a
contiguous range of that order, split by the next octal digit of the codes until it holds
at most `leaf_size` surfels.  Nodes with a single child are skipped, so every inner node
has 2–8 children.  `bits_per_level=1` builds the binary radix tree over the same codes.

Per node, from its surfels (area-weighted): centroid, total area, a bounding sphere about
the centroid, and a directional description of how much area it shows toward a direction
ω (from the node toward a viewer) and how bright that area is.  Three descriptions:

* 'mean' (a single disk): total area A, mean normal n̄ = Σ a n / |Σ a n|; shows
  A · max(0, n̄ · ω).  Exact for flat clusters, too large for a box's edge seen along one
  face, undefined where Σ a n vanishes (thin two-sided sheets, a closed box): there the
  node shows A / 4 (the mean projected area of a closed surface, Cauchy's formula) from
  every side, blended in as |Σ a n| / A falls.  Colour: the area-weighted mean radiance.
* 'sh': spherical harmonics (3 bands, 9 coefficients) of the projected area
  Σ a max(0, n · ω) and of the power Σ a L max(0, n · ω).  Smooth in ω but off by up to
  6 % for a flat cluster head on and showing ~6 % of its area from behind (the truncated
  clamped cosine).
* 'bins' (the default): surfels binned by their normal's dominant axis (±x, ±y, ±z), a
  vector Σ a n and a mean radiance per bin; shows Σ_b max(0, N_b · ω) and radiates
  Σ_b max(0, N_b · ω) L_b.  Exact wherever each bin is flat (rooms, boxes, their edges), a
  lower bound of the true area otherwise, never undefined.  A bin whose surfels are
  coplanar is moreover drawn as a polygon, the convex hull of its surfels' corners: the
  raster then has the cluster's true outline, which tiles with its neighbours'.

Radiance is aggregated per bounce by `node_radiance` without rebuilding anything.
docs/pbgi.md has the measurements that chose these.
"""

from dataclasses import dataclass

import math

import numpy as np
from numba import njit

MODES = ("mean", "sh", "bins")
MODE_MEAN, MODE_SH, MODE_BINS = 0, 1, 2
COEFFICIENTS = {MODE_MEAN: 3, MODE_SH: 9, MODE_BINS: 18}
COLOURS = {MODE_MEAN: 1, MODE_SH: 9, MODE_BINS: 6}
DEFAULT_MODE = "bins"
DEFAULT_LEAF_SIZE = 8
MORTON_BITS = 63
# Clamped-cosine lobe in SH, band by band (Funk–Hecke): π, 2π/3, π/4.
SH_BAND_SCALE = (np.pi, 2.0 * np.pi / 3.0, np.pi / 4.0)
# 'bins': surfels of one bin are coplanar when their normals agree to this cosine and their
# plane offsets to this fraction of the node's radius; such a bin is drawn as the convex
# hull of its surfels' corners unless that hull exceeds the bin's area by this factor, with
# at most this many corners (what the raster's polygon buffers hold after clipping).
FLAT_COSINE = 1.0 - 1e-6
PLANE_TOLERANCE = 1e-4
FLAT_AREA_EXCESS = 1.25
MAX_HULL_CORNERS = 12
# 'mean': below this |Σ a n| / A the node's normal is meaningless and it shows A/4 from
# every side (blended linearly above it up to 1).
MEAN_NORMAL_FLOOR = 1e-3


@dataclass
class SurfelTree:
    """Octree (or binary tree) over a SurfelCloud's surfels, in tree order.

    order: (n,) int64 cloud index of the surfel at each tree position; the surfel arrays
        below are the cloud's in that order (positions, normals (n, 3) float32, areas, radii
        (n,) float32, polygon_offsets (n + 1,) int64 and polygon_vertices (V, 3) float32).
    first_child, child_count: (m,) int32 (first_child −1: a leaf); start, count: (m,) int32
        range of tree-ordered surfels; node 0 is the root and children follow parents.
    centroid: (m, 3) float32 area-weighted; radius: (m,) float32 bounding sphere about it;
    area: (m,) float32; area_coeffs: (m, K) float32 (COEFFICIENTS[mode]).
    mode: MODE_MEAN / MODE_SH / MODE_BINS.
    cluster_areas: (n,) float32 the surfels' areas as their clusters count them (0: hidden).
    box_lo, box_hi: (m, 3) float32 tight bounds of each node's polygons.
    Flat bins ('bins' mode): flat_bins (m,) uint8, bit b set when the surfels of bin b are
    coplanar; each such bin is drawn as one polygon, the convex hull of its surfels'
    corners (node_polygon_offsets (m + 1,) int64 into polygon_bin (P,) int8 and
    polygon_corner_offsets (P + 1,) int64 into polygon_corners (C, 3) float32).
    """

    order: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    areas: np.ndarray
    radii: np.ndarray
    polygon_offsets: np.ndarray
    polygon_vertices: np.ndarray
    first_child: np.ndarray
    child_count: np.ndarray
    start: np.ndarray
    count: np.ndarray
    centroid: np.ndarray
    radius: np.ndarray
    area: np.ndarray
    area_coeffs: np.ndarray
    mode: int
    cluster_areas: np.ndarray = None
    box_lo: np.ndarray = None
    box_hi: np.ndarray = None
    flat_bins: np.ndarray = None
    node_polygon_offsets: np.ndarray = None
    polygon_bin: np.ndarray = None
    polygon_corner_offsets: np.ndarray = None
    polygon_corners: np.ndarray = None

    @property
    def node_count(self) -> int:
        return len(self.first_child)

    @property
    def nbytes(self) -> int:
        """Bytes of the tree's own arrays and its reordered surfel copy, and of one bounce's
        node radiance (node_radiance)."""
        own = sum(getattr(self, f).nbytes for f in ("order", "positions", "normals", "areas", "radii",
                                                    "polygon_offsets", "polygon_vertices", "first_child",
                                                    "child_count", "start", "count", "centroid", "radius", "area",
                                                    "area_coeffs", "cluster_areas", "box_lo", "box_hi",
                                                    "flat_bins", "node_polygon_offsets", "polygon_bin",
                                                    "polygon_corner_offsets", "polygon_corners"))
        return own + self.node_count * COLOURS[self.mode] * 3 * 4


def build_tree(cloud, mode: str = DEFAULT_MODE, leaf_size: int = DEFAULT_LEAF_SIZE, bits_per_level: int = 3,
               hidden=None):
    """The SurfelTree of a core.pbgi_points.SurfelCloud.

    hidden: (n,) bool surfels no viewer sees from afar (under another object): they stay
    leaves, drawn when a receiver is near, but add nothing to their clusters."""
    if mode not in MODES:
        raise ValueError(f"unknown PBGI cluster mode '{mode}' (choose from {', '.join(MODES)})")
    mode_id = MODES.index(mode)
    n = cloud.count
    positions = cloud.positions.astype(np.float64)
    if n:
        lo, hi = positions.min(axis=0), positions.max(axis=0)
        side = float((hi - lo).max()) or 1.0
        lo = 0.5 * (lo + hi) - 0.5 * side * 1.0001
        scale = (1 << 21) / (side * 1.0001)
        cells = np.clip(((positions - lo) * scale).astype(np.int64), 0, (1 << 21) - 1)
        codes = _morton(cells)
        # Ties (back-to-back twins) broken by index: the order is the same on every run.
        order = np.lexsort((np.arange(n), codes))
        codes = codes[order]
    else:
        order = np.zeros(0, np.int64)
        codes = np.zeros(0, np.uint64)
    first_child, child_count, start, count = _build_nodes(codes, int(leaf_size), int(bits_per_level))
    offsets = cloud.polygon_offsets
    corner_count = np.diff(offsets)[order]
    new_offsets = np.concatenate([[0], np.cumsum(corner_count)]).astype(np.int64)
    gather = (np.repeat(offsets[:-1][order] - new_offsets[:-1], corner_count) + np.arange(new_offsets[-1]))
    visible_area = cloud.areas if hidden is None else np.where(hidden, np.float32(0.0), cloud.areas)
    tree = SurfelTree(
        order=order, positions=cloud.positions[order], normals=cloud.normals[order], areas=cloud.areas[order],
        radii=cloud.radii[order], polygon_offsets=new_offsets, polygon_vertices=cloud.polygon_vertices[gather],
        first_child=first_child, child_count=child_count, start=start, count=count,
        centroid=np.zeros((len(start), 3), np.float32), radius=np.zeros(len(start), np.float32),
        area=np.zeros(len(start), np.float32), area_coeffs=np.zeros((len(start), COEFFICIENTS[mode_id]), np.float32),
        mode=mode_id, cluster_areas=np.ascontiguousarray(visible_area[order]),
        box_lo=np.zeros((len(start), 3), np.float32), box_hi=np.zeros((len(start), 3), np.float32))
    _node_geometry(tree.first_child, tree.child_count, tree.start, tree.count, tree.positions, tree.normals,
                   tree.cluster_areas, tree.radii, mode_id, tree.centroid, tree.radius, tree.area, tree.area_coeffs)
    _node_boxes(tree.first_child, tree.child_count, tree.start, tree.count, tree.polygon_offsets,
                tree.polygon_vertices, tree.box_lo, tree.box_hi)
    m = len(start)
    if mode_id == MODE_BINS:
        (tree.flat_bins, tree.node_polygon_offsets, tree.polygon_bin, tree.polygon_corner_offsets,
         tree.polygon_corners) = _flat_bin_polygons(tree.first_child, tree.child_count, tree.start, tree.count,
                                                    tree.positions, tree.normals, tree.cluster_areas, tree.radius,
                                                    tree.polygon_offsets, tree.polygon_vertices, tree.area_coeffs,
                                                    float(FLAT_AREA_EXCESS))
    else:
        tree.flat_bins = np.zeros(m, np.uint8)
        tree.node_polygon_offsets = np.zeros(m + 1, np.int64)
        tree.polygon_bin = np.zeros(0, np.int8)
        tree.polygon_corner_offsets = np.zeros(1, np.int64)
        tree.polygon_corners = np.zeros((0, 3), np.float32)
    return tree


def kernel_arrays(tree: SurfelTree):
    """The tree's arrays as core.pbgi_raster's kernels take them: (nodes, surfels,
    polygons) tuples."""
    nodes = (tree.first_child, tree.child_count, tree.start, tree.count, tree.centroid, tree.radius, tree.area,
             tree.area_coeffs, tree.box_lo, tree.box_hi, tree.flat_bins)
    surfels = (tree.positions, tree.normals, tree.areas, tree.radii, tree.polygon_offsets, tree.polygon_vertices)
    polygons = (tree.node_polygon_offsets, tree.polygon_bin, tree.polygon_corner_offsets, tree.polygon_corners)
    return nodes, surfels, polygons


def node_radiance(tree: SurfelTree, surfel_radiance):
    """(m, C, 3) float32 radiance description per node for one bounce (C = COLOURS[mode]):
    'mean' the area-weighted mean, 'bins' the mean per normal bin, 'sh' power coefficients.

    surfel_radiance: (n, 3) float32 per surfel in *cloud* order (SurfelCloud.radiance)."""
    return node_colours(tree, tree_surfel_radiance(tree, surfel_radiance))


def node_colours(tree: SurfelTree, tree_radiance):
    """node_radiance of surfel radiance already in tree order: (n, 3) float32
    (tree_surfel_radiance).  Returns (m, C, 3) float32."""
    radiance = np.ascontiguousarray(tree_radiance, np.float32)
    out = np.zeros((tree.node_count, COLOURS[tree.mode], 3), np.float32)
    _node_colours(tree.first_child, tree.child_count, tree.start, tree.count, tree.normals, tree.cluster_areas,
                  radiance, tree.mode, out)
    return out


def tree_surfel_radiance(tree: SurfelTree, surfel_radiance):
    """(n, 3) float32 surfel radiance in tree order."""
    return np.ascontiguousarray(np.asarray(surfel_radiance, np.float32)[tree.order])


# --------------------------------------------------------------------------- kernels

def _morton(cells):
    """(n,) uint64 Morton codes of (n, 3) int64 cells < 2^21."""
    codes = np.zeros(len(cells), np.uint64)
    for axis in range(3):
        v = cells[:, axis].astype(np.uint64)
        v = (v | (v << np.uint64(32))) & np.uint64(0x1F00000000FFFF)
        v = (v | (v << np.uint64(16))) & np.uint64(0x1F0000FF0000FF)
        v = (v | (v << np.uint64(8))) & np.uint64(0x100F00F00F00F00F)
        v = (v | (v << np.uint64(4))) & np.uint64(0x10C30C30C30C30C3)
        v = (v | (v << np.uint64(2))) & np.uint64(0x1249249249249249)
        codes |= v << np.uint64(2 - axis)
    return codes


@njit(cache=True)
def _build_nodes(codes, leaf_size, bits):
    """Nodes breadth first (children contiguous, after their parent) over sorted codes."""
    n = codes.shape[0]
    cap = 2 * n + 1
    first_child = np.full(cap, -1, np.int32)
    child_count = np.zeros(cap, np.int32)
    start = np.zeros(cap, np.int32)
    count = np.zeros(cap, np.int32)
    level = np.zeros(cap, np.int32)
    levels = (MORTON_BITS + bits - 1) // bits
    mask = np.uint64((1 << bits) - 1)
    start[0], count[0], level[0] = 0, n, 0
    nodes = 1
    head = 0
    while head < nodes:
        s, c, lv = start[head], count[head], level[head]
        if c > leaf_size:
            # Descend until the range splits (single-child levels are skipped).
            while lv < levels:
                shift = np.uint64(max(MORTON_BITS - (lv + 1) * bits, 0))
                if ((codes[s] >> shift) & mask) != ((codes[s + c - 1] >> shift) & mask):
                    break
                lv += 1
            if lv < levels:
                shift = np.uint64(max(MORTON_BITS - (lv + 1) * bits, 0))
                first_child[head] = nodes
                i = s
                while i < s + c:
                    digit = (codes[i] >> shift) & mask
                    j = i + 1
                    while j < s + c and ((codes[j] >> shift) & mask) == digit:
                        j += 1
                    start[nodes], count[nodes], level[nodes] = i, j - i, lv + 1
                    nodes += 1
                    i = j
                child_count[head] = nodes - first_child[head]
        head += 1
    return first_child[:nodes].copy(), child_count[:nodes].copy(), start[:nodes].copy(), count[:nodes].copy()


@njit(cache=True)
def _sh9(x, y, z, out):
    out[0] = 0.282095
    out[1] = 0.488603 * y
    out[2] = 0.488603 * z
    out[3] = 0.488603 * x
    out[4] = 1.092548 * x * y
    out[5] = 1.092548 * y * z
    out[6] = 0.315392 * (3.0 * z * z - 1.0)
    out[7] = 1.092548 * x * z
    out[8] = 0.546274 * (x * x - y * y)


@njit(cache=True)
def _normal_bin(x, y, z):
    ax, ay, az = abs(x), abs(y), abs(z)
    if ax >= ay and ax >= az:
        return 0 if x >= 0.0 else 1
    if ay >= az:
        return 2 if y >= 0.0 else 3
    return 4 if z >= 0.0 else 5


@njit(cache=True)
def _surfel_coeffs(x, y, z, a, mode, basis, out):
    """Directional area description of one surfel (area a, normal (x, y, z)) added to out."""
    if mode == MODE_MEAN:
        out[0] += a * x
        out[1] += a * y
        out[2] += a * z
    elif mode == MODE_SH:
        _sh9(x, y, z, basis)
        for k in range(9):
            scale = np.pi if k == 0 else (2.0 * np.pi / 3.0 if k < 4 else np.pi / 4.0)
            out[k] += a * scale * basis[k]
    else:
        b = _normal_bin(x, y, z)
        out[3 * b] += a * x
        out[3 * b + 1] += a * y
        out[3 * b + 2] += a * z


@njit(cache=True)
def _node_geometry(first_child, child_count, start, count, positions, normals, areas, radii, mode, centroid, radius,
                   area, coeffs):
    m = first_child.shape[0]
    basis = np.empty(9)
    k_count = coeffs.shape[1]
    acc = np.zeros(k_count)
    for node in range(m - 1, -1, -1):
        cx, cy, cz, total = 0.0, 0.0, 0.0, 0.0
        acc[:] = 0.0
        if first_child[node] < 0:
            for i in range(start[node], start[node] + count[node]):
                a = np.float64(areas[i])
                cx += a * positions[i, 0]
                cy += a * positions[i, 1]
                cz += a * positions[i, 2]
                total += a
                _surfel_coeffs(np.float64(normals[i, 0]), np.float64(normals[i, 1]), np.float64(normals[i, 2]), a,
                               mode, basis, acc)
        else:
            for c in range(first_child[node], first_child[node] + child_count[node]):
                a = np.float64(area[c])
                cx += a * centroid[c, 0]
                cy += a * centroid[c, 1]
                cz += a * centroid[c, 2]
                total += a
                for k in range(k_count):
                    acc[k] += coeffs[c, k]
        inv = 1.0 / total if total > 0.0 else 0.0
        cx, cy, cz = cx * inv, cy * inv, cz * inv
        if total <= 0.0:
            # Only hidden surfels: the node shows nothing; its sphere still bounds them.
            cx, cy, cz = 0.0, 0.0, 0.0
            for i in range(start[node], start[node] + count[node]):
                cx += positions[i, 0] / count[node]
                cy += positions[i, 1] / count[node]
                cz += positions[i, 2] / count[node]
        centroid[node, 0], centroid[node, 1], centroid[node, 2] = cx, cy, cz
        area[node] = total
        for k in range(k_count):
            coeffs[node, k] = acc[k]
        r = 0.0
        if first_child[node] < 0:
            for i in range(start[node], start[node] + count[node]):
                d = np.sqrt((positions[i, 0] - cx) ** 2 + (positions[i, 1] - cy) ** 2 + (positions[i, 2] - cz) ** 2)
                r = max(r, d + radii[i])
        else:
            for c in range(first_child[node], first_child[node] + child_count[node]):
                d = np.sqrt((centroid[c, 0] - cx) ** 2 + (centroid[c, 1] - cy) ** 2 + (centroid[c, 2] - cz) ** 2)
                r = max(r, d + radius[c])
        radius[node] = r


@njit(cache=True)
def _node_boxes(first_child, child_count, start, count, offsets, vertices, lo, hi):
    for node in range(first_child.shape[0] - 1, -1, -1):
        for d in range(3):
            lo[node, d] = np.inf
            hi[node, d] = -np.inf
        if first_child[node] < 0:
            for v in range(offsets[start[node]], offsets[start[node] + count[node]]):
                for d in range(3):
                    lo[node, d] = min(lo[node, d], vertices[v, d])
                    hi[node, d] = max(hi[node, d], vertices[v, d])
        else:
            for c in range(first_child[node], first_child[node] + child_count[node]):
                for d in range(3):
                    lo[node, d] = min(lo[node, d], lo[c, d])
                    hi[node, d] = max(hi[node, d], hi[c, d])


@njit(cache=True)
def _flat_bin_polygons(first_child, child_count, start, count, positions, normals, areas, radius, offsets, vertices,
                       coeffs, area_excess):
    """Per node and normal bin: whether its (visible) surfels are coplanar, and if so the
    convex hull of their corners in that plane (see SurfelTree).  A bin whose hull exceeds
    area_excess × its area (an L-shaped piece, a sparse strip) is not drawn flat;
    hulls of more than MAX_HULL_CORNERS corners are reduced by dropping the corners that
    add least area.  Children come after parents, so a node's hull is the hull of its
    children's (only hulls are kept)."""
    m = first_child.shape[0]
    has = np.zeros((m, 6), np.bool_)
    flat = np.zeros((m, 6), np.bool_)
    normal = np.zeros((m, 6, 3))
    offset = np.zeros((m, 6))
    hull_start = np.full((m, 6), -1, np.int64)
    hull_count = np.zeros((m, 6), np.int64)
    store = np.empty((max(16, 8 * m), 2))
    stored = 0
    points = np.empty((64, 2))
    hull = np.empty((64, 2))
    for node in range(m - 1, -1, -1):
        tol = PLANE_TOLERANCE * max(radius[node], 1e-30)
        leaf = first_child[node] < 0
        # Coplanarity per bin.
        if leaf:
            for i in range(start[node], start[node] + count[node]):
                if areas[i] <= 0.0:
                    continue
                b = _normal_bin(normals[i, 0], normals[i, 1], normals[i, 2])
                nx, ny, nz = np.float64(normals[i, 0]), np.float64(normals[i, 1]), np.float64(normals[i, 2])
                o = nx * positions[i, 0] + ny * positions[i, 1] + nz * positions[i, 2]
                if not has[node, b]:
                    has[node, b], flat[node, b] = True, True
                    normal[node, b, 0], normal[node, b, 1], normal[node, b, 2] = nx, ny, nz
                    offset[node, b] = o
                elif flat[node, b]:
                    same = nx * normal[node, b, 0] + ny * normal[node, b, 1] + nz * normal[node, b, 2]
                    if same < FLAT_COSINE or abs(o - offset[node, b]) > tol:
                        flat[node, b] = False
        else:
            for c in range(first_child[node], first_child[node] + child_count[node]):
                for b in range(6):
                    if not has[c, b]:
                        continue
                    if not has[node, b]:
                        has[node, b], flat[node, b] = True, flat[c, b]
                        normal[node, b] = normal[c, b]
                        offset[node, b] = offset[c, b]
                    elif flat[node, b]:
                        same = (normal[c, b, 0] * normal[node, b, 0] + normal[c, b, 1] * normal[node, b, 1]
                                + normal[c, b, 2] * normal[node, b, 2])
                        if not flat[c, b] or same < FLAT_COSINE or abs(offset[c, b] - offset[node, b]) > tol:
                            flat[node, b] = False
        # Hulls of flat bins, in the plane's (u, v) coordinates.
        for b in range(6):
            if not (has[node, b] and flat[node, b]):
                continue
            ux, uy, uz, vx, vy, vz = _plane_axes(normal[node, b, 0], normal[node, b, 1], normal[node, b, 2])
            n = 0
            if leaf:
                for i in range(start[node], start[node] + count[node]):
                    if areas[i] <= 0.0 or _normal_bin(normals[i, 0], normals[i, 1], normals[i, 2]) != b:
                        continue
                    for v in range(offsets[i], offsets[i + 1]):
                        if n == points.shape[0]:
                            points = _grow_points(points)
                            hull = np.empty_like(points)
                        points[n, 0] = ux * vertices[v, 0] + uy * vertices[v, 1] + uz * vertices[v, 2]
                        points[n, 1] = vx * vertices[v, 0] + vy * vertices[v, 1] + vz * vertices[v, 2]
                        n += 1
            else:
                for c in range(first_child[node], first_child[node] + child_count[node]):
                    if not has[c, b]:
                        continue
                    for k in range(hull_start[c, b], hull_start[c, b] + hull_count[c, b]):
                        if n == points.shape[0]:
                            points = _grow_points(points)
                            hull = np.empty_like(points)
                        points[n, 0], points[n, 1] = store[k, 0], store[k, 1]
                        n += 1
            h = _convex_hull(points, n, hull)
            h = _reduce_hull(hull, h, MAX_HULL_CORNERS)
            while stored + h > store.shape[0]:
                bigger = np.empty((2 * store.shape[0], 2))
                bigger[:stored] = store[:stored]
                store = bigger
            hull_start[node, b] = stored
            hull_count[node, b] = h
            for k in range(h):
                store[stored + k, 0], store[stored + k, 1] = hull[k, 0], hull[k, 1]
            stored += h
    # Polygons (two passes: count, fill).
    mask = np.zeros(m, np.uint8)
    node_offsets = np.zeros(m + 1, np.int64)
    total_p, total_c = 0, 0
    out_bin = np.empty(0, np.int8)
    out_corner_offsets = np.zeros(1, np.int64)
    out_corners = np.empty((0, 3), np.float32)
    for fill in range(2):
        if fill == 1:
            out_bin = np.empty(total_p, np.int8)
            out_corner_offsets = np.zeros(total_p + 1, np.int64)
            out_corners = np.empty((total_c, 3), np.float32)
            total_p, total_c = 0, 0
        for node in range(m):
            node_offsets[node] = total_p
            for b in range(6):
                h = hull_count[node, b]
                if not (has[node, b] and flat[node, b]) or h < 3:
                    continue
                # The bin's area (|Σ a n| of a flat bin) against the hull's.
                area_bin = math.sqrt(coeffs[node, 3 * b] ** 2 + coeffs[node, 3 * b + 1] ** 2
                                     + coeffs[node, 3 * b + 2] ** 2)
                area_hull = 0.0
                k0 = hull_start[node, b]
                for k in range(h):
                    kk = k0 + (k + 1) % h
                    area_hull += store[k0 + k, 0] * store[kk, 1] - store[kk, 0] * store[k0 + k, 1]
                area_hull = 0.5 * abs(area_hull)
                if area_hull <= 0.0 or area_hull > area_excess * area_bin:
                    continue
                if fill == 1:
                    mask[node] |= np.uint8(1 << b)
                    out_bin[total_p] = b
                    nx, ny, nz = normal[node, b, 0], normal[node, b, 1], normal[node, b, 2]
                    ux, uy, uz, vx, vy, vz = _plane_axes(nx, ny, nz)
                    o = offset[node, b]
                    for k in range(h):
                        a, c = store[k0 + k, 0], store[k0 + k, 1]
                        out_corners[total_c + k, 0] = a * ux + c * vx + o * nx
                        out_corners[total_c + k, 1] = a * uy + c * vy + o * ny
                        out_corners[total_c + k, 2] = a * uz + c * vz + o * nz
                    out_corner_offsets[total_p + 1] = total_c + h
                total_p += 1
                total_c += h
        node_offsets[m] = total_p
    return mask, node_offsets, out_bin, out_corner_offsets, out_corners


@njit(cache=True)
def _grow_points(points):
    out = np.empty((2 * points.shape[0], 2))
    out[:points.shape[0]] = points
    return out


@njit(cache=True)
def _plane_axes(nx, ny, nz):
    """Duff et al.'s tangent and bitangent of a unit normal."""
    sign = 1.0 if nz >= 0.0 else -1.0
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    return 1.0 + sign * nx * nx * a, sign * b, -sign * nx, b, sign + ny * ny * a, -ny


@njit(cache=True)
def _convex_hull(points, n, hull):
    """Andrew's monotone chain over points[:n] (2D); writes the hull counter-clockwise into
    hull and returns its corner count (collinear points dropped)."""
    if n < 3:
        for k in range(n):
            hull[k, 0], hull[k, 1] = points[k, 0], points[k, 1]
        return n
    order = np.argsort(points[:n, 0] + 1e-9 * points[:n, 1])
    # Sort by (x, y) exactly: the perturbed key orders ties by y.
    xs = points[:n, 0][order]
    ys = points[:n, 1][order]
    k = 0
    for i in range(n):
        while k >= 2 and ((hull[k - 1, 0] - hull[k - 2, 0]) * (ys[i] - hull[k - 2, 1])
                          - (hull[k - 1, 1] - hull[k - 2, 1]) * (xs[i] - hull[k - 2, 0])) <= 0.0:
            k -= 1
        hull[k, 0], hull[k, 1] = xs[i], ys[i]
        k += 1
    lower = k + 1
    for i in range(n - 2, -1, -1):
        while k >= lower and ((hull[k - 1, 0] - hull[k - 2, 0]) * (ys[i] - hull[k - 2, 1])
                              - (hull[k - 1, 1] - hull[k - 2, 1]) * (xs[i] - hull[k - 2, 0])) <= 0.0:
            k -= 1
        hull[k, 0], hull[k, 1] = xs[i], ys[i]
        k += 1
    return k - 1


@njit(cache=True)
def _reduce_hull(hull, h, limit):
    """Cut corners off a convex hull (counter-clockwise) until at most `limit` remain, by
    growing it: an edge is replaced by the meeting point of its neighbours' lines, the
    edge whose replacement adds least area first.  The polygon still contains every
    surfel (dropping corners inward would open gaps between clusters)."""
    while h > limit:
        best, which, bx, by = np.inf, -1, 0.0, 0.0
        for k in range(h):
            p0, p1, p2, p3 = (k - 1) % h, k, (k + 1) % h, (k + 2) % h
            d1x, d1y = hull[p1, 0] - hull[p0, 0], hull[p1, 1] - hull[p0, 1]
            d2x, d2y = hull[p3, 0] - hull[p2, 0], hull[p3, 1] - hull[p2, 1]
            det = d1x * d2y - d1y * d2x
            if det <= 1e-300:
                continue  # the neighbours' lines do not meet beyond the edge
            ex, ey = hull[p2, 0] - hull[p1, 0], hull[p2, 1] - hull[p1, 1]
            t = (ex * d2y - ey * d2x) / det
            if t < 0.0:
                continue
            x, y = hull[p1, 0] + t * d1x, hull[p1, 1] + t * d1y
            area = abs((x - hull[p1, 0]) * ey - (y - hull[p1, 1]) * ex)
            if area < best:
                best, which, bx, by = area, k, x, y
        if which < 0:
            break
        hull[which, 0], hull[which, 1] = bx, by
        drop = (which + 1) % h
        for k in range(drop, h - 1):
            hull[k, 0], hull[k, 1] = hull[k + 1, 0], hull[k + 1, 1]
        h -= 1
    return h


@njit(cache=True)
def _node_colours(first_child, child_count, start, count, normals, areas, radiance, mode, out):
    """Per node: 'mean' Σ a L / Σ a; 'bins' per bin Σ a L / Σ a; 'sh' Σ a L clamped-cosine SH."""
    m = first_child.shape[0]
    colours = out.shape[1]
    basis = np.empty(9)
    weight = np.zeros((m, colours))
    for node in range(m - 1, -1, -1):
        if first_child[node] < 0:
            for i in range(start[node], start[node] + count[node]):
                a = np.float64(areas[i])
                if mode == MODE_MEAN:
                    weight[node, 0] += a
                    for ch in range(3):
                        out[node, 0, ch] += a * radiance[i, ch]
                elif mode == MODE_BINS:
                    b = _normal_bin(normals[i, 0], normals[i, 1], normals[i, 2])
                    weight[node, b] += a
                    for ch in range(3):
                        out[node, b, ch] += a * radiance[i, ch]
                else:
                    _sh9(np.float64(normals[i, 0]), np.float64(normals[i, 1]), np.float64(normals[i, 2]), basis)
                    for k in range(9):
                        scale = np.pi if k == 0 else (2.0 * np.pi / 3.0 if k < 4 else np.pi / 4.0)
                        for ch in range(3):
                            out[node, k, ch] += a * scale * basis[k] * radiance[i, ch]
        else:
            for c in range(first_child[node], first_child[node] + child_count[node]):
                for k in range(colours):
                    if mode != MODE_SH:
                        weight[node, k] += weight[c, k]
                        for ch in range(3):
                            out[node, k, ch] += weight[c, k] * out[c, k, ch]
                    else:
                        for ch in range(3):
                            out[node, k, ch] += out[c, k, ch]
        if mode != MODE_SH:
            for k in range(colours):
                inv = 1.0 / weight[node, k] if weight[node, k] > 0.0 else 0.0
                for ch in range(3):
                    out[node, k, ch] *= inv
