"""Settings saved with the .blend: `scene.gibake` and `object.gibake`.

Scene settings use the CLI's names (`lighting`, `method`, `resolution`, `samples`, ...), so
a script reads like the command line: `scene.gibake.samples = 256`.
"""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

LIGHTING_ITEMS = [
    ("AO", "Ambient Occlusion", "Occlusion within the AO distance, 1 = unoccluded"),
    ("DIRECT", "Direct Light", "Irradiance / π from lights and the world, as Cycles' Diffuse bake (Direct, no Color)"),
    ("INDIRECT", "Indirect Light", "Irradiance / π of light that bounced, as Cycles' Diffuse bake (Indirect)"),
    ("FULL", "Full Light", "Direct and indirect light together"),
]
METHOD_ITEMS = [
    ("BRUTE", "Brute Force", "Every texel traces all its rays; indirect light by final gathering over the "
                             "previous bounce's lightmaps"),
    ("PATH", "Path Tracing", "The converged reference: every texel traces full diffuse paths (slowest)"),
    ("IC", "Irradiance Cache", "Hemisphere gathers at a few record texels, interpolated everywhere else "
                               "(indirect light and AO; direct light stays per texel)"),
]
UV_SOURCE_ITEMS = [
    ("AUTO", "Auto", "Use the 'GIBake' UV map if present, else unwrap with xatlas"),
    ("EXISTING", "Existing UV Map", "Bake onto the UV map named below"),
    ("XATLAS", "xatlas Unwrap", "Always unwrap into a new 'GIBake' UV map"),
]
SIZE_MODE_ITEMS = [
    ("RESOLUTION", "Resolution", "Same texels per side for every object"),
    ("DENSITY", "Texel Density", "Texels per metre of surface, rounded to a power of two"),
]
FORMAT_ITEMS = [
    ("EXR_HALF", "OpenEXR Half", "16-bit float EXR"),
    ("EXR_FLOAT", "OpenEXR Float", "32-bit float EXR"),
    ("PNG16", "PNG 16-bit", "16-bit PNG (AO only: values in [0, 1])"),
]

# Numbers each preset sets: (samples, resolution, texel density per metre, margin).
QUALITY_PRESETS = {
    "DRAFT": (32, 128, 16.0, 2),
    "MEDIUM": (128, 256, 32.0, 4),
    "HIGH": (512, 512, 64.0, 4),
    "PRODUCTION": (2048, 1024, 128.0, 8),
}
PRESET_ITEMS = [
    ("DRAFT", "Draft", "32 samples, 128 px: a quick look"),
    ("MEDIUM", "Medium", "128 samples, 256 px"),
    ("HIGH", "High", "512 samples, 512 px"),
    ("PRODUCTION", "Production", "2048 samples, 1024 px: final quality"),
]


class GIBakeSceneSettings(bpy.types.PropertyGroup):
    lighting: EnumProperty(name="Lighting", items=LIGHTING_ITEMS, default="AO")
    method: EnumProperty(name="Method", items=METHOD_ITEMS, default="BRUTE")
    size_mode: EnumProperty(name="Size", items=SIZE_MODE_ITEMS, default="RESOLUTION")
    resolution: IntProperty(name="Resolution", description="Texels per side", default=256, min=1,
                            soft_min=16, soft_max=4096, max=16384)
    texel_density: FloatProperty(name="Texels per Metre", default=32.0, min=0.01, soft_max=1024.0)
    min_resolution: IntProperty(name="Min", default=32, min=1, max=16384)
    max_resolution: IntProperty(name="Max", default=2048, min=1, max=16384)
    samples: IntProperty(name="Samples", description="Hemisphere rays per texel", default=128, min=1,
                         soft_max=4096, max=1 << 20)
    use_world_ao_distance: BoolProperty(
        name="World AO Distance", default=True,
        description="Use World › Light Settings › Distance, as Cycles' AO bake does")
    ao_distance: FloatProperty(name="AO Distance", default=10.0, min=0.0, soft_max=100.0, unit="LENGTH")
    uv_source: EnumProperty(name="UV Source", items=UV_SOURCE_ITEMS, default="AUTO")
    uv_map: StringProperty(name="UV Map", default="UVMap", description="UV map to bake onto")
    margin: IntProperty(name="Margin", description="Dilation in texels around UV charts", default=4, min=0, max=64)
    output_dir: StringProperty(name="Output", default="//gibake/", subtype="DIR_PATH")
    image_format: EnumProperty(name="Format", items=FORMAT_ITEMS, default="EXR_HALF")
    use_scene_bounces: BoolProperty(
        name="Scene Bounces", default=True,
        description="Use Render › Light Paths › Diffuse bounces, as a Cycles bake of this file does")
    bounces: IntProperty(name="Bounces", description="Diffuse bounces of indirect light", default=4, min=0, max=128)
    # Irradiance cache (method IC); the CLI's --kappa, --min-radius, --max-radius, --gradients.
    record_rays: IntProperty(name="Rays per Record", description="Hemisphere rays of each cache record",
                             default=512, min=16, soft_min=256, soft_max=8192, max=1 << 16)
    direct_samples: IntProperty(name="Direct Samples",
                                description="Rays per texel for direct light with the cache (0: 128; 32 for Indirect Light)",
                                default=0, min=0, soft_max=4096, max=1 << 20)
    kappa: FloatProperty(name="Kappa", description="Record weight's κ: larger means smaller records, more of them",
                         default=4.0, min=0.05, soft_max=8.0, max=100.0)
    min_radius: FloatProperty(name="Min Radius", description="Smallest record radius, in texels (for indirect light, "
                              "never below 1.5% of the object's size)", default=1.5,
                              min=0.1, soft_max=16.0)
    max_radius: FloatProperty(name="Max Radius",
                              description="Largest record radius, in texels (0: 10% of the object's size, "
                                          "at least 10 × Min Radius)", default=0.0, min=0.0, soft_max=256.0)
    use_gradients: BoolProperty(name="Gradients", default=True,
                                description="First-order interpolation with rotational and translational gradients")
    seed: IntProperty(name="Seed", default=0, min=0)
    threads: IntProperty(name="Threads", description="0: all cores", default=0, min=0, max=1024)


class GIBakeObjectSettings(bpy.types.PropertyGroup):
    include: BoolProperty(name="Bake", default=True, description="Bake a lightmap for this object")
    override_resolution: BoolProperty(name="Override Resolution", default=False)
    resolution: IntProperty(name="Resolution", default=256, min=1, soft_max=4096, max=16384)


classes = (GIBakeSceneSettings, GIBakeObjectSettings)


def register_properties():
    bpy.types.Scene.gibake = PointerProperty(type=GIBakeSceneSettings)
    bpy.types.Object.gibake = PointerProperty(type=GIBakeObjectSettings)


def unregister_properties():
    del bpy.types.Object.gibake
    del bpy.types.Scene.gibake
