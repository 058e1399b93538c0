"""What a synthetic frame shows, as plain data (no OpenGL): robots, clutter, the follower.

World frame W: z up, the ground at z = 0. The follower's body frame B2 is
``T_W_follower``; the camera is ``T_W_follower @ camera.T_B_C``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fidtrack.markers.structure import StructureSpec
from fidtrack.vision.geometry.transforms import planar_T


@dataclass(frozen=True, eq=False)
class Robot:
    """A leader robot: a simple body plus its marker structure."""

    robot_id: int
    T_W_B: np.ndarray
    spec: StructureSpec
    body_color: tuple = (0.25, 0.27, 0.3)

    @classmethod
    def at(cls, robot_id: int, x: float, y: float, yaw: float, spec: StructureSpec, **kw) -> "Robot":
        return cls(robot_id=robot_id, T_W_B=planar_T(x, y, yaw), spec=spec, **kw)


@dataclass(frozen=True, eq=False)
class Box:
    """Clutter: an axis-aligned-in-its-frame box of ``extents`` (m), pose ``T_W_O`` at its centre."""

    T_W_O: np.ndarray
    extents: tuple
    color: tuple = (0.6, 0.4, 0.3)


@dataclass(frozen=True, eq=False)
class LooseMarker:
    """A distractor: one code on a white square card (``card_size`` m) with its centre at ``T_W_M``.

    The card's frame follows the face frame convention: x right, y down, z into
    the card, so the code is seen from the side its -z points to.
    """

    T_W_M: np.ndarray
    marker_id: int
    family: str
    code_size: float = 0.08
    card_size: float = 0.10


@dataclass(frozen=True, eq=False)
class Board:
    """A calibration board (a :class:`fidtrack.vision.camera.calibration.BoardSpec`) with its frame at ``T_W_board``
    (board frame: x right, y down, z into the board; the printed side faces -z)."""

    T_W_board: np.ndarray
    spec: object


@dataclass(frozen=True, eq=False)
class World:
    """One frame's content."""

    robots: tuple[Robot, ...] = ()
    boxes: tuple[Box, ...] = ()
    loose_markers: tuple[LooseMarker, ...] = ()
    boards: tuple[Board, ...] = ()
    T_W_follower: np.ndarray = field(default_factory=lambda: np.eye(4))
    name: str = "frame"
    ground_color: tuple = (0.55, 0.55, 0.52)
    background: tuple = (0.75, 0.78, 0.82)
    ground: bool = True


def render_leader(renderer, spec: StructureSpec, robot_id: int, leader, follower, effects,
                  rng) -> np.ndarray:
    """The follower camera's BGR frame of one leader; ``leader`` and ``follower`` are world poses (X, Y, yaw)."""
    world = World(robots=(Robot(robot_id, planar_T(*leader), spec),), T_W_follower=planar_T(*follower))
    return np.ascontiguousarray(renderer.render(world, effects, rng).image[:, :, ::-1])
