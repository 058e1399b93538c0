"""PRA, projection ray attraction (docs/methods.md, "PRA").

Eq. 5-6 of Z. Li, Y. Ma and T. Ren, "Formation Control of Multiple Mobile Robots Systems" (the
formation paper; docs/methods.md, "Sources").

Minimises ``F(R, t, d) = sum_i || d_i v_i - (R p_i + t) ||^2`` over the pose
and the depths by alternating two linear steps:

1. depth approximation: each image ray attracts its model point,
   ``d_i = v_i . q_i / (v_i . v_i)``, ``M_i = d_i v_i`` (the point of ray i
   closest to ``q_i = R p_i + t``);
2. pose computation: absolute orientation between {p_i} and {M_i} by SVD
   (Arun / Umeyama): ``H = sum (p_i - mu_p)(M_i - mu_M)^T = U S V^T``,
   ``R = V diag(1, 1, det(V U^T)) U^T``, ``t = mu_M - R mu_p``.

Neither step can increase F, so F decreases monotonically; convergence is
linear. **Cold start** (uses nothing from earlier frames): every point is put
at one common depth ``d0 = rms spread of the model / rms spread of the
rays`` (weak perspective), ``M_i = d0 v_i``, then step 2 gives the first
pose. **Warm start**: a given pose (e.g. the previous frame's).
"""

from __future__ import annotations

import numpy as np

from fidtrack.vision.errors import GeometryError
from fidtrack.vision.geometry.so3 import rotation_angle
from fidtrack.vision.pose.reprojection import covariance, residuals_and_jacobian
from fidtrack.vision.pose.result import PoseResult, check_correspondences


def absolute_orientation(P: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``T`` minimising ``sum || M_i - (R p_i + t) ||^2`` (Arun / Umeyama, no scale)."""
    mp, mm = P.mean(0), M.mean(0)
    H = (P - mp).T @ (M - mm)
    U, _, Vt = np.linalg.svd(H)
    V = Vt.T
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(V @ U.T)) or 1.0])
    R = V @ D @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = mm - R @ mp
    return T


def cold_start(P: np.ndarray, V: np.ndarray) -> np.ndarray:
    """The documented cold-start pose: all points at one weak-perspective depth, then step 2."""
    xy = V[:, :2] / V[:, 2:]
    spread_p = np.sqrt(np.mean(np.sum((P - P.mean(0)) ** 2, axis=1)))
    spread_x = np.sqrt(np.mean(np.sum((xy - xy.mean(0)) ** 2, axis=1)))
    d0 = spread_p / max(spread_x, 1e-12)
    return absolute_orientation(P, d0 * V / V[:, 2:])


def pra(object_pts, image_xy, T_init: np.ndarray | None = None, max_iter: int = 1000, tol: float = 1e-12,
        A: np.ndarray | None = None, sigma_px: float | None = None, T_true: np.ndarray | None = None,
        check: bool = True) -> PoseResult:
    """Projection ray attraction.

    Parameters
    ----------
    object_pts : (N, 3) model points, metres.
    image_xy : (N, 2) undistorted normalised image points (rays ``v_i = (x, y, 1)``).
    T_init : (4, 4) warm start; ``None`` for the cold start.
    max_iter, tol : stop when the relative decrease of F is below ``tol`` or after ``max_iter``.
    A : (2, 2) pixel part of K, for the reprojection RMS and the covariance (default identity).
    sigma_px : pixel noise for the covariance (default: from the residuals).
    T_true : optional truth, recorded in the history (rot_err, trans_err).
    """
    if check:
        P, x = check_correspondences(object_pts, image_xy)
    else:
        P, x = np.asarray(object_pts, float), np.asarray(image_xy, float)
    A = np.eye(2) if A is None else np.asarray(A, float)
    V = np.column_stack([x, np.ones(len(x))])
    vv = np.sum(V * V, axis=1)
    T = cold_start(P, V) if T_init is None else np.asarray(T_init, float).copy()

    def objective(T):
        q = P @ T[:3, :3].T + T[:3, 3]
        d = np.sum(V * q, axis=1) / vv
        return float(np.sum((d[:, None] * V - q) ** 2)), d

    def rms(T):
        q = P @ T[:3, :3].T + T[:3, 3]
        if np.any(q[:, 2] <= 0):
            return float("inf")
        e = (x - q[:, :2] / q[:, 2:]) @ A.T
        return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))

    F, d = objective(T)
    hist = {"objective": [F], "rms_px": [rms(T)]}
    if T_true is not None:
        hist["rot_err"] = [rotation_angle(T[:3, :3], T_true[:3, :3])]
        hist["trans_err"] = [float(np.linalg.norm(T[:3, 3] - T_true[:3, 3]))]
    reason, it = "max_iter", 0
    for it in range(1, max_iter + 1):
        M = d[:, None] * V  # step 1: depth approximation (from the previous pose)
        T = absolute_orientation(P, M)  # step 2: pose computation
        F_new, d = objective(T)
        hist["objective"].append(F_new)
        hist["rms_px"].append(rms(T))
        if T_true is not None:
            hist["rot_err"].append(rotation_angle(T[:3, :3], T_true[:3, :3]))
            hist["trans_err"].append(float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])))
        done = F - F_new <= tol * max(F, 1e-300) or F_new < 1e-30
        F = F_new
        if done:
            reason = "tolerance"
            break
    q = P @ T[:3, :3].T + T[:3, 3]
    if np.any(q[:, 2] <= 0):
        raise GeometryError("PRA converged to a pose with model points behind the camera")
    r, J = residuals_and_jacobian(T, P, x, A)
    dof = max(2 * len(P) - 6, 1)
    s = sigma_px if sigma_px is not None else float(np.sqrt(r @ r / dof))
    return PoseResult(T_cam_obj=T, solver="pra", iterations=it, history=hist, converged=reason == "tolerance",
                      reason=reason, covariance=covariance(J, s), rms_px=float(np.sqrt(r @ r / len(P))))
