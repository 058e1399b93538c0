"""The per-face corner-noise model: correlated corners, the solvers that use it, the gross-face gate.

References are Monte Carlo spreads of estimates from corners drawn with the model's own correlated noise
(independent of the covariance algebra under test), and the truth.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.pose import corner_noise
from fidtrack.vision.pose.corner_noise import face_covariance, symmetrised
from fidtrack.vision.detect.detector import FaceDetection
from fidtrack.vision.detect.grouping import RobotObservation
from fidtrack.vision.geometry.transforms import apply_T, inv_T, planar_T, wrap_angle
from fidtrack.vision.pose.robot import gate_faces, solve_robot


def _truth(spec, cam, faces, x=1.2, y=0.1, yaw=0.2):
    T = inv_T(cam.T_B_C) @ planar_T(x, y, yaw)
    return T, {f: cam.project(apply_T(T, spec.code_corners(f))) for f in faces}, np.array(
        [math.hypot(x, y), math.atan2(y, x), yaw])


def _obs(spec, uvs):
    return RobotObservation(0, spec, [FaceDetection(spec.marker_id(0, f), uv, 1.0, "confidence", None, "test", 0, f)
                                      for f, uv in uvs.items()])


def _planar_nees(rp, zt):
    e = rp.planar - zt
    e[1:] = [wrap_angle(v) for v in e[1:]]
    return float(e @ np.linalg.solve(rp.planar_cov, e)), e


def test_templates_are_symmetric_positive_definite_and_mirror_invariant():
    for T in corner_noise.TEMPLATES:
        np.testing.assert_allclose(T, T.T, atol=1e-12)
        assert np.linalg.eigvalsh(T).min() > 0
        np.testing.assert_allclose(symmetrised(T), T, atol=2e-3)  # stored rounded to 3 decimals
    C = face_covariance(np.array([[100, 100], [150, 102], [150, 200], [100, 198.0]]))
    assert np.linalg.eigvalsh(C).min() > 0
    np.testing.assert_array_equal(face_covariance(np.zeros((4, 2)), 0.3), np.eye(8) * 0.09)


def test_model_covariance_turns_with_the_face_in_the_image():
    """A face turned by 90 deg in the image: its covariance is the upright one seen in turned axes (the
    template is held in the face's edge frame, so its corner order and axes follow the face)."""
    c = np.array([[100, 100], [150, 102], [150, 200], [100, 198.0]])
    R = np.array([[0.0, -1.0], [1.0, 0.0]])
    C0, C1 = face_covariance(c), face_covariance(c @ R.T)
    Rb = np.kron(np.eye(4), R)
    np.testing.assert_allclose(C1, Rb @ C0 @ Rb.T, atol=1e-12)


def _draw(rng, uvs):
    """Each face's corners with noise drawn from the model's correlated covariance at its true corners."""
    out = {}
    for f, uv in uvs.items():
        L = np.linalg.cholesky(face_covariance(uv))
        out[f] = uv + (L @ rng.standard_normal(8)).reshape(4, 2)
    return out


@pytest.mark.parametrize("faces", [(1, 2, 3), (1, 2)])
def test_lowe_and_wls_covariances_match_the_spread_under_correlated_corners(spec, faces):
    """Corners drawn with the model's correlated noise (400 trials): the planar NEES of Lowe (generalised least
    squares over each face's 8x8 covariance) and of the WLS solver (face poses from the same covariances) sits
    at 3; taking the corners as independent leaves the WLS covariance too small. Measured (seed 3): lowe
    2.89 / 3.00, wls 2.94 / 3.02 for 3 / 2 faces (95 % band of a 400-trial mean: 2.76-3.24); with independent
    corners wls 4.56 / 5.19, and Lowe's e12 RMSE 1.43 / 1.40x the correlated fit's (theta12 1.01-1.08x)."""
    cam = CameraModel.default()
    _, uvs, zt = _truth(spec, cam, faces)
    rng = np.random.default_rng(3)
    nees = {k: [] for k in ("lowe", "wls", "wls_iid")}
    err = {k: [] for k in ("lowe", "lowe_iid")}
    for _ in range(400):
        obs = _obs(spec, _draw(rng, uvs))
        for s in ("lowe", "wls"):
            n, e = _planar_nees(solve_robot(obs, cam, s), zt)
            nees[s].append(n)
            if s == "lowe":
                err["lowe"].append(e)
        nees["wls_iid"].append(_planar_nees(solve_robot(obs, cam, "wls", correlated=False), zt)[0])
        err["lowe_iid"].append(_planar_nees(solve_robot(obs, cam, "lowe", correlated=False), zt)[1])
    m = {k: float(np.mean(v)) for k, v in nees.items()}
    assert 2.76 <= m["lowe"] <= 3.24 and 2.76 <= m["wls"] <= 3.24, m
    assert m["wls_iid"] > 3.8, m  # 4.56 / 5.19 measured
    gain = np.sqrt(np.mean(np.square(err["lowe_iid"]), 0) / np.mean(np.square(err["lowe"]), 0))
    assert gain[0] > 1.2, gain  # 1.43 / 1.40 measured


@pytest.mark.parametrize("faces", [(1, 2, 3), (2, 3)])
def test_wls_solver_nees_matches_monte_carlo_with_independent_corners(spec, faces):
    """The WLS solver with the true sigma (independent corners, 0.3 px per axis, 500 trials): mean planar
    NEES against the truth. Measured (seed 4): 3.10 (3 faces), 3.11 (2 faces); band of a 500-trial mean
    2.79-3.22."""
    cam = CameraModel.default()
    _, uvs, zt = _truth(spec, cam, faces, x=1.5, y=-0.2, yaw=0.3)
    rng = np.random.default_rng(4)
    n = [_planar_nees(solve_robot(_obs(spec, {f: uv + rng.normal(0, 0.3, uv.shape) for f, uv in uvs.items()}),
                                  cam, "wls", sigma_px=0.3), zt)[0] for _ in range(500)]
    assert 2.79 <= np.mean(n) <= 3.22, np.mean(n)


def test_gate_flags_one_gross_face_and_no_good_one(spec):
    """Three faces with model noise: no face flagged in 200 trials; one face with a corner 3 px off: that face
    flagged with its reason, and the robot solved from the other two within 4 sigma of the truth."""
    cam = CameraModel.default()
    _, uvs, zt = _truth(spec, cam, (1, 2, 3))
    rng = np.random.default_rng(6)
    for _ in range(200):
        assert len(gate_faces(_obs(spec, _draw(rng, uvs)), cam).faces) == 3
    bad = _draw(rng, uvs)
    bad[3] = bad[3] + np.array([[3.0, 0.0], [0, 0], [0, 0], [0, 0]])
    obs = gate_faces(_obs(spec, bad), cam)
    assert [f.face_index for f in obs.faces] == [1, 2]
    assert [f.face_index for f, _ in obs.flagged] == [3] and "disagree" in obs.flagged[0][1]
    rp = solve_robot(_obs(spec, bad), cam, "lowe")
    assert rp.faces == [1, 2]
    _, e = _planar_nees(rp, zt)
    assert np.all(np.abs(e) < 4 * np.sqrt(np.diag(rp.planar_cov))), e


def test_one_face_s_geometry_in_scalars_equals_the_array_version():
    """The scalar path of ``face_geometry`` (one (4, 2) face, the pose path's) against the array path on 2000
    random faces, some degenerate (two corners equal): side and cos within 1 ulp (measured 2.2e-16 relative)."""
    from fidtrack.vision.pose.corner_noise import face_geometry

    rng = np.random.default_rng(0)
    C = rng.uniform(0, 640, (2000, 4, 2))
    C[::7, 2] = C[::7, 1]
    side, cos_v = face_geometry(C)
    one = np.array([face_geometry(c) for c in C]).T
    np.testing.assert_allclose(one[0], side, rtol=4.5e-16, atol=0)
    np.testing.assert_allclose(one[1], cos_v, rtol=4.5e-16, atol=0)
