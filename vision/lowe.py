"""Lowe's method: Gauss-Newton with Levenberg-Marquardt damping on the reprojection error.

Minimises ``E(R, t) = sum_i || A (x_i - pi(R p_i + t)) ||^2`` where ``x_i`` are
undistorted normalised image points, ``pi`` the pinhole projection and ``A``
the 2x2 pixel part of K (focal lengths and skew), so E is in square pixels
(METHODS.md, "Lowe's method"). The update is ``R <- exp([delta]x) R``,
``t <- t + dt`` with the analytic Jacobian ``dq/d delta = -[R p]x``,
``dq/dt = I``. Under Gaussian pixel noise this is the maximum-likelihood
pose; ``sigma^2 (J^T J)^-1`` at the optimum is its covariance.
"""

from __future__ import annotations

import numpy as np

from .errors import GeometryError
from .pose_result import PoseResult, check_correspondences
from .so3 import exp_so3, rotation_angle


def residuals_and_jacobian(T: np.ndarray, P: np.ndarray, x: np.ndarray, A: np.ndarray):
    """Pixel residuals (2N,) ``A (x - pi(q))`` and their Jacobian (2N, 6) w.r.t. (delta, t).

    Raises :class:`GeometryError` when a point is at or behind the camera.
    """
    R, t = T[:3, :3], T[:3, 3]
    Rp = P @ R.T
    q = Rp + t
    z = q[:, 2]
    if np.any(z <= 1e-12):
        raise GeometryError("a model point is at or behind the camera for this pose")
    iz = 1.0 / z
    u = q[:, 0] * iz
    v = q[:, 1] * iz
    r = ((x - np.column_stack([u, v])) @ A.T).reshape(-1)
    # d pi / d q: (N, 2, 3)
    dpi = np.zeros((len(P), 2, 3))
    dpi[:, 0, 0] = iz
    dpi[:, 0, 2] = -u * iz
    dpi[:, 1, 1] = iz
    dpi[:, 1, 2] = -v * iz
    # d q / d delta = -[R p]x ; d q / d t = I
    hx = np.zeros((len(P), 3, 3))
    hx[:, 0, 1], hx[:, 0, 2] = -Rp[:, 2], Rp[:, 1]
    hx[:, 1, 0], hx[:, 1, 2] = Rp[:, 2], -Rp[:, 0]
    hx[:, 2, 0], hx[:, 2, 1] = -Rp[:, 1], Rp[:, 0]
    dq = np.concatenate([-hx, np.broadcast_to(np.eye(3), (len(P), 3, 3))], axis=2)  # (N, 3, 6)
    J = -np.einsum("ab,nbc,ncd->nad", A, dpi, dq).reshape(-1, 6)  # r = A (x - pi): minus sign
    return r, J


def covariance(J: np.ndarray, sigma_px: float) -> np.ndarray:
    """``sigma^2 (J^T J)^-1``; NaN matrix when J^T J is singular."""
    H = J.T @ J
    try:
        C = np.linalg.inv(H) * sigma_px**2
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.nan)
    return (C + C.T) / 2


def apply_update(T: np.ndarray, step: np.ndarray) -> np.ndarray:
    out = T.copy()
    out[:3, :3] = exp_so3(step[:3]) @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + step[3:]
    return out


def lowe(object_pts, image_xy, T_init: np.ndarray, A: np.ndarray | None = None, max_iter: int = 50,
         tol: float = 1e-12, sigma_px: float | None = None, lam0: float = 1e-3, T_true: np.ndarray | None = None,
         check: bool = True) -> PoseResult:
    """Refine ``T_init`` (4x4, object to camera) by Lowe's method.

    Parameters
    ----------
    object_pts : (N, 3) model points, metres.
    image_xy : (N, 2) undistorted normalised image points.
    T_init : (4, 4) start pose (from PRA, a planar solution, or the previous frame).
    A : (2, 2) pixel part of K (default identity: errors in normalised units).
    max_iter, tol : iteration cap; stop when the step is below ``tol`` (relative) or the
        cost stops decreasing.
    sigma_px : pixel noise for the covariance (default: estimated from the residuals).
    T_true : optional truth, recorded in the history as rot_err / trans_err.
    """
    if check:
        P, x = check_correspondences(object_pts, image_xy)
    else:
        P, x = np.asarray(object_pts, float), np.asarray(image_xy, float)
    A = np.eye(2) if A is None else np.asarray(A, float)
    T = np.asarray(T_init, float).copy()
    r, J = residuals_and_jacobian(T, P, x, A)
    cost = float(r @ r)
    hist = {"objective": [cost], "rms_px": [float(np.sqrt(cost / len(P)))]}
    if T_true is not None:
        hist["rot_err"] = [rotation_angle(T[:3, :3], T_true[:3, :3])]
        hist["trans_err"] = [float(np.linalg.norm(T[:3, 3] - T_true[:3, 3]))]
    lam = lam0
    reason, it = "max_iter", 0
    for it in range(1, max_iter + 1):
        H = J.T @ J
        g = J.T @ r
        accepted = False
        for _ in range(30):
            Hd = H + lam * np.diag(np.maximum(np.diag(H), 1e-12))
            try:
                step = -np.linalg.solve(Hd, g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            T_new = apply_update(T, step)
            try:
                r_new, J_new = residuals_and_jacobian(T_new, P, x, A)
            except GeometryError:
                lam *= 10
                continue
            cost_new = float(r_new @ r_new)
            if cost_new <= cost:
                accepted = True
                break
            lam *= 10
        if not accepted:
            reason = "converged (no decrease)" if cost < 1e-20 or lam > 1e8 else "no decrease"
            it -= 1
            break
        small = np.linalg.norm(step) <= tol * (1 + np.linalg.norm(T[:3, 3]))
        T, r, J = T_new, r_new, J_new
        decrease = cost - cost_new
        cost = cost_new
        lam = max(lam / 10, 1e-12)
        hist["objective"].append(cost)
        hist["rms_px"].append(float(np.sqrt(cost / len(P))))
        if T_true is not None:
            hist["rot_err"].append(rotation_angle(T[:3, :3], T_true[:3, :3]))
            hist["trans_err"].append(float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])))
        if small or decrease <= 1e-15 * max(cost, 1e-300) or cost < 1e-28:
            reason = "tolerance"
            break
    dof = max(2 * len(P) - 6, 1)
    s = sigma_px if sigma_px is not None else float(np.sqrt(cost / dof))
    converged = reason in ("tolerance", "converged (no decrease)")
    return PoseResult(T_cam_obj=T, solver="lowe", iterations=it, history=hist, converged=converged, reason=reason,
                      covariance=covariance(J, s), rms_px=float(np.sqrt(cost / len(P))))
