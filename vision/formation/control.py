"""The followers' controllers (docs/formation.md, "Control").

* **separation-bearing** (one leader): :func:`fidtrack.vision.track.kinematics.formation_control`, the
  controller of ``fidtrack track --closed-loop``: ``(v2, w2)`` such that ``de/dt = -k_e (e - e_d)`` and
  ``dalpha/dt = -k_a (alpha - alpha_d)``, with the leader's speed ``v1`` as feed-forward;
* **separation-separation** (two leaders, :func:`separation_separation`): the control point ``P``, ``d`` m ahead
  of the follower's centre, holds its distances ``l_i`` to both leaders: with ``u_i`` the unit vector from
  ``P`` to leader ``i`` and ``V_i = v1_i (cos theta_i, sin theta_i)`` its velocity (both in the follower's
  frame B2), ``dl_i/dt = u_i . (V_i - V_P)``; asking ``dl_i/dt = -k (l_i - l_i^d)`` for both gives the
  2 x 2 system ``[u_1; u_2] V_P = [u_i . V_i + k (l_i - l_i^d)]``, and ``V_P = (v2, d w2)``;
* **stopping** (:func:`slow_down`): a follower that has lost its leader slows at ``decel`` m/s^2 and stops.
"""

from __future__ import annotations

import math

import numpy as np

from fidtrack.vision.track.kinematics import formation_control

V_MAX, W_MAX = 1.0, 2.0


def separation_bearing(x, w, e_d: float, alpha_d: float) -> tuple[float, float]:
    """``(v2, w2)`` (m/s, rad/s) from the relative state ``x = (e, alpha, theta)`` (m, rad, rad) of the leader
    and its velocities ``w = (v1, w1)``: :func:`fidtrack.vision.track.kinematics.formation_control`."""
    return formation_control(x, w, e_d=e_d, alpha_d=alpha_d, v_max=V_MAX, w_max=W_MAX)


def leader_point(x, offset: float) -> np.ndarray:
    """A leader's centre in the frame of a follower's control point ``offset`` m ahead: ``(e cos alpha - d,
    e sin alpha)`` (2,), m."""
    e, a = float(x[0]), float(x[1])
    return np.array([e * math.cos(a) - offset, e * math.sin(a)])


def separation_separation(x1, w1, x2, w2, distances, offset: float, k: float = 1.0) -> tuple[float, float]:
    """``(v2, w2)`` holding the control point's distances to two leaders (see the module text).

    Parameters
    ----------
    x1, x2 : (3,) relative states (e, alpha, theta) of the two leaders (m, rad, rad).
    w1, w2 : (2,) their velocities (v, w) (m/s, rad/s); only v is used.
    distances : (2,) desired distances l_1^d, l_2^d from the control point (m).
    offset : the control point's distance ahead of the follower's centre (m), > 0.
    """
    rows, rhs = [], []
    for x, w, ld in ((x1, w1, distances[0]), (x2, w2, distances[1])):
        q = leader_point(x, offset)
        ell = max(float(np.hypot(*q)), 1e-6)
        u = q / ell
        V = float(w[0]) * np.array([math.cos(float(x[2])), math.sin(float(x[2]))])
        rows.append(u)
        rhs.append(float(u @ V) + k * (ell - ld))
    A = np.array(rows)
    # the two lines of sight nearly parallel: the system is near singular; least squares with a small damping
    V_P = np.linalg.solve(A.T @ A + 1e-3 * np.eye(2), A.T @ np.array(rhs))
    v2 = float(np.clip(V_P[0], -V_MAX, V_MAX))
    return v2, float(np.clip(V_P[1] / offset, -W_MAX, W_MAX))


def slow_down(v: float, decel: float, dt: float) -> tuple[float, float]:
    """The command of a follower that is stopping: its speed ``v`` brought ``decel * dt`` closer to 0, no
    turning."""
    return math.copysign(max(abs(v) - decel * dt, 0.0), v), 0.0
