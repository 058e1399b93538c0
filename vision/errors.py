"""fidtrack's exception hierarchy (defined in :mod:`markers.errors`, extended here)."""

from markers.errors import FamilyError, FidtrackError, SpecError, UsageError


class CameraError(UsageError, ValueError):
    """Invalid intrinsics, distortion, image size or mount."""


class CalibrationError(UsageError):
    """A calibration file cannot be read, or holds something invalid."""


class GeometryError(FidtrackError, ValueError):
    """Degenerate geometric input (points behind the camera, NaN, too few points ...)."""


__all__ = ["CalibrationError", "CameraError", "FamilyError", "FidtrackError", "GeometryError",
           "SpecError", "UsageError"]
