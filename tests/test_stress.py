"""Stress: scale, distance from the origin, degenerate input, fuzzed input, a million
triangles, and the command line on broken scenes.  `make stress` runs all of it (marker
`stress`); the cases not also marked slow run in `make test`.

Every case either bakes finite values in range (AO in [0, 1], light ≥ 0, coverage 0 or
1) or raises the documented core.errors.BakeInputError with one line naming the object.
"""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings as hypothesis_settings, strategies as st

from gibake.core import memory
from gibake.core.bake import BakeResult
from gibake.core.errors import BakeInputError
from gibake.core.frames import frame_bake_steps, scene_frames
from gibake.core.geometry import MeshInstance
from gibake.core.lights import SunLight, WorldLight
from gibake.core.settings import BakeSettings
from gibake.core.texels import rasterize_texels
from gibake.core.unwrap import compute_unwrap

from scenes import box, floor

pytestmark = pytest.mark.stress
HERE = os.path.dirname(os.path.abspath(__file__))
SUN = SunLight("Sun", np.array([0.45, 0.25, -0.86]) / np.linalg.norm([0.45, 0.25, -0.86]), np.full(3, 3.0),
               math.radians(2.0))
SKY = WorldLight(np.array([0.3, 0.4, 0.6]))


def bake_instances(instances, **values):
    """Bake every target of `instances` as the CLI does (float32 frames included):
    [(res, res, 4) pixels] in target order."""
    settings = BakeSettings(**{"margin": 0, "resolution": 16, "samples": 8, "bounces": 1, **values})
    targets = [i for i, inst in enumerate(instances) if inst.is_target]
    result = BakeResult()
    for _ in frame_bake_steps(instances, scene_frames(instances, targets), settings, result, lights=[SUN], world=SKY):
        pass
    by_index = {lm.instance_index: lm.pixels for lm in result.lightmaps}
    return [by_index[i] for i in targets]


def check_pixels(pixels, lighting):
    for p in pixels:
        assert np.all(np.isfinite(p))
        assert set(np.unique(p[..., 3])) <= {0.0, 1.0} and p[..., 3].max() == 1.0
        rgb = p[..., :3][p[..., 3] == 1]
        assert rgb.min() >= 0.0
        if lighting == "ao":
            assert rgb.max() <= 1.0


def box_on_floor(scale=1.0, offset=0.0):
    transform = np.eye(4)
    transform[:3, :3] *= scale
    transform[:3, 3] = offset
    parts = [floor("Floor", half=2.0, is_target=True), box("Box", (-0.5, -0.5, 0), (0.5, 0.5, 1), is_target=True)]
    for part in parts:
        part.matrix_world = transform.copy()
        part.triangle_albedo = np.full((len(part.triangles), 3), 0.7, np.float32)
    return parts


# --- scale and distance ---------------------------------------------------------------

QUICK = [(1e-3, 0.0), (1e4, 0.0), (1.0, 1e5)]
SWEEP = [(1e-3, 0.0), (1e-2, 0.0), (0.1, 0.0), (10.0, 0.0), (100.0, 0.0), (1e3, 0.0), (1e4, 0.0), (1.0, 1e5),
         (1e-3, 1e5)]


def _scaled_case(scale, offset, lighting):
    common = dict(lighting=lighting, samples=16, bounces=2)
    reference = bake_instances(box_on_floor(), ao_distance=1.0, **common)
    other_seed = bake_instances(box_on_floor(), ao_distance=1.0, seed=1, **common)
    pixels = bake_instances(box_on_floor(scale, offset), ao_distance=scale, **common)
    check_pixels(pixels, lighting)
    for p, r, o in zip(pixels, reference, other_seed):
        assert np.array_equal(p[..., 3], r[..., 3])
        covered = r[..., 3] == 1
        difference = np.abs(p[..., :3][covered] - r[..., :3][covered]).mean()
        noise = np.abs(o[..., :3][covered] - r[..., :3][covered]).mean()
        # A scaled or moved scene may differ from the unit one only by float rounding: far
        # less than two seeds differ (ray offsets near a frame's origin stay Cycles' fixed
        # 1/65536, so the smallest scales differ most; README, Stress).
        assert difference <= 0.25 * noise, (scale, offset, difference, noise)
        assert abs(p[..., :3][covered].mean() / r[..., :3][covered].mean() - 1.0) < 0.005


