"""An environment-texture world: radiance by direction from an equirectangular image, and
importance sampling of it.

Blender's convention, exactly as Cycles' `direction_to_equirectangular` (world +Z up):

    u = (atan2(d.y, d.x) − π) / (−2π) = ½ − atan2(d.y, d.x) / (2π)
    v = (acos(d.z) − π) / (−π)        = 1 − acos(d.z) / π

so u = ½ looks along +X, u = ¼ along +Y, v = 1 (the top row) straight up.  The image is
read as Cycles reads it (core.textures: bilinear or closest, repeat wrapping).

Sampling (pbrt-v4's piecewise-constant 2-D distribution, paired names
`sample_environment` / `environment_pdf`): a pixel is picked with probability ∝ its
luminance × sin θ (the solid angle of its row), the direction uniformly inside the pixel
in (u, v), so the solid-angle pdf is p(u, v) / (2π² sin θ).  The pixel weight takes the
brightest of the pixel and its eight neighbours, because bilinear filtering spreads each
pixel half a pixel into its neighbours: a dark pixel next to a bright one still gets
samples.  Estimators combine these samples with cosine-distributed rays by MIS, so even
a direction of zero pdf here is counted (by the cosine rays).
"""

import math

import numpy as np

from .sampling import sample_discrete
from .textures import LUMINANCE_WEIGHTS, ImageTexture


def equirectangular_uv(directions):
    """(m, 3) directions (need not be unit) → u, v (m,) float64 in [0, 1]."""
    d = np.asarray(directions, dtype=np.float64)
    length = np.maximum(np.linalg.norm(d, axis=-1), 1e-300)
    u = 0.5 - np.arctan2(d[..., 1], d[..., 0]) / (2.0 * math.pi)
    v = 1.0 - np.arccos(np.clip(d[..., 2] / length, -1.0, 1.0)) / math.pi
    return u, v


def equirectangular_direction(u, v):
    """Inverse of equirectangular_uv: φ = π − 2πu, θ = π − πv → (m, 3) float64 unit."""
    phi = math.pi - 2.0 * math.pi * np.asarray(u, dtype=np.float64)
    theta = math.pi - math.pi * np.asarray(v, dtype=np.float64)
    sin_theta = np.sin(theta)
    return np.stack([sin_theta * np.cos(phi), sin_theta * np.sin(phi), np.cos(theta)], axis=-1)


class EnvironmentMap:
    """An equirectangular world.

    pixels: (h, w, 3) float32 radiance (image colour × Background strength), row 0 = v 0
    (the bottom of the image, straight down); interpolation 'Linear' or 'Closest'.
    """

    def __init__(self, pixels, interpolation="Linear", name="environment"):
        self.texture = ImageTexture(name, pixels, interpolation)
        height, width = self.texture.pixels.shape[:2]
        self.width, self.height = width, height
        luminance = np.maximum(self.texture.pixels.astype(np.float64) @ LUMINANCE_WEIGHTS, 0.0)
        padded = np.pad(luminance, 1, mode="wrap")
        brightest = np.max([padded[1 + dy:1 + dy + height, 1 + dx:1 + dx + width]
                            for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0)
        row_sin = np.sin(math.pi * (1.0 - (np.arange(height) + 0.5) / height))
        weights = (brightest * row_sin[:, None]).reshape(-1)
        total = weights.sum()
        # A black image gives a uniform distribution: nothing to find, but no 0/0.
        self.pixel_probabilities = weights / total if total > 0.0 else np.full(weights.size, 1.0 / weights.size)
        self.pixel_cdf = np.cumsum(self.pixel_probabilities)
        self.pixel_cdf[-1] = 1.0
        # Mean radiance over the sphere (solid-angle weighted): what a uniform world of the
        # same power would have; reports and the "is the scene dark" check read it.
        row_weight = np.cos(math.pi * (1.0 - (np.arange(height) + 1.0) / height)) \
            - np.cos(math.pi * (1.0 - np.arange(height) / height))
        self.mean_radiance = np.einsum("h,hwc->c", np.abs(row_weight),
                                       self.texture.pixels.astype(np.float64)) / (2.0 * width)

    def radiance(self, directions):
        """Radiance arriving from each direction (m, 3) → (m, 3) float64."""
        u, v = equirectangular_uv(directions)
        return self.texture.lookup(np.stack([u, v], axis=-1))


def sample_environment(environment: EnvironmentMap, u1, u2):
    """Directions toward the environment with pdf ∝ luminance × solid angle.

    u1 (m,) picks the pixel (and, rescaled, the position across it in v), u2 (m,) the
    position along it in u.  Returns (directions (m, 3) float64 unit, solid-angle pdf (m,)).
    """
    pixel, across = sample_discrete(environment.pixel_cdf, environment.pixel_probabilities, u1)
    probability = environment.pixel_probabilities[pixel]
    row, column = np.divmod(pixel, environment.width)
    u = (column + np.asarray(u2, dtype=np.float64)) / environment.width
    v = (row + across) / environment.height
    directions = equirectangular_direction(u, v)
    return directions, _solid_angle_pdf(environment, probability, v)


def environment_pdf(environment: EnvironmentMap, directions):
    """Solid-angle pdf of sample_environment for directions (m, 3): (m,) float64."""
    u, v = equirectangular_uv(directions)
    column = np.floor(u * environment.width).astype(np.int64) % environment.width
    row = np.clip(np.floor(v * environment.height).astype(np.int64), 0, environment.height - 1)
    probability = environment.pixel_probabilities[row * environment.width + column]
    return _solid_angle_pdf(environment, probability, v)


def _solid_angle_pdf(environment, probability, v):
    # Uniform within a pixel of (u, v) area 1/(w h); dω = 2π² sin θ du dv.
    sin_theta = np.sin(math.pi * (1.0 - v))
    density_uv = probability * (environment.width * environment.height)
    return np.where(sin_theta > 0.0, density_uv / (2.0 * math.pi ** 2 * np.maximum(sin_theta, 1e-300)), 0.0)
