"""The calibration scene set: a ChArUco board in random poses before the synthetic camera.

The board is one textured quad (OpenCV's ``CharucoBoard.generateImage`` plus
a white margin of half a square) at a resolution where every square and
marker-cell edge falls on a texel edge, drawn with *bilinear* texture
filtering: an edge becomes a ramp one texel wide centred on the true edge,
so its position survives sampling at fine-pixel centres. (Nearest filtering,
used for the robots' codes, snaps edges to the supersampled pixel grid:
measured corner noise 0.148 px RMS against 0.057 px bilinear, 12 views,
seed 0.) The renderer's supersampling antialiases the edges and its remap
applies the camera's distortion exactly.

Board frame: OpenCV's (origin at the chessboard's outer top-left corner, x
right, y down, z into the board; the printed side faces -z).

Poses (frame ``i`` from ``numpy.random.default_rng([seed, i])``): the board
centre on the ray through a target pixel drawn in cell ``i % 12`` of a 4 x 3
grid over the image (so consecutive frames sweep the whole image, corners
included), at a depth where the board spans 35-75 % of the image width,
tilted by 20-55 degrees about a random in-plane axis (tilt is what separates
the focal length from the distance and pins the principal point) and rolled by up to
+-30 degrees; a pose is redrawn until at least 40 % of the charuco corners are
in the image and the board is seen at most 60 degrees off its normal (beyond
that, views at the image edges tilted away have sliver squares where the
corner finder is off by pixels: measured up to 2.4 px, a 0.14 px corner noise
over a whole run, before this limit).
"""

from __future__ import annotations

import math

import numpy as np

from fidtrack.vision.camera.calibration import BoardSpec
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.geometry.transforms import apply_T, inv_T

from .meshes import _CLAMP, _material

_LINEAR = 9729  # GL_LINEAR
from fidtrack.vision.errors import RenderError
from .platform import import_pyrender
from .world import Board, World

GRID = (4, 3)
MIN_TILT_DEG = 20.0
MAX_TILT_DEG = 55.0
MAX_ROLL_DEG = 30.0
SPAN = (0.35, 0.75)
MAX_VIEW_DEG = 60.0
MIN_VISIBLE = 0.4


def texels_per_square(board: BoardSpec, lo: int = 40, hi: int = 1200) -> int:
    """The smallest texture resolution (texels per square, >= ``lo``) at which the marker margin and
    every marker cell are whole texels; 200 when none up to ``hi`` is."""
    bits = int(board.cv_dictionary().markerSize) + 2
    margin = (board.square_length - board.marker_length) / 2 / board.square_length
    cell = board.marker_length / bits / board.square_length
    for p in range(lo, hi + 1):
        if abs(p * margin - round(p * margin)) < 1e-6 and abs(p * cell - round(p * cell)) < 1e-6 and p % 2 == 0:
            return p
    return 200


def board_texture(board: BoardSpec) -> tuple[np.ndarray, float]:
    """(H, W) uint8 image of the board with a white margin of half a square; and the margin, metres."""
    pps = texels_per_square(board)
    img = board.cv_board().generateImage((board.squares_x * pps, board.squares_y * pps), marginSize=0,
                                         borderBits=1)
    m = pps // 2
    img = np.pad(img, m, constant_values=255)
    return img, m / pps * board.square_length


def board_mesh(board: BoardSpec):
    """The board as one textured quad in the board frame (visible from -z)."""
    pr = import_pyrender()
    img, margin = board_texture(board)
    W, H = board.size_m
    x0, y0, x1, y1 = -margin, -margin, W + margin, H + margin
    corners = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], np.float32)
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)  # pyrender flips rows: image row 0 -> t = 1
    rgba = np.dstack([img, img, img, np.full_like(img, 255)])
    sampler = pr.Sampler(magFilter=_LINEAR, minFilter=_LINEAR, wrapS=_CLAMP, wrapT=_CLAMP)
    tex = pr.Texture(source=rgba, source_channels="RGBA", sampler=sampler)
    prim = pr.Primitive(positions=corners, normals=np.tile([0, 0, -1.0], (4, 1)).astype(np.float32),
                        texcoord_0=uv, indices=np.array([[0, 1, 2], [0, 2, 3]], np.uint32),
                        material=_material(texture=tex))
    return pr.Mesh(primitives=[prim])


