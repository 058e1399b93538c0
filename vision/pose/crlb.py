"""Cramer-Rao lower bound of the pose under Gaussian pixel noise (docs/methods.md, "Cramér-Rao bound").

For N(0, sigma^2 I) noise on every corner the Fisher information at the true
pose is ``J^T J / sigma^2`` (J: Jacobian of all projected corners w.r.t. the
six pose parameters, left rotation perturbation then translation); its
inverse bounds the covariance of any unbiased estimator. With correlated corner
noise of covariance ``S`` (px^2, e.g. each face's 8x8 block of
:func:`fidtrack.vision.pose.corner_noise.face_covariance`) the information is
``J^T S^-1 J``.
"""

from __future__ import annotations

import numpy as np

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.pose.reprojection import residuals_and_jacobian


def crlb(T_cam_obj: np.ndarray, object_pts, camera: CameraModel, sigma_px: float = 1.0,
         cov_px: np.ndarray | None = None) -> np.ndarray:
    """6x6 CRLB of (delta, t) for ``object_pts`` (N, 3) seen by ``camera`` at the true pose.

    ``sigma_px``: independent N(0, sigma^2) noise on each pixel axis; ``cov_px`` (2N, 2N) instead: the
    corners' noise covariance, rows (u0, v0, u1, v1, ...) in pixels^2.
    """
    P = np.asarray(object_pts, float)
    q = P @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]
    x = q[:, :2] / q[:, 2:]
    _, J = residuals_and_jacobian(T_cam_obj, P, x, camera.K[:2, :2])
    if cov_px is None:
        C = np.linalg.inv(J.T @ J) * sigma_px**2
    else:
        C = np.linalg.inv(J.T @ np.linalg.solve(np.asarray(cov_px, float), J))
    return (C + C.T) / 2


def pose_error(T_est: np.ndarray, T_true: np.ndarray) -> np.ndarray:
    """6-vector error in the same parameters: ``log(R_est R_true^T)`` and ``t_est - t_true``."""
    from fidtrack.vision.geometry.so3 import log_so3

    return np.concatenate([log_so3(T_est[:3, :3] @ T_true[:3, :3].T), T_est[:3, 3] - T_true[:3, 3]])
