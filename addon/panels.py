"""The GI Bake panel (Properties › Render) and the per-object overrides (Properties › Object)."""

import bpy


class GIBAKE_MT_presets(bpy.types.Menu):
    bl_label = "Quality Presets"
    bl_idname = "GIBAKE_MT_presets"

    def draw(self, context):
        from .properties import PRESET_ITEMS

        for key, label, _ in PRESET_ITEMS:
            self.layout.operator("gibake.apply_preset", text=label).preset = key


def split_layout(panel):
    """The panel's layout in Blender's property-split style (labels left, values right)."""
    layout = panel.layout
    layout.use_property_split = True
    layout.use_property_decorate = False
    return layout


class _RenderPanel:
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"


class GIBAKE_PT_main(_RenderPanel, bpy.types.Panel):
    bl_label = "GI Bake"
    bl_idname = "GIBAKE_PT_main"

    def draw(self, context):
        ui = context.scene.gibake
        layout = split_layout(self)
        row = layout.row(align=True)
        row.menu("GIBAKE_MT_presets", text="Quality Preset", icon="PRESET")
        layout.prop(ui, "lighting")
        layout.prop(ui, "method")
        row = layout.row()
        row.scale_y = 1.5
        row.operator("gibake.bake", icon="RENDER_STILL")
        layout.operator("gibake.remove_lightmaps", icon="TRASH")


class GIBAKE_PT_quality(_RenderPanel, bpy.types.Panel):
    bl_label = "Quality"
    bl_parent_id = "GIBAKE_PT_main"

    def draw(self, context):
        ui = context.scene.gibake
        layout = split_layout(self)
        if ui.method == "IC":
            layout.prop(ui, "record_rays")
            layout.prop(ui, "direct_samples")
        else:
            layout.prop(ui, "samples")
        layout.prop(ui, "size_mode")
        if ui.size_mode == "RESOLUTION":
            layout.prop(ui, "resolution")
        else:
            layout.prop(ui, "texel_density")
            col = layout.column(align=True)
            col.prop(ui, "min_resolution", text="Resolution Min")
            col.prop(ui, "max_resolution", text="Max")
        layout.prop(ui, "use_world_ao_distance")
        row = layout.row()
        row.enabled = not ui.use_world_ao_distance
        row.prop(ui, "ao_distance")
        if ui.lighting in ("INDIRECT", "FULL"):
            layout.prop(ui, "use_scene_bounces")
            row = layout.row()
            row.enabled = not ui.use_scene_bounces
            row.prop(ui, "bounces")
        layout.prop(ui, "seed")
        layout.prop(ui, "threads")


class GIBAKE_PT_cache(_RenderPanel, bpy.types.Panel):
    bl_label = "Irradiance Cache"
    bl_parent_id = "GIBAKE_PT_main"

    @classmethod
    def poll(cls, context):
        return context.scene.gibake.method == "IC"

    def draw(self, context):
        ui = context.scene.gibake
        layout = split_layout(self)
        layout.prop(ui, "kappa")
        col = layout.column(align=True)
        col.prop(ui, "min_radius", text="Radius Min")
        col.prop(ui, "max_radius", text="Max")
        layout.prop(ui, "use_gradients")


class GIBAKE_PT_uv(_RenderPanel, bpy.types.Panel):
    bl_label = "UV Maps"
    bl_parent_id = "GIBAKE_PT_main"

    def draw(self, context):
        ui = context.scene.gibake
        layout = split_layout(self)
        layout.prop(ui, "uv_source")
        if ui.uv_source == "EXISTING":
            layout.prop(ui, "uv_map")
        layout.prop(ui, "margin")


class GIBAKE_PT_output(_RenderPanel, bpy.types.Panel):
    bl_label = "Output"
    bl_parent_id = "GIBAKE_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        ui = context.scene.gibake
        layout = split_layout(self)
        layout.prop(ui, "output_dir")
        layout.prop(ui, "image_format")


class GIBAKE_PT_object(bpy.types.Panel):
    bl_label = "GI Bake"
    bl_idname = "GIBAKE_PT_object"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "object"

    @classmethod
    def poll(cls, context):
        return context.object is not None and context.object.type == "MESH"

    def draw(self, context):
        settings = context.object.gibake
        layout = split_layout(self)
        layout.prop(settings, "include")
        col = layout.column()
        col.enabled = settings.include
        col.prop(settings, "override_resolution")
        row = col.row()
        row.enabled = settings.override_resolution
        row.prop(settings, "resolution")


classes = (GIBAKE_MT_presets, GIBAKE_PT_main, GIBAKE_PT_quality, GIBAKE_PT_cache, GIBAKE_PT_uv, GIBAKE_PT_output, GIBAKE_PT_object)
