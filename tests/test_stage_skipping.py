"""Stages a bake does not need are not run: a black scene, no bounces, direct light alone,
and AO, which reads no materials, lights or textures."""

import numpy as np
import pytest

from gibake.core import gather, passes
from gibake.core.lights import SceneLights, WorldLight

from gi_scenes import bake_pixels, box_on_floor, covered


@pytest.mark.parametrize("lighting", ["direct", "indirect", "full"])
def test_a_black_scene_bakes_zeros_without_a_ray(lighting):
    geometry, _ = box_on_floor()
    dark = SceneLights([], WorldLight(np.zeros(3)))
    pixels, result = bake_pixels(geometry, dark, lighting=lighting, resolution=16, samples=4, bounces=2)
    assert result.rays == 0
    assert all(np.all(p[..., :3] == 0.0) for p in pixels)
    # Coverage is still the objects' UVs: alpha marks the same texels as a traced bake.
    lit, _ = bake_pixels(*box_on_floor(), lighting="direct", resolution=16, samples=1)
    assert all(np.array_equal(p[..., 3], q[..., 3]) for p, q in zip(pixels, lit))
    assert result.log.warnings == ["the scene has no light at all (no lights, black world): lightmaps are black, "
                                   "nothing was traced"]
    assert [s["object"] for s in result.skipped] == ["Floor", "Box"]


def test_indirect_light_without_bounces_is_black_without_a_ray():
    pixels, result = bake_pixels(*box_on_floor(), lighting="indirect", resolution=16, samples=4, bounces=0)
    assert result.rays == 0 and all(np.all(p[..., :3] == 0.0) for p in pixels)
    assert "0 bounces" in result.log.warnings[0]


def _no_gathers(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a gather ran")

    monkeypatch.setattr(gather, "final_gather_pass", refuse)
    monkeypatch.setattr(gather, "LightmapLevels", refuse)


@pytest.mark.parametrize("method", ["brute", "path", "ic"])
def test_direct_light_runs_no_gather(method, monkeypatch):
    _no_gathers(monkeypatch)
    pixels, result = bake_pixels(*box_on_floor(), lighting="direct", method=method, resolution=16, samples=4,
                                 record_rays=64)
    assert all(covered(p).mean() > 0.1 for p in pixels)


@pytest.mark.parametrize("method", ["brute", "path", "ic"])
def test_full_light_without_bounces_is_the_direct_light(method, monkeypatch):
    direct, _ = bake_pixels(*box_on_floor(), lighting="direct", method=method, resolution=16, samples=4,
                            record_rays=64)
    _no_gathers(monkeypatch)
    monkeypatch.setattr(passes, "_path", lambda *a, **k: (_ for _ in ()).throw(AssertionError("paths ran")))
    full, _ = bake_pixels(*box_on_floor(), lighting="full", method=method, resolution=16, samples=4, bounces=0,
                          record_rays=64)
    assert all(np.array_equal(a, b) for a, b in zip(direct, full))


bpy = pytest.importorskip("bpy")


def test_ao_reads_no_materials_lights_or_textures(monkeypatch, tmp_path):
    """A scene whose every material, light and image would fail to read bakes AO."""
    import blend_builders
    from gibake.addon import export, export_lights
    from gibake.addon.compat import use_nodes
    from gibake.addon.job import BakeJob
    from gibake.core.settings import BakeSettings

    blend_builders.box_on_floor_scene()
    material = bpy.data.materials.new("Textured")
    use_nodes(material)
    image = material.node_tree.nodes.new("ShaderNodeTexImage")
    image.image = bpy.data.images.new("Missing", 4, 4)
    image.image.source, image.image.filepath = "FILE", str(tmp_path / "missing.png")
    material.node_tree.links.new(image.outputs["Color"], material.node_tree.nodes["Principled BSDF"].inputs[0])
    bpy.data.objects["Cube"].data.materials.append(material)
    bpy.ops.object.light_add(type="POINT", location=(0, 0, 3))

    def refuse(*args, **kwargs):
        raise AssertionError("read for an AO bake")

    for module, name in ((export, "_triangle_surfaces"), (export, "MaterialReader"),
                         (export_lights, "export_lights"), (export_lights, "export_world")):
        monkeypatch.setattr(module, name, refuse)
    job = BakeJob(bpy.context, BakeSettings(lighting="ao", resolution=16, samples=4), ["Floor", "Cube"], "UVMap")
    assert all(inst.triangle_albedo is None and not inst.textures for inst in job.instances)
    assert job.result.log.warnings == []
    for _ in job.steps():
        pass
    assert len(job.result.lightmaps) == 2
