import numpy as np
import pytest

from fidtrack.assets import DEFAULT_CAMERA, DEFAULT_CAMERA_INFO
from fidtrack.vision.camera.calib_io import load_camera, save_camera
from fidtrack.vision.camera.model import CameraModel, default_mount
from fidtrack.vision.errors import CalibrationError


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
