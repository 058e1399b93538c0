"""What a follower computes: one subpackage per stage (geometry, camera, detect, pose, estimation2d, track),
the per-frame pipeline and the application (app). Never imports pyrender or OpenGL outside fidtrack.vision.app.

The names below are imported when first used (PEP 562), so ``import fidtrack.vision.errors`` (every command's
first import) loads neither numpy nor OpenCV."""

from fidtrack.vision.errors import CalibrationError, CameraError, FidtrackError, GeometryError, UsageError

_LAZY = {"CameraModel": "fidtrack.vision.camera.model", "Frustum": "fidtrack.vision.camera.model",
         "Intrinsics": "fidtrack.vision.camera.model", "default_mount": "fidtrack.vision.camera.model"}

__all__ = ["CalibrationError", "CameraError", "CameraModel", "FidtrackError", "Frustum", "GeometryError",
           "Intrinsics", "UsageError", "default_mount"]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'fidtrack.vision' has no attribute {name!r}")
