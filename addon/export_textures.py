"""Image textures for the bake: Blender images → core.textures.ImageTexture, linear RGB.

`image.pixels` holds a float image (EXR, HDR) already in scene-linear (Blender converts
float buffers on load, whatever their colour space), but a byte image (PNG, JPEG) as
stored, in its own colour space (checked with bpy 4.5: an sRGB PNG of 128 reads 0.502, the
same image as EXR with colour space sRGB reads 0.214).  So byte images in sRGB are
decoded to linear (after filtering, as Cycles does: core.textures), Non-Color and linear
byte images are used as read, and other colour
spaces (Filmic, AgX, ...) are reported and used as read.  Row 0 of `pixels` is the bottom
of the image, which is v = 0, as core.textures expects.
"""

import numpy as np

from ..core.textures import ImageTexture

# Byte colour spaces whose numbers are already linear light.
LINEAR_SPACES = {"Non-Color", "Linear Rec.709", "Linear", "Raw", "Linear CIE-XYZ E", "Linear Rec.2020"}
INTERPOLATIONS = {"Linear": "Linear", "Closest": "Closest", "Cubic": "Linear", "Smart": "Linear"}


class TextureReader:
    """Reads each Blender image once per export (textures shared by materials stay one
    ImageTexture, so the scene arrays refer to it by one index)."""

    def __init__(self, log=None):
        self.log = log
        self._cache = {}

    def _warn(self, message):
        if self.log is not None:
            self.log.warning(message)

    def read(self, image, interpolation="Linear", owner=""):
        """An ImageTexture of `image`, or None (reported) when it has no pixels."""
        key = (image.name, interpolation)
        if key in self._cache:
            return self._cache[key]
        width, height = int(image.size[0]), int(image.size[1])
        channels = int(image.channels)
        if width < 1 or height < 1 or channels < 1:
            self._warn(f"{owner}: image '{image.name}' has no pixels (missing file?); it is ignored")
            self._cache[key] = None
            return None
        flat = np.empty(width * height * channels, dtype=np.float32)
        image.pixels.foreach_get(flat)
        pixels = flat.reshape(height, width, channels)
        if channels >= 3:
            rgb = pixels[..., :3]
        else:
            rgb = np.repeat(pixels[..., :1], 3, axis=2)
        space = image.colorspace_settings.name
        srgb_encoded = False
        if not image.is_float:
            if space == "sRGB":
                srgb_encoded = True  # decoded after filtering, as Cycles does (core.textures)
            elif space not in LINEAR_SPACES:
                self._warn(f"{owner}: image '{image.name}' is in colour space '{space}', which gibake does not "
                           "convert; its values are used as linear")
        if interpolation not in ("Linear", "Closest"):
            self._warn(f"{owner}: image '{image.name}' uses {interpolation} interpolation; gibake samples it "
                       "bilinearly")
        texture = ImageTexture(image.name, np.ascontiguousarray(rgb, dtype=np.float32),
                               INTERPOLATIONS.get(interpolation, "Linear"), srgb_encoded)
        self._cache[key] = texture
        return texture
