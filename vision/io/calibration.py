"""Calibration files: OpenCV FileStorage YAML and ROS ``camera_info`` YAML.

OpenCV FileStorage (what ``cv2.FileStorage`` and OpenCV's calibration samples
write): ``camera_matrix``, ``distortion_coefficients`` (opencv-matrix nodes),
``image_width``, ``image_height``; fidtrack adds an optional ``T_B_C``
(4x4 opencv-matrix, camera to follower body) for the mount.

ROS ``camera_info`` (camera_calibration_parsers): ``image_width``,
``image_height``, ``camera_name``, ``camera_matrix: {rows, cols, data}``,
``distortion_model``, ``distortion_coefficients``, ``rectification_matrix``,
``projection_matrix``. It has no mount: the default mount is used unless
``T_B_C`` is given (as an argument, or as fidtrack's optional
``T_B_C: {rows: 4, cols: 4, data: [...]}`` key).

Both readers refuse a key they do not know (:data:`OPENCV_KEYS`,
:data:`ROS_KEYS`), naming it and the known ones: a misspelt ``T_BC:`` would
otherwise load with the default mount, silently. Calibrations from
``fidtrack calibrate`` also carry ``avg_reprojection_error`` (pixels) and
``std_deviations_intrinsics`` (one standard deviation per estimated
parameter, in the order of ``std_deviations_order``).

The readers return plain :class:`CameraCalibration` records and the writers take arrays;
:mod:`fidtrack.vision.camera.files` turns them into and from a
:class:`~fidtrack.vision.camera.model.CameraModel` (``load_camera``, ``save_camera``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fidtrack.vision.errors import CalibrationError

#: keys an OpenCV FileStorage calibration may hold: fidtrack's, and those OpenCV's calibration samples write
OPENCV_KEYS = ("camera_name", "image_width", "image_height", "camera_matrix", "distortion_coefficients",
               "distortion_model", "T_B_C", "avg_reprojection_error", "std_deviations_intrinsics",
               "std_deviations_order", "calibration_time", "nr_of_frames", "nframes", "board_width",
               "board_height", "square_size", "aspectRatio", "fix_aspect_ratio", "flags", "fisheye_model",
               "per_view_reprojection_errors", "extrinsic_parameters", "image_points", "grid_points")
#: keys of a ROS camera_info YAML (camera_calibration_parsers), plus fidtrack's optional mount and fit figures
ROS_KEYS = ("image_width", "image_height", "camera_name", "camera_matrix", "distortion_model",
            "distortion_coefficients", "rectification_matrix", "projection_matrix", "T_B_C",
            "avg_reprojection_error", "std_deviations_intrinsics", "std_deviations_order")
#: distortion models fidtrack's camera model represents
SUPPORTED_MODELS = ("plumb_bob", "rational_polynomial")
#: what :func:`read_calibration` reads, in words (for error messages)
FORMATS = ("an OpenCV FileStorage YAML (camera_matrix, distortion_coefficients, image_width, image_height, "
           "optional T_B_C) or a ROS camera_info YAML (image_width, image_height, camera_matrix, "
           "distortion_coefficients)")


@dataclass(frozen=True)
class CameraCalibration:
    """What a calibration file (or a bag's ``camera_info`` message) holds, as plain data.

    Attributes
    ----------
    K : (3, 3) float array, the camera matrix (pixels).
    dist : (n,) float array, OpenCV distortion coefficients (n = 0, 4, 5, 8, 12; unitless).
    width, height : int, the image size (pixels).
    T_B_C : (4, 4) float array, camera to follower body (metres), or None when the source holds no mount.
    name : str, the camera's name (the file's stem when it names none).
    """

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int
    T_B_C: np.ndarray | None
    name: str


def _check_keys(keys, known, path, kind: str) -> None:
    from fidtrack.vision.config import check_keys

    check_keys(keys, known, f"{path} ({kind} calibration)", CalibrationError)


def _check_model(model, path) -> None:
    if model in ("fisheye", "equidistant"):
        raise CalibrationError(f"{path}: distortion_model {model!r} (fisheye) is not supported by fidtrack's "
                               "camera model; recalibrate with `fidtrack calibrate --model rational`")
    if model not in SUPPORTED_MODELS and model is not None:
        raise CalibrationError(f"{path}: distortion_model {model!r} is not supported "
                               f"({', '.join(SUPPORTED_MODELS)})")


def _is_ros(text: str) -> bool:
    return "camera_matrix" in text and "data:" in text and "opencv-matrix" not in text


def _size(w, h, path) -> tuple[int, int]:
    try:
        return int(w), int(h)
    except (TypeError, ValueError, OverflowError) as e:
        raise CalibrationError(f"{path}: {e}") from None


def read_calibration(path: str | Path) -> CameraCalibration:
    """Read a calibration in either format (detected from the content).

    Raises
    ------
    CalibrationError : the file cannot be read, is an image or a binary file, or is not a valid calibration of
        either format (unknown keys named, unsupported distortion models refused).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise CalibrationError(f"cannot read calibration {path}: {e.strerror or e}") from None
    from fidtrack.vision.io.kinds import sniff

    kind = sniff(path)
    if kind.kind not in ("calibration", "yaml", "text"):  # a result, a board, a spec, an image ...: named as such
        raise CalibrationError(f"{path} is {kind.words}, not a camera calibration: give {FORMATS}")
    text = data.decode("utf-8", errors="replace")
    return read_camera_info(path) if _is_ros(text) else read_opencv_yaml(path)


