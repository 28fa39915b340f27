"""The Blender extension through the bpy module: operator, images, materials, remove, cancel."""

import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import gibake  # noqa: E402
from gibake.addon.compat import NODE_TREES_ALWAYS_USED, use_nodes, uses_nodes  # noqa: E402

import blend_builders  # noqa: E402


@pytest.fixture
def registered():
    gibake.register()
    yield
    gibake.unregister()


def tree_signature(material):
    """Everything about a node tree that a restore must bring back."""
    if material is None or material.node_tree is None:
        return (material.name if material else None, uses_nodes(material) if material else None)
    tree = material.node_tree
    nodes = []
    for node in sorted(tree.nodes, key=lambda n: n.name):
        inputs = []
        for socket in node.inputs:
            value = getattr(socket, "default_value", None)
            try:
                value = tuple(value)
            except TypeError:
                pass
            inputs.append((socket.identifier, value))
        nodes.append((node.name, node.bl_idname, tuple(node.location), node.parent.name if node.parent else None,
                      tuple(inputs)))
    links = sorted((l.from_node.name, l.from_socket.identifier, l.to_node.name, l.to_socket.identifier)
                   for l in tree.links)
    return (material.name, uses_nodes(material), tuple(nodes), tuple(links))


def scene_signature():
    return {
        "materials": sorted(tree_signature(m) for m in bpy.data.materials),
        "slots": {o.name: [(s.link, s.material.name if s.material else None) for s in o.material_slots]
                  for o in bpy.data.objects},
        "images": sorted(i.name for i in bpy.data.images),
        "uv_maps": {m.name: list(m.uv_layers.keys()) for m in bpy.data.meshes},
    }


def build_scene():
    blend_builders.box_on_floor_scene()
    shared = bpy.data.materials.new("Shared")
    use_nodes(shared)
    tex = shared.node_tree.nodes.new("ShaderNodeTexChecker")
    shared.node_tree.links.new(tex.outputs["Color"], shared.node_tree.nodes["Principled BSDF"].inputs["Base Color"])
    bpy.data.objects["Cube"].data.materials.append(shared)
    bpy.data.objects["Ball"].data.materials.append(shared)
    plain = bpy.data.materials.new("Plain")
    use_nodes(plain)
    bpy.data.objects["Floor"].data.materials.append(plain)
    # A linked duplicate of the cube: a multi-user mesh.
    twin = bpy.data.objects.new("CubeTwin", bpy.data.objects["Cube"].data)
    twin.location = (1.5, 1.2, 0.5)
    bpy.context.scene.collection.objects.link(twin)
    # An object with no material at all.
    blend_builders.add_mesh("cube", "Bare", size=0.5, location=(-1.2, -1.2, 0.25))
    scene = bpy.context.scene
    scene.gibake.resolution = 32
    scene.gibake.samples = 16
    return scene


