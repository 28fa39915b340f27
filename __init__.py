"""gibake: global illumination lightmaps for Blender, baked by its own fast core.

Enabling the extension must be instant, so nothing heavy is imported here: `addon` (and
through it NumPy, Embree, OpenImageIO) is imported only inside register().
"""


def register():
    from .addon import registration

    registration.register()


def unregister():
    from .addon import registration

    registration.unregister()
