"""Blender glue: everything that touches bpy.  Imports core, never the reverse."""
