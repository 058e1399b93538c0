"""Pose solvers by name, from pixel corners through the camera model.

``solve_pose`` undistorts the corners (skew and distortion, through
:class:`~vision.camera.CameraModel`), then runs one solver; every solver
returns a :class:`~vision.pose_result.PoseResult`. Names:

* ``pra``: projection ray attraction (cold start, or warm from ``T_init``);
* ``lowe``: Lowe's method, started from ``T_init``, else from the planar
  (IPPE) solution of the first 4 points when they are coplanar, else from
  50 PRA iterations;
* ``sqpnp``, ``ippe``, ``ippe_square``, ``iterative``: OpenCV baselines.
"""

from __future__ import annotations

import numpy as np

from .camera import CameraModel
from .errors import GeometryError
from .lowe import lowe
from .pnp_baselines import METHODS, opencv_pnp
from .pose_result import PoseResult, check_correspondences
from .pra import pra

SOLVERS = ("pra", "lowe") + tuple(METHODS)
DEFAULT_SOLVER = "lowe"


def normalised(camera: CameraModel, corners_px) -> np.ndarray:
    uv = np.asarray(corners_px, float)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise GeometryError(f"image points must be (N, 2) pixels, got shape {uv.shape}")
    if not np.all(np.isfinite(uv)):
        raise GeometryError("image points contain NaN or inf")
    xy = camera.pixels_to_normalised(uv)
    if not np.all(np.isfinite(xy)):
        raise GeometryError("image points cannot be undistorted (outside the lens model's range)")
    return xy


def _coplanar(P: np.ndarray) -> bool:
    s = np.linalg.svd(P - P.mean(0), compute_uv=False)
    return s[2] <= 1e-9 * max(s[0], 1e-300)


def lowe_start(P: np.ndarray, xy: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Lowe's default start: of the two IPPE poses of the first 4 points (when coplanar), the one that
    reprojects all points best; else 50 PRA iterations."""
    import cv2

    from .lowe import residuals

    if len(P) >= 4 and _coplanar(P[:4]):
        try:
            n, rvs, tvs, _ = cv2.solvePnPGeneric(P[:4], xy[:4].reshape(-1, 1, 2), np.eye(3), None,
                                                 flags=cv2.SOLVEPNP_IPPE)
        except cv2.error:
            n = 0
        best, best_cost = None, np.inf
        for rv, tv in zip(rvs[:n], tvs[:n]) if n else ():
            T = np.eye(4)
            T[:3, :3] = cv2.Rodrigues(rv)[0]
            T[:3, 3] = tv.ravel()
            r = residuals(T, P, xy, A)
            if r is None:
                continue
            c = float(r @ r)
            if c < best_cost:
                best, best_cost = T, c
        if best is not None:
            return best
    return pra(P, xy, max_iter=50, A=A, check=False).T_cam_obj


def solve_normalised(object_pts, xy, A: np.ndarray, solver: str = DEFAULT_SOLVER, T_init=None,
                     sigma_px: float | None = None, T_true=None, **kw) -> PoseResult:
    """Run ``solver`` on (N, 3) model points and (N, 2) undistorted normalised points."""
    if solver not in SOLVERS:
        raise GeometryError(f"unknown pose solver {solver!r}; use one of {', '.join(SOLVERS)}")
    P, xy = check_correspondences(object_pts, xy)
    if solver == "pra":
        return pra(P, xy, T_init=T_init, A=A, sigma_px=sigma_px, T_true=T_true, check=False, **kw)
    if solver == "lowe":
        start = T_init if T_init is not None else lowe_start(P, xy, A)
        return lowe(P, xy, start, A=A, sigma_px=sigma_px, T_true=T_true, check=False, **kw)
    return opencv_pnp(P, xy, solver, A=A, T_init=T_init, sigma_px=sigma_px)


def solve_pose(object_pts, corners_px, camera: CameraModel, solver: str = DEFAULT_SOLVER, T_init=None,
               sigma_px: float | None = None, **kw) -> PoseResult:
    """``T_cam_obj`` of (N, 3) model points seen at (N, 2) pixel corners (distorted image)."""
    return solve_normalised(object_pts, normalised(camera, corners_px), camera.K[:2, :2], solver, T_init,
                            sigma_px, **kw)
