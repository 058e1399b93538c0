"""The planar measurement ``(e12, alpha12, theta12)`` of a leader, with covariance.

``T_B2_B1 = T_B2_C @ T_C_B1`` (follower body <- camera <- leader body);
``e12 = hypot(x, y)``, ``alpha12 = atan2(y, x)``, ``theta12 = yaw`` (docs/methods.md,
"Planar measurement"). The 6x6 pose covariance (left rotation perturbation,
translation) is propagated through this map with a central-difference
Jacobian.
"""

from __future__ import annotations

import numpy as np

from fidtrack.vision.geometry.jacobian import central_difference
from fidtrack.vision.geometry.se3 import apply_update
from fidtrack.vision.geometry.transforms import planar_from_T, planar_residual


def planar_measurement(T_C_B1: np.ndarray, T_B2_C: np.ndarray, cov6: np.ndarray | None = None):
    """``(z, P)``: z = (e12, alpha12, theta12), P its 3x3 covariance (NaN without ``cov6``)."""
    z = np.array(planar_from_T(T_B2_C @ T_C_B1))
    if cov6 is None or not np.all(np.isfinite(cov6)):
        return z, np.full((3, 3), np.nan)

    def z_of(T):
        return np.array(planar_from_T(T_B2_C @ T))

    J = central_difference(z_of, T_C_B1, 1e-6, add=apply_update, subtract=planar_residual, dim=6)
    P = J @ cov6 @ J.T
    return z, (P + P.T) / 2


def tilt_of(T_C_B1: np.ndarray, T_B2_C: np.ndarray) -> float:
    """Angle (rad) between the leader's up axis and the follower's: 0 for a robot standing upright."""
    R = (T_B2_C @ T_C_B1)[:3, :3]
    return float(np.arccos(np.clip(R[2, 2], -1.0, 1.0)))
