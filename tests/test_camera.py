import math

import numpy as np
import pytest

from fidtrack.vision.camera.model import CameraModel, Frustum, Intrinsics, default_mount
from fidtrack.vision.errors import CameraError, GeometryError

CAMS = {
    "square_centred": dict(K=[[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]], width=640, height=480),
    "fx_ne_fy_offcentre": dict(K=[[1100.0, 0, 600.3], [0, 950.0, 510.7], [0, 0, 1]], width=1280, height=960),
    "skewed": dict(K=[[1000.0, 35.0, 650.2], [0, 1010.0, 470.9], [0, 0, 1]], width=1280, height=960),
}


def random_points(rng, n=200):
    return np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-0.8, 0.8, n), rng.uniform(0.3, 5, n)])


@pytest.mark.parametrize("name", CAMS)
def test_K_frustum_projection_round_trip_exact(name):
    cam = CameraModel(**CAMS[name])
    fr = cam.frustum(0.05, 30.0)
    P = fr.projection_matrix()
    fr2 = Frustum.from_projection_matrix(P, cam.width, cam.height)
    for key in ("near", "far", "left", "right", "bottom", "top", "skew"):
        assert getattr(fr2, key) == pytest.approx(getattr(fr, key), abs=1e-9, rel=1e-9)
    np.testing.assert_allclose(CameraModel.from_frustum(fr).K, cam.K, atol=1e-9, rtol=0)
    np.testing.assert_allclose(CameraModel.from_projection_matrix(P, cam.width, cam.height).K, cam.K, atol=1e-9,
                               rtol=0)
    np.testing.assert_allclose(CameraModel.from_frustum(fr).projection_matrix(0.05, 30.0), P, atol=1e-12)


@pytest.mark.parametrize("name", CAMS)
def test_projection_matrix_reproduces_K_in_window_coordinates(name, rng):
    """A point through P and the viewport lands where K puts it, offset by the 0.5 px pixel-centre shift."""
    cam = CameraModel(**CAMS[name])
    P = cam.projection_matrix(0.05, 30.0)
    X_cv = random_points(rng)
    X_gl = X_cv * [1, -1, -1]
    clip = np.column_stack([X_gl, np.ones(len(X_gl))]) @ P.T
    ndc = clip[:, :3] / clip[:, 3:]
    x_win = (ndc[:, 0] + 1) * cam.width / 2
    y_win = (ndc[:, 1] + 1) * cam.height / 2
    uv = cam.project(X_cv)
    np.testing.assert_allclose(x_win, uv[:, 0] + 0.5, atol=1e-9)
    np.testing.assert_allclose(y_win, cam.height - (uv[:, 1] + 0.5), atol=1e-9)
    # depth row: NDC z in [-1, 1] between the planes
    assert np.all(np.abs(ndc[:, 2]) < 1)


def test_seed_eq4_intrinsics_from_frustum():
    """Seed eq. 4: alpha = n w / (r - l), beta = n h / (t - b), u0 = -l w / (r - l), v0 = -b h / (t - b)
    (signed frustum, window coordinates with y up); in OpenCV pixels u0 and v0 shift by the pixel centre."""
    n, f, l, r, b, t, w, h = 0.1, 50.0, -0.06, 0.07, -0.04, 0.05, 800, 600
    cam = CameraModel.from_frustum(Frustum(n, f, l, r, b, t, w, h))
    alpha = n * w / (r - l)
    beta = n * h / (t - b)
    u0_win = -l * w / (r - l)
    v0_win = -b * h / (t - b)
    intr = cam.intrinsics
    assert intr.alpha == pytest.approx(alpha, abs=1e-9)
    assert intr.beta == pytest.approx(beta, abs=1e-9)
    assert intr.theta_s == pytest.approx(math.pi / 2, abs=1e-12)
    assert intr.u0 == pytest.approx(u0_win - 0.5, abs=1e-9)
    assert intr.v0 == pytest.approx(h - v0_win - 0.5, abs=1e-9)
    # and eq. 3: the glFrustum matrix entries
    P = cam.projection_matrix(n, f)
    assert P[0, 0] == pytest.approx(2 * n / (r - l))
    assert P[1, 1] == pytest.approx(2 * n / (t - b))
    assert P[2, 2] == pytest.approx(-(f + n) / (f - n))
    assert P[2, 3] == pytest.approx(-2 * f * n / (f - n))


