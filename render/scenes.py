"""Named scene sets for ``fidtrack render --scenes NAME`` (what frames show; the leader-follower motion
scenarios of ``fidtrack track --scenario`` are :mod:`fidtrack.vision.track.scenarios`).

* ``envelope``: one leader, swept over the envelope: distance 0.3-2.0 m from
  the camera to the leader's origin (horizontal), relative heading -90..+90
  deg, bearing inside the field of view with the whole structure in view.
  Frames are stratified: frame i falls in distance bin ``i % 6`` and heading
  bin ``(i // 6) % 6`` and is jittered uniformly inside its cell.
* ``side``: one leader seen from its front quarter (relative heading
  +-105..145 deg, distance 0.3-2.0 m, bearing in the field of view): of the
  default structure's coded faces (normals 90..270 deg) only one side face is
  within the view limit, so these are the single-face frames of the
  planar-ambiguity evaluation.
* ``far``: one leader beyond the envelope, 2.0-4.0 m, heading -90..+90 deg, stratified as the envelope
  (distance bin ``i % 4`` of 0.5 m, heading bin ``(i // 4) % 6``): where small codes stop decoding.
* ``random``: 2-4 robots at random poses (any heading), clutter boxes,
  distractor markers whose ids belong to no registered robot, occlusions.
* ``clutter``: no robot at all: boxes and a ground plane (marker-free frames).
* ``calibration``: a ChArUco board in random poses (:mod:`fidtrack.render.calibration`).
* ``floor``: the board lying flat on the ground at a given place before the follower, the photo of
  ``fidtrack calibrate mount`` (:func:`fidtrack.render.calibration.floor_world`).

Every frame is drawn from ``numpy.random.default_rng([seed, i])``: the same
seed gives the same frames, and frame i does not depend on the frames before
it (so a resumed run renders exactly what an uninterrupted one would).
"""

from __future__ import annotations

import math

import numpy as np

from fidtrack.markers.structure import StructureSpec
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.geometry.transforms import make_T, planar_T

from fidtrack.vision.errors import RenderError
from .world import Box, LooseMarker, Robot, World

DIST_EDGES = np.array([0.3, 0.4, 0.55, 0.75, 1.0, 1.4, 2.0])
HEAD_EDGES = np.radians(np.linspace(-90, 90, 7))
FAR_EDGES = np.array([2.0, 2.5, 3.0, 3.5, 4.0])
SCENE_SETS = ("envelope", "side", "far", "random", "clutter", "calibration", "floor")  # the last two: render/calibration.py
SIDE_HEADING_DEG = (105.0, 145.0)


def _half_fov(camera: CameraModel) -> float:
    K = camera.K
    left = math.atan((K[0, 2] + 0.5) / K[0, 0])
    right = math.atan((camera.width - K[0, 2] - 0.5) / K[0, 0])
    return min(left, right)


def _cam_xy(camera: CameraModel) -> tuple[float, float, float]:
    T = camera.T_B_C
    fwd = T[:3, 2]
    return T[0, 3], T[1, 3], math.atan2(fwd[1], fwd[0])


def _one_leader(rng, d: float, theta: float, camera: CameraModel, spec: StructureSpec, name: str) -> World:
    """One leader at distance ``d`` and heading ``theta``, at a bearing drawn so the whole structure is in view."""
    R = spec.face_width / (2 * math.sin(math.pi / spec.sides))
    bmax = max(_half_fov(camera) - math.atan2(R * 1.15, d), 0.0)
    b = rng.uniform(-bmax, bmax)
    cx, cy, cyaw = _cam_xy(camera)
    x, y = cx + d * math.cos(cyaw + b), cy + d * math.sin(cyaw + b)
    return World(robots=(Robot(robot_id=spec.robot_ids[0], T_W_B=planar_T(x, y, theta), spec=spec),), name=name)


