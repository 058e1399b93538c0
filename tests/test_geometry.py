"""The geometry helpers: the SE(3) update, the one central-difference Jacobian and the rvec/tvec transform,
against closed forms."""

import numpy as np
import pytest

from fidtrack.vision.geometry.jacobian import central_difference
from fidtrack.vision.geometry.se3 import apply_update
from fidtrack.vision.geometry.so3 import exp_so3, rotation_angle
from fidtrack.vision.geometry.transforms import T_from_rvec_tvec, apply_T, inv_T, make_T, planar_residual


def test_central_difference_matches_an_analytic_jacobian(rng):
    A = rng.normal(size=(3, 4))

    def f(x):
        return np.array([np.sin(x[0]) * x[1], A[0] @ x, np.exp(0.3 * x[2]) + x[3] ** 2])

    x0 = rng.normal(size=4)
    J = np.array([[np.cos(x0[0]) * x0[1], np.sin(x0[0]), 0, 0], A[0],
                  [0, 0, 0.3 * np.exp(0.3 * x0[2]), 2 * x0[3]]])
    np.testing.assert_allclose(central_difference(f, x0), J, atol=1e-8)  # measured ~1e-10


def test_central_difference_on_se3_increments_is_the_left_perturbation(rng):
    """d(R p + t)/d(delta, dt) under R <- exp([delta]x) R is [-[R p]x | I] (the reprojection model's basis)."""
    T = make_T(exp_so3(rng.normal(size=3)), rng.normal(size=3))
    p = rng.normal(size=3)
    J = central_difference(lambda T_: T_[:3, :3] @ p + T_[:3, 3], T, add=apply_update, dim=6)
    a = T[:3, :3] @ p
    skew = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    np.testing.assert_allclose(J, np.hstack([-skew, np.eye(3)]), atol=1e-8)


def test_T_from_rvec_tvec_is_the_axis_angle_rotation_then_the_translation(rng):
    """OpenCV's (rvec, tvec) as T_a_b: against this package's own Rodrigues formula (exp_so3), for (3,) and
    (3, 1) inputs and a zero rotation; p_a = R p_b + t, and projectPoints agrees with the transform."""
    import cv2

    for w in (rng.normal(size=3), np.array([0.0, 0.0, 3.1]), np.zeros(3)):
        t = rng.normal(size=3)
        T = T_from_rvec_tvec(w.reshape(3, 1), t.reshape(3, 1))
        np.testing.assert_allclose(T[:3, :3], exp_so3(w), atol=1e-12)
        np.testing.assert_array_equal(T[:3, 3], t)
        np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
        np.testing.assert_array_equal(T_from_rvec_tvec(w, t), T)
        np.testing.assert_allclose(inv_T(T) @ T, np.eye(4), atol=1e-12)
    w, t, p = rng.normal(size=3), rng.normal(size=3), rng.normal(size=(5, 3)) + [0, 0, 5]
    uv = cv2.projectPoints(p, w, t, np.eye(3), None)[0].reshape(-1, 2)
    q = apply_T(T_from_rvec_tvec(w, t), p)
    np.testing.assert_allclose(uv, q[:, :2] / q[:, 2:], atol=1e-12)


def test_the_update_rotates_on_the_left_by_the_step_angle(rng):
    T = make_T(exp_so3(rng.normal(size=3)), rng.normal(size=3))
    step = np.array([0.01, -0.02, 0.03, 0.1, 0.2, -0.3])
    T2 = apply_update(T, step)
    np.testing.assert_allclose(T2[:3, :3], exp_so3(step[:3]) @ T[:3, :3], atol=1e-12)
    np.testing.assert_allclose(T2[:3, 3], T[:3, 3] + step[3:], atol=1e-15)
    assert rotation_angle(T[:3, :3], T2[:3, :3]) == pytest.approx(np.linalg.norm(step[:3]), rel=1e-9)


@pytest.mark.parametrize("a, b, want", [([1.0, 3.1, -3.1], [0.5, -3.1, 3.1], [0.5, 6.2 - 2 * np.pi, 2 * np.pi - 6.2]),
                                        ([2.0, 0.1, 0.2, 7.0], [1.0, 0.3, 0.1, 0.0], [1.0, -0.2, 0.1, 7.0])])
def test_planar_residual_wraps_only_the_angles(a, b, want):
    np.testing.assert_allclose(planar_residual(a, b), want, atol=1e-12)