def test_intrinsics_skew_angle_round_trip():
    intr = Intrinsics(alpha=800.0, beta=780.0, u0=320.0, v0=240.0, theta_s=math.radians(88.0))
    K = intr.K
    assert K[0, 1] == pytest.approx(800.0 / math.tan(math.radians(88.0)))
    assert K[1, 1] == pytest.approx(780.0 / math.sin(math.radians(88.0)))
    back = Intrinsics.from_K(K)
    for key in ("alpha", "beta", "u0", "v0", "theta_s"):
        assert getattr(back, key) == pytest.approx(getattr(intr, key), abs=1e-12)


@pytest.mark.parametrize("dist", [[], [-0.28, 0.07, 0.001, -0.0005], [-0.3, 0.1, 0.001, 0.002, -0.02],
                                  [0.1, -0.05, 0.0, 0.0, 0.01, 0.05, -0.01, 0.002]])
def test_project_matches_opencv_and_unproject_inverts(dist, rng):
    import cv2

    cam = CameraModel(K=[[600.0, 0, 330.0], [0, 610.0, 245.0], [0, 0, 1]], width=640, height=480, dist=dist)
    # rays inside the lens's field (|x| <= 0.55, |y| <= 0.42), where the model is one-to-one
    z = rng.uniform(0.3, 5, 300)
    X = np.column_stack([rng.uniform(-0.55, 0.55, 300) * z, rng.uniform(-0.42, 0.42, 300) * z, z])
    uv = cam.project(X)
    ref, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), cam.K, np.asarray(dist, float))
    np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-6)
    rays = cam.unproject(uv)
    np.testing.assert_allclose(rays[:, :2], X[:, :2] / X[:, 2:], atol=1e-9)
    np.testing.assert_allclose(cam.unproject(uv, depth=X[:, 2]), X, atol=1e-8)


def test_skewed_projection_and_unprojection(rng):
    cam = CameraModel(**CAMS["skewed"])
    X = random_points(rng)
    uv = cam.project(X)
    x, y = X[:, 0] / X[:, 2], X[:, 1] / X[:, 2]
    np.testing.assert_allclose(uv[:, 0], 1000 * x + 35 * y + 650.2, atol=1e-9)
    np.testing.assert_allclose(uv[:, 1], 1010 * y + 470.9, atol=1e-9)
    np.testing.assert_allclose(cam.unproject(uv, X[:, 2]), X, atol=1e-9)


def test_points_behind_camera_project_to_nan():
    cam = CameraModel.default()
    uv = cam.project(np.array([[0.0, 0.0, 1.0], [0.1, 0.0, -1.0], [0.0, 0.0, 0.0]]))
    assert np.all(np.isfinite(uv[0])) and np.all(np.isnan(uv[1:]))
    with pytest.raises(GeometryError):
        cam.project(np.zeros((3, 2)))


def test_scaled_camera_pixel_centres():
    cam = CameraModel(**CAMS["skewed"])
    X = random_points(np.random.default_rng(0))
    for s in (2, 3):
        np.testing.assert_allclose(cam.scaled(s).project(X), s * (cam.project(X) + 0.5) - 0.5, atol=1e-9)


def test_default_camera_and_mount():
    cam = CameraModel.default()
    assert (cam.width, cam.height) == (640, 480)
    np.testing.assert_allclose(cam.K, [[500, 0, 319.5], [0, 500, 239.5], [0, 0, 1]])
    T = default_mount()
    # optical axis along the body's forward axis, 0.20 m up, image x to the robot's right
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0])
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0])
    assert T[2, 3] == pytest.approx(0.20)


@pytest.mark.parametrize("kw, match", [
    (dict(K=np.eye(2)), "3x3"),
    (dict(K=[[0, 0, 1], [0, 1, 1], [0, 0, 1]]), "focal"),
    (dict(K=[[1, 0, 1], [0, 1, np.nan], [0, 0, 1]]), "NaN"),
    (dict(K=[[1, 0, 1], [1, 1, 1], [0, 0, 1]]), "upper triangular"),
    (dict(dist=[0.1, 0.2, 0.3]), "4, 5, 8 or 12"),
    (dict(width=0), "width"),
    (dict(height=2.5), "height"),
    (dict(T_B_C=np.diag([1, 1, -1, 1.0])), "rigid"),
])
def test_bad_camera_raises_camera_error(kw, match):
    base = dict(K=[[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]], width=640, height=480)
    base.update(kw)
    with pytest.raises(CameraError, match=match):
        CameraModel(**base)


def test_frustum_rejects_bad_planes_and_matrices():
    cam = CameraModel.default()
    with pytest.raises(CameraError):
        cam.frustum(near=1.0, far=0.5)
    with pytest.raises(CameraError):
        Frustum.from_projection_matrix(np.eye(4), 640, 480)