def test_bake_operator_images_materials_and_remove(registered, tmp_path):
    scene = build_scene()
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))
    before = scene_signature()
    assert bpy.ops.gibake.bake() == {"FINISHED"}

    names = ["Ball", "Bare", "Cube", "CubeTwin", "Floor"]
    for name in names:
        image = bpy.data.images[f"{name}_gibake_ao"]
        assert image.size[0] == 32
        path = bpy.path.abspath(image.filepath)
        assert os.path.dirname(path) == str(tmp_path / "gibake") and os.path.exists(path)
        pixels = np.empty(32 * 32 * 4, np.float32)
        image.pixels.foreach_get(pixels)
        assert pixels.reshape(-1, 4)[:, 3].max() == 1.0 and np.all(np.isfinite(pixels))
    # Each object shows its own lightmap through its own material (copies for shared ones).
    shown = {}
    for name in names:
        obj = bpy.data.objects[name]
        for slot in obj.material_slots:
            frame = slot.material.node_tree.nodes["GIBake"]
            images = [n.image.name for n in slot.material.node_tree.nodes
                      if n.type == "TEX_IMAGE" and n.parent == frame]
            shown.setdefault(name, set()).update(images)
    assert shown == {name: {f"{name}_gibake_ao"} for name in names}
    cube_tree = bpy.data.objects["Cube"].material_slots[0].material.node_tree
    base = cube_tree.nodes["Principled BSDF"].inputs["Base Color"]
    assert base.links[0].from_node.type == "MIX" and base.links[0].from_node.blend_type == "MULTIPLY"
    assert "GIBake" in bpy.data.objects["Cube"].data.uv_layers

    # Re-baking replaces, never duplicates.
    assert bpy.ops.gibake.bake() == {"FINISHED"}
    assert len([i for i in bpy.data.images if i.name.startswith("Cube_gibake_ao")]) == 1
    assert len([n for n in cube_tree.nodes if n.type == "FRAME"]) == 1

    assert bpy.ops.gibake.remove_lightmaps() == {"FINISHED"}
    after = scene_signature()
    assert after["materials"] == before["materials"]
    assert after["slots"] == before["slots"]
    assert after["images"] == before["images"]


def test_cancel_mid_bake_leaves_scene_unchanged(registered, tmp_path):
    from gibake.addon.job import job_from_panel

    scene = build_scene()
    scene.gibake.samples = 256
    before = scene_signature()
    job = job_from_panel(bpy.context)
    steps = job.steps()
    next(steps)
    next(steps)
    steps.close()
    assert scene_signature() == before


def test_presets_set_numbers_and_settings_are_scriptable(registered):
    scene = build_scene()
    bpy.ops.gibake.apply_preset(preset="DRAFT")
    assert (scene.gibake.samples, scene.gibake.resolution, scene.gibake.denoise) == (32, 128, False)
    bpy.ops.gibake.apply_preset(preset="MEDIUM")
    assert (scene.gibake.samples, scene.gibake.resolution, scene.gibake.denoise) == (128, 256, True)
    scene.gibake.lighting = "AO"
    scene.gibake.method = "BRUTE"
    with pytest.raises(TypeError):
        scene.gibake.lighting = "NOPE"


def test_texel_density_and_object_override(registered):
    from gibake.addon.apply import resolution_by_density

    scene = build_scene()
    floor = bpy.data.objects["Floor"]  # 4 m × 4 m: sqrt(16) = 4 m per side
    assert resolution_by_density(floor, 32.0, 16, 4096) == 128
    assert resolution_by_density(floor, 1000.0, 16, 1024) == 1024
    floor.gibake.override_resolution = True
    floor.gibake.resolution = 16
    bpy.data.objects["Ball"].gibake.include = False
    assert bpy.ops.gibake.bake() == {"FINISHED"}
    assert bpy.data.images["Floor_gibake_ao"].size[0] == 16
    assert "Ball_gibake_ao" not in bpy.data.images


def test_unsaved_file_packs_images(registered):
    scene = build_scene()
    assert not bpy.data.filepath
    assert bpy.ops.gibake.bake() == {"FINISHED"}
    assert bpy.data.images["Cube_gibake_ao"].packed_file is not None


def test_register_twice():
    for _ in range(2):
        gibake.register()
        assert hasattr(bpy.types.Scene, "gibake")
        gibake.unregister()
        assert not hasattr(bpy.types.Scene, "gibake")


def test_enabling_loads_no_heavy_module():
    # Enabling must be instant: NumPy comes with Blender, but numba, Embree, xatlas and
    # OpenImageIO load only when a bake starts.
    import subprocess
    import sys

    code = ("import sys, bpy, gibake\n"
            "gibake.register()\n"
            "print('LOADED', sorted(m for m in ('numba', 'llvmlite', 'embreex', 'xatlas', 'OpenImageIO')"
            " if m in sys.modules), flush=True)")
    # The exit code is not checked: the bpy module may crash while shutting down.
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert "LOADED []" in done.stdout.splitlines(), done.stdout[-2000:] + done.stderr[-2000:]


