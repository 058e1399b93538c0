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


def mount_text(camera) -> str:
    """The camera mount in words, and whether it is the default one (no ``T_B_C`` in the calibration)."""
    import numpy as np

    from fidtrack.vision.camera.model import default_mount

    x, y, z = camera.T_B_C[:3, 3]
    default = np.allclose(camera.T_B_C, default_mount())
    return (f"camera mount T_B_C: {x:.3f} m forward, {y:.3f} m left, {z:.3f} m up"
            + (" (the default mount: the calibration gives no T_B_C, so e12 and alpha12 hold only for a camera "
               "mounted there; add T_B_C to the calibration file, docs/calibration.md)" if default else ""))
