"""Motion during the exposure: the world at any time near the frame's, and the sub-frame count it needs.

Motion blur is the image integrated over the exposure in linear light (docs/methods.md, eq. CE-1)::

    I(x) = (1 / T) * integral over [-T/2, T/2] of L(x, t) dt  ~  sum_k w_k L(x, t_k),
    t_k = -T/2 + k T / (n - 1),  w_k = 1 / (n - 1) (the two ends 1 / (2 (n - 1)))

(the trapezoid rule on ``n`` sub-frames); ``n`` is chosen from the motion, so that no scene point moves
more than ``subframe_px`` between two sub-frames (:func:`subframe_count`).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable

import numpy as np

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.geometry.transforms import apply_T, inv_T

from ..world import World


def unicycle_increment(v: float, w: float, dt: float) -> np.ndarray:
    """The body-frame motion (4, 4) of a unicycle at constant ``v`` (m/s) and ``w`` (rad/s) over ``dt`` (s),
    the exact arc."""
    th = w * dt
    if abs(th) < 1e-9:
        x, y = v * dt, 0.5 * v * w * dt * dt
    else:
        x, y = v / w * math.sin(th), v / w * (1 - math.cos(th))
    c, s = math.cos(th), math.sin(th)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3], T[1, 3] = x, y
    return T


def moving_world(world: World, follower_vw=(0.0, 0.0), robot_vw=None) -> Callable[[float], World]:
    """``world_at(dt)``: ``world`` with the follower and every robot moved as unicycles over ``dt`` (s, from
    the frame's time; negative: before it).

    ``robot_vw``: one ``(v, w)`` for every robot, or a dict robot id -> ``(v, w)`` (a robot not in it stands
    still); None: the robots stand still. Clutter, cards and boards stand still."""
    v2, w2 = (float(x) for x in follower_vw)
    if robot_vw is None:
        rvw = {}
    elif isinstance(robot_vw, dict):
        rvw = {int(k): (float(a), float(b)) for k, (a, b) in robot_vw.items()}
    else:
        rvw = {rb.robot_id: (float(robot_vw[0]), float(robot_vw[1])) for rb in world.robots}

    def world_at(dt: float) -> World:
        if dt == 0:
            return world
        robots = tuple(rb if rb.robot_id not in rvw else
                       replace(rb, T_W_B=rb.T_W_B @ unicycle_increment(*rvw[rb.robot_id], dt)) for rb in world.robots)
        return replace(world, robots=robots, T_W_follower=world.T_W_follower @ unicycle_increment(v2, w2, dt))

    world_at.static = v2 == 0 and w2 == 0 and all(v == 0 and w == 0 for v, w in rvw.values())
    return world_at


def scene_points_W(world: World) -> np.ndarray:
    """The points whose image motion sets the sub-frame count (N, 3), world frame: every robot's code
    corners, the cards' centres and the boxes' corners."""
    pts = []
    for rb in world.robots:
        for f in range(rb.spec.faces_per_robot):
            pts.append(apply_T(rb.T_W_B, rb.spec.code_corners(f)))
    for lm in world.loose_markers:
        pts.append(lm.T_W_M[None, :3, 3])
    for bx in world.boxes:
        e = np.asarray(bx.extents) / 2
        c = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * e
        pts.append(apply_T(bx.T_W_O, c))
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def _points_C(world: World, camera: CameraModel, robot_pts: bool = True) -> np.ndarray:
    T_C_W = inv_T(world.T_W_follower @ camera.T_B_C)
    return apply_T(T_C_W, scene_points_W(world))


def image_motion_px(world_at: Callable[[float], World], camera: CameraModel, t0: float, t1: float,
                    steps: int = 4) -> float:
    """The largest image displacement (px) of :func:`scene_points_W` between ``t0`` and ``t1`` (s), over
    ``steps`` pieces (a turning motion's path is longer than its chord), plus the follower's rotation
    (``fx * |yaw change|``: the background of a turning camera)."""
    if getattr(world_at, "static", False) or t1 <= t0:
        return 0.0
    ts = np.linspace(t0, t1, steps + 1)
    worlds = [world_at(float(t)) for t in ts]
    pcs = [_points_C(w, camera) for w in worlds]
    if not len(pcs[0]):
        path = np.zeros(0)
    else:
        front = np.all(np.stack([p[:, 2] for p in pcs]) > 0.05, axis=0)
        uvs = [camera.project(p[front]) for p in pcs] if front.any() else []
        path = sum(np.linalg.norm(b - a, axis=1) for a, b in zip(uvs[:-1], uvs[1:])) if uvs else np.zeros(0)
    R0, R1 = worlds[0].T_W_follower[:3, :3], worlds[-1].T_W_follower[:3, :3]
    yaw = abs(math.atan2((R0.T @ R1)[1, 0], (R0.T @ R1)[0, 0]))
    return float(max(np.max(path) if np.size(path) else 0.0, camera.K[0, 0] * yaw))


def subframe_count(motion_px: float, subframe_px: float, max_subframes: int) -> int:
    """Sub-frames for a motion of ``motion_px`` across the exposure: ``ceil(motion / subframe_px) + 1``, made
    odd (the middle one at the frame's time), at most ``max_subframes`` (its odd floor)."""
    n = int(math.ceil(max(motion_px, 0.0) / subframe_px)) + 1 if motion_px > 0 else 1
    cap = max_subframes if max_subframes % 2 else max_subframes - 1
    n = min(n + (n % 2 == 0), max(cap, 1))
    return n