def _rot(axis, angle: float) -> np.ndarray:
    import cv2

    return cv2.Rodrigues(np.asarray(axis, float) * angle)[0]


def board_pose(rng: np.random.Generator, i: int, camera: CameraModel, board: BoardSpec,
               max_tries: int = 200) -> np.ndarray:
    """``T_C_board`` (4, 4) of frame ``i`` (see the module docstring)."""
    W, H = camera.width, camera.height
    gx, gy = GRID
    cell = i % (gx * gy)
    cu, cv = cell % gx, cell // gx
    P = board.corners_3d
    centre = np.array([board.size_m[0] / 2, board.size_m[1] / 2, 0.0])
    fx = camera.K[0, 0]
    T = np.eye(4)
    for _ in range(max_tries):
        target = np.array([rng.uniform(cu * W / gx, (cu + 1) * W / gx) - 0.5,
                           rng.uniform(cv * H / gy, (cv + 1) * H / gy) - 0.5])
        span = rng.uniform(*SPAN)
        depth = fx * board.size_m[0] / (span * W)
        phi = rng.uniform(0, 2 * math.pi)
        tilt = math.radians(rng.uniform(MIN_TILT_DEG, MAX_TILT_DEG))
        roll = math.radians(rng.uniform(-MAX_ROLL_DEG, MAX_ROLL_DEG))
        R = _rot((math.cos(phi), math.sin(phi), 0.0), tilt) @ _rot((0, 0, 1.0), roll)
        ray = camera.unproject(target[None])[0]
        if not np.all(np.isfinite(ray)):
            continue
        T[:3, :3] = R
        T[:3, 3] = ray * depth - R @ centre
        P_C = apply_T(T, P)
        if np.any(P_C[:, 2] < 0.05):
            continue
        c_C = T[:3, :3] @ centre + T[:3, 3]
        if R[:, 2] @ c_C / np.linalg.norm(c_C) < math.cos(math.radians(MAX_VIEW_DEG)):
            continue  # seen too obliquely: squares become slivers and the corner finder fails
        uv = camera.project(P_C)
        if camera.in_image(uv, margin=4.0).mean() >= MIN_VISIBLE:
            return T.copy()
    raise RenderError(f"no board pose with {MIN_VISIBLE:.0%} of the corners in view after {max_tries} tries; "
                      "is the board far larger than the field of view?")


def calibration_world(i: int, seed: int, camera: CameraModel, board: BoardSpec) -> World:
    """Frame ``i`` of the calibration scene set: the board only (no ground), follower at the origin."""
    rng = np.random.default_rng([seed, i])
    T_C_board = board_pose(rng, i, camera, board)
    T_W_board = camera.T_B_C @ T_C_board
    return World(boards=(Board(T_W_board=T_W_board, spec=board),), ground=False, background=(0.45, 0.47, 0.5),
                 name=f"calibration_{i:06d}")


def board_truth(world: World, camera: CameraModel) -> list[dict]:
    """Per board: ``T_cam_board`` and every charuco corner projected through the true camera
    (``ids``, ``corners`` (N, 2) OpenCV pixels, ``in_image``)."""
    T_C_W = inv_T(world.T_W_follower @ camera.T_B_C)
    out = []
    for bd in world.boards:
        T_C_board = T_C_W @ bd.T_W_board
        uv = camera.project(apply_T(T_C_board, bd.spec.corners_3d))
        inside = camera.in_image(uv)
        out.append({"board": bd.spec.to_dict(), "T_cam_board": np.round(T_C_board, 12).tolist(),
                    "ids": list(range(len(uv))), "corners": np.round(uv, 6).tolist(),
                    "in_image": inside.tolist()})
    return out


def floor_world(board: BoardSpec, T_B_board: np.ndarray, name: str = "board_on_floor") -> World:
    """The board lying on the ground before the follower (at the world origin, so W = B), with the ground:
    the scene of ``fidtrack calibrate mount``. ``T_B_board`` as from
    :func:`fidtrack.vision.camera.calibration.board_on_floor` (lift it a few mm above the ground: the board's thickness)."""
    return World(boards=(Board(T_W_board=np.asarray(T_B_board, float), spec=board),), name=name)
