"""Argument helpers shared by commands (no heavy imports)."""

from __future__ import annotations

from fidtrack.vision.errors import UsageError


def load_camera_arg(path, width=None, height=None):
    """Camera from ``--camera/--calib`` (or the default), resized to ``--width/--height`` if given.

    Resizing scales K with the image (same field of view); a calibration's K is
    only rescaled when asked for, with both sizes proportional.
    """
    from fidtrack.vision.camera.files import load_camera
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.errors import CameraError

    cam = CameraModel.default() if path is None else load_camera(path)
    if width is None and height is None:
        return cam
    if width is None or height is None:
        raise UsageError("give both --width and --height")
    try:
        return cam.resized(width, height)
    except CameraError as e:
        raise UsageError(f"--width/--height: {e}") from None


def load_structure_arg(path):
    from fidtrack.markers.structure import load_structure

    return load_structure(path)
