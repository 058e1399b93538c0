"""Calibration files (vision/io/calibration.py) and the camera model from and to them (vision/camera/files.py):
both formats round trip, OpenCV's sample layout loads, bad files and unknown keys are refused by name."""

import cv2
import numpy as np
import pytest

from fidtrack.assets import DEFAULT_CAMERA, DEFAULT_CAMERA_INFO
from fidtrack.vision.camera.files import load_camera, save_camera, save_camera_info, save_opencv_yaml
from fidtrack.vision.camera.model import CameraModel, default_mount
from fidtrack.vision.errors import CalibrationError
from fidtrack.vision.io.calibration import CameraCalibration, read_calibration, write_opencv_calibration

# the camera of test_calibration.py
TRUE_K = [[1000.0, 0.0, 641.3], [0.0, 1003.0, 477.8], [0.0, 0.0, 1.0]]
TRUE_DIST = [-0.2, 0.05, 0.0, 0.0, 0.0]


def true_camera(dist=TRUE_DIST) -> CameraModel:
    return CameraModel(K=TRUE_K, width=1280, height=960, dist=dist, name="truth")


def make_cam():
    T = default_mount(0.3, 0.05)
    return CameraModel(K=[[612.5, 0.7, 321.1], [0, 615.25, 238.9], [0, 0, 1]], width=640, height=480,
                       dist=[-0.21, 0.05, 0.001, -0.002, 0.01], T_B_C=T, name="cam_a")


@pytest.mark.parametrize("fmt", ["opencv", "ros"])
def test_round_trip(tmp_path, fmt):
    cam = make_cam()
    p = tmp_path / f"c_{fmt}.yaml"
    save_camera(cam, p, fmt)
    back = load_camera(p, T_B_C=cam.T_B_C if fmt == "ros" else None)
    np.testing.assert_allclose(back.K, cam.K, atol=1e-12)
    np.testing.assert_allclose(back.dist, cam.dist, atol=1e-12)
    np.testing.assert_allclose(back.T_B_C, cam.T_B_C, atol=1e-12)
    assert (back.width, back.height, back.name) == (640, 480, "cam_a")


def test_assets_default_camera_both_formats():
    a, b = load_camera(DEFAULT_CAMERA), load_camera(DEFAULT_CAMERA_INFO)
    np.testing.assert_allclose(a.K, CameraModel.default().K)
    np.testing.assert_allclose(b.K, a.K)
    np.testing.assert_allclose(b.T_B_C, default_mount())


def test_opencv_calibration_sample_layout(tmp_path):
    """The file OpenCV's calibration sample writes (no mount, extra keys) loads with the default mount."""
    p = tmp_path / "out_camera_data.yml"
    p.write_text("""%YAML:1.0
---
calibration_time: "Thu Jan  1 00:00:00 2026"
image_width: 1280
image_height: 720
flags: 0
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.1e+02, 0., 6.4e+02, 0., 9.1e+02, 3.6e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.1, 0.02, 0., 0., 0. ]
avg_reprojection_error: 0.21
""")
    cam = load_camera(p)
    assert cam.width == 1280 and cam.K[0, 0] == 910.0
    np.testing.assert_allclose(cam.dist, [-0.1, 0.02, 0, 0, 0])
    np.testing.assert_allclose(cam.T_B_C, default_mount())


@pytest.mark.parametrize("content, match", [
    (None, "does not exist|cannot read"),
    ("not: [valid", "not a calibration OpenCV can parse: give an OpenCV FileStorage YAML"),
    ("image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [1, 2]}\n", "9"),
    ("image_width: 640\ncamera_matrix: {rows: 3, cols: 3, data: [500,0,320,0,500,240,0,0,1]}\n", "image_height"),
    ("image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [-5,0,320,0,500,240,0,0,1]}\n",
     "focal"),
    ("%YAML:1.0\n---\nimage_width: 640\n", "camera_matrix|FileStorage"),
])
def test_bad_calibration_files(tmp_path, content, match):
    p = tmp_path / "bad.yaml"
    if content is not None:
        p.write_text(content)
    with pytest.raises(CalibrationError, match=match):
        load_camera(p)


def test_misspelt_mount_key_is_an_error_naming_it(tmp_path):
    p = tmp_path / "cam.yaml"
    save_opencv_yaml(true_camera(), p)
    p.write_text(p.read_text().replace("T_B_C:", "T_BC:"))
    with pytest.raises(CalibrationError, match=r"unknown key 'T_BC' \(did you mean 'T_B_C'\?\).*known keys: .*T_B_C"):
        load_camera(p)


def test_unknown_key_in_ros_camera_info_is_named(tmp_path):
    p = tmp_path / "cam_info.yaml"
    save_camera_info(true_camera(), p)
    p.write_text(p.read_text() + "camera_mount: 3\n")
    with pytest.raises(CalibrationError, match=r"unknown key 'camera_mount'.*known keys: image_width"):
        load_camera(p)


def test_calibration_output_with_rms_and_std_loads_back(tmp_path):
    """What `fidtrack calibrate` writes (RMS, std, model name) is read by both loaders; mount from camera_info."""
    cam = true_camera().with_(T_B_C=default_mount(0.31, 0.07))
    std = {"fx": 0.4, "fy": 0.41, "cx": 0.5, "cy": 0.45, "k1": 1e-3, "k2": 2e-3, "p1": 1e-5, "p2": 1e-5, "k3": 3e-3}
    p, q = tmp_path / "cv.yaml", tmp_path / "ros.yaml"
    save_opencv_yaml(cam, p, rms=0.07, std=std, distortion_model="plumb_bob")
    save_camera_info(cam, q, rms=0.07, std=std, with_mount=True)
    for f in (p, q):
        back = load_camera(f)
        np.testing.assert_allclose(back.K, cam.K, atol=1e-12)
        np.testing.assert_allclose(back.dist, cam.dist, atol=1e-12)
        np.testing.assert_allclose(back.T_B_C, cam.T_B_C, atol=1e-12)
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(fs.getNode("std_deviations_intrinsics").mat().ravel(), list(std.values()))
    assert fs.getNode("std_deviations_order").string() == " ".join(std)
    fs.release()


def test_fisheye_calibration_file_is_refused_with_the_fix(tmp_path):
    p = tmp_path / "fish.yaml"
    write_opencv_calibration(p, TRUE_K, [0.1, 0.01, 0.0, 0.0], 1280, 960, distortion_model="fisheye")
    with pytest.raises(CalibrationError, match="fisheye.*--model rational"):
        load_camera(p)


@pytest.mark.parametrize("fmt", ["opencv", "ros"])
def test_the_reader_returns_plain_data_and_no_mount_where_the_file_has_none(tmp_path, fmt):
    cam = make_cam()
    p = tmp_path / f"c_{fmt}.yaml"
    save_camera(cam, p, fmt)
    c = read_calibration(p)
    assert isinstance(c, CameraCalibration) and (c.width, c.height, c.name) == (640, 480, "cam_a")
    np.testing.assert_allclose(c.K, cam.K, atol=1e-12)
    np.testing.assert_allclose(c.dist, cam.dist, atol=1e-12)
    if fmt == "opencv":
        np.testing.assert_allclose(c.T_B_C, cam.T_B_C, atol=1e-12)
    else:
        assert c.T_B_C is None  # save_camera's camera_info carries no mount: load_camera applies the default
