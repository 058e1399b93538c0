"""Planar poses ``(x, y, yaw)`` as arrays: composition, inverse, relative motion (metres, radians).

``compose(a, b)`` is ``a (+) b``: the pose b, given in the frame of pose a, expressed in a's parent frame.
"""

from __future__ import annotations

import numpy as np

from fidtrack.vision.geometry.transforms import wrap_angle


def compose(a, b) -> np.ndarray:
    """``a (+) b`` for (..., 3) poses."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack([a[..., 0] + c * b[..., 0] - s * b[..., 1], a[..., 1] + s * b[..., 0] + c * b[..., 1],
                     wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def inverse(a) -> np.ndarray:
    """``(-) a`` for (..., 3) poses."""
    a = np.asarray(a, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack([-c * a[..., 0] - s * a[..., 1], s * a[..., 0] - c * a[..., 1], wrap_angle(-a[..., 2])], axis=-1)


def between(a, b) -> np.ndarray:
    """``(-) a (+) b``: pose b in the frame of pose a, (..., 3)."""
    return compose(inverse(a), b)


def compose_jacobians(a, b) -> tuple[np.ndarray, np.ndarray]:
    """(3, 3) Jacobians of ``compose(a, b)`` with respect to a and to b (single poses)."""
    c, s = np.cos(a[2]), np.sin(a[2])
    Ja = np.array([[1.0, 0.0, -s * b[0] - c * b[1]], [0.0, 1.0, c * b[0] - s * b[1]], [0.0, 0.0, 1.0]])
    Jb = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return Ja, Jb
