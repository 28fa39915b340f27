"""UV rasterization, dilation and image files."""

import numpy as np

from gibake.core.dilate import dilate
from gibake.core.images import read_image, write_image
from gibake.core.texels import rasterize_texels


def square_uvs(lo, hi):
    (u0, v0), (u1, v1) = lo, hi
    return np.array([[(u0, v0), (u1, v0), (u1, v1)], [(u0, v0), (u1, v1), (u0, v1)]], np.float32)


def test_full_square_covers_every_texel_once():
    texels = rasterize_texels(square_uvs((0, 0), (1, 1)), 16, 8)
    assert texels.count == 128
    assert np.all(texels.centre_covered)
    assert np.array_equal(texels.texel_index, np.arange(128))


def test_sample_points_are_texel_centres_and_rows_start_at_v0():
    texels = rasterize_texels(square_uvs((0, 0), (1, 1)), 4, 4)
    # Reconstruct the UV of each sample from its barycentrics and compare with the centre.
    uv = square_uvs((0, 0), (1, 1)).astype(np.float64)
    sample_uv = np.einsum("kc,kcd->kd", texels.barycentrics, uv[texels.triangle])
    col, row = texels.texel_index % 4, texels.texel_index // 4
    assert np.allclose(sample_uv, np.c_[(col + 0.5) / 4, (row + 0.5) / 4])


def test_thin_chart_between_texel_centres_still_bakes():
    # A sliver 0.2 texels wide that contains no texel centre.
    res = 32
    u0 = 10.6 / res
    texels = rasterize_texels(square_uvs((u0, 0.1), (u0 + 0.2 / res, 0.9)), res, res)
    assert texels.count > 0
    assert not np.any(texels.centre_covered)
    cols = texels.texel_index % res
    assert np.all(cols == 10)
    # Sample points lie inside the sliver.
    uv = square_uvs((u0, 0.1), (u0 + 0.2 / res, 0.9)).astype(np.float64)
    sample_uv = np.einsum("kc,kcd->kd", texels.barycentrics, uv[texels.triangle])
    assert np.all((sample_uv[:, 0] >= u0) & (sample_uv[:, 0] <= u0 + 0.2 / res))


def test_one_texel_chart():
    res = 64
    texels = rasterize_texels(square_uvs((20.3 / res, 20.3 / res), (20.7 / res, 20.7 / res)), res, res)
    assert texels.count == 1 and texels.texel_index[0] == 20 * res + 20


def test_degenerate_and_outside_uvs_give_no_texels():
    flat = np.zeros((1, 3, 2), np.float32)
    assert rasterize_texels(flat, 8, 8).count == 0
    assert rasterize_texels(square_uvs((2, 2), (3, 3)), 8, 8).count == 0
    nan = np.full((1, 3, 2), np.nan, np.float32)
    assert rasterize_texels(nan, 8, 8).count == 0


def test_overlapping_triangles_each_texel_once():
    uvs = np.concatenate([square_uvs((0, 0), (1, 1)), square_uvs((0.25, 0.25), (0.75, 0.75))])
    texels = rasterize_texels(uvs, 8, 8)
    assert texels.count == 64 and len(np.unique(texels.texel_index)) == 64
    # As Blender's bake rasterizer: where triangles overlap, the last one scanned wins.
    x = (texels.texel_index % 8 + 0.5) / 8
    y = (texels.texel_index // 8 + 0.5) / 8
    inner = (x > 0.25) & (x < 0.75) & (y > 0.25) & (y < 0.75)
    assert inner.sum() == 16
    assert np.all(texels.triangle[inner] >= 2) and np.all(texels.triangle[~inner] < 2)


def test_a_centre_on_a_shared_edge_goes_where_blender_puts_it():
    # Texel centres on a quad's diagonal: Blender tests the point (0.001, 0.002) texels
    # off the centre (CYCLES_PIXEL_BIAS), which lies above the diagonal y = x here, in the
    # triangle (0,0)-(1,1)-(0,1), whatever the order of the two triangles.
    lower = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]
    upper = [[0.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
    for order, upper_index in (([lower, upper], 1), ([upper, lower], 0)):
        texels = rasterize_texels(np.array(order, np.float32), 8, 8)
        x, y = texels.texel_index % 8, texels.texel_index // 8
        on_diagonal = x == y
        assert on_diagonal.sum() == 8
        assert np.all(texels.triangle[on_diagonal] == upper_index)
        assert np.all(texels.centre_covered[on_diagonal])


def test_dilation_grows_by_margin_and_keeps_baked_values():
    values = np.zeros((9, 9, 1), np.float32)
    mask = np.zeros((9, 9), bool)
    values[4, 4] = 0.7
    mask[4, 4] = True
    out, filled = dilate(values, mask, 2)
    assert filled.sum() == 25 and np.allclose(out[filled, 0], 0.7)
    assert out[4, 4, 0] == np.float32(0.7) and np.all(out[~filled] == 0)


def _dilated_by_rule(values, mask, margin):
    """Each pass: every empty texel with a filled 8-neighbour takes their mean (float64)."""
    values, filled = values.astype(np.float64), mask.copy()
    h, w = mask.shape
    for _ in range(margin):
        grown = {}
        for y in range(h):
            for x in range(w):
                if filled[y, x]:
                    continue
                near = [values[yy, xx] for yy in range(max(y - 1, 0), min(y + 2, h))
                        for xx in range(max(x - 1, 0), min(x + 2, w)) if filled[yy, xx]]
                if near:
                    grown[y, x] = np.mean(near, axis=0)
        for (y, x), value in grown.items():
            values[y, x], filled[y, x] = value, True
    return values, filled


def test_dilation_takes_the_mean_of_the_neighbours_filled_by_earlier_passes():
    rng = np.random.default_rng(5)
    values = rng.random((13, 11, 3)).astype(np.float32)
    mask = rng.random((13, 11)) < 0.15
    for margin in (1, 2, 3):
        out, filled = dilate(values, mask, margin)
        expected, expected_filled = _dilated_by_rule(values, mask, margin)
        assert np.array_equal(filled, expected_filled) and filled.sum() > mask.sum()
        assert np.allclose(out[filled], expected[filled], rtol=1e-6, atol=0)
        assert np.array_equal(out[mask], values[mask]) and np.all(out[~filled] == values[~filled])


def test_exr_round_trip_keeps_orientation(tmp_path):
    pixels = np.zeros((4, 6, 4), np.float32)
    pixels[0, 0] = (1, 0, 0, 1)  # row 0 = v 0 = bottom
    pixels[3, 5] = (0, 1, 0, 1)
    path = str(tmp_path / "t.exr")
    write_image(path, pixels)
    assert np.array_equal(read_image(path), pixels)
    import OpenImageIO as oiio

    raw = oiio.ImageInput.open(path)
    top_first = raw.read_image(format=oiio.FLOAT)
    raw.close()
    # In the file the top row comes first, so our bottom-left red texel is its last row.
    assert tuple(top_first[3, 0]) == (1, 0, 0, 1)
