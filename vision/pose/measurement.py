"""The planar measurement ``(e12, alpha12, theta12)`` of a leader, with covariance.

``T_B2_B1 = T_B2_C @ T_C_B1`` (follower body <- camera <- leader body);
``e12 = hypot(x, y)``, ``alpha12 = atan2(y, x)``, ``theta12 = yaw`` (docs/methods.md,
"Planar measurement"). The 6x6 pose covariance (left rotation perturbation ``delta``,
translation ``dt``, :mod:`fidtrack.vision.geometry.se3`) is propagated through this map with its
Jacobian in closed form (:func:`planar_jacobian`; :func:`planar_jacobian_numerical` is the
central-difference reference the tests hold it to).
"""

from __future__ import annotations

import math

import numpy as np

from fidtrack.vision.geometry.transforms import planar_from_T


def planar_jacobian(T_C_B1: np.ndarray, T_B2_C: np.ndarray) -> np.ndarray:
    """``J`` (3, 6): d(e12, alpha12, theta12) / d(delta, dt) of the left update of ``T_C_B1``, in closed form.

    With ``R_M, t_M`` the rotation and translation of ``M = T_B2_C T_C_B1`` and ``R_c = R(T_B2_C)``, the update
    moves ``t_M`` by ``R_c dt`` and ``R_M`` by ``[w]x R_M``, ``w = R_c delta`` (docs/methods.md, eq. PM-J)::

        de/dt      = (x, y, 0) R_c / e          dalpha/dt = (-y, x, 0) R_c / e^2
        dtheta/ddelta = (-r00 r20, -r10 r20, r00^2 + r10^2) R_c / (r00^2 + r10^2)

    and zero elsewhere (a rotation about the camera's centre leaves ``t_M`` where it is; a translation leaves
    ``R_M``). ``r_ij`` are ``R_M``'s entries; e in metres, angles in radians.
    """
    M = T_B2_C @ T_C_B1
    Rc = T_B2_C[:3, :3]
    x, y = M[0, 3], M[1, 3]
    e2 = x * x + y * y
    e = math.sqrt(e2)
    r00, r10, r20 = M[0, 0], M[1, 0], M[2, 0]
    n = r00 * r00 + r10 * r10
    J = np.zeros((3, 6))
    J[0, 3:] = (x * Rc[0] + y * Rc[1]) / e
    J[1, 3:] = (x * Rc[1] - y * Rc[0]) / e2
    J[2, :3] = (-r00 * r20 * Rc[0] - r10 * r20 * Rc[1]) / n + Rc[2]
    return J


def planar_jacobian_numerical(T_C_B1: np.ndarray, T_B2_C: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """The same ``J`` (3, 6) by central differences of step ``h`` (angle differences wrapped): the reference."""
    from fidtrack.vision.geometry.jacobian import central_difference
    from fidtrack.vision.geometry.se3 import apply_update
    from fidtrack.vision.geometry.transforms import planar_residual

    def z_of(T):
        return np.array(planar_from_T(T_B2_C @ T))

    return central_difference(z_of, T_C_B1, h, add=apply_update, subtract=planar_residual, dim=6)


def planar_measurement(T_C_B1: np.ndarray, T_B2_C: np.ndarray, cov6: np.ndarray | None = None):
    """``(z, P)``: z = (e12, alpha12, theta12), P its 3x3 covariance ``J C J^T`` (NaN without ``cov6``)."""
    z = np.array(planar_from_T(T_B2_C @ T_C_B1))
    if cov6 is None or not np.all(np.isfinite(cov6)):
        return z, np.full((3, 3), np.nan)
    J = planar_jacobian(T_C_B1, T_B2_C)
    P = J @ cov6 @ J.T
    return z, (P + P.T) / 2


def tilt_of(T_C_B1: np.ndarray, T_B2_C: np.ndarray) -> float:
    """Angle (rad) between the leader's up axis and the follower's: 0 for a robot standing upright."""
    R = (T_B2_C @ T_C_B1)[:3, :3]
    return float(np.arccos(np.clip(R[2, 2], -1.0, 1.0)))
