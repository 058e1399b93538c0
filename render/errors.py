"""Errors of the synthetic camera."""

from fidtrack.markers.errors import FidtrackError


class RenderError(FidtrackError):
    """The renderer cannot do what was asked."""


class GLUnavailableError(RenderError):
    """No headless OpenGL platform could be started on this machine."""

    exit_code = 3