@pytest.mark.parametrize("lighting", ["ao", "full"])
@pytest.mark.parametrize("scale, offset", QUICK)
def test_scale_and_offset_give_the_same_image(scale, offset, lighting):
    _scaled_case(scale, offset, lighting)


@pytest.mark.slow
@pytest.mark.parametrize("lighting", ["ao", "full"])
@pytest.mark.parametrize("scale, offset", [case for case in SWEEP if case not in QUICK])
def test_scale_sweep_gives_the_same_image(scale, offset, lighting):
    _scaled_case(scale, offset, lighting)


# --- degenerate input -------------------------------------------------------------------

def _mesh(name, positions, triangles, uvs=None, normals=None, matrix=None, is_target=True):
    positions = np.asarray(positions, np.float32)
    triangles = np.asarray(triangles, np.int32).reshape(-1, 3)
    if normals is None:
        corners = positions[triangles].astype(np.float64)
        n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        n = np.where(length > 0, n / np.where(length > 0, length, 1), [0.0, 0.0, 1.0])
        normals = np.repeat(n[:, None], 3, axis=1)
    return MeshInstance(name, positions, triangles, np.asarray(normals, np.float32),
                        np.eye(4) if matrix is None else np.asarray(matrix, np.float64),
                        corner_uvs=None if uvs is None else np.asarray(uvs, np.float32), is_target=is_target)


def _with_ground(*targets):
    return [floor("Ground", half=3.0, z=-0.001, is_target=False), *targets]


def _floor_plus(extra_positions, extra_triangles, extra_uvs):
    base = floor("Floor", half=1.0, is_target=True)
    positions = np.concatenate([base.local_positions, np.asarray(extra_positions, np.float32)])
    triangles = np.concatenate([base.triangles, np.asarray(extra_triangles, np.int32) + len(base.local_positions)])
    uvs = np.concatenate([base.corner_uvs, np.asarray(extra_uvs, np.float32)])
    return _mesh("Floor", positions, triangles, uvs)


DEGENERATE = {
    "zero-area and sliver triangles": lambda: [_floor_plus(
        [(0, 0, 0), (0.5, 0, 0), (1, 0, 0), (0, 0, 0.1), (1, 1e-13, 0.1), (2, 0, 0.1)],
        [(0, 1, 2), (3, 4, 5)], [[(0.1, 0.1), (0.2, 0.1), (0.3, 0.1)], [(0.1, 0.5), (0.2, 0.5), (0.3, 0.5)]])],
    "duplicate coincident faces": lambda: [_floor_plus(floor().local_positions, floor().triangles,
                                                       floor().corner_uvs)],
    "open box (non-manifold border), unwrapped": lambda: _with_ground(_mesh(
        "Open", box("Open", (0, 0, 0), (1, 1, 1)).local_positions, box("Open", (0, 0, 0), (1, 1, 1)).triangles[2:])),
    "three faces on one edge, unwrapped": lambda: _with_ground(_mesh(
        "Fin", [(0, 0, 0), (0, 0, 1), (1, 0, 0.5), (-1, 0, 0.5), (0, 1, 0.5)], [(0, 1, 2), (0, 1, 3), (0, 1, 4)])),
    "flipped shading normals": lambda: [_mesh("Floor", floor().local_positions, floor().triangles, floor().corner_uvs,
                                              normals=-floor().corner_normals)],
    "mirrored transform": lambda: [_mesh("Floor", floor().local_positions, floor().triangles, floor().corner_uvs,
                                         matrix=np.diag([-1.0, 1.0, 1.0, 1.0]))],
    "single-texel charts": lambda: [_mesh("Floor", floor().local_positions, floor().triangles,
                                          [[(0.51, 0.51), (0.515, 0.51), (0.51, 0.515)],
                                           [(0.21, 0.71), (0.215, 0.71), (0.21, 0.715)]])],
    "UVs partly outside [0, 1]": lambda: [_mesh("Floor", floor().local_positions, floor().triangles,
                                                floor().corner_uvs + np.float32([0.5, 0.0]))],
}


@pytest.mark.parametrize("lighting", ["ao", "full"])
@pytest.mark.parametrize("case", sorted(DEGENERATE))
def test_degenerate_input_bakes_finite_values(case, lighting):
    pixels = bake_instances(DEGENERATE[case](), lighting=lighting)
    check_pixels(pixels, lighting)
    if case == "single-texel charts":
        assert [int((p[..., 3] == 1).sum()) for p in pixels] == [2]