def envelope_world(i: int, seed: int, camera: CameraModel, spec: StructureSpec) -> World:
    rng = np.random.default_rng([seed, i])
    db, hb = i % (len(DIST_EDGES) - 1), (i // (len(DIST_EDGES) - 1)) % (len(HEAD_EDGES) - 1)
    d = rng.uniform(DIST_EDGES[db], DIST_EDGES[db + 1])
    theta = rng.uniform(HEAD_EDGES[hb], HEAD_EDGES[hb + 1])
    return _one_leader(rng, d, theta, camera, spec, f"envelope_{i:06d}")


def far_world(i: int, seed: int, camera: CameraModel, spec: StructureSpec) -> World:
    rng = np.random.default_rng([seed, i])
    db, hb = i % (len(FAR_EDGES) - 1), (i // (len(FAR_EDGES) - 1)) % (len(HEAD_EDGES) - 1)
    d = rng.uniform(FAR_EDGES[db], FAR_EDGES[db + 1])
    theta = rng.uniform(HEAD_EDGES[hb], HEAD_EDGES[hb + 1])
    return _one_leader(rng, d, theta, camera, spec, f"far_{i:06d}")


def side_world(i: int, seed: int, camera: CameraModel, spec: StructureSpec) -> World:
    rng = np.random.default_rng([seed, i])
    db = i % (len(DIST_EDGES) - 1)
    d = rng.uniform(DIST_EDGES[db], DIST_EDGES[db + 1])
    theta = math.radians(rng.uniform(*SIDE_HEADING_DEG)) * (1 if (i // (len(DIST_EDGES) - 1)) % 2 else -1)
    return _one_leader(rng, d, theta, camera, spec, f"side_{i:06d}")


def card_rotation(face_dir: float) -> np.ndarray:
    """Rotation W <- card of an upright card whose front (its -z) faces the world direction ``face_dir``."""
    c, s = math.cos(face_dir), math.sin(face_dir)
    return np.array([[-s, 0.0, -c], [c, 0.0, -s], [0.0, -1.0, 0.0]])


def _clutter(rng, n: int, keep_out: list, camera: CameraModel) -> list[Box]:
    cx, cy, cyaw = _cam_xy(camera)
    half = _half_fov(camera)
    boxes = []
    for _ in range(50 * max(n, 1)):
        if len(boxes) == n:
            break
        d = rng.uniform(0.5, 4.0)
        b = rng.uniform(-half * 1.2, half * 1.2)
        x, y = cx + d * math.cos(cyaw + b), cy + d * math.sin(cyaw + b)
        if any(math.hypot(x - px, y - py) < 0.35 for px, py in keep_out):
            continue
        ext = tuple(float(v) for v in rng.uniform([0.05, 0.05, 0.05], [0.4, 0.4, 0.5]))
        color = tuple(float(v) for v in rng.uniform(0.1, 0.95, 3))
        T = planar_T(x, y, rng.uniform(-math.pi, math.pi), ext[2] / 2)
        boxes.append(Box(T_W_O=T, extents=ext, color=color))
        keep_out.append((x, y))
    return boxes


def random_world(i: int, seed: int, camera: CameraModel, spec: StructureSpec, max_robots: int = 4) -> World:
    rng = np.random.default_rng([seed, i])
    cx, cy, cyaw = _cam_xy(camera)
    half = _half_fov(camera)
    n = int(rng.integers(2, min(max_robots, len(spec.robot_ids)) + 1))
    ids = rng.choice(spec.robot_ids, size=n, replace=False)
    robots, spots = [], []
    for rid in ids:
        for _ in range(100):
            d = rng.uniform(0.5, 2.5)
            b = rng.uniform(-half * 0.8, half * 0.8)
            x, y = cx + d * math.cos(cyaw + b), cy + d * math.sin(cyaw + b)
            if all(math.hypot(x - px, y - py) > 0.4 for px, py in spots):
                break
        else:
            continue
        spots.append((x, y))
        yaw = rng.uniform(-math.pi, math.pi)
        robots.append(Robot(robot_id=int(rid), T_W_B=planar_T(x, y, yaw), spec=spec))
    boxes = _clutter(rng, int(rng.integers(3, 9)), list(spots), camera)
    loose = []
    bad_ids = spec.unregistered_ids(3)
    for k in range(int(rng.integers(1, 4))):
        d = rng.uniform(0.6, 2.5)
        b = rng.uniform(-half * 0.8, half * 0.8)
        x, y = cx + d * math.cos(cyaw + b), cy + d * math.sin(cyaw + b)
        if any(math.hypot(x - px, y - py) < 0.3 for px, py in spots):
            continue
        spots.append((x, y))
        # card upright, facing back towards the camera (-z of the card frame points at it)
        face_dir = math.atan2(cy - y, cx - x) + rng.uniform(-0.6, 0.6)
        T = make_T(card_rotation(face_dir), (x, y, rng.uniform(0.1, 0.4)))
        loose.append(LooseMarker(T_W_M=T, marker_id=bad_ids[k % len(bad_ids)], family=spec.family,
                                 code_size=spec.code_size, card_size=spec.face_width))
        # a post behind the card (along the card's +z, away from its front), up to the card's centre
        back = T[:3, 2] * 0.011
        boxes.append(Box(T_W_O=planar_T(x + back[0], y + back[1], face_dir, T[2, 3] / 2), extents=(0.02, 0.02, T[2, 3]),
                         color=(0.3, 0.3, 0.3)))
    return World(robots=tuple(robots), boxes=tuple(boxes), loose_markers=tuple(loose), name=f"random_{i:06d}")


def clutter_world(i: int, seed: int, camera: CameraModel, spec: StructureSpec) -> World:
    rng = np.random.default_rng([seed, i])
    return World(boxes=tuple(_clutter(rng, int(rng.integers(4, 12)), [], camera)), name=f"clutter_{i:06d}")


_BUILDERS = {"envelope": envelope_world, "side": side_world, "far": far_world, "random": random_world,
             "clutter": clutter_world}
DEFAULT_COUNT = {"envelope": 144, "side": 144, "far": 96, "random": 50, "clutter": 50, "calibration": 40, "floor": 1}


def scene_world(name: str, i: int, seed: int, camera: CameraModel, spec: StructureSpec) -> World:
    """Frame ``i`` of the scene set ``name`` (one of :data:`SCENE_SETS` but ``calibration``)."""
    if name in ("calibration", "floor"):
        raise RenderError(f"the {name} scene set renders a board: use fidtrack.render.calibration "
                          "calibration_world or floor_world")
    try:
        build = _BUILDERS[name]
    except KeyError:
        raise RenderError(f"unknown scene set {name!r}; known: {', '.join(SCENE_SETS)}") from None
    return build(i, seed, camera, spec)
