"""Point-based GI's known artifacts, each against brute force or an analytic answer:
contacts (leaks, over-darkening), convex edges (over-occlusion), chart seams, popping
between neighbouring texels, thin two-sided sheets (NaN); and its determinism, bounces,
memory and settings."""

import math

import numpy as np
import pytest

from gibake.core.ao import ao_brute_force
from gibake.core.contact import contact_probe_for
from gibake.core.geometry import build_scene_geometry
from gibake.core.pbgi import PbgiSettings
from gibake.core.pbgi_points import TargetTexels, build_surfel_cloud, texel_spacing
from gibake.core.pbgi_tree import MODES, build_tree
from gibake.core.texels import rasterize_texels, texel_surface
from gibake.core.tracer import Tracer
from scenes import box, floor, quad

from pbgi_helpers import FINE, pbgi_scene, world_points

RES = 24


def brute_ao(instances, resolution, distance, samples=2048, seed=3):
    """Brute-force AO per target (list of (k,) arrays), the estimator PBGI must match."""
    geometry = build_scene_geometry(list(instances))
    out = []
    with Tracer(geometry.vertices, geometry.triangles, 2) as tracer:
        for index, inst in enumerate(instances):
            if not inst.is_target:
                continue
            kept = geometry.kept_local_triangles[index]
            texels = rasterize_texels(np.asarray(inst.corner_uvs)[kept], resolution, resolution)
            surface = texel_surface(texels, geometry, geometry.instance_triangle_ranges[index][0])
            probe = contact_probe_for(geometry, index)
            out.append(ao_brute_force(tracer, surface, samples, distance, seed=seed, contact_probe=probe))
            if probe is not None:
                probe.tracer.close()
    return out


def box_on_floor(gap=0.0):
    return [floor("Floor", half=2.0, is_target=True),
            box("Box", [-0.5, -0.5, gap], [0.5, 0.5, 1.0 + gap], is_target=True)]


def test_contact_neither_leaks_nor_darkens_the_floor_around_a_box():
    """Floor texels under the box bake 0; along its outline PBGI's AO follows brute force's
    (a receiver on an occluding disk would see light through it; surfels sticking out from
    under the box would darken the ring)."""
    instances = box_on_floor()
    scene, geometry, surfaces = pbgi_scene(instances, RES)
    ao = scene.split_rows(scene.ambient_occlusion(2.0))
    reference = brute_ao(instances, RES, 2.0)
    points = world_points(geometry, surfaces[0])
    inside = np.all(np.abs(points[:, :2]) < 0.5 - 0.6 * (4.0 / RES), axis=1)
    assert np.all(ao[0][inside] == 0.0)
    ring = ~inside & np.all(np.abs(points[:, :2]) < 0.5 + 3 * (4.0 / RES), axis=1)
    difference = ao[0][ring] - reference[0][ring]
    # Brute force's own noise at 2048 rays is ~0.01 per texel.
    assert abs(difference.mean()) < 0.01
    assert np.abs(difference).max() < 0.05


def test_texels_across_the_contact_outline_bake_their_free_share():
    """At 20² the box's outline cuts the floor's texels: each bakes its free share × the AO
    of its free part, as brute force's footprint mean does.  Its 2 × 2 free points alone
    would round the share to quarters (rms 0.039, max 0.12 against brute force)."""
    from gibake.core.contact import PARTIAL
    from gibake.core.texel_rays import contact_states

    instances = box_on_floor()
    scene, geometry, surfaces = pbgi_scene(instances, 20)
    ao = scene.split_rows(scene.ambient_occlusion(2.0))
    reference = brute_ao(instances, 20, 2.0, samples=4096)
    probe = contact_probe_for(geometry, 0)
    partial = contact_states(probe, surfaces[0]) == PARTIAL
    probe.tracer.close()
    assert partial.sum() >= 16
    difference = ao[0][partial] - reference[0][partial]
    # Brute force's own noise at 4096 rays is ~0.007 per texel.
    assert np.sqrt(np.mean(difference ** 2)) < 0.025
    assert np.abs(difference).max() < 0.08


