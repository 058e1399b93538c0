"""fidtrack's one exception hierarchy.

Every error fidtrack raises on purpose is a :class:`FidtrackError`; the CLI maps each to a one-line message
and its ``exit_code`` (1 by default, 2 for bad input, 3 for something missing on the machine). This module
imports nothing, so every part of the package (``markers`` and ``render`` too) can import it. Errors that
belong to one format or stage (``ImageError``, ``BagError``, ``LogError``, ``FilterError``, ...) subclass
these beside their code.
"""

from __future__ import annotations


class FidtrackError(Exception):
    """Base class of every error fidtrack raises on purpose."""

    #: exit status the CLI uses for this error
    exit_code = 1


class UsageError(FidtrackError):
    """Bad arguments or a bad input file given by the user (CLI exit 2)."""

    exit_code = 2


class SpecError(UsageError, ValueError):
    """A structure spec, marker family or other specification is invalid."""


class FamilyError(SpecError):
    """Unknown or unsupported marker family name."""


class CameraError(UsageError, ValueError):
    """Invalid intrinsics, distortion, image size or mount."""


class CalibrationError(UsageError):
    """A calibration file cannot be read, or holds something invalid."""


class CalibrationViewsError(CalibrationError):
    """The calibration views are too few or leave parts of the image uncovered (exit 2)."""


class PackageError(FidtrackError):
    """An optional package the asked-for feature needs is not installed; the message says how to install it
    (exit 3)."""

    exit_code = 3


class GeometryError(FidtrackError, ValueError):
    """Degenerate geometric input (points behind the camera, NaN, too few points ...)."""


class RenderError(FidtrackError):
    """The synthetic camera cannot do what was asked."""


class GLUnavailableError(RenderError):
    """No headless OpenGL platform could be started on this machine (exit 3)."""

    exit_code = 3


__all__ = ["CalibrationError", "CalibrationViewsError", "CameraError", "FamilyError", "FidtrackError", "GLUnavailableError",
           "GeometryError", "PackageError", "RenderError", "SpecError", "UsageError"]
