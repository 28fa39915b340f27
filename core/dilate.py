"""Margin dilation: grow baked values into the empty texels around UV charts.

Bilinear filtering and mip-mapping read texels just outside a chart; without a margin they
read the background and seams show.  Each pass fills every empty texel that has a baked
8-neighbour with the mean of those neighbours (Cycles' "extend" margin behaves alike).
"""

import numpy as np

_NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def _shifted(array, dy, dx):
    """array shifted by (dy, dx) with zero fill: out[y, x] = array[y + dy, x + dx]."""
    out = np.zeros_like(array)
    h, w = array.shape[:2]
    ys, yd = (slice(dy, h), slice(0, h - dy)) if dy >= 0 else (slice(0, h + dy), slice(-dy, h))
    xs, xd = (slice(dx, w), slice(0, w - dx)) if dx >= 0 else (slice(0, w + dx), slice(-dx, w))
    out[yd, xd] = array[ys, xs]
    return out


def dilate(values, mask, margin: int):
    """Extend `values` outward from `mask` by `margin` texels.

    values: (h, w, c) float32; mask: (h, w) bool, True where baked.
    Returns (values (h, w, c) float32, filled (h, w) bool): the dilated image and the mask
    of texels that now hold a value (baked or dilated).
    """
    values = np.array(values, dtype=np.float32, copy=True)
    filled = np.array(mask, dtype=bool, copy=True)
    for _ in range(max(0, int(margin))):
        total = np.zeros_like(values)
        weight = np.zeros(filled.shape, dtype=np.float32)
        masked = values * filled[..., None]
        for dy, dx in _NEIGHBOURS:
            total += _shifted(masked, dy, dx)
            weight += _shifted(filled.astype(np.float32), dy, dx)
        grow = (~filled) & (weight > 0)
        if not grow.any():
            break
        values[grow] = total[grow] / weight[grow, None]
        filled |= grow
    return values, filled
