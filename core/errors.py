"""Errors a user can act on. Their message is one line that names the object."""


class GIBakeError(Exception):
    """Base class: a bake that cannot go on, for a reason the user can fix."""


class BakeInputError(GIBakeError):
    """The scene or the settings are not bakeable (missing UV map, NaN vertices, ...)."""


class BakeCancelled(GIBakeError):
    """The stop flag was raised; nothing was written."""
