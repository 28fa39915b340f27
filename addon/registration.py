"""Registration of everything gibake adds to Blender."""

import bpy

_cli_handle = None


def _cli_handler(argv):
    from .cli import blender_command

    return blender_command(argv)


def register():
    global _cli_handle
    if _cli_handle is None and hasattr(bpy.utils, "register_cli_command"):
        _cli_handle = bpy.utils.register_cli_command("gibake", _cli_handler)


def unregister():
    global _cli_handle
    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
