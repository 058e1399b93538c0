"""Rigid transforms and the planar relative state.

``T_a_b`` is a 4x4 matrix taking coordinates in frame b to frame a:
``p_a = T_a_b @ p_b``.
"""

from __future__ import annotations

import math

import numpy as np

#: OpenGL camera frame (x right, y up, z back) <-> OpenCV camera frame (x right, y down, z forward).
#: Its own inverse: T_gl_cv = T_cv_gl.
T_GL_CV = np.diag([1.0, -1.0, -1.0, 1.0])


_TWO_PI = 2 * math.pi


def wrap_angle(a):
    """Wrap angles to (-pi, pi] (a float for a scalar, an array for an array)."""
    if isinstance(a, (float, int)):  # scalar fast path (the filters call this per sigma point)
        w = math.remainder(a, _TWO_PI)
        return math.pi if w <= -math.pi else float(w)
    a = np.asarray(a, dtype=float)
    w = np.mod(a + np.pi, 2 * np.pi) - np.pi
    w = np.where(w == -np.pi, np.pi, w)
    return float(w) if w.ndim == 0 else w


def planar_residual(a, b) -> np.ndarray:
    """``a - b`` for vectors whose components 1 and 2 are angles (``(e, alpha, theta, ...)``: the planar
    relative state and measurement), those two wrapped to (-pi, pi]."""
    d = np.subtract(a, b, dtype=float)
    d[1:3] = wrap_angle(d[1:3])
    return d


def rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def make_T(R: np.ndarray | None = None, t=None) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = np.asarray(t, float).reshape(3)
    return T


def T_from_rvec_tvec(rvec, tvec) -> np.ndarray:
    """The rigid transform ``T_a_b`` (4, 4) of an OpenCV rotation vector and translation.

    Parameters
    ----------
    rvec : array_like, 3 values (any shape, e.g. (3,) or (3, 1))
        Rotation vector (radians): axis times angle, as OpenCV's ``solvePnP`` and ``calibrateCamera`` return
        it; the rotation is ``cv2.Rodrigues(rvec)``.
    tvec : array_like, 3 values
        Translation (metres): the origin of frame b in frame a.

    Returns
    -------
    (4, 4) float array
        ``T_a_b`` with ``p_a = R p_b + t``; for a pose from ``solvePnP`` of object points, ``T_cam_obj``.
    """
    import cv2

    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, float).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, float).reshape(3)
    return T


def planar_T(x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
    """``T_world_body`` of a robot standing at (x, y) with heading ``yaw``."""
    return make_T(rot_z(yaw), (x, y, z))


def inv_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def apply_T(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to (N, 3) points."""
    p = np.asarray(p, float)
    return p @ T[:3, :3].T + T[:3, 3]


def yaw_of(T: np.ndarray) -> float:
    """Rotation about z of a transform (robots stand upright)."""
    return math.atan2(T[1, 0], T[0, 0])


def planar_from_T(T_B2_B1: np.ndarray) -> tuple[float, float, float]:
    """``(e12, alpha12, theta12)`` of leader 1 in follower frame B2.

    ``e12 = hypot(x, y)``, ``alpha12 = atan2(y, x)``, ``theta12 = yaw(T_B2_B1)``.
    """
    x, y = T_B2_B1[0, 3], T_B2_B1[1, 3]
    return math.hypot(x, y), math.atan2(y, x), float(wrap_angle(yaw_of(T_B2_B1)))


def T_from_planar(e12: float, alpha12: float, theta12: float) -> np.ndarray:
    """``T_B2_B1`` for a leader at distance ``e12``, bearing ``alpha12``, relative heading ``theta12``."""
    return planar_T(e12 * math.cos(alpha12), e12 * math.sin(alpha12), theta12)
