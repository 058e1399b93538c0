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
from .so3 import rotation_angle


def residuals_and_jacobian(T: np.ndarray, P: np.ndarray, x: np.ndarray, A: np.ndarray):
    """Pixel residuals (2N,) ``A (x - pi(q))`` and their Jacobian (2N, 6) w.r.t. (delta, t).

    With ``a = R p``, ``q = a + t``, ``(u, v) = (q_x, q_y) / q_z``::

        du/d delta = (-u a_y, a_z + u a_x, -a_y) / q_z     du/dt = (1, 0, -u) / q_z
        dv/d delta = (-a_z - v a_y, v a_x, a_x) / q_z      dv/dt = (0, 1, -v) / q_z

    and ``J = -A [du; dv]`` per point. Raises :class:`GeometryError` when a
    point is at or behind the camera.
    """
    a = P @ T[:3, :3].T
    q = a + T[:3, 3]
    z = q[:, 2]
    if np.any(z <= 1e-12):
        raise GeometryError("a model point is at or behind the camera for this pose")
    iz = 1.0 / z
    u = q[:, 0] * iz
    v = q[:, 1] * iz
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
    n = len(P)
    du = np.empty((n, 6))
    dv = np.empty((n, 6))
    du[:, 0] = -u * ay * iz
    du[:, 1] = (az + u * ax) * iz
    du[:, 2] = -ay * iz
    du[:, 3] = iz
    du[:, 4] = 0.0
    du[:, 5] = -u * iz
    dv[:, 0] = (-az - v * ay) * iz
    dv[:, 1] = v * ax * iz
    dv[:, 2] = ax * iz
    dv[:, 3] = 0.0
    dv[:, 4] = iz
    dv[:, 5] = -v * iz
    eu, ev = x[:, 0] - u, x[:, 1] - v
    J = np.empty((n, 2, 6))
    r = np.empty((n, 2))
    if A[0, 1] == 0.0:
        J[:, 0] = du * -A[0, 0]
        r[:, 0] = A[0, 0] * eu
    else:
        J[:, 0] = -(A[0, 0] * du + A[0, 1] * dv)
        r[:, 0] = A[0, 0] * eu + A[0, 1] * ev
    J[:, 1] = dv * -A[1, 1]
    r[:, 1] = A[1, 1] * ev
    return r.reshape(-1), J.reshape(-1, 6)


def residuals(T: np.ndarray, P: np.ndarray, x: np.ndarray, A: np.ndarray) -> np.ndarray | None:
    """Pixel residuals (2N,) only (no Jacobian); ``None`` when a point is at or behind the camera."""
    q = P @ T[:3, :3].T + T[:3, 3]
    if np.any(q[:, 2] <= 1e-12):
        return None
    e = x - q[:, :2] / q[:, 2:]
    return (e @ A.T).reshape(-1)


def covariance(J: np.ndarray, sigma_px: float) -> np.ndarray:
    """``sigma^2 (J^T J)^-1``; NaN matrix when J^T J is singular."""
    H = J.T @ J
    try:
        C = np.linalg.inv(H) * sigma_px**2
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.nan)
    return (C + C.T) / 2


def apply_update(T: np.ndarray, step: np.ndarray) -> np.ndarray:
    """``R <- exp([delta]x) R``, ``t <- t + dt`` for ``step = (delta, dt)``."""
    import cv2

    out = T.copy()  # cv2.Rodrigues is exp_so3 at a third of the cost, on Lowe's hot path
    out[:3, :3] = cv2.Rodrigues(np.ascontiguousarray(step[:3], dtype=np.float64))[0] @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + step[3:]
    return out


def lowe(object_pts, image_xy, T_init: np.ndarray, A: np.ndarray | None = None, max_iter: int = 50,
         tol: float = 1e-10, sigma_px: float | None = None, lam0: float = 1e-3, T_true: np.ndarray | None = None,
         check: bool = True) -> PoseResult:
    """Refine ``T_init`` (4x4, object to camera) by Lowe's method.

    Parameters
    ----------
    object_pts : (N, 3) model points, metres.
    image_xy : (N, 2) undistorted normalised image points.
    T_init : (4, 4) start pose (from PRA, a planar solution, or the previous frame).
    A : (2, 2) pixel part of K (default identity: errors in normalised units).
    max_iter, tol : iteration cap; stop when the step is below ``tol`` (relative to the
        range) or the cost stops decreasing. Gauss-Newton steps are tried first;
        a step that raises the cost switches on Levenberg-Marquardt damping.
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
    lam = 0.0  # Gauss-Newton first; damping (Levenberg-Marquardt) only after a step that fails
    reason, it = "max_iter", 0
    for it in range(1, max_iter + 1):
        H = J.T @ J
        g = J.T @ r
        dH = np.maximum(H.diagonal(), 1e-12)
        accepted, final = False, False
        for _ in range(30):
            Hd = H.copy()
            Hd.flat[::7] += lam * dH
            try:
                step = -np.linalg.solve(Hd, g)
            except np.linalg.LinAlgError:
                lam = max(lam * 10, lam0)
                continue
            T_new = apply_update(T, step)
            if lam == 0.0 and np.linalg.norm(step) <= tol * (1 + np.linalg.norm(T[:3, 3])):
                # a tiny Gauss-Newton step: take it and stop (the Jacobian barely changes)
                r_new = residuals(T_new, P, x, A)
                if r_new is not None and float(r_new @ r_new) <= cost * (1 + 1e-12):
                    accepted = final = True
                    J_new = J
                    cost_new = float(r_new @ r_new)
                    break
            try:
                r_new, J_new = residuals_and_jacobian(T_new, P, x, A)
            except GeometryError:
                lam = max(lam * 10, lam0)
                continue
            cost_new = float(r_new @ r_new)
            if cost_new <= cost:
                accepted = True
                break
            lam = max(lam * 10, lam0)
        if not accepted:
            reason = "converged (no decrease)" if cost < 1e-20 or lam > 1e8 else "no decrease"
            it -= 1
            break
        small = final or np.linalg.norm(step) <= tol * (1 + np.linalg.norm(T[:3, 3]))
        T, r, J = T_new, r_new, J_new
        decrease = cost - cost_new
        cost = cost_new
        lam = lam / 10 if lam > 1e-9 else 0.0
        hist["objective"].append(cost)
        hist["rms_px"].append(float(np.sqrt(cost / len(P))))
        if T_true is not None:
            hist["rot_err"].append(rotation_angle(T[:3, :3], T_true[:3, :3]))
            hist["trans_err"].append(float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])))
        if small or decrease <= 1e-12 * max(cost, 1e-300) or cost < 1e-28:
            reason = "tolerance"
            break
    dof = max(2 * len(P) - 6, 1)
    s = sigma_px if sigma_px is not None else float(np.sqrt(cost / dof))
    converged = reason in ("tolerance", "converged (no decrease)")
    return PoseResult(T_cam_obj=T, solver="lowe", iterations=it, history=hist, converged=converged, reason=reason,
                      covariance=covariance(J, s), rms_px=float(np.sqrt(cost / len(P))))
