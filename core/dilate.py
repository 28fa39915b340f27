"""Margin dilation: grow baked values into the empty texels around UV charts.

Bilinear filtering and mip-mapping read texels just outside a chart; without a margin they
read the background and seams show.  Each pass fills every empty texel that has a baked
8-neighbour with the mean of those neighbours (Cycles' "extend" margin behaves alike).
"""

import numpy as np
from numba import njit


def dilate(values, mask, margin: int):
    """Extend `values` outward from `mask` by `margin` texels.

    values: (h, w, c) float32; mask: (h, w) bool, True where baked.
    Returns (values (h, w, c) float32, filled (h, w) bool): the dilated image and the mask
    of texels that now hold a value (baked or dilated).
    """
    values = np.array(values, dtype=np.float32, copy=True)
    filled = np.array(mask, dtype=bool, copy=True)
    if values.ndim != 3 or values.shape[:2] != filled.shape:
        raise ValueError(f"dilate needs (h, w, c) values and an (h, w) mask, got {values.shape} and {filled.shape}")
    if int(margin) > 0 and values.size:
        _dilate_passes(values, filled, int(margin))
    return values, filled


@njit(cache=True, nogil=True)
def _dilate_passes(values, filled, margin):
    """dilate's passes, in place.  A pass reads only what the passes before it filled (its
    own texels are written when it ends), and sums each texel's neighbours in float32 in
    the order (dy, dx) = (−1, −1), (−1, 0), … (1, 1): the same sums and quotients as the
    array form, shifted copies of the image added in that order."""
    h, w, c = values.shape
    rows = np.empty(h * w, np.int64)
    grown = np.empty((h * w, c), np.float32)
    total = np.empty(c, np.float32)
    for _ in range(margin):
        count = 0
        for y in range(h):
            for x in range(w):
                if filled[y, x]:
                    continue
                weight = np.float32(0.0)
                total[:] = 0.0
                for yy in range(y - 1, y + 2):
                    for xx in range(x - 1, x + 2):
                        if (yy == y and xx == x) or yy < 0 or yy >= h or xx < 0 or xx >= w or not filled[yy, xx]:
                            continue
                        weight += np.float32(1.0)
                        for k in range(c):
                            total[k] += values[yy, xx, k]
                if weight > 0.0:
                    rows[count] = y * w + x
                    for k in range(c):
                        grown[count, k] = np.float32(total[k] / weight)
                    count += 1
        if count == 0:
            break
        for i in range(count):
            y, x = rows[i] // w, rows[i] % w
            filled[y, x] = True
            for k in range(c):
                values[y, x, k] = grown[i, k]
