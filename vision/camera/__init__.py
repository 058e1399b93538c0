"""The camera: pinhole + distortion model (K <-> OpenGL frustum), the camera model from and to its calibration
files (:mod:`~fidtrack.vision.camera.files`, over the formats of :mod:`fidtrack.vision.io.calibration`), and
calibration from board views.

Imports: :mod:`fidtrack.vision.geometry`, :mod:`fidtrack.vision.io`, :mod:`fidtrack.vision.errors`, numpy, OpenCV.
"""

from fidtrack.vision.camera.model import CameraModel, Frustum, Intrinsics, default_mount

__all__ = ["CameraModel", "Frustum", "Intrinsics", "default_mount"]