@pytest.mark.parametrize("resolution", [1, 2])
def test_tiny_lightmaps(resolution):
    for parts in (box_on_floor(), _with_ground(_mesh("Open", box("O", (0, 0, 0), (1, 1, 1)).local_positions,
                                                     box("O", (0, 0, 0), (1, 1, 1)).triangles))):
        pixels = bake_instances(parts, lighting="ao", resolution=resolution)
        check_pixels(pixels, "ao")
        assert all(p.shape == (resolution, resolution, 4) for p in pixels)


REFUSED = {
    "only zero-area faces": (lambda: [_mesh("Flat", [(0, 0, 0), (1, 0, 0), (2, 0, 0)], [(0, 1, 2)],
                                            [[(0, 0), (1, 0), (1, 1)]])], "object 'Flat' has only zero-area faces"),
    "every UV outside [0, 1]": (lambda: [_mesh("Floor", floor().local_positions, floor().triangles,
                                               floor().corner_uvs + np.float32(3.0))],
                                "object 'Floor': its UV map covers no texels"),
    "a NaN vertex": (lambda: [_mesh("Broken", [(0, 0, 0), (1, 0, np.nan), (0, 1, 0)], [(0, 1, 2)],
                                    [[(0, 0), (1, 0), (0, 1)]])], "object 'Broken' has 1 non-finite vertex"),
    "triangle indices out of range": (lambda: [_mesh("Bad", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)],
                                                     [[(0, 0), (1, 0), (0, 1)]])], "object 'Bad' has triangle indices"),
}


@pytest.mark.parametrize("case", sorted(REFUSED))
def test_unbakeable_input_is_one_line_naming_the_object(case):
    build, message = REFUSED[case]
    parts = build()
    if case == "triangle indices out of range":
        parts[0].triangles = np.array([[0, 1, 7]], np.int32)
    with pytest.raises(BakeInputError) as error:
        bake_instances(parts, lighting="ao")
    assert str(error.value).startswith(message) and "\n" not in str(error.value)


def test_an_8192_lightmap_is_refused_by_the_memory_estimate(monkeypatch):
    """8192² is 67 M texels, about 29 GiB by the estimate; a 24 GiB machine refuses it
    before anything is unwrapped or traced."""
    monkeypatch.setattr(memory, "available_memory_bytes", lambda: 24 << 30)
    with pytest.raises(BakeInputError) as error:
        bake_instances(box_on_floor(), lighting="ao", resolution=8192)
    assert str(error.value) == ("resolution 8192 needs about 58.0 GiB for 2 objects, but only 24.0 GiB of memory is "
                                "available")
    with pytest.raises(BakeInputError, match=r"^resolution 8192 needs about 29\.0 GiB, but only 24\.0 GiB"):
        bake_instances(box_on_floor()[:1], lighting="ao", resolution=8192)


# --- property-based fuzzing -------------------------------------------------------------

