"""Covariance intersection: consistent under unknown correlation, where independent fusion is not."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from fidtrack.vision.errors import GeometryError
from fidtrack.vision.estimation2d.covariance_intersection import ci_pair, covariance_intersection, independent_fusion


def _nees(rng, rho, fuse, trials=2000):
    """Mean NEES of a fused 2-D estimate from two estimates with correlated errors (correlation rho)."""
    Pa = np.array([[1.0, 0.3], [0.3, 0.5]])
    Pb = np.array([[0.4, -0.1], [-0.1, 1.2]])
    La, Lb = np.linalg.cholesky(Pa), np.linalg.cholesky(Pb)
    out = []
    for _ in range(trials):
        u = rng.normal(size=2)
        v = rho * u + np.sqrt(1 - rho**2) * rng.normal(size=2)
        a, b = La @ u, Lb @ v  # truth at 0
        x, P = fuse([a, b], [Pa, Pb])
        out.append(x @ np.linalg.solve(P, x))
    return float(np.mean(out))


@pytest.mark.parametrize("rho", [0.0, 0.3, 0.6, 0.9])
def test_ci_is_consistent_for_any_correlation_and_independent_fusion_is_not(rng, rho):
    bound = chi2.ppf(0.975, 2 * 2000) / 2000  # 95 % two-sided upper bound of the mean NEES (2 dof)
    ci = _nees(rng, rho, covariance_intersection)
    naive = _nees(rng, rho, independent_fusion)
    assert ci <= bound
    if rho >= 0.6:
        assert naive > bound  # overconfident once the errors are correlated


def test_ci_weight_and_trace_are_optimal():
    a, Pa = np.zeros(2), np.diag([1.0, 4.0])
    b, Pb = np.ones(2), np.diag([4.0, 1.0])
    x, P, z = ci_pair(a, Pa, b, Pb)
    assert z == pytest.approx(0.5, abs=1e-4)  # symmetric problem
    for zz in (0.2, 0.4, 0.6, 0.8):
        Pz = np.linalg.inv(zz * np.linalg.inv(Pa) + (1 - zz) * np.linalg.inv(Pb))
        assert np.trace(P) <= np.trace(Pz) + 1e-9
    np.testing.assert_allclose(x, [0.2, 0.8], atol=1e-4)  # P (z Pa^-1 a + (1 - z) Pb^-1 b) at z = 1/2


def test_ci_of_a_sharper_estimate_keeps_it():
    x, P, z = ci_pair([0.0], [[0.01]], [1.0], [[100.0]])
    assert z == pytest.approx(1.0, abs=1e-4) and x[0] == pytest.approx(0.0, abs=1e-3)


def test_ci_wraps_angles():
    """An angle near -pi fused with one near +pi: as if the second were written 2 pi higher."""
    a, b = np.array([1.0, np.pi - 0.05]), np.array([1.2, -np.pi + 0.05])
    Pa, Pb = np.diag([0.01, 0.04]), np.diag([0.04, 0.01])
    x, P = covariance_intersection([a, b], [Pa, Pb], angles=(1,))
    x2, P2 = covariance_intersection([a, b + [0, 2 * np.pi]], [Pa, Pb])
    np.testing.assert_allclose(x[0], x2[0], atol=1e-9)
    assert abs(np.remainder(x[1] - x2[1] + np.pi, 2 * np.pi) - np.pi) < 1e-9
    assert -np.pi < x[1] <= np.pi
    np.testing.assert_allclose(P, P2, atol=1e-12)


@pytest.mark.parametrize("xs,Ps", [([np.zeros(2)], [np.eye(3)]), ([np.zeros(2), np.ones(2)], [np.eye(2), -np.eye(2)]),
                                    ([np.array([np.nan, 0])], [np.eye(2)])])
def test_bad_estimates_raise_geometry_error(xs, Ps):
    with pytest.raises(GeometryError):
        covariance_intersection(xs, Ps)
