"""gibake's computation core: pure NumPy + Embree, never imports bpy.

Modules follow the data's path through a bake:
geometry (scene arrays) → unwrap → texels → tracer / sampling → ao → dilate → images,
orchestrated by bake.
"""
