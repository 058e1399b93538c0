"""Lowe's method: Gauss-Newton with Levenberg-Marquardt damping on the reprojection error.

Minimises ``E(R, t) = sum_i || A (x_i - pi(R p_i + t)) ||^2`` where ``x_i`` are
undistorted normalised image points, ``pi`` the pinhole projection and ``A``
the 2x2 pixel part of K (focal lengths and skew), so E is in square pixels
(docs/methods.md, "Lowe's method"; D. G. Lowe, "Fitting parameterized three-dimensional
models to images", IEEE TPAMI 13(5), 1991). The update is ``R <- exp([delta]x) R``,
``t <- t + dt`` with the analytic Jacobian ``dq/d delta = -[R p]x``,
``dq/dt = I``. Under Gaussian pixel noise this is the maximum-likelihood
pose; ``sigma^2 (J^T J)^-1`` at the optimum is its covariance.

The loop is written for small N (a robot's 4-16 corners), where numpy's
per-call cost dominates: :class:`~fidtrack.vision.pose.reprojection.NormalEquations`
forms ``J^T J``, ``J^T r`` and ``r^T r`` in one product, and the 6x6 systems go
through ``cv2.solve``.
"""

from __future__ import annotations

import math

import numpy as np

from fidtrack.vision.errors import GeometryError
from fidtrack.vision.geometry.se3 import exp_left
from fidtrack.vision.geometry.so3 import rotation_angle
from fidtrack.vision.pose.reprojection import NormalEquations, inverse_pd, solve6, whitening
from fidtrack.vision.pose.result import PoseResult, check_correspondences


