"""Pose solvers: exactness, common optimum, degenerate input, efficiency against the CRLB."""

from __future__ import annotations

import numpy as np
import pytest

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.errors import GeometryError
from fidtrack.vision.geometry.so3 import exp_so3, rotation_angle
from fidtrack.vision.geometry.transforms import inv_T, planar_T
from fidtrack.vision.pose.crlb import crlb, pose_error
from fidtrack.vision.pose.lowe import lowe
from fidtrack.vision.pose.opencv import opencv_pnp
from fidtrack.vision.pose.pra import pra
from fidtrack.vision.pose.reprojection import residuals_and_jacobian
from fidtrack.vision.pose.solvers import SOLVERS, _solve_normalised, lowe_start, solve_pose


def setup(spec, faces=(1, 2, 3), x=1.2, y=0.1, yaw=0.3):
    cam = CameraModel.default()
    T = inv_T(cam.T_B_C) @ planar_T(x, y, yaw)
    P = np.concatenate([spec.code_corners(f) for f in faces])
    q = P @ T[:3, :3].T + T[:3, 3]
    return cam, T, P, q[:, :2] / q[:, 2:]


def test_jacobian_matches_finite_differences(spec):
    from fidtrack.vision.geometry.se3 import apply_update

    cam, T, P, x = setup(spec)
    A = cam.K[:2, :2]
    r0, J = residuals_and_jacobian(T, P, x + 0.001, A)
    for k in range(6):
        e = np.zeros(6)
        e[k] = 1e-7
        rp, _ = residuals_and_jacobian(apply_update(T, e), P, x + 0.001, A)
        rm, _ = residuals_and_jacobian(apply_update(T, -e), P, x + 0.001, A)
        np.testing.assert_allclose((rp - rm) / 2e-7, J[:, k], rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("skew", [0.0, 3.0])
def test_normal_equations_equal_the_reference_jacobian(spec, skew):
    """The solver's fast 7x7 [J r]^T [J r] equals J^T J, J^T r, r^T r of the readable reference."""
    from fidtrack.vision.pose.reprojection import NormalEquations

    cam, T, P, x = setup(spec)
    A = cam.K[:2, :2].copy()
    A[0, 1] = skew
    xn = x + 0.002
    r, J = residuals_and_jacobian(T, P, xn, A)
    G = NormalEquations(P, xn, A).at(T[:3, :3], T[:3, 3])
    np.testing.assert_allclose(G[:6, :6], J.T @ J, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(G[:6, 6], J.T @ r, rtol=1e-12, atol=1e-9)
    assert G[6, 6] == pytest.approx(r @ r, rel=1e-12)
    T_back = T.copy()
    T_back[2, 3] = -1.0
    assert NormalEquations(P, xn, A).at(T_back[:3, :3], T_back[:3, 3]) is None


@pytest.mark.parametrize("start", ["sqpnp", "ippe", "pra"])
def test_lowe_reaches_the_same_optimum_from_every_start(spec, rng, start):
    from fidtrack.vision.pose.solvers import lowe_start

    cam, T, P, x = setup(spec)
    A = cam.K[:2, :2]
    xn = x + rng.normal(0, 0.5 / 500, x.shape)
    ref = opencv_pnp(P, xn, "iterative", A=A)
    lw = lowe(P, xn, lowe_start(P, xn, A, start), A=A)
    assert lw.converged and lw.iterations <= 8
    assert rotation_angle(ref.R, lw.R) < 1e-6 and np.linalg.norm(ref.t - lw.t) < 1e-6


def test_unknown_lowe_start_is_refused(spec):
    from fidtrack.vision.pose.solvers import lowe_start

    cam, T, P, x = setup(spec)
    with pytest.raises(GeometryError, match="unknown Lowe start"):
        lowe_start(P, x, cam.K[:2, :2], "dlt")


@pytest.mark.parametrize("faces", [(2,), (1, 2), (1, 2, 3)])
def test_noise_free_pra_and_lowe_are_exact(spec, faces):
    cam, T, P, x = setup(spec, faces)
    A = cam.K[:2, :2]
    r = pra(P, x, A=A, max_iter=100000, tol=1e-15)
    if len(faces) > 1:  # one face: PRA's cold start may fall in the planar twin; the structure solver picks
        assert rotation_angle(r.R, T[:3, :3]) < 1e-6 and np.linalg.norm(r.t - T[:3, 3]) < 1e-6
        assert np.all(np.diff(r.history["objective"]) <= 1e-18)  # monotone (seed: each step cannot increase F)
    # one face: started from the better-reprojecting IPPE candidate (lowe_start "ippe"), not the truth
    lw = lowe(P, x, pra(P, x, A=A, max_iter=30).T_cam_obj if len(faces) > 1 else lowe_start(P, x, A, "ippe"),
              A=A)
    assert rotation_angle(lw.R, T[:3, :3]) < 1e-6 and np.linalg.norm(lw.t - T[:3, 3]) < 1e-6
    assert lw.converged and lw.rms_px < 1e-6


def test_lowe_from_a_perturbed_start(spec):
    cam, T, P, x = setup(spec)
    start = T.copy()
    start[:3, :3] = exp_so3([0.1, -0.15, 0.05]) @ T[:3, :3]
    start[:3, 3] += [0.05, -0.03, 0.1]
    r = lowe(P, x, start, A=cam.K[:2, :2], T_true=T)
    assert r.iterations < 15 and r.history["rot_err"][-1] < 1e-8
    assert r.history["trans_err"][-1] < 1e-9


def test_noisy_lowe_and_iterative_reach_the_same_optimum(spec, rng):
    """Lowe and OpenCV's ITERATIVE minimise the same reprojection error: same optimum to 1e-6.
    SQPNP and PRA minimise the object-space error instead; one Lowe step from either lands on it too."""
    cam, T, P, x = setup(spec)
    A = cam.K[:2, :2]
    for trial in range(20):
        xn = x + rng.normal(0, 0.5 / 500, x.shape)
        lw = lowe(P, xn, opencv_pnp(P, xn, "sqpnp", A=A).T_cam_obj, A=A)
        it = opencv_pnp(P, xn, "iterative", A=A)
        lw_pra = lowe(P, xn, pra(P, xn, A=A, max_iter=50).T_cam_obj, A=A)
        for other in (it, lw_pra):
            assert rotation_angle(other.R, lw.R) < 1e-6
            assert np.linalg.norm(other.t - lw.t) < 1e-6


def test_pra_and_sqpnp_share_the_object_space_optimum(spec, rng):
    cam, T, P, x = setup(spec)
    V = lambda xx: np.column_stack([xx, np.ones(len(xx))])

    def F(Tm, xx):
        v = V(xx)
        q = P @ Tm[:3, :3].T + Tm[:3, 3]
        d = (v * q).sum(1) / (v * v).sum(1)
        return float(((d[:, None] * v - q) ** 2).sum())

    xn = x + rng.normal(0, 0.5 / 500, x.shape)
    p = pra(P, xn, max_iter=20000, tol=0.0)
    s = opencv_pnp(P, xn, "sqpnp", A=cam.K[:2, :2])
    assert F(p.T_cam_obj, xn) <= F(s.T_cam_obj, xn) * (1 + 1e-6)  # PRA's F is at least as low
    assert rotation_angle(p.R, s.R) < 1e-3


@pytest.mark.parametrize("solver", SOLVERS)
def test_every_solver_through_one_interface(spec, solver):
    cam, T, P, x = setup(spec, (2,) if solver in ("ippe", "ippe_square") else (1, 2, 3))
    if solver == "ippe_square":
        s = spec.code_size / 2
        P = np.array([[-s, s, 0], [s, s, 0], [s, -s, 0], [-s, -s, 0]])
        Tf = T @ spec.face_frame(2) @ np.diag([1, -1, -1, 1.0])
        q = P @ Tf[:3, :3].T + Tf[:3, 3]
        x, T = q[:, :2] / q[:, 2:], Tf
    uv = cam.normalised_to_pixels(x)
    # PRA from its own cold start (not the truth): it converges linearly: 4,458 iterations here
    r = solve_pose(P, uv, cam, solver, **({"max_iter": 20000} if solver == "pra" else {}))
    assert rotation_angle(r.R, T[:3, :3]) < 1e-5 and np.linalg.norm(r.t - T[:3, 3]) < 1e-5
    assert r.covariance.shape == (6, 6) and r.solver == solver


@pytest.mark.parametrize("P, x, match", [
    (np.zeros((3, 3)), np.zeros((3, 2)), "at least 4"),
    (np.column_stack([np.arange(5.0), np.zeros(5), np.zeros(5)]), np.random.default_rng(0).normal(size=(5, 2)),
     "collinear"),
    (np.random.default_rng(1).normal(size=(6, 3)), np.full((6, 2), np.nan), "NaN"),
    (np.random.default_rng(1).normal(size=(6, 3)), np.full((6, 2), np.inf), "NaN or inf"),
    (np.random.default_rng(1).normal(size=(6, 3)), np.zeros((6, 2)), "collinear"),
    (np.random.default_rng(1).normal(size=(6, 3)), np.zeros((5, 2)), "5 image points"),
])
@pytest.mark.parametrize("solver", ["pra", "lowe", "sqpnp", "iterative"])
def test_degenerate_input_raises_geometry_error(P, x, match, solver):
    with pytest.raises(GeometryError, match=match):
        _solve_normalised(P, x, np.eye(2) * 500, solver)


def test_points_behind_the_camera(spec):
    cam, T, P, x = setup(spec)
    T_back = T.copy()
    T_back[2, 3] = -T_back[2, 3]
    with pytest.raises(GeometryError, match="behind"):
        lowe(P, x, T_back, A=cam.K[:2, :2])
    with pytest.raises(GeometryError, match="forward"):
        _solve_normalised(P, np.column_stack([x, -np.ones(len(x))]), np.eye(2), "lowe")


@pytest.mark.parametrize("faces, dist", [((1, 2, 3), 0.6), ((2, 3), 1.2), ((1, 2, 3), 1.9)])
def test_lowe_is_efficient(spec, faces, dist):
    """sigma 0.5 px on the corners of 2-3 faces: Lowe's RMSE <= 1.1 sqrt(CRLB) for each parameter (500 trials),
    Lowe started from its own start (SQPnP), not the truth."""
    cam, T, P, x = setup(spec, faces, x=dist, y=0.05, yaw=0.25)
    A = cam.K[:2, :2]
    sigma = 0.5
    bound = np.sqrt(np.diag(crlb(T, P, cam, sigma)))
    rng = np.random.default_rng(2026)
    errs = []
    uv = cam.normalised_to_pixels(x)
    for _ in range(500):
        xn = cam.pixels_to_normalised(uv + rng.normal(0, sigma, uv.shape))
        errs.append(pose_error(_solve_normalised(P, xn, A, "lowe").T_cam_obj, T))
    rmse = np.sqrt(np.mean(np.square(errs), axis=0))
    assert np.all(rmse <= 1.1 * bound), rmse / bound
    assert np.all(rmse >= 0.8 * bound)  # and the bound is not vacuous: an estimator reaches it


@pytest.mark.parametrize("per_face_sigma", [(0.5, 0.5, 0.5), (0.2, 0.4, 1.2)])
def test_covariance_matches_the_spread(spec, per_face_sigma):
    """Lowe's covariance (sigma^2 (J^T J)^-1, or (J^T W J)^-1 with a sigma per corner) against the spread of
    1000 estimates from noisy corners (an independent reference; Lowe started from SQPnP, not the truth).
    Measured: variance ratios 0.88-1.08 (the sampling sd of one is 0.045) and mean NEES 6.02, 6.04 (6 dof; the
    95 % band of a 1000-trial mean is 5.7-6.3). With unequal noise the weighted fit's RMSE is 0.51-0.61x the
    unweighted one's."""
    cam, T, P, x = setup(spec)
    A = cam.K[:2, :2]
    uv = cam.normalised_to_pixels(x)
    sig = np.repeat(per_face_sigma, 4)
    rng = np.random.default_rng(5)
    errs, nees, covs, plain = [], [], [], []
    for _ in range(1000):
        xn = cam.pixels_to_normalised(uv + rng.normal(0, 1, uv.shape) * sig[:, None])
        r = _solve_normalised(P, xn, A, "lowe", sigma_px=sig)
        e = pose_error(r.T_cam_obj, T)
        errs.append(e)
        covs.append(r.covariance)
        nees.append(e @ np.linalg.solve(r.covariance, e))
        if len(set(per_face_sigma)) > 1:
            plain.append(pose_error(_solve_normalised(P, xn, A, "lowe").T_cam_obj, T))
    ratio = np.diag(np.mean(covs, axis=0)) / np.var(errs, axis=0)
    assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio
    assert 5.5 < np.mean(nees) < 6.6, np.mean(nees)
    if plain:
        gain = np.sqrt(np.mean(np.square(errs), axis=0) / np.mean(np.square(plain), axis=0))
        assert np.all(gain < 0.95), gain


def test_crlb_with_a_corner_covariance(spec):
    """``cov_px = s^2 I`` is the bound of independent corners of sigma s; with each face's correlated 8x8
    covariance the bound matches the spread of Lowe's estimates from corners drawn with that covariance
    (Monte Carlo, 400 trials, Lowe started at SQPnP; measured sd / bound 0.91-1.07 on the six parameters)."""
    from fidtrack.vision.pose.corner_noise import face_covariance
    from scipy.linalg import block_diag

    cam, T, P, x = setup(spec)
    np.testing.assert_allclose(crlb(T, P, cam, cov_px=np.eye(2 * len(P)) * 0.3**2), crlb(T, P, cam, 0.3),
                               rtol=1e-9, atol=1e-15)
    uv = cam.project(P @ T[:3, :3].T + T[:3, 3]).reshape(-1, 4, 2)
    S = block_diag(*[face_covariance(c) for c in uv])
    bound = np.sqrt(np.diag(crlb(T, P, cam, cov_px=S)))
    rng = np.random.default_rng(5)
    L = np.linalg.cholesky(S)
    errs = []
    for _ in range(400):
        noisy = uv.reshape(-1) + L @ rng.standard_normal(len(S))
        xy = cam.pixels_to_normalised(noisy.reshape(-1, 2))
        r = lowe(P, xy, lowe_start(P, xy, cam.K[:2, :2]), A=cam.K[:2, :2],
                 corner_cov=np.stack([face_covariance(c) for c in uv]))
        errs.append(pose_error(r.T_cam_obj, T))
    ratio = np.std(errs, axis=0) / bound
    assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio  # 400 trials: the sd of an sd is ~3.5 %


def test_planar_jacobian_in_closed_form_matches_central_differences_and_a_monte_carlo_spread():
    """docs/methods.md, eq. PM-J: against the central-difference Jacobian (step 1e-6) on 200 random poses and
    mounts (largest difference 6.7e-10 relative to the largest entry: the differences' own truncation), and
    P = J C J^T against the spread of z over 20,000 poses drawn from C (standard deviations within 4 %, measured 0.5, 0.9 and 1.1 %)."""
    import cv2

    from fidtrack.vision.geometry.se3 import apply_update
    from fidtrack.vision.geometry.transforms import planar_from_T, planar_residual
    from fidtrack.vision.pose.measurement import planar_jacobian, planar_jacobian_numerical, planar_measurement

    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(200):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = cv2.Rodrigues(rng.normal(0, 1, 3))[0], rng.normal(0, 1, 3) + [0, 0, 2]
        B = np.eye(4)
        B[:3, :3], B[:3, 3] = cv2.Rodrigues(rng.normal(0, 1, 3))[0], rng.normal(0, 0.2, 3)
        Jn = planar_jacobian_numerical(T, B)
        worst = max(worst, float(np.abs(planar_jacobian(T, B) - Jn).max() / max(1.0, np.abs(Jn).max())))
    assert worst < 3e-9, worst
    from fidtrack.vision.camera.model import CameraModel

    B = CameraModel.default().T_B_C
    T = np.linalg.inv(B) @ np.array([[np.cos(0.3), -np.sin(0.3), 0, 1.2], [np.sin(0.3), np.cos(0.3), 0, -0.2],
                                     [0, 0, 1, 0], [0, 0, 0, 1.0]])
    L = rng.normal(0, 1, (6, 6)) * np.array([2e-3] * 3 + [4e-3] * 3)
    C = L @ L.T / 6
    z0, P = planar_measurement(T, B, C)
    steps = rng.multivariate_normal(np.zeros(6), C, 20_000)
    dz = np.array([planar_residual(np.array(planar_from_T(B @ apply_update(T, s))), z0) for s in steps])
    S = np.cov(dz.T)
    np.testing.assert_allclose(np.sqrt(np.diag(P)), np.sqrt(np.diag(S)), rtol=0.04)