def test_convex_edges_are_not_over_occluded():
    """The box's top sees only the sky (AO 1 exactly); the floor beside it matches brute
    force: clusters are drawn as the hulls of their pieces, never enlarged disks."""
    instances = box_on_floor()
    scene, geometry, surfaces = pbgi_scene(instances, RES)
    ao = scene.split_rows(scene.ambient_occlusion(2.0))
    box_points = world_points(geometry, surfaces[1])
    top = surfaces[1].geometric_normals[:, 2] > 0.99
    assert np.all(ao[1][top] > 0.999)
    reference = brute_ao(instances, RES, 2.0)
    side = (np.abs(surfaces[1].geometric_normals[:, 2]) < 0.01) & (box_points[:, 2] > 0.05)
    difference = ao[1][side] - reference[1][side]
    assert abs(difference.mean()) < 0.01
    assert np.abs(difference).max() < 0.04


def test_thin_gap_under_a_box_is_dark_not_leaking():
    """A box floating 2 mm over the floor: under it the floor sees almost nothing."""
    instances = box_on_floor(gap=0.002)
    scene, geometry, surfaces = pbgi_scene(instances, RES)
    ao = scene.split_rows(scene.ambient_occlusion(2.0))
    points = world_points(geometry, surfaces[0])
    deep = np.all(np.abs(points[:, :2]) < 0.3, axis=1)
    assert deep.any() and ao[0][deep].max() < 0.02


def two_halves():
    """A 4 × 4 floor as two objects meeting at x = 0, each on its own lightmap: a seam."""
    uv = [(0, 0), (1, 0), (1, 1), (0, 1)]
    return [quad("Left", [(-2, -2, 0), (0, -2, 0), (0, 2, 0), (-2, 2, 0)], uv_corners=uv, is_target=True),
            quad("Right", [(0, -2, 0), (2, -2, 0), (2, 2, 0), (0, 2, 0)], uv_corners=uv, is_target=True)]


@pytest.mark.parametrize("stride,bound", [(1, 1e-3), (4, 1.5e-3)])
def test_chart_seams_leave_no_step(stride, bound):
    """Texels either side of a seam between two lightmaps read the same light: every piece
    of surface up to the seam has its surfel, so neither side sees a gap.  The receiver
    lattice (stride 4) interpolates within its tolerance, which may add a little."""
    wall = quad("Wall", [(-2, 1.0, 0), (-2, 1.0, 1.5), (2, 1.0, 1.5), (2, 1.0, 0)])
    scene, geometry, surfaces = pbgi_scene(two_halves() + [wall], 32, **{**FINE, "lattice_stride": stride})
    ao = scene.split_rows(scene.ambient_occlusion(np.inf))
    left, right = (world_points(geometry, s) for s in surfaces)
    # The scene is symmetric about the seam: each left texel within 0.3 of it has a mirror.
    near = np.flatnonzero((left[:, 0] > -0.3) & (left[:, 1] < 0.95))
    mirror = left[near] * np.array([-1.0, 1.0, 1.0])
    match = np.argmin(np.linalg.norm(right[None, :, :] - mirror[:, None, :], axis=2), axis=1)
    assert np.linalg.norm(right[match] - mirror, axis=1).max() < 1e-4
    np.testing.assert_allclose(ao[0][near], ao[1][match], atol=bound)


def test_no_popping_along_a_profile_in_front_of_a_wall():
    """A floor's AO rising with distance from a wall: texel by texel within 0.4 % of the
    exact profile, and the error smooth, so changes of the cut between neighbouring
    texels leave no visible steps."""
    wall = quad("Wall", [(-30, 0.0, 0), (-30, 0.0, 1.0), (30, 0.0, 1.0), (30, 0.0, 0)])
    ground = quad("Ground", [(-0.25, 0.05, 0), (0.25, 0.05, 0), (0.25, 2.05, 0), (-0.25, 2.05, 0)],
                  uv_corners=[(0, 0), (1, 0), (1, 1), (0, 1)], is_target=True)
    scene, geometry, (surface,) = pbgi_scene([ground, wall], 64, **FINE)
    ao = scene.split_rows(scene.ambient_occlusion(np.inf))[0]
    d = world_points(geometry, surface)[:, 1]
    h = 1.0
    expected = 1.0 - 0.5 * (1.0 - d / np.hypot(d, h))
    np.testing.assert_allclose(ao, expected, atol=4e-3)
    # Along the middle column the error changes by less than 0.1 % from texel to texel.
    column = np.abs(world_points(geometry, surface)[:, 0]) < 0.01
    order = np.argsort(d[column])
    steps = np.diff((ao - expected)[column][order])
    assert np.abs(steps).max() < 1e-3


