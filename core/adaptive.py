"""Adaptive sampling per texel: converged texels stop receiving rays, the others get the rest.

A pass of S rays per texel runs as two: first every texel traces S₁ = FIRST_FRACTION · S
rays (at least MIN_FIRST_SAMPLES) and estimates the variance of its mean from them; a
texel whose relative standard error is below the threshold keeps that mean, and every
other texel traces the remaining S − S₁ rays of the same set in a second pass over just
those texels (core.texel_rays.RayWindow), whose mean is combined with the first by ray
count.  As Cycles' adaptive sampling, the threshold is on the noise relative to the
texel's value; dark texels are measured against DARK_FLOOR × the object's mean, so a
black corner is not refined for ever.

Deterministic: which texels are refined depends only on the first pass's values, which
depend only on the seed; the second pass traces a window of the same work items' rays,
its gathers' hits evaluated on the spot drawing from a random stream of their own
(core.random_streams.refinement_stream), so the image is the same for any thread count.
"""

import numpy as np

# The first pass's share of a pass's rays, and its least rays per texel (a variance from
# fewer is itself too noisy to decide on).
FIRST_FRACTION = 0.25
MIN_FIRST_SAMPLES = 8
# Relative errors are measured against at least this fraction of the object's mean
# luminance.
DARK_FLOOR = 0.1


def first_samples(samples: int) -> int:
    """Rays per texel of the first pass of an adaptive pass of `samples` rays."""
    samples = int(samples)
    return min(samples, max(MIN_FIRST_SAMPLES, int(round(samples * FIRST_FRACTION))))


def texel_luminance(values):
    """(k,) mean RGB of a pass's values: (k, 3), or (k, 2, 3) split into two parts (their
    sum)."""
    rgb = values.reshape(len(values), -1, 3).sum(axis=1)
    return rgb.mean(axis=1)


def unconverged_texels(values, variances, threshold: float, texels=None):
    """(m,) int64 rows whose relative standard error exceeds `threshold`, and with
    `texels` (their core.texels.TexelSet) every texel beside one in the lightmap.

    values: (k, 3) or (k, 2, 3) float32 a first pass's means; variances: (k,) the
    variance of each mean's luminance.  A texel's few first rays can all agree where its
    neighbours' do not (all of a penumbra texel's first sun samples lit): the neighbours
    catch such edges."""
    luminance = texel_luminance(values).astype(np.float64)
    if not len(luminance):
        return np.zeros(0, np.int64)
    scale = np.maximum(luminance, DARK_FLOOR * max(float(luminance.mean()), 0.0))
    error = np.sqrt(np.maximum(variances.astype(np.float64), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        relative = np.where(scale > 0.0, error / scale, np.where(error > 0.0, np.inf, 0.0))
    noisy = relative > threshold
    if texels is not None:
        noisy = _with_neighbours(noisy, texels)
    return np.flatnonzero(noisy).astype(np.int64)


def _with_neighbours(flags, texels):
    """(k,) bool flags of a TexelSet's texels grown by one texel (8-neighbours) on its
    lightmap."""
    image = np.zeros(texels.width * texels.height, bool)
    image[texels.texel_index] = flags
    image = image.reshape(texels.height, texels.width)
    grown = image.copy()
    grown[1:] |= image[:-1]
    grown[:-1] |= image[1:]
    wide = grown.copy()
    wide[:, 1:] |= grown[:, :-1]
    wide[:, :-1] |= grown[:, 1:]
    return wide.reshape(-1)[texels.texel_index]


def combined_means(first, second, rows, weights_first, weights_second):
    """first (k, …) with rows (m,) replaced by the ray-count weighted mean of first[rows]
    and second (m, …).  weights_*: scalars, or for split values (k, 2, 3) a pair (one
    count per part)."""
    out = np.array(first, dtype=np.float32, copy=True)
    if not len(rows):
        return out
    a = np.asarray(weights_first, np.float64)
    b = np.asarray(weights_second, np.float64)
    if a.ndim:  # one count per part of split values
        a, b = a[None, :, None], b[None, :, None]
    mixed = (a * first[rows].astype(np.float64) + b * second.astype(np.float64)) / (a + b)
    out[rows] = mixed.astype(np.float32)
    return out


def ray_budget_image(texels, rays_per_texel, resolution: int):
    """A picture of the rays each texel received: (res, res, 3) float32 in [0, 1], black
    outside the charts, brightness = rays / the object's most (a debug image)."""
    image = np.zeros((resolution * resolution, 3), np.float32)
    most = max(float(rays_per_texel.max()) if len(rays_per_texel) else 0.0, 1.0)
    image[texels.texel_index] = (rays_per_texel / most)[:, None]
    return image.reshape(resolution, resolution, 3)
