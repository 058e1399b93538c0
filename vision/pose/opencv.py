"""OpenCV's solvePnP as baselines, through fidtrack's solver interface.

SQPNP (globally optimal for the algebraic cost), IPPE (planar points, both
solutions), IPPE_SQUARE (one square code, both solutions) and ITERATIVE
(Levenberg-Marquardt on the reprojection error, run on with
``solvePnPRefineLM`` and strict criteria, since OpenCV's default stopping
leaves it ~1e-6 rad short of the optimum). OpenCV ignores K's skew, so
the points are passed as undistorted pixels of the skew-free K
(``diag(fx, fy)``, principal point): the cost equals fidtrack's pixel cost
whenever the camera has no skew.
"""

from __future__ import annotations

import numpy as np

from fidtrack.vision.errors import GeometryError
from fidtrack.vision.geometry.transforms import T_from_rvec_tvec
from fidtrack.vision.pose.reprojection import covariance, residuals_and_jacobian
from fidtrack.vision.pose.result import PoseResult, check_correspondences

METHODS = {"sqpnp": "SOLVEPNP_SQPNP", "ippe": "SOLVEPNP_IPPE", "ippe_square": "SOLVEPNP_IPPE_SQUARE",
           "iterative": "SOLVEPNP_ITERATIVE"}


def opencv_pnp(object_pts, image_xy, method: str = "sqpnp", A: np.ndarray | None = None,
               T_init: np.ndarray | None = None, sigma_px: float | None = None) -> PoseResult:
    """Solve with ``cv2.solvePnPGeneric``; every solution is kept in ``candidates`` (best first)."""
    import cv2

    if method not in METHODS:
        raise GeometryError(f"unknown OpenCV PnP method {method!r}; use one of {', '.join(METHODS)}")
    P, x = check_correspondences(object_pts, image_xy)
    A = np.eye(2) if A is None else np.asarray(A, float)
    f = np.array([A[0, 0], A[1, 1]])
    K = np.array([[f[0], 0, 0], [0, f[1], 0], [0, 0, 1.0]])
    uv = (x * f).reshape(-1, 1, 2)
    kw = {}
    if method == "iterative" and T_init is not None:
        rv, _ = cv2.Rodrigues(np.asarray(T_init)[:3, :3])
        kw = dict(useExtrinsicGuess=True, rvec=rv.copy(), tvec=np.asarray(T_init)[:3, 3].reshape(3, 1).copy())
    if method == "iterative":
        try:
            if T_init is None:
                ok, rv, tv = cv2.solvePnP(P, uv, K, None, flags=cv2.SOLVEPNP_ITERATIVE)
            else:
                ok, rv, tv = cv2.solvePnP(P, uv, K, None, kw["rvec"], kw["tvec"], True, cv2.SOLVEPNP_ITERATIVE)
            if ok:  # OpenCV's LM stops early (~1e-6 rad); run it on to convergence with strict criteria
                crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)
                rv, tv = cv2.solvePnPRefineLM(P, uv, K, None, rv, tv, crit)
        except cv2.error as e:
            raise GeometryError(f"solvePnP iterative failed: {str(e).strip().splitlines()[-1]}") from None
        sols = [(rv, tv)] if ok else []
    else:
        try:
            n, rvs, tvs, _ = cv2.solvePnPGeneric(P, uv, K, None, flags=getattr(cv2, METHODS[method]))
        except cv2.error as e:
            raise GeometryError(f"solvePnP {method} failed: {str(e).strip().splitlines()[-1]}") from None
        sols = list(zip(rvs[:n], tvs[:n]))
    if not sols:
        raise GeometryError(f"solvePnP {method} found no solution")
    scored = []
    for rv, tv in sols:
        if not (np.all(np.isfinite(rv)) and np.all(np.isfinite(tv))):
            continue
        T = T_from_rvec_tvec(rv, tv)
        try:
            r, J = residuals_and_jacobian(T, P, x, A)
        except GeometryError:
            continue
        scored.append((float(np.sqrt(r @ r / len(P))), T, r, J))
    if not scored:
        raise GeometryError(f"solvePnP {method}: every solution puts points behind the camera")
    scored.sort(key=lambda s: s[0])
    rms, T, r, J = scored[0]
    dof = max(2 * len(P) - 6, 1)
    s = sigma_px if sigma_px is not None else float(np.sqrt(r @ r / dof))
    return PoseResult(T_cam_obj=T, solver=method, iterations=0, history={"objective": [float(r @ r)],
                                                                         "rms_px": [rms]},
                      converged=True, reason="closed form" if method != "iterative" else "opencv",
                      covariance=covariance(J, s), rms_px=rms, candidates=[(c[1], c[0]) for c in scored[1:]])
