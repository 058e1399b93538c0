"""A :class:`~fidtrack.vision.camera.model.CameraModel` from and to its files: the model-level wrappers over the
calibration formats of :mod:`fidtrack.vision.io.calibration` (OpenCV FileStorage and ROS ``camera_info`` YAML)
and the ``camera_info`` messages of :mod:`fidtrack.vision.io.bags`.

The formats are io's; here the records become camera models (validated by the model: positive focal lengths,
a known number of distortion coefficients, a rigid mount), with the default mount where a file holds none.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fidtrack.vision.camera.model import CameraModel, default_mount
from fidtrack.vision.errors import CalibrationError, CameraError
from fidtrack.vision.io.calibration import (
    CameraCalibration,
    read_calibration,
    rewrite_mount,
    write_camera_info,
    write_opencv_calibration,
)


def camera_of(c: CameraCalibration, where, T_B_C=None) -> CameraModel:
    """The camera model of a calibration record (``T_B_C`` (4, 4) overrides the record's mount; the default
    mount where neither gives one). CalibrationError naming ``where`` when the model refuses the record."""
    mount = c.T_B_C if T_B_C is None else T_B_C
    try:
        return CameraModel(K=c.K, width=c.width, height=c.height, dist=c.dist,
                           T_B_C=default_mount() if mount is None else mount, name=c.name)
    except (CameraError, TypeError, ValueError) as e:
        raise CalibrationError(f"{where}: {e}") from None


def load_camera(path: str | Path, T_B_C=None) -> CameraModel:
    """Read a calibration in either format (detected from the content).

    Parameters
    ----------
    path : str or Path, an OpenCV FileStorage or ROS camera_info YAML.
    T_B_C : (4, 4) array, optional, the mount to use instead of the file's (camera to body, metres).

    Raises
    ------
    CalibrationError : the file is not a calibration, or holds an invalid camera.
    """
    return camera_of(read_calibration(path), Path(path), T_B_C)


def save_opencv_yaml(cam: CameraModel, path: str | Path, *, rms: float | None = None, std: dict | None = None,
                     distortion_model: str | None = None, mount_placeholder: bool = False) -> None:
    """Write ``cam`` as OpenCV FileStorage YAML, its mount included.

    Parameters
    ----------
    rms : float, optional
        RMS reprojection error of the calibration, pixels (``avg_reprojection_error``).
    std : dict, optional
        Parameter name -> standard deviation (``fx fy cx cy`` in pixels, distortion unitless).
    distortion_model : str, optional
        Written as ``distortion_model`` (``plumb_bob`` / ``rational_polynomial``); omitted when None.
    mount_placeholder : bool, optional
        ``cam.T_B_C`` is not measured (``fidtrack calibrate`` writes the default mount): a comment above it
        says so and how to measure it (:data:`fidtrack.vision.io.calibration.PLACEHOLDER_COMMENT`).
    """
    write_opencv_calibration(path, cam.K, cam.dist if cam.dist.size else np.zeros(5), cam.width, cam.height,
                             name=cam.name, T_B_C=cam.T_B_C, rms=rms, std=std, distortion_model=distortion_model,
                             mount_placeholder=mount_placeholder)


def save_camera_info(cam: CameraModel, path: str | Path, *, rms: float | None = None, std: dict | None = None,
                     with_mount: bool = False) -> None:
    """Write ``cam`` as ROS camera_info YAML (``rms`` px and ``std`` as in :func:`save_opencv_yaml`;
    ``with_mount`` adds fidtrack's ``T_B_C``)."""
    d = cam.dist if cam.dist.size else np.zeros(5)
    write_camera_info(path, cam.K, d, cam.width, cam.height, name=cam.name,
                      distortion_model="rational_polynomial" if d.size > 5 else "plumb_bob", rms=rms, std=std,
                      T_B_C=cam.T_B_C if with_mount else None)


def save_camera(cam: CameraModel, path: str | Path, fmt: str = "opencv") -> None:
    """Write ``cam`` as ``fmt`` = ``"opencv"`` (FileStorage) or ``"ros"`` (camera_info)."""
    if fmt == "opencv":
        save_opencv_yaml(cam, path)
    elif fmt == "ros":
        save_camera_info(cam, path)
    else:
        raise CalibrationError(f"unknown calibration format {fmt!r}; use 'opencv' or 'ros'")


def write_mount(path: str | Path, T_B_C, out: str | Path | None = None) -> Path:
    """Set ``T_B_C`` (4, 4; camera to body frame, metres) in the calibration file ``path``, every other key
    kept, once the file's camera with that mount is a valid camera model; written to ``out`` (default:
    ``path``), which is returned. The file's format is :func:`fidtrack.vision.io.calibration.rewrite_mount`'s."""
    cam = load_camera(path)  # a valid calibration, or its own error
    try:
        cam.with_(T_B_C=T_B_C)
    except CameraError as e:
        raise CalibrationError(f"{path}: {e}") from None
    return rewrite_mount(path, T_B_C, out)


def camera_from_bag(path, topic: str | None = None, T_B_C=None) -> CameraModel | None:
    """The camera of a ROS bag's first CameraInfo message (:func:`fidtrack.vision.io.bags.camera_info_from_bag`;
    None when the bag has no CameraInfo topic and none is asked for). ``T_B_C`` (4, 4): the mount, else the
    default one."""
    from fidtrack.vision.io.bags import camera_info_from_bag

    c = camera_info_from_bag(path, topic)
    return None if c is None else camera_of(c, path, T_B_C)


__all__ = ["camera_from_bag", "camera_of", "load_camera", "save_camera", "save_camera_info", "save_opencv_yaml",
           "write_mount"]