def sun_lit_scene():
    """build_scene() with a sun in it: (scene, the sun object)."""
    scene = build_scene()
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    scene.collection.objects.link(sun)
    return scene, sun


def test_direct_light_bake_from_the_operator(registered):
    scene, sun = sun_lit_scene()
    sun.data.energy = 2.0
    scene.world = None  # the sun alone (a new world's grey colour would add its own light)
    scene.gibake.lighting = "DIRECT"
    assert bpy.ops.gibake.bake() == {"FINISHED"}
    image = bpy.data.images["Floor_gibake_direct"]
    pixels = np.empty(32 * 32 * 4, np.float32)
    image.pixels.foreach_get(pixels)
    covered = pixels.reshape(-1, 4)[:, 3] == 1.0
    # A sun straight down on an open floor: E/π = 2/π where nothing stands in the way.
    assert abs(np.percentile(pixels.reshape(-1, 4)[covered, 0], 90) - 2.0 / np.pi) < 1e-3
    assert bpy.ops.gibake.remove_lightmaps() == {"FINISHED"}


def test_full_light_bake_uses_the_scene_bounces(registered):
    scene, _ = sun_lit_scene()
    scene.world = None
    before = scene_signature()
    scene.gibake.lighting = "FULL"
    scene.cycles.diffuse_bounces = 0  # no bounce: full light equals direct light
    assert bpy.ops.gibake.bake() == {"FINISHED"}
    full = np.empty(32 * 32 * 4, np.float32)
    bpy.data.images["Floor_gibake_full"].pixels.foreach_get(full)
    scene.gibake.lighting = "DIRECT"
    assert bpy.ops.gibake.bake() == {"FINISHED"}
    direct = np.empty(32 * 32 * 4, np.float32)
    bpy.data.images["Floor_gibake_direct"].pixels.foreach_get(direct)
    assert np.array_equal(full, direct)
    scene.cycles.diffuse_bounces = 2
    scene.gibake.lighting = "FULL"
    assert bpy.ops.gibake.bake() == {"FINISHED"}
    bounced = np.empty(32 * 32 * 4, np.float32)
    bpy.data.images["Floor_gibake_full"].pixels.foreach_get(bounced)
    assert bounced.reshape(-1, 4)[:, 0].mean() > direct.reshape(-1, 4)[:, 0].mean()  # light off the boxes
    # The light map is what the surface shows: emission of base colour × lightmap.
    tree = bpy.data.objects["Floor"].material_slots[0].material.node_tree
    output = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    shown = output.inputs["Surface"].links[0].from_node
    assert shown.type == "EMISSION" and shown.parent.name == "GIBake"
    assert bpy.ops.gibake.remove_lightmaps() == {"FINISHED"}
    after = scene_signature()
    assert after["materials"] == before["materials"] and after["slots"] == before["slots"]


def test_irradiance_cache_settings_from_the_panel(registered):
    from gibake.addon.settings import settings_from_panel

    scene, _ = sun_lit_scene()
    ui = scene.gibake
    ui.lighting, ui.method = "INDIRECT", "IC"
    ui.record_rays, ui.direct_samples, ui.kappa = 400, 16, 1.5
    ui.min_radius, ui.max_radius, ui.gradients = 2.0, 20.0, False
    settings = settings_from_panel(scene)
    assert (settings.method, settings.record_rays, settings.texel_samples) == ("ic", 400, 16)
    assert (settings.kappa, settings.min_radius, settings.max_radius, settings.gradients) == (1.5, 2.0, 20.0, False)
    ui.use_scene_bounces, ui.bounces = False, 1
    assert bpy.ops.gibake.bake() == {"FINISHED"}
    pixels = np.empty(32 * 32 * 4, np.float32)
    bpy.data.images["Floor_gibake_indirect"].pixels.foreach_get(pixels)
    covered = pixels.reshape(-1, 4)[:, 3] == 1.0
    assert np.all(np.isfinite(pixels)) and pixels.reshape(-1, 4)[covered, 0].mean() > 0.0  # light off the boxes
    assert bpy.ops.gibake.remove_lightmaps() == {"FINISHED"}


