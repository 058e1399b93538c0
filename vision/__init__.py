"""What a follower computes: one subpackage per stage (geometry, camera, detect, pose, estimation2d, track),
the per-frame pipeline and the application (app). Never imports pyrender or OpenGL outside fidtrack.vision.app."""

from fidtrack.vision.camera.model import CameraModel, Frustum, Intrinsics, default_mount
from fidtrack.vision.errors import CalibrationError, CameraError, FidtrackError, GeometryError, UsageError

__all__ = ["CalibrationError", "CameraError", "CameraModel", "FidtrackError", "Frustum", "GeometryError",
           "Intrinsics", "UsageError", "default_mount"]
