"""gibake's AO against Cycles' AO bake of the same scene on the same UV map.

Cycles bakes at 1024 samples without adaptive stopping; gibake at 1024 rays per texel.  The
per-texel noise of each is ≈ sqrt(p(1 − p)/1024) ≤ 0.016, so the mean signed difference
over thousands of texels is far inside 0.005 unless the conventions differ (distance,
normals, contact, orientation), and after a 5×5 box blur the noise RMSE drops to ≈ 0.005,
well inside 0.02.
"""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from gibake.addon.cli import run  # noqa: E402
from gibake.core.images import read_image  # noqa: E402

import blend_builders  # noqa: E402

RES = 64
SAMPLES = 1024


def masked_box_blur(values, mask, size=5):
    """Mean over the size×size window of the masked texels (normalized convolution)."""
    pad = size // 2
    v = np.pad(np.where(mask, values, 0.0), pad)
    m = np.pad(mask.astype(np.float64), pad)
    total = np.zeros_like(values, dtype=np.float64)
    weight = np.zeros_like(values, dtype=np.float64)
    h, w = values.shape
    for dy in range(size):
        for dx in range(size):
            total += v[dy:dy + h, dx:dx + w]
            weight += m[dy:dy + h, dx:dx + w]
    return total / np.maximum(weight, 1)


@pytest.mark.parametrize("world", [True, False], ids=["world-distance", "no-world"])
def test_ao_matches_cycles_bake(tmp_path, world):
    blend_builders.box_on_floor_scene(ao_distance=1.0)
    if not world:
        bpy.context.scene.world = None  # Cycles then bounds AO rays by nothing
    cycles = {
        name: blend_builders.cycles_bake_ao(bpy.data.objects[name], RES, SAMPLES)
        for name in ("Floor", "Cube", "Ball")
    }
    code = run(["bake", "--uv-map", "UVMap", "--samples", str(SAMPLES), "--margin", "0",
                "--resolution", str(RES), "--out", str(tmp_path), "--quiet"], with_scene=False)
    assert code == 0
    for name, reference in cycles.items():
        ours = read_image(str(tmp_path / f"{name}.exr"))
        # Blender itself loads the file onto the same texels (row 0 = v 0).
        loaded = bpy.data.images.load(str(tmp_path / f"{name}.exr"))
        blender_pixels = np.empty(RES * RES * 4, np.float32)
        loaded.pixels.foreach_get(blender_pixels)
        assert np.allclose(blender_pixels.reshape(RES, RES, 4), ours, atol=1e-6), name
        both = (reference[..., 3] == 1.0) & (ours[..., 3] == 1.0)
        # Every texel Cycles bakes, gibake bakes too (gibake adds conservative edge texels).
        assert np.array_equal(both, reference[..., 3] == 1.0), name
        assert both.sum() > 1000
        diff = ours[..., 0] - reference[..., 0]
        assert abs(diff[both].mean()) < 0.005, name
        blurred = masked_box_blur(ours[..., 0], both) - masked_box_blur(reference[..., 0], both)
        assert np.sqrt(np.mean(blurred[both] ** 2)) < 0.02, name
