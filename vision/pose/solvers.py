"""Pose solvers by name, from pixel corners through the camera model.

``solve_pose`` undistorts the corners (skew and distortion, through
:class:`~fidtrack.vision.camera.model.CameraModel`), then runs one solver; every solver
returns a :class:`~fidtrack.vision.pose.result.PoseResult`. Names:

* ``pra``: projection ray attraction (cold start, or warm from ``T_init``);
* ``lowe``: Lowe's method, started from ``T_init``, else from
  :func:`lowe_start` (SQPnP's object-space optimum by default);
* ``sqpnp``, ``ippe``, ``ippe_square``, ``iterative``: OpenCV baselines.
"""

from __future__ import annotations

import numpy as np

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.errors import GeometryError
from fidtrack.vision.geometry.transforms import T_from_rvec_tvec
from fidtrack.vision.pose.lowe import lowe
from fidtrack.vision.pose.opencv import METHODS, opencv_pnp
from fidtrack.vision.pose.pra import pra
from fidtrack.vision.pose.result import PoseResult, check_correspondences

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


def _coplanar4(P: np.ndarray) -> bool:
    """Whether 4 points lie in one plane: triple product against the edge lengths (scalar code, on the hot path)."""
    (x0, y0, z0), (x1, y1, z1), (x2, y2, z2), (x3, y3, z3) = P.tolist()
    a, b, c = (x1 - x0, y1 - y0, z1 - z0), (x2 - x0, y2 - y0, z2 - z0), (x3 - x0, y3 - y0, z3 - z0)
    det = (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
           + a[2] * (b[0] * c[1] - b[1] * c[0]))
    scale = max(sum(v * v for v in a), sum(v * v for v in b), sum(v * v for v in c)) ** 1.5
    return abs(det) <= 1e-9 * max(scale, 1e-300)


LOWE_STARTS = ("sqpnp", "ippe", "pra")


def lowe_start(P: np.ndarray, xy: np.ndarray, A: np.ndarray, method: str = "sqpnp") -> np.ndarray:
    """A start pose for Lowe's method, ``T_cam_obj`` (4, 4), from nothing but this frame.

    ``"sqpnp"`` (default): OpenCV's SQPnP, the global minimum of the object-space
    error, coplanar points or not; it lies within ~1e-4 of the reprojection
    optimum, so Lowe needs two or three Gauss-Newton steps. ``"ippe"``: of the
    two IPPE poses of the first 4 points (when coplanar: one face), the one that
    reprojects all points best. ``"pra"``: 50 PRA iterations from its cold start.
    ``"sqpnp"`` and ``"ippe"`` fall back to ``"pra"`` when OpenCV finds nothing.
    """
    import cv2

    from fidtrack.vision.pose.reprojection import NormalEquations

    if method not in LOWE_STARTS:
        raise GeometryError(f"unknown Lowe start {method!r}; use one of {', '.join(LOWE_STARTS)}")
    cands = []
    try:
        if method == "sqpnp":
            ok, rv, tv = cv2.solvePnP(P, xy.reshape(-1, 1, 2), np.eye(3), None, flags=cv2.SOLVEPNP_SQPNP)
            cands = [(rv, tv)] if ok else []
        elif method == "ippe" and len(P) >= 4 and _coplanar4(P[:4]):
            n, rvs, tvs, _ = cv2.solvePnPGeneric(P[:4], xy[:4].reshape(-1, 1, 2), np.eye(3), None,
                                                 flags=cv2.SOLVEPNP_IPPE)
            cands = list(zip(rvs[:n], tvs[:n]))
    except cv2.error:
        cands = []
    ne = NormalEquations(P, xy, A) if len(cands) > 1 else None  # one candidate (SQPnP) needs no scoring
    best, best_cost = None, np.inf
    for rv, tv in cands:
        T = T_from_rvec_tvec(rv, tv)
        e = ne.residuals(T[:3, :3], T[:3, 3]) if ne is not None else np.zeros(1)
        if e is None:  # a point behind the camera under this candidate
            continue
        c = float(np.vdot(e, e))
        if c < best_cost:
            best, best_cost = T, c
    if best is None:
        return pra(P, xy, max_iter=50, A=A, check=False).T_cam_obj
    return best


def _solve_normalised(object_pts, xy, A: np.ndarray, solver: str = DEFAULT_SOLVER, T_init=None,
                      sigma_px: float | None = None, T_true=None, **kw) -> PoseResult:
    """:func:`solve_pose` on (N, 3) model points and (N, 2) undistorted normalised points ``xy``, ``A`` (2, 2)
    the pixel scale of the residuals (``K[:2, :2]``): the core the robot solver calls after undistorting once."""
    if solver not in SOLVERS:
        raise GeometryError(f"unknown pose solver {solver!r}; use one of {', '.join(SOLVERS)}")
    P, xy = check_correspondences(object_pts, xy)
    if solver == "pra":
        r = pra(P, xy, T_init=T_init, A=A, sigma_px=sigma_px, T_true=T_true, check=False, **kw)
    elif solver == "lowe":
        start = T_init if T_init is not None else lowe_start(P, xy, A)
        r = lowe(P, xy, start, A=A, sigma_px=sigma_px, T_true=T_true, check=False, **kw)
    else:
        r = opencv_pnp(P, xy, solver, A=A, T_init=T_init, sigma_px=sigma_px)
    T = r.T_cam_obj
    if not (np.all(np.isfinite(T)) and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6)):
        raise GeometryError(f"{solver}: no valid pose for these correspondences (numerically degenerate)")
    return r


def solve_pose(object_pts, corners_px, camera: CameraModel, solver: str = DEFAULT_SOLVER, T_init=None,
               sigma_px: float | None = None, **kw) -> PoseResult:
    """The pose of one object from its points: the entry point of the pose solvers (a robot from all its faces
    is :func:`fidtrack.vision.pose.robot.solve_robot`).

    Parameters
    ----------
    object_pts : (N, 3) array
        Model points in the object frame (metres).
    corners_px : (N, 2) array
        Their image points, pixels of the distorted image (undistorted here through ``camera``).
    camera : CameraModel
    solver : str
        One of :data:`SOLVERS` (module text).
    T_init : (4, 4) array or None
        ``T_cam_obj`` to start from (Lowe, PRA warm start, OpenCV ITERATIVE).
    sigma_px : float or None
        Corner noise (px, per axis) for the covariance (Lowe also takes an (N,) array, one per point); None:
        estimated from the residuals.
    **kw
        Passed to the solver (e.g. ``max_iter``, ``corner_cov``).

    Returns
    -------
    PoseResult
        ``T_cam_obj`` (4, 4), the 6x6 covariance, iterations, reprojection RMS (px).
    """
    return _solve_normalised(object_pts, normalised(camera, corners_px), camera.K[:2, :2], solver, T_init,
                             sigma_px, **kw)
