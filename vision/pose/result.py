"""The one result type of every pose solver, and input validation shared by all of them.

Pose parameters (for covariances and Jacobians): ``(delta, t)`` where a small
rotation ``delta`` acts on the left, ``R <- exp([delta]x) R``, and ``t`` is the
translation of ``T_cam_obj``; covariance order ``(delta_x, delta_y, delta_z,
t_x, t_y, t_z)``, radians and metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fidtrack.vision.errors import GeometryError


@dataclass(eq=False)
class PoseResult:
    """A solved pose.

    Attributes
    ----------
    T_cam_obj : (4, 4) array
        Object (model) frame to camera frame.
    solver : str
    iterations : int
        Iterations run (0 for closed-form baselines).
    history : dict
        Per iteration: ``objective`` (the solver's own cost), ``rms_px``
        (reprojection RMS in pixels) and, when a truth was given,
        ``rot_err`` (rad) and ``trans_err`` (m). Entry 0 is the start.
    converged : bool
    reason : str
        Why it stopped (``"tolerance"``, ``"max_iter"``, ``"closed form"``, ...).
    covariance : (6, 6) array
        ``sigma^2 (J^T J)^-1`` at the solution, order (delta, t).
    rms_px : float
        Final reprojection RMS, pixels.
    candidates : list
        Other poses considered (the planar twin), as (T_cam_obj, rms_px).
    ambiguous : bool
        True when the chosen and the rejected planar candidate could not be told apart clearly.
    fallback : str
        Empty, or why this result is another solver's (the ``ci`` solver returning Lowe's result when the
        WLS side failed or a covariance is not finite).
    """

    T_cam_obj: np.ndarray
    solver: str
    iterations: int = 0
    history: dict = field(default_factory=lambda: {"objective": [], "rms_px": []})
    converged: bool = True
    reason: str = "closed form"
    covariance: np.ndarray = field(default_factory=lambda: np.full((6, 6), np.nan))
    rms_px: float = float("nan")
    candidates: list = field(default_factory=list)
    ambiguous: bool = False
    fallback: str = ""

    @property
    def R(self) -> np.ndarray:
        return self.T_cam_obj[:3, :3]

    @property
    def t(self) -> np.ndarray:
        return self.T_cam_obj[:3, 3]


def check_correspondences(object_pts, rays) -> tuple[np.ndarray, np.ndarray]:
    """Validate (N, 3) model points and (N, 2) normalised image points; raise :class:`GeometryError`.

    Refuses fewer than 4 points, NaN or inf, duplicated points making the set
    degenerate, and collinear model points.
    """
    P = np.asarray(object_pts, dtype=float)
    x = np.asarray(rays, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise GeometryError(f"model points must be (N, 3), got shape {P.shape}")
    if x.ndim != 2 or x.shape[1] not in (2, 3):
        raise GeometryError(f"image points must be (N, 2), got shape {x.shape}")
    if x.shape[1] == 3:
        if np.any(x[:, 2] <= 0):
            raise GeometryError("rays must point forward (z > 0)")
        x = x[:, :2] / x[:, 2:]
    if len(P) != len(x):
        raise GeometryError(f"{len(P)} model points but {len(x)} image points")
    if len(P) < 4:
        raise GeometryError(f"need at least 4 correspondences, got {len(P)}")
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(x))):
        raise GeometryError("correspondences contain NaN or inf")
    if np.abs(P).max() > 1e6 or np.abs(x).max() > 1e6:
        raise GeometryError("correspondences beyond any physical range (model points over 1e6 m, or image rays "
                            "over 1e6: points at the horizon)")
    c = P - P.mean(0)
    s = np.linalg.svd(c, compute_uv=False)
    scale = max(s[0], 1e-300)
    if s[0] < 1e-12 or s[1] / scale < 1e-6:
        raise GeometryError("model points are collinear (or all the same): the pose is not determined")
    xs = np.linalg.svd(x - x.mean(0), compute_uv=False)
    if xs[0] < 1e-12 or xs[1] / max(xs[0], 1e-300) < 1e-6:
        raise GeometryError("image points are collinear (or all the same): the pose is not determined")
    return P, x


def check_in_front(T_cam_obj, object_pts) -> None:
    z = (np.asarray(object_pts) @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3])[:, 2]
    if np.any(z <= 0):
        raise GeometryError("the solved pose puts model points behind the camera")


#: added to a planar covariance to make it a filter's measurement covariance (keeps R positive definite when
#: a fit is exact): (m^2, rad^2, rad^2), sd 0.1 mm, 0.03 mrad, 0.1 mrad. (It was 100x that, sd 1 mm: on the
#: rendered standard run R's e12 sd was then 1.07 mm against a raw error of 0.30 mm.)
R_FLOOR = np.diag([1e-8, 1e-9, 1e-8])


@dataclass(eq=False)
class RobotPose:
    """One robot's solved pose: ``pose.T_cam_obj`` is ``T_cam_robot``; ``planar`` is (e12, alpha12, theta12)
    in the follower frame with covariance ``planar_cov``. ``left_out``: the faces the solve left out (beyond
    the grouping's flagged ones), each ``{"face_index", "marker_id", "reason"}``."""

    robot_id: int
    faces: list[int]
    pose: PoseResult
    T_B2_B1: np.ndarray
    planar: np.ndarray
    planar_cov: np.ndarray
    left_out: list = field(default_factory=list)

    @property
    def filter_R(self) -> np.ndarray:
        """The measurement covariance for the trackers: ``planar_cov`` plus :data:`R_FLOOR`."""
        return np.asarray(self.planar_cov) + R_FLOOR

    def to_dict(self) -> dict:
        p = self.pose
        return {"robot_id": self.robot_id, "faces": self.faces, "solver": p.solver,
                "T_cam_robot": np.round(p.T_cam_obj, 9).tolist(), "iterations": p.iterations,
                "converged": p.converged, "reason": p.reason, "reprojection_rms_px": round(p.rms_px, 5),
                "ambiguous": p.ambiguous, **({"fallback": p.fallback} if p.fallback else {}),
                **({"left_out": self.left_out} if self.left_out else {}),
                "planar": {"e12": float(self.planar[0]), "alpha12": float(self.planar[1]),
                           "theta12": float(self.planar[2])},
                "planar_cov": np.asarray(self.planar_cov).tolist() if np.all(np.isfinite(self.planar_cov))
                else None}
