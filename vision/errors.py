"""fidtrack's exception hierarchy (defined in :mod:`fidtrack.markers.errors`, extended here)."""

from fidtrack.markers.errors import FamilyError, FidtrackError, SpecError, UsageError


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


__all__ = ["CalibrationError", "CalibrationViewsError", "CameraError", "FamilyError", "FidtrackError", "GeometryError",
           "PackageError", "SpecError", "UsageError"]
