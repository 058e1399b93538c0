"""Leader-follower kinematics of two unicycles (docs/methods.md, "Relative kinematics").

Relative state ``x = (e, alpha, theta)`` of leader 1 in follower frame B2,
follower inputs ``u = (v2, w2)`` (known), leader velocities ``w = (v1, w1)``
(unknown parameters)::

    de/dt     = v1 cos(theta - alpha) - v2 cos(alpha)
    dalpha/dt = (v1 sin(theta - alpha) + v2 sin(alpha)) / e - w2
    dtheta/dt = w1 - w2
"""

from __future__ import annotations

import math

import numpy as np

from fidtrack.vision.geometry.transforms import wrap_angle


def _rates(e, a, th, v1, w1, v2, w2):
    e = max(e, 1e-6)
    return (v1 * math.cos(th - a) - v2 * math.cos(a), (v1 * math.sin(th - a) + v2 * math.sin(a)) / e - w2, w1 - w2)


def relative_rates(x, u, w) -> np.ndarray:
    """d/dt of (e, alpha, theta)."""
    return np.array(_rates(*(float(v) for v in x), float(w[0]), float(w[1]), float(u[0]), float(u[1])))


def propagate(x, u, w, dt: float, steps: int = 1) -> np.ndarray:
    """Integrate the relative model over ``dt`` (RK4, ``steps`` sub-steps); angles wrapped.

    Scalar code: the filters call it once per sigma point, where numpy's per-call cost would dominate.
    """
    e, a, th = (float(v) for v in x)
    v1, w1, v2, w2 = float(w[0]), float(w[1]), float(u[0]), float(u[1])
    h = dt / steps
    for _ in range(steps):
        k1 = _rates(e, a, th, v1, w1, v2, w2)
        k2 = _rates(e + h / 2 * k1[0], a + h / 2 * k1[1], th + h / 2 * k1[2], v1, w1, v2, w2)
        k3 = _rates(e + h / 2 * k2[0], a + h / 2 * k2[1], th + h / 2 * k2[2], v1, w1, v2, w2)
        k4 = _rates(e + h * k3[0], a + h * k3[1], th + h * k3[2], v1, w1, v2, w2)
        e += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        a += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        th += h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
    return np.array([e, wrap_angle(a), wrap_angle(th)])


def unicycle_step(pose, v: float, w: float, dt: float) -> np.ndarray:
    """Exact arc integration of a unicycle pose (X, Y, yaw) over ``dt``."""
    X, Y, yaw = pose
    if abs(w) < 1e-9:
        return np.array([X + v * dt * math.cos(yaw), Y + v * dt * math.sin(yaw), yaw])
    r = v / w
    yaw2 = yaw + w * dt
    return np.array([X + r * (math.sin(yaw2) - math.sin(yaw)), Y - r * (math.cos(yaw2) - math.cos(yaw)),
                     float(wrap_angle(yaw2))])


def relative_state(leader, follower) -> np.ndarray:
    """(e12, alpha12, theta12) of a leader pose seen from a follower pose (both (X, Y, yaw), world frame)."""
    dx, dy = leader[0] - follower[0], leader[1] - follower[1]
    c, s = math.cos(follower[2]), math.sin(follower[2])
    x, y = c * dx + s * dy, -s * dx + c * dy
    return np.array([math.hypot(x, y), math.atan2(y, x), float(wrap_angle(leader[2] - follower[2]))])


def formation_control(x, w_est, e_d: float = 1.0, alpha_d: float = 0.0, k_e: float = 1.0, k_a: float = 2.0,
                      v_max: float = 1.0, w_max: float = 2.0) -> tuple[float, float]:
    """Separation-bearing controller: follower (v2, w2) driving (e, alpha) to (e_d, alpha_d).

    Inverts the kinematics so that ``de/dt = -k_e (e - e_d)`` and
    ``dalpha/dt = -k_a (alpha - alpha_d)``: both errors decay at first order.
    Uses the leader velocities ``w_est`` (the filter's estimate: no
    communication).
    """
    e, a, th = x
    v1, _ = w_est
    ca = math.cos(a)
    ca = math.copysign(max(abs(ca), 0.2), ca)
    v2 = (v1 * math.cos(th - a) + k_e * (e - e_d)) / ca
    v2 = float(np.clip(v2, -v_max, v_max))
    w2 = (v1 * math.sin(th - a) + v2 * math.sin(a)) / max(e, 0.05) + k_a * float(wrap_angle(a - alpha_d))
    return v2, float(np.clip(w2, -w_max, w_max))
