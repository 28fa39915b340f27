"""Indirect (and full) light against Cycles' Diffuse bake with Indirect (and Direct).

Every object shades with a Diffuse BSDF of albedo 0.8 in both bakers, so the bounces are
Lambertian on both sides (a Principled BSDF's specular layer takes ~4 % of the bounced
energy in Cycles, which gibake's diffuse-only surfaces do not model yet).  Cycles' indirect
clamp is off.  512 samples each: path-traced indirect light is noisier than direct, and
the bounds (1 % on the mean, 3 % on the 5×5-blurred relative RMSE, over all covered
texels) hold with room to spare at that count (measured: 0.1–0.4 %, ≤ 2 %).
"""

import math

import pytest

bpy = pytest.importorskip("bpy")

from gibake.addon.cli import run  # noqa: E402
from gibake.addon.compat import use_nodes  # noqa: E402

import blend_builders  # noqa: E402
from test_cycles_direct import assert_light_matches  # noqa: E402

RES = 32
PBGI_RES = 128
SAMPLES = 512
OBJECTS = ("Floor", "Cube", "Ball")


def build(kind):
    blend_builders.box_on_floor_scene()
    scene = bpy.context.scene
    scene.world = None
    scene.cycles.sample_clamp_indirect = 0.0
    scene.cycles.diffuse_bounces = 3
    if kind == "sky":
        world = bpy.data.worlds.new("Sky")
        use_nodes(world)
        world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.5, 0.6, 0.8, 1.0)
        scene.world = world
        return
    data = bpy.data.lights.new("Light", "SUN" if kind == "sun" else "POINT")
    data.energy = 3.0 if kind == "sun" else 500.0
    if kind == "point":
        data.shadow_soft_size = 0.2
    light = bpy.data.objects.new("Light", data)
    scene.collection.objects.link(light)
    light.location = (0.8, -0.6, 2.5)
    light.rotation_euler = (math.radians(30), math.radians(10), 0.0)


_references = {}


def reference_of(kind, passes, resolution):
    """Cycles' bake of the scene `kind` ({object: pixels}) at `resolution`, once per test
    run; the scene is left built."""
    build(kind)
    key = (kind, resolution)
    if key not in _references:
        _references[key] = {name: blend_builders.cycles_bake(bpy.data.objects[name], resolution, SAMPLES,
                                                             "DIFFUSE", passes, diffuse_bsdf=True)
                            for name in OBJECTS}
    return _references[key]


@pytest.mark.parametrize("kind,passes,lighting", [
    ("sun", {"INDIRECT"}, "indirect"),
    ("sky", {"INDIRECT"}, "indirect"),
    ("point", {"DIRECT", "INDIRECT"}, "full"),
])
def test_indirect_light_matches_cycles(tmp_path, kind, passes, lighting):
    reference = reference_of(kind, passes, RES)
    bake_and_compare(tmp_path, reference, lighting, "brute", RES)


# PBGI's error is bias at the texel scale (its surfels radiate each texel's value over the
# texel's square): on these scenes at 32² the ball's underside reads +3.5 % over brute
# force, at 128² +0.8 %.  Measured at 128² against Cycles: mean +0.63 % (sun), +0.29 %
# (sky), +0.05 % (point, full light).
@pytest.mark.slow
@pytest.mark.parametrize("kind,passes,lighting", [
    ("sun", {"INDIRECT"}, "indirect"),
    ("sky", {"INDIRECT"}, "indirect"),
    ("point", {"DIRECT", "INDIRECT"}, "full"),
])
def test_pbgi_matches_cycles(tmp_path, kind, passes, lighting):
    """The issue's bounds for PBGI: mean within 1 %, 5×5-blurred relative RMSE within 5 %."""
    reference = reference_of(kind, passes, PBGI_RES)
    bake_and_compare(tmp_path, reference, lighting, "pbgi", PBGI_RES, blur_bound=0.05)


def bake_and_compare(tmp_path, reference, lighting, method, resolution, **bounds):
    code = run(["bake", "--lighting", lighting, "--method", method, "--objects", *OBJECTS, "--uv-map", "UVMap",
                "--samples", str(SAMPLES), "--margin", "0", "--resolution", str(resolution), "--out", str(tmp_path),
                "--quiet"], with_scene=False)
    assert code == 0
    assert_light_matches(reference, tmp_path, **bounds)
