"""The camera: pinhole + distortion model (K <-> OpenGL frustum), calibration files, image loading.

Imports: :mod:`fidtrack.vision.geometry`, :mod:`fidtrack.vision.errors`, numpy, OpenCV.
"""

from fidtrack.vision.camera.model import CameraModel, Frustum, Intrinsics, default_mount

__all__ = ["CameraModel", "Frustum", "Intrinsics", "default_mount"]
