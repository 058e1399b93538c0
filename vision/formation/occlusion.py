"""Who hides whom: the line-of-sight geometry of robots seen from a follower's camera (top view).

Each robot is a disc of radius ``r`` (the structure's circumradius: its prism, the tallest part, at the
camera's height) centred on its pose. Seen from the camera at ``c`` (the follower's pose composed with the
mount), a robot at distance ``d`` covers the bearings ``beta +- asin(r / d)``. A leader is **hidden** by the
robots nearer the camera than it over the part of its interval their intervals cover (their union);
``hidden`` is that part's fraction of the leader's interval (0: in clear view, 1: wholly hidden), and
``out_of_view`` the fraction outside the camera's horizontal field of view. This is the reference the
rendered frames are checked against (tests/test_formation.py): no rendering, plain geometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fidtrack.vision.geometry.transforms import wrap_angle


@dataclass(frozen=True)
class Sight:
    """A leader seen from a follower's camera: the ``hidden`` and ``out_of_view`` fractions of its angular
    interval (0..1), the ``visible`` fraction (in view and not hidden), the ids of the robots hiding part of
    it, and its distance from the camera (m)."""

    hidden: float
    out_of_view: float
    visible: float
    occluders: tuple
    distance: float


def camera_xy_yaw(pose, T_B_C) -> tuple[float, float, float]:
    """The camera's position (X, Y) and optical-axis heading (rad) in the world, for a body pose (X, Y, yaw)
    and the mount ``T_B_C`` (4, 4)."""
    X, Y, yaw = (float(v) for v in pose)
    c, s = math.cos(yaw), math.sin(yaw)
    tx, ty = float(T_B_C[0, 3]), float(T_B_C[1, 3])
    fwd = T_B_C[:3, 2]
    return X + c * tx - s * ty, Y + s * tx + c * ty, yaw + math.atan2(float(fwd[1]), float(fwd[0]))


def _interval(cx, cy, p, r):
    dx, dy = float(p[0]) - cx, float(p[1]) - cy
    d = math.hypot(dx, dy)
    return math.atan2(dy, dx), math.asin(min(1.0, r / max(d, 1e-9))), d


def _covered(lo, hi, spans) -> float:
    """Length of [lo, hi] covered by the union of ``spans`` (each (a, b))."""
    cut = sorted((max(a, lo), min(b, hi)) for a, b in spans if b > lo and a < hi)
    total, end = 0.0, lo
    for a, b in cut:
        a = max(a, end)
        if b > a:
            total += b - a
            end = b
    return total


def sight(camera_pose, leader, others, radius: float, half_fov: float) -> Sight:
    """How much of ``leader`` (X, Y, ...) a camera at ``camera_pose = (X, Y, heading)`` sees past ``others``
    (robot id -> (X, Y, ...)), every robot a disc of ``radius`` m; ``half_fov``: the camera's horizontal half
    field of view (rad)."""
    cx, cy, heading = camera_pose
    b0, h0, d0 = _interval(cx, cy, leader, radius)
    lo, hi = -h0, h0  # bearings relative to the leader's centre
    spans, who = [], []
    for rid, p in others.items():
        b, h, d = _interval(cx, cy, p, radius)
        if d >= d0:
            continue
        rel = float(wrap_angle(b - b0))
        if rel + h > lo and rel - h < hi:
            spans.append((rel - h, rel + h))
            who.append(rid)
    width = hi - lo
    rel_fov = float(wrap_angle(heading - b0))  # the optical axis, relative to the leader's centre
    f_lo, f_hi = rel_fov - half_fov, rel_fov + half_fov
    in_view = _covered(lo, hi, [(f_lo, f_hi)])
    hidden_in_view = _covered(max(lo, f_lo), min(hi, f_hi), spans) if f_hi > lo and f_lo < hi else 0.0
    return Sight(hidden=_covered(lo, hi, spans) / width, out_of_view=1.0 - in_view / width,
                 visible=max(0.0, in_view - hidden_in_view) / width, occluders=tuple(sorted(who)), distance=d0)