@pytest.mark.parametrize("mode", MODES)
def test_thin_two_sided_sheets_give_no_nan(mode):
    """Two open sheets 0.1 mm apart: clusters holding both sides have Σ a·n ≈ 0, which a
    mean-normal disk cannot normalize; every mode stays finite and occludes."""
    sheets = [quad(f"Sheet{k}", [(-1, -1, 1 + dz), (1, -1, 1 + dz), (1, 1, 1 + dz), (-1, 1, 1 + dz)])
              for k, dz in enumerate((0.0, 1e-4))]
    scene, _, _ = pbgi_scene([floor("Floor", half=2.0, is_target=True)] + sheets, 16, cluster_mode=mode)
    ao = scene.split_rows(scene.ambient_occlusion(np.inf))[0]
    light = scene.split_rows(scene.gather(np.ones((scene.cloud.row_count, 3), np.float32)))[0]
    assert np.all(np.isfinite(ao)) and np.all(np.isfinite(light))
    assert ao.min() >= 0.0 and ao.max() <= 1.0
    assert ao.min() < 0.7  # the sheets do occlude the floor under them


def test_same_result_for_any_thread_count_and_chunking(monkeypatch):
    import gibake.core.pbgi as pbgi

    instances = box_on_floor()
    results = []
    for threads, chunk in ((1, 256), (2, 256), (2, 37)):
        monkeypatch.setattr(pbgi, "RECEIVERS_PER_ITEM", chunk)
        scene, _, _ = pbgi_scene(instances, 16, threads=threads, lattice_stride=2)
        direct = np.ones((scene.cloud.row_count, 3), np.float32)
        results.append(scene.indirect(direct, 2))
    np.testing.assert_array_equal(results[0], results[1])
    np.testing.assert_array_equal(results[0], results[2])


def test_recorded_bounces_equal_rendered_bounces():
    """Re-reading the weights each receiver saw gives what rendering again gives."""
    instances = box_on_floor()
    direct = None
    out = []
    for budget in (1 << 30, 0):
        scene, _, _ = pbgi_scene(instances, 16, record_budget_bytes=budget)
        direct = np.random.default_rng(1).random((scene.cloud.row_count, 3)).astype(np.float32)
        out.append(scene.indirect(direct, 3))
        assert (scene.records is not None) == (budget > 0)
    np.testing.assert_allclose(out[0], out[1], rtol=1e-5, atol=1e-7)


def test_covered_texels_take_the_whole_image_dilation_within_their_window():
    from types import SimpleNamespace

    from gibake.core.dilate import dilate
    from gibake.core.pbgi import COVERED_FILL_TEXELS, CoveredFill

    rng = np.random.default_rng(11)
    width, height, start = 20, 16, 7
    texel_index = np.flatnonzero(rng.random(width * height) < 0.8)  # the rest: outside every chart
    texels = SimpleNamespace(texel_index=texel_index, width=width, height=height, count=len(texel_index))
    y, x = np.divmod(texel_index, width)
    free = ~((y >= 5) & (y < 9) & (x >= 6) & (x < 12) & (rng.random(len(texel_index)) < 0.9))
    light = rng.random((start + len(texel_index) + 3, 3)).astype(np.float32)
    image = np.zeros((width * height, 3), np.float32)
    image[texel_index] = light[start:start + len(texel_index)]
    mask = np.zeros(width * height, bool)
    mask[texel_index[free]] = True
    whole, _ = dilate(image.reshape(height, width, 3), mask.reshape(height, width), COVERED_FILL_TEXELS)
    fill = CoveredFill.of(texels, free, start)
    assert fill.mask.size < width * height  # a window, not the image
    out = light.copy()
    fill.apply(out)
    covered = np.flatnonzero(~free)
    assert np.array_equal(out[start + covered], whole.reshape(-1, 3)[texel_index[covered]])
    assert np.array_equal(np.delete(out, start + covered, axis=0), np.delete(light, start + covered, axis=0))


