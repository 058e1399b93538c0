"""The geometry helpers: the SE(3) update and the one central-difference Jacobian, against closed forms."""

import numpy as np
import pytest

from fidtrack.vision.geometry.jacobian import central_difference
from fidtrack.vision.geometry.se3 import apply_update
from fidtrack.vision.geometry.so3 import exp_so3, rotation_angle
from fidtrack.vision.geometry.transforms import make_T, planar_residual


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
