"""The shutter-aware pose: each corner at its own row's read-out time, the robot moving over the frame.

With a rolling shutter, row ``v`` is read at ``t_mid + dt(v)``, ``dt(v) = (v - (H - 1) / 2) * line_delay``
(``t_mid`` the middle row's time, the frame's measurement time). Over the frame the leader (B1) and the
follower (B2) move as unicycles at constant ``(v1, w1)`` and ``(v2, w2)`` (the filter's prediction: its
leader velocity estimate and the follower's odometry), so a model point ``X`` (robot frame) seen in the row
read at ``dt`` is (docs/methods.md, "The shutter-aware pose", eq. RS-1)::

    X_C(dt) = N(dt) T M1(dt) X,    N(dt) = T_B_C^-1 M2(dt)^-1 T_B_C

with ``T = T_C_B1(t_mid)`` the unknown, ``M1``, ``M2`` the robots' body-frame arcs over ``dt``. Writing
``N T M1 X = T (T^-1 N T) M1 X`` moves the follower's motion onto the model side with the current estimate
of ``T``; Lowe's Gauss-Newton (:mod:`fidtrack.vision.pose.lowe`) then solves the pose at ``t_mid`` from the
moved model points, and the moved points are recomputed from the new ``T`` (two passes: the error of the
substitution is the product of the follower's motion over the frame and the pose error, second order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.errors import GeometryError
from fidtrack.vision.geometry.transforms import inv_T

from .corner_noise import face_covariance, weigh_faces
from .measurement import planar_measurement
from .result import RobotPose
from .solvers import _solve_normalised, normalised


@dataclass(frozen=True)
class RollingShutter:
    """``line_delay_s`` between consecutive rows of a ``rows``-row image (s)."""

    line_delay_s: float
    rows: int

    def row_time(self, v) -> np.ndarray:
        """Read-out time of pixel rows ``v`` relative to the middle row, s."""
        return (np.asarray(v, float) - (self.rows - 1) / 2.0) * self.line_delay_s

    @property
    def half_span_s(self) -> float:
        """The middle row's time after the first row's, s (a frame stamped at its first row is this early)."""
        return (self.rows - 1) / 2.0 * self.line_delay_s


@dataclass(frozen=True)
class FrameMotion:
    """Constant velocities over one frame: the leader's ``(v1, w1)`` and the follower's ``(v2, w2)`` (m/s,
    rad/s)."""

    v1: float = 0.0
    w1: float = 0.0
    v2: float = 0.0
    w2: float = 0.0


def arc(v: float, w: float, dt: float) -> np.ndarray:
    """A unicycle's body-frame motion (4, 4) over ``dt`` at constant ``(v, w)``: the exact arc."""
    th = w * dt
    if abs(th) < 1e-9:
        x, y = v * dt, 0.5 * v * w * dt * dt
    else:
        x, y = v / w * math.sin(th), v / w * (1.0 - math.cos(th))
    T = np.eye(4)
    T[0, 0] = T[1, 1] = math.cos(th)
    T[1, 0], T[0, 1] = math.sin(th), -math.sin(th)
    T[0, 3], T[1, 3] = x, y
    return T


def moved_points(P: np.ndarray, dts: np.ndarray, T: np.ndarray, T_B_C: np.ndarray, m: FrameMotion) -> np.ndarray:
    """Model points (N, 3) moved to the frame's time: ``(T^-1 N(dt_i) T) M1(dt_i) X_i`` (eq. RS-1)."""
    Ti, Ci = inv_T(T), inv_T(T_B_C)
    out = np.empty_like(P, dtype=float)
    for i, (X, dt) in enumerate(zip(P, dts)):
        M1 = arc(m.v1, m.w1, dt)
        N = Ci @ inv_T(arc(m.v2, m.w2, dt)) @ T_B_C
        A = Ti @ N @ T @ M1
        out[i] = A[:3, :3] @ X + A[:3, 3]
    return out


def solve_shutter_aware(rp: RobotPose, obs, camera: CameraModel, shutter: RollingShutter, motion: FrameMotion,
                        sigma_px: float | None = None, passes: int = 2) -> RobotPose:
    """The pose of ``rp`` (from :func:`fidtrack.vision.pose.robot.solve_robot`, whose faces, gate and
    ambiguity choice it keeps) solved again with each corner at its row's time (eq. RS-1).

    Parameters
    ----------
    rp : RobotPose
        The frame-time solve (its ``T_cam_robot`` starts Lowe).
    obs : RobotObservation
        The grouped faces (those of ``rp.faces`` are used).
    camera : CameraModel
    shutter : RollingShutter
    motion : FrameMotion
        The velocities over the frame (the filter's prediction).
    sigma_px : float or None
        As :func:`~fidtrack.vision.pose.robot.solve_robot` (None: the corner-noise model's per-face sigma and
        correlated 8x8 covariance).
    passes : int
        Solves, each recomputing the moved points from the last pose.

    Returns
    -------
    RobotPose
        ``T_cam_robot`` (4, 4) and the planar measurement (e12 m, alpha12 rad, theta12 rad) at the middle
        row's time, with the covariance of the last Lowe solve (its corners' noise is that of the frame-time
        solve). Raises GeometryError when the solve fails (the caller keeps ``rp`` and counts it).
    """
    faces = [f for f in obs.faces if f.face_index in set(rp.faces)]
    if not faces:
        raise GeometryError(f"robot {rp.robot_id}: no face to solve the shutter-aware pose with")
    sub = type(obs)(obs.robot_id, obs.spec, faces)
    sub, face_sig = weigh_faces(sub, sigma_px)
    faces = sub.faces
    kw = {}
    if sigma_px is None:
        kw["corner_cov"] = np.array([face_covariance(f.corners) for f in faces])
    sig = np.repeat(face_sig, 4)
    P = np.concatenate([obs.spec.code_corners(f.face_index) for f in faces])
    uv = np.concatenate([f.corners for f in faces])
    dts = shutter.row_time(uv[:, 1])
    xy = normalised(camera, uv)
    A = camera.K[:2, :2]
    T = rp.pose.T_cam_obj
    pose = None
    for _ in range(max(1, passes)):
        pose = _solve_normalised(moved_points(P, dts, T, camera.T_B_C, motion), xy, A, "lowe", T_init=T,
                                 sigma_px=sig, **kw)
        T = pose.T_cam_obj
    pose.ambiguous = rp.pose.ambiguous
    z, Pz = planar_measurement(T, camera.T_B_C, pose.covariance)
    return RobotPose(rp.robot_id, [f.face_index for f in faces], pose, camera.T_B_C @ T, z, Pz, rp.left_out)