def read_opencv_yaml(path: str | Path) -> CameraCalibration:
    """Read an OpenCV FileStorage YAML calibration (:data:`OPENCV_KEYS`)."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"calibration file {path} does not exist")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except Exception:  # cv2.error, or SystemError from the bindings on a malformed file (its text says nothing)
        raise CalibrationError(f"{path} is not a calibration OpenCV can parse: give {FORMATS}") from None
    try:
        if not fs.isOpened():
            raise CalibrationError(f"{path} is not an OpenCV FileStorage file")
        _check_keys(fs.root().keys(), OPENCV_KEYS, path, "OpenCV")
        m_node = fs.getNode("distortion_model")
        if not m_node.empty():
            _check_model(m_node.string(), path)
        f_node = fs.getNode("fisheye_model")
        if not f_node.empty() and f_node.isInt() and f_node.real() != 0:
            _check_model("fisheye", path)
        K = fs.getNode("camera_matrix").mat()
        if K is None:
            raise CalibrationError(f"{path}: no camera_matrix node")
        d_node = fs.getNode("distortion_coefficients")
        dist = d_node.mat() if not d_node.empty() else None
        w_node, h_node = fs.getNode("image_width"), fs.getNode("image_height")
        if w_node.empty() or h_node.empty():
            raise CalibrationError(f"{path}: image_width and image_height are required")
        w, h = w_node.real(), h_node.real()
        t_node = fs.getNode("T_B_C")
        mount = t_node.mat() if not t_node.empty() else None
        name = fs.getNode("camera_name").string() if not fs.getNode("camera_name").empty() else path.stem
    finally:
        fs.release()
    width, height = _size(w, h, path)
    return CameraCalibration(K=K, dist=np.zeros(0) if dist is None else dist.reshape(-1), width=width,
                             height=height, T_B_C=mount, name=name or path.stem)


def _std_order(std: dict | None) -> tuple[list[str], list[float]]:
    if not std:
        return [], []
    names = list(std)
    return names, [float(std[k]) for k in names]


#: the comment above a ``T_B_C`` that is only a placeholder (``fidtrack calibrate`` writes the default mount);
#: :func:`rewrite_mount` removes it when the measured mount replaces the placeholder
PLACEHOLDER_COMMENT = (
    "T_B_C below is a PLACEHOLDER, not measured: the default mount (camera 0.10 m ahead of the robot centre,",
    "0.20 m up, looking forward). Measure it with `fidtrack calibrate mount` (docs/calibration.md, step 5),",
    "or replace the 16 numbers (camera-to-body transform, row-major, metres) by your own and delete these lines.",
)


def write_opencv_calibration(path, K, dist, width: int, height: int, *, name: str = "camera", T_B_C=None,
                             rms: float | None = None, std: dict | None = None,
                             distortion_model: str | None = None, mount_placeholder: bool = False) -> None:
    """The one OpenCV FileStorage writer.

    Parameters
    ----------
    path : str or Path, the file written.
    K : (3, 3) array, the camera matrix (pixels).
    dist : (n,) array, distortion coefficients (unitless).
    width, height : int, image size (pixels).
    name : str, written as ``camera_name``.
    T_B_C : (4, 4) array, optional, the mount (camera to body, metres).
    rms : float, optional, RMS reprojection error of the calibration, pixels (``avg_reprojection_error``).
    std : dict, optional, parameter name -> standard deviation (``fx fy cx cy`` in pixels, distortion unitless).
    distortion_model : str, optional, written as ``distortion_model`` (``plumb_bob`` / ``rational_polynomial``;
        ``fisheye`` for equidistant coefficients, which fidtrack itself cannot load back); omitted when None.
    mount_placeholder : bool, ``T_B_C`` is not measured: :data:`PLACEHOLDER_COMMENT` is written above it.
    """
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        fs.write("camera_name", str(name))
        fs.write("image_width", int(width))
        fs.write("image_height", int(height))
        fs.write("camera_matrix", np.asarray(K, float))
        if distortion_model is not None:
            fs.write("distortion_model", str(distortion_model))
        fs.write("distortion_coefficients", np.asarray(dist, float).reshape(1, -1))
        if T_B_C is not None:
            if mount_placeholder:
                for line in PLACEHOLDER_COMMENT:
                    fs.writeComment(line)
            fs.write("T_B_C", np.asarray(T_B_C, float))
        if rms is not None:
            fs.write("avg_reprojection_error", float(rms))
        names, vals = _std_order(std)
        if names:
            fs.write("std_deviations_intrinsics", np.asarray(vals, float).reshape(1, -1))
            fs.write("std_deviations_order", " ".join(names))
    finally:
        fs.release()


def _matrix(node, key: str, shape, path) -> np.ndarray:
    if not isinstance(node, dict) or "data" not in node:
        raise CalibrationError(f"{path}: {key} must be a mapping with rows, cols and data")
    try:
        a = np.asarray(node["data"], dtype=float)
    except (TypeError, ValueError):
        raise CalibrationError(f"{path}: {key}.data is not numeric") from None
    if shape is not None:
        if a.size != int(np.prod(shape)):
            raise CalibrationError(f"{path}: {key} has {a.size} values, expected {int(np.prod(shape))}")
        a = a.reshape(shape)
    return a


def read_camera_info(path: str | Path) -> CameraCalibration:
    """Read a ROS ``camera_info`` YAML calibration (:data:`ROS_KEYS`)."""
    from fidtrack.vision.config import read_mapping

    path = Path(path)
    d = read_mapping(path, "calibration", CalibrationError)
    _check_keys(d, ROS_KEYS, path, "ROS camera_info")
    for key in ("image_width", "image_height", "camera_matrix"):
        if key not in d:
            raise CalibrationError(f"{path}: camera_info lacks {key}")
    K = _matrix(d["camera_matrix"], "camera_matrix", (3, 3), path)
    dist = np.zeros(0)
    if d.get("distortion_coefficients") is not None:
        dist = _matrix(d["distortion_coefficients"], "distortion_coefficients", None, path).reshape(-1)
    model = d.get("distortion_model", "plumb_bob")
    if dist.size:
        _check_model(model, path)
    mount = _matrix(d["T_B_C"], "T_B_C", (4, 4), path) if d.get("T_B_C") is not None else None
    width, height = _size(d["image_width"], d["image_height"], path)
    return CameraCalibration(K=K, dist=dist, width=width, height=height, T_B_C=mount,
                             name=str(d.get("camera_name") or path.stem))


def write_camera_info(path, K, dist, width: int, height: int, *, name: str = "camera",
                      distortion_model: str = "plumb_bob", rms: float | None = None, std: dict | None = None,
                      T_B_C=None) -> None:
    """The one ROS camera_info writer (``equidistant`` for fisheye coefficients); the parameters as in
    :func:`write_opencv_calibration`."""
    import yaml

    K = np.asarray(K, float)
    d = np.asarray(dist, float).reshape(-1)
    P = np.hstack([K, np.zeros((3, 1))])
    doc = {
        "image_width": int(width),
        "image_height": int(height),
        "camera_name": str(name),
        "camera_matrix": {"rows": 3, "cols": 3, "data": [float(x) for x in K.reshape(-1)]},
        "distortion_model": distortion_model,
        "distortion_coefficients": {"rows": 1, "cols": int(d.size), "data": [float(x) for x in d]},
        "rectification_matrix": {"rows": 3, "cols": 3, "data": [float(x) for x in np.eye(3).reshape(-1)]},
        "projection_matrix": {"rows": 3, "cols": 4, "data": [float(x) for x in P.reshape(-1)]},
    }
    if T_B_C is not None:
        doc["T_B_C"] = {"rows": 4, "cols": 4, "data": [float(x) for x in np.asarray(T_B_C, float).reshape(-1)]}
    if rms is not None:
        doc["avg_reprojection_error"] = float(rms)
    names, vals = _std_order(std)
    if names:
        doc["std_deviations_intrinsics"] = {"rows": 1, "cols": len(vals), "data": vals}
        doc["std_deviations_order"] = " ".join(names)
    Path(path).write_text(yaml.safe_dump(doc, sort_keys=False))


def _opencv_matrix_block(key: str, M: np.ndarray) -> str:
    M = np.asarray(M, float)
    data = ", ".join(repr(float(v)) for v in M.reshape(-1))
    return (f"{key}: !!opencv-matrix\n   rows: {M.shape[0]}\n   cols: {M.shape[1]}\n   dt: d\n"
            f"   data: [ {data} ]\n")


def rewrite_mount(path: str | Path, T_B_C, out: str | Path | None = None) -> Path:
    """Set ``T_B_C`` in a calibration file (OpenCV FileStorage or ROS camera_info), every other key kept.

    The OpenCV file is edited as text (its ``T_B_C`` block replaced, or appended), so comments and keys
    fidtrack does not read survive; the ROS file is rewritten through YAML. The result is read back and
    its mount compared with ``T_B_C`` before it replaces anything. Whether ``T_B_C`` is a rigid transform is
    the camera model's to check (:func:`fidtrack.vision.camera.files.write_mount`).

    Parameters
    ----------
    path : the calibration to read
    T_B_C : (4, 4) array, camera to body frame (metres)
    out : where to write (default: ``path`` itself)

    Returns
    -------
    Path written.
    """
    import os
    import re

    import yaml

    path = Path(path)
    out = path if out is None else Path(out)
    read_calibration(path)  # a calibration, or its own error
    T = np.asarray(T_B_C, float)
    text = path.read_text()
    if _is_ros(text):
        d = yaml.safe_load(text)
        d["T_B_C"] = {"rows": 4, "cols": 4, "data": [float(x) for x in T.reshape(-1)]}
        new = yaml.safe_dump(d, sort_keys=False)
    else:
        block = _opencv_matrix_block("T_B_C", T)
        comment = {f"# {line}" for line in PLACEHOLDER_COMMENT}  # the mount is measured now
        text = "".join(ln for ln in text.splitlines(keepends=True) if ln.rstrip("\n").rstrip() not in comment)
        pat = re.compile(r"^T_B_C:.*?(?=^\S|\Z)", re.MULTILINE | re.DOTALL)
        if pat.search(text):
            new = pat.sub(lambda _: block, text, count=1)
        else:
            new = text.rstrip("\n") + "\n" + block
    tmp = out.with_name(f".{out.stem}.partial{out.suffix}")  # checked before it replaces anything
    tmp.write_text(new)
    try:
        back = read_calibration(tmp).T_B_C
        if back is None or back.shape != T.shape or not np.allclose(back, T, atol=1e-9):
            raise CalibrationError(f"{out}: the mount read back differs from the one written; {out} is unchanged")
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out


__all__ = ["FORMATS", "OPENCV_KEYS", "ROS_KEYS", "SUPPORTED_MODELS", "CameraCalibration", "read_calibration",
           "read_camera_info", "read_opencv_yaml", "rewrite_mount", "write_camera_info", "write_opencv_calibration"]