def test_point_based_gi_settings_from_the_panel(registered):
    """The panel's PBGI sub-panel settings reach the bake, and the operator bakes with it:
    indirect light off the boxes on the floor, AO in [0, 1]."""
    from gibake.addon.settings import settings_from_panel

    scene, _ = sun_lit_scene()
    ui = scene.gibake
    ui.lighting, ui.method = "INDIRECT", "PBGI"
    ui.max_solid_angle, ui.raster_resolution, ui.surfel_density = 0.2, 6, 2.0
    settings = settings_from_panel(scene)
    assert (settings.method, settings.max_solid_angle, settings.raster_resolution, settings.surfel_density) == (
        "pbgi", pytest.approx(0.2), 6, 2.0)
    ui.use_scene_bounces, ui.bounces = False, 2
    assert bpy.ops.gibake.bake() == {"FINISHED"}
    pixels = np.empty(32 * 32 * 4, np.float32)
    bpy.data.images["Floor_gibake_indirect"].pixels.foreach_get(pixels)
    covered = pixels.reshape(-1, 4)[:, 3] == 1.0
    assert np.all(np.isfinite(pixels)) and pixels.reshape(-1, 4)[covered, 0].mean() > 0.0
    ui.lighting = "AO"
    assert bpy.ops.gibake.bake() == {"FINISHED"}
    bpy.data.images["Floor_gibake_ao"].pixels.foreach_get(pixels)
    values = pixels.reshape(-1, 4)[pixels.reshape(-1, 4)[:, 3] == 1.0, 0]
    assert 0.0 <= values.min() < values.max() <= 1.0
    assert bpy.ops.gibake.remove_lightmaps() == {"FINISHED"}


@pytest.mark.skipif(NODE_TREES_ALWAYS_USED, reason="from Blender 5.0 on every material renders through its nodes")
@pytest.mark.parametrize("lighting", ["AO", "DIRECT"])
def test_a_material_without_nodes_shows_its_viewport_colour_times_the_lightmap(registered, lighting):
    # gibake (like Cycles) bakes a node-less material with its viewport colour; the hook
    # turns nodes on, whose default tree is a grey Principled BSDF: the viewport colour is
    # what the lightmap multiplies.
    scene = build_scene()
    scene.gibake.lighting = lighting
    if lighting == "DIRECT":
        data = bpy.data.lights.new("Sun", "SUN")
        scene.collection.objects.link(bpy.data.objects.new("Sun", data))
    paint = bpy.data.materials.new("Paint")
    use_nodes(paint, False)
    paint.diffuse_color = (0.9, 0.2, 0.1, 1.0)
    bare = bpy.data.objects["Bare"]
    bare.data.materials.append(paint)
    assert bpy.ops.gibake.bake() == {"FINISHED"}
    assert uses_nodes(paint)
    mixes = [n for n in paint.node_tree.nodes if n.type == "MIX" and n.parent is not None]
    assert len(mixes) == 1 and tuple(mixes[0].inputs[6].default_value) == pytest.approx((0.9, 0.2, 0.1, 1.0))
    assert not mixes[0].inputs[6].is_linked
    assert bpy.ops.gibake.remove_lightmaps() == {"FINISHED"}
    # Blender keeps the node tree that turning nodes on made (Python cannot delete it);
    # with nodes off again it is not used.
    assert not uses_nodes(paint) and not any(n.name == "GIBake" for n in paint.node_tree.nodes)