def test_lattice_interpolates_only_where_light_is_smooth():
    """AO of a floor round a box on the lattice of every 4th texel: most of the open floor
    interpolated, the result within 1 % of rendering every texel (near the box, where AO
    changes fast, the corners disagree and texels are rendered)."""
    instances = box_on_floor()
    scenes = [pbgi_scene(instances, 32, lattice_stride=stride, lattice_tolerance=0.01)[0] for stride in (1, 4)]
    full, sparse = (np.concatenate(s.split_rows(s.ambient_occlusion(1.0))) for s in scenes)
    floor_texels = scenes[0].cloud.target_row_offsets[1]
    assert scenes[1].stats.interpolated_texels > 0.4 * floor_texels
    assert np.abs(sparse - full).max() < 0.01


def test_memory_of_surfels_and_tree_for_two_million_texels_stays_under_1_gb():
    """Bytes per texel of cloud and tree on a box on a floor, times 2 M texels."""
    instances = box_on_floor()
    geometry = build_scene_geometry(instances)
    targets = []
    for index, inst in enumerate(instances):
        kept = geometry.kept_local_triangles[index]
        targets.append(TargetTexels(index, inst.corner_uvs, 128,
                                    rasterize_texels(np.asarray(inst.corner_uvs)[kept], 128, 128)))
    cloud = build_surfel_cloud(geometry, targets, texel_spacing(geometry, targets))
    tree = build_tree(cloud)
    texels = sum(t.texels.count for t in targets)
    per_texel = (cloud.nbytes + tree.nbytes) / texels
    assert per_texel * 2e6 < 1 << 30, per_texel


@pytest.mark.parametrize("bad", [dict(max_solid_angle=0.0), dict(raster_resolution=7), dict(lattice_stride=3),
                                 dict(surfel_density=-1.0), dict(edge_points=0), dict(lattice_tolerance=-0.1)])
def test_bad_settings_raise_one_line(bad):
    with pytest.raises(ValueError) as error:
        PbgiSettings(**bad).validate()
    assert "\n" not in str(error.value)


@pytest.mark.slow
def test_error_falls_as_the_cut_tightens_and_the_raster_grows():
    """AO of a box on a floor against brute force at 8192 rays: the error with the
    default cut is well below a coarse cut's, and a fine cut with a larger raster lower
    still (docs/pbgi.md has the curve)."""
    instances = box_on_floor()
    # Two references with their own seeds: their difference is the reference's own noise,
    # taken out of every error (it is of the size of PBGI's error at fine cuts).
    a, b = (np.concatenate(brute_ao(instances, RES, 2.0, samples=8192, seed=seed)) for seed in (3, 4))
    reference, noise = 0.5 * (a + b), float(np.mean((a - b) ** 2) / 4)
    errors = {}
    for omega, raster in ((1.0, 6), (0.3, 10), (0.1, 10), (0.03, 16)):
        # Every texel rendered: the lattice's interpolation error (its tolerance) is not
        # the cut's and would hide it.
        scene, _, _ = pbgi_scene(instances, RES, max_solid_angle=omega, raster_resolution=raster, lattice_stride=1)
        ao = np.concatenate(scene.split_rows(scene.ambient_occlusion(2.0)))
        errors[omega] = math.sqrt(max(np.mean((ao - reference) ** 2) - noise, 0.0))
    assert errors[1.0] > errors[0.3] > errors[0.03], errors
    assert errors[0.1] < 0.6 * errors[1.0], errors