def lowe(object_pts, image_xy, T_init: np.ndarray, A: np.ndarray | None = None, max_iter: int = 50,
         tol: float = 1e-6, sigma_px: float | None = None, lam0: float = 1e-3, T_true: np.ndarray | None = None,
         check: bool = True, corner_cov: np.ndarray | None = None) -> PoseResult:
    """Refine ``T_init`` (4x4, object to camera) by Lowe's method.

    Parameters
    ----------
    object_pts : (N, 3) model points, metres.
    image_xy : (N, 2) undistorted normalised image points.
    T_init : (4, 4) start pose (from PRA, a planar solution, or the previous frame).
    A : (2, 2) pixel part of K (default identity: errors in normalised units).
    max_iter : iteration cap.
    tol : stop after a Gauss-Newton step shorter than ``tol * (1 + |t|)`` (radians and
        metres together), or when the cost stops decreasing (relative change below
        1e-12). Near a small-residual optimum Gauss-Newton converges quadratically,
        so after such a step the pose is correct to far better than ``tol``. Steps
        are Gauss-Newton first; one that raises the cost switches on
        Levenberg-Marquardt damping.
    sigma_px : pixel noise for the covariance (default: estimated from the residuals); an (N,) array gives
        each point its own sigma: the residuals are weighted by it (weighted least squares) and the
        covariance is ``(J^T W J)^-1``, ``W = diag(1 / sigma_i^2)``.
    lam0 : first damping factor, relative to the diagonal of ``J^T J``.
    corner_cov : (B, 2k, 2k) px^2, optional: the covariance of each group of k consecutive points (a face's
        4 corners, flattened x0, y0, x1, ...), for correlated corner noise (generalised least squares: the
        residuals whitened block by block, covariance ``(J^T S^-1 J)^-1``); replaces ``sigma_px``.
    T_true : optional truth, recorded in the history as rot_err / trans_err.
    """
    if check:
        P, x = check_correspondences(object_pts, image_xy)
    else:
        P, x = np.asarray(object_pts, float), np.asarray(image_xy, float)
    A = np.eye(2) if A is None else np.asarray(A, float)
    wts, s_ref = None, sigma_px
    if sigma_px is not None and np.ndim(sigma_px) > 0:
        sp = np.asarray(sigma_px, float)
        if sp.shape != (len(P),) or not np.all(np.isfinite(sp)) or np.any(sp <= 0):
            raise GeometryError(f"per-point sigma_px must be ({len(P)},) positive, got shape {sp.shape}")
        s_ref = float(sp.min())
        wts = s_ref / sp
    Wb = None
    if corner_cov is not None:
        S = np.asarray(corner_cov, float)
        s_ref = float(np.sqrt(np.min(np.trace(S, axis1=1, axis2=2) / S.shape[1])))  # px, the sharpest block
        Wb = whitening(S) * s_ref
        wts = None
    ne = NormalEquations(P, x, A, wts, Wb)
    T_init = np.asarray(T_init, float)
    R, t = T_init[:3, :3].copy(), T_init[:3, 3].copy()
    G = ne.at(R, t)
    if G is None:
        raise GeometryError("a model point is at or behind the camera for the start pose")
    cost = float(G[6, 6])
    n = len(P)
    objective, rms = [cost], [float(np.sqrt(cost / n))]
    errs = None
    if T_true is not None:
        errs = ([rotation_angle(R, T_true[:3, :3])], [float(np.linalg.norm(t - T_true[:3, 3]))])
    lam = 0.0  # Gauss-Newton first; damping (Levenberg-Marquardt) only after a step that fails
    reason, it = "max_iter", 0
    for it in range(1, max_iter + 1):
        H, g = G[:6, :6], G[:6, 6]
        accepted = final = False
        for _ in range(30):
            if lam:
                Hd = H.copy()
                Hd.flat[::7] += lam * np.maximum(H.diagonal(), 1e-12)
            else:
                Hd = H
            s = solve6(Hd, g)
            if s is None:
                lam = max(lam * 10, lam0)
                continue
            R_new, t_new = exp_left(-s[:3], R), t - s[3:]
            if lam == 0.0 and float(s @ s) <= tol * tol * (1.0 + math.sqrt(float(t @ t))) ** 2:
                # a tiny Gauss-Newton step: take it and stop (G barely changes; keep it for the covariance)
                e = ne.residuals(R_new, t_new)
                cost_new = float(np.vdot(e, e)) if e is not None else np.inf
                if cost_new <= cost * (1 + 1e-12):
                    accepted = final = True
                    G_new = G
                    break
            G_new = ne.at(R_new, t_new)
            cost_new = float(G_new[6, 6]) if G_new is not None else np.inf
            if cost_new <= cost:
                accepted = True
                break
            lam = max(lam * 10, lam0)
        if not accepted:
            reason = "converged (no decrease)" if cost < 1e-20 or lam > 1e8 else "no decrease"
            it -= 1
            break
        R, t, G = R_new, t_new, G_new
        decrease = cost - cost_new
        cost = cost_new
        lam = lam / 10 if lam > 1e-9 else 0.0
        objective.append(cost)
        rms.append(float(np.sqrt(cost / n)))
        if errs is not None:
            errs[0].append(rotation_angle(R, T_true[:3, :3]))
            errs[1].append(float(np.linalg.norm(t - T_true[:3, 3])))
        if final or decrease <= 1e-12 * max(cost, 1e-300) or cost < 1e-28:
            reason = "tolerance"
            break
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    hist = {"objective": objective, "rms_px": rms}
    if errs is not None:
        hist["rot_err"], hist["trans_err"] = errs
    dof = max(2 * n - 6, 1)
    sig = s_ref if s_ref is not None else float(np.sqrt(cost / dof))
    converged = reason in ("tolerance", "converged (no decrease)")
    rms_px = rms[-1]
    if wts is not None or Wb is not None:  # the reported RMS is the plain (unweighted) reprojection RMS
        e = NormalEquations(P, x, A).residuals(R, t)
        rms_px = float(np.sqrt(np.vdot(e, e) / n)) if e is not None else float("nan")
    return PoseResult(T_cam_obj=T, solver="lowe", iterations=it, history=hist, converged=converged, reason=reason,
                      covariance=inverse_pd(G[:6, :6]) * sig**2, rms_px=rms_px)