FUZZ = hypothesis_settings(max_examples=int(os.environ.get("GIBAKE_FUZZ_EXAMPLES", "12")), deadline=None,
                           derandomize=os.environ.get("GIBAKE_FUZZ_EXAMPLES") is None, database=None,
                           suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
coordinate = st.one_of(st.floats(-10.0, 10.0, allow_nan=False), st.sampled_from([0.0, 1.0, 1e-7, -1e-7, 1e4]))


@st.composite
def triangle_soups(draw, max_triangles=12):
    """(positions (v, 3), triangles (t, 3), corner UVs (t, 3, 2) or None): any coordinates,
    shared, repeated or collinear vertices, UVs anywhere around the unit square."""
    count = draw(st.integers(1, max_triangles))
    vertices = draw(st.integers(3, 3 * count))
    positions = np.array(draw(st.lists(st.tuples(coordinate, coordinate, coordinate), min_size=vertices,
                                       max_size=vertices)), np.float32)
    triangles = np.array(draw(st.lists(st.tuples(*[st.integers(0, vertices - 1)] * 3), min_size=count,
                                       max_size=count)), np.int32)
    uvs = None
    if draw(st.booleans()):
        uvs = np.array(draw(st.lists(st.floats(-0.5, 1.5, allow_nan=False), min_size=count * 6,
                                     max_size=count * 6)), np.float32).reshape(count, 3, 2)
    return positions, triangles, uvs


@FUZZ
@given(soup=triangle_soups(), lighting=st.sampled_from(["ao", "direct", "full"]),
       method=st.sampled_from(["brute", "ic", "pbgi"]), resolution=st.integers(1, 12), samples=st.integers(1, 4),
       ao_distance=st.floats(0.0, 20.0), margin=st.integers(0, 3), with_ground=st.booleans())
def test_fuzzed_scenes_bake_in_range_or_refuse(soup, lighting, method, resolution, samples, ao_distance, margin,
                                               with_ground):
    positions, triangles, uvs = soup
    parts = [_mesh("Soup", positions, triangles, uvs)]
    if with_ground:
        parts.insert(0, floor("Ground", half=5.0, z=-0.5, is_target=False))
    try:
        pixels = bake_instances(parts, lighting=lighting, method=method, resolution=resolution, samples=samples,
                                ao_distance=ao_distance, margin=margin, record_rays=16)
    except BakeInputError as error:
        message = str(error)
        assert "\n" not in message and "'Soup'" in message
        assert any(known in message for known in ("only zero-area faces", "covers no texels"))
        return
    check_pixels(pixels, lighting)


@FUZZ
@given(soup=triangle_soups(max_triangles=8), resolution=st.integers(1, 64), padding=st.integers(1, 4),
       quality=st.sampled_from(["fast", "balanced"]))
def test_fuzzed_unwraps_stay_in_the_unit_square(soup, resolution, padding, quality):
    positions, triangles, _ = soup
    corner_uvs, _ = compute_unwrap(positions, triangles, resolution, padding, quality)
    assert corner_uvs.shape == (len(triangles), 3, 2)
    assert np.all(np.isfinite(corner_uvs)) and corner_uvs.min() >= 0.0 and corner_uvs.max() <= 1.0


@FUZZ
@given(uvs=st.lists(st.floats(-2.0, 3.0, allow_nan=False, width=32), min_size=6, max_size=60),
       width=st.integers(1, 32), height=st.integers(1, 32))
def test_fuzzed_uvs_rasterize_to_valid_texels(uvs, width, height):
    corner_uvs = np.array(uvs[:len(uvs) // 6 * 6], np.float32).reshape(-1, 3, 2)
    texels = rasterize_texels(corner_uvs, width, height)
    assert np.all((texels.texel_index >= 0) & (texels.texel_index < width * height))
    assert len(np.unique(texels.texel_index)) == texels.count
    assert np.all(np.isfinite(texels.barycentrics)) and np.allclose(texels.barycentrics.sum(axis=1), 1.0, atol=1e-6)
    assert np.all((texels.barycentrics >= -1e-6) & (texels.barycentrics <= 1 + 1e-6))


@FUZZ
@given(values=st.fixed_dictionaries({
    "resolution": st.one_of(st.integers(-5, 40000), st.floats(allow_nan=True)),
    "samples": st.integers(-3, 1 << 21), "bounces": st.integers(-2, 2000),
    "ao_distance": st.floats(allow_nan=True, allow_infinity=True), "kappa": st.floats(-1.0, 200.0),
    "lighting": st.sampled_from(["ao", "full", "nope"]), "method": st.sampled_from(["brute", "ic", "path", "pbgi", "x"])}))
def test_fuzzed_settings_validate_or_refuse(values):
    settings = BakeSettings(**values)
    try:
        settings.validate()
    except BakeInputError as error:
        assert "\n" not in str(error)


# --- a million triangles ----------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("lighting", ["ao", "full"])
def test_a_million_triangles_within_memory_and_time(lighting):
    """1.08 M triangles (400 buildings and a ground), three targets at 128², in a process of
    its own, within the bounds the README states (Stress), which leave room for a slower
    or busier machine than the one measured."""
    completed = subprocess.run([sys.executable, os.path.join(HERE, "stress_million.py"), lighting],
                               capture_output=True, text=True, timeout=600)
    assert completed.returncode == 0, completed.stderr
    report = json.loads(completed.stdout.strip().splitlines()[-1])
    assert report["triangles"] > 1_000_000 and report["finite"] and report["min"] >= 0.0
    assert report["covered"] == [7616] * 3
    assert report["peak_rss_mb"] < 1500 and report["seconds"] < 180, report
