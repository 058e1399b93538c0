"""Camera calibration from a ChArUco board: board spec, detection, view selection, coverage, solve.

Everything here works on numpy arrays and returns frozen dataclasses; it
reads the small board YAML but writes nothing (the app layer writes files,
draws plots and shows progress).

Board frame (OpenCV's ``CharucoBoard``): origin at the outer top-left corner
of the printed chessboard, x to the right along the squares, y down, z into
the board (metres). Charuco corner ``i`` is the inner chessboard corner
``(col, row) = (i % (sx - 1) + 1, i // (sx - 1) + 1)`` at
``(col * square, row * square, 0)``.

Coverage (the refusal rule): the image is split into a 3 x 3 grid of regions
named :data:`REGION_NAMES`; a region is covered when at least
``min_views_per_region`` kept views put at least ``min_corners_in_region``
detected corners in it. Distortion is worst at the image edges, so a
calibration whose views leave a region empty extrapolates there and is
refused (:class:`~fidtrack.vision.errors.CalibrationViewsError`, exit 2) with the
regions named.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fidtrack.vision.camera.model import CameraModel, default_mount
from fidtrack.vision.errors import CalibrationError, CalibrationViewsError
from fidtrack.vision.geometry.transforms import T_from_rvec_tvec

#: the 3 x 3 image regions, row-major from the top-left
REGION_NAMES = ("top-left", "top", "top-right", "left", "centre", "right", "bottom-left", "bottom", "bottom-right")
MODELS = ("pinhole", "rational", "fisheye")
#: distortion coefficient names per model, in OpenCV's order
DIST_NAMES = {
    "pinhole": ("k1", "k2", "p1", "p2", "k3"),
    "rational": ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
    "fisheye": ("k1", "k2", "k3", "k4"),
}
BOARD_KEYS = ("type", "squares_x", "squares_y", "square_length", "marker_length", "dictionary", "legacy_pattern")


# ---------------------------------------------------------------- the board
@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board.

    Parameters
    ----------
    squares_x, squares_y : int
        Chessboard squares across and down (>= 3 and >= 2).
    square_length : float
        Side of one chessboard square, metres.
    marker_length : float
        Side of the ArUco marker inside each white square, metres (< square_length).
    dictionary : str
        OpenCV predefined ArUco dictionary name, e.g. ``"DICT_5X5_100"``.
    legacy_pattern : bool
        OpenCV's pre-4.6 layout for boards with an even number of rows.
    """

    squares_x: int = 7
    squares_y: int = 5
    square_length: float = 0.035
    marker_length: float = 0.028
    dictionary: str = "DICT_5X5_100"
    legacy_pattern: bool = False

    def __post_init__(self):
        import cv2

        for k, lo in (("squares_x", 3), ("squares_y", 2)):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise CalibrationError(f"board {k} must be an integer >= {lo}, got {v!r}")
        if self.squares_x < 3 and self.squares_y < 3:
            raise CalibrationError("a ChArUco board needs at least 3 squares on one side")
        for k in ("square_length", "marker_length"):
            v = getattr(self, k)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise CalibrationError(f"board {k} must be a positive length in metres, got {v!r}")
        if not self.marker_length < self.square_length:
            raise CalibrationError(f"marker_length {self.marker_length} m must be smaller than square_length "
                                   f"{self.square_length} m")
        if not hasattr(cv2.aruco, str(self.dictionary)) or not str(self.dictionary).startswith("DICT_"):
            known = [n for n in dir(cv2.aruco) if n.startswith("DICT_")]
            raise CalibrationError(f"unknown ArUco dictionary {self.dictionary!r}; known: {', '.join(known)}")
        n_markers = (self.squares_x * self.squares_y) // 2
        dict_size = int(self.cv_dictionary().bytesList.shape[0])
        if n_markers > dict_size:
            raise CalibrationError(f"a {self.squares_x}x{self.squares_y} board needs {n_markers} markers; "
                                   f"{self.dictionary} has {dict_size}: choose a larger dictionary")
        object.__setattr__(self, "square_length", float(self.square_length))
        object.__setattr__(self, "marker_length", float(self.marker_length))
        object.__setattr__(self, "squares_x", int(self.squares_x))
        object.__setattr__(self, "squares_y", int(self.squares_y))

    def cv_dictionary(self):
        import cv2

        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))

    def cv_board(self):
        """The ``cv2.aruco.CharucoBoard``."""
        import cv2

        b = cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_length, self.marker_length,
                                   self.cv_dictionary())
        b.setLegacyPattern(bool(self.legacy_pattern))
        return b

    @property
    def size_m(self) -> tuple[float, float]:
        """Printed chessboard width and height, metres."""
        return self.squares_x * self.square_length, self.squares_y * self.square_length

    @property
    def n_corners(self) -> int:
        return (self.squares_x - 1) * (self.squares_y - 1)

    @property
    def corners_3d(self) -> np.ndarray:
        """(N, 3) charuco corner positions in the board frame, metres, indexed by corner id."""
        return np.asarray(self.cv_board().getChessboardCorners(), float).reshape(-1, 3)

    def to_dict(self) -> dict:
        return {"type": "charuco", "squares_x": self.squares_x, "squares_y": self.squares_y,
                "square_length": self.square_length, "marker_length": self.marker_length,
                "dictionary": self.dictionary, "legacy_pattern": bool(self.legacy_pattern)}

    def to_yaml(self) -> str:
        """The board file's text (see :func:`load_board`)."""
        import yaml

        head = ("# fidtrack ChArUco calibration board (lengths in metres). If the printed square is not\n"
                f"# {self.square_length * 1000:.1f} mm, put the measured side in square_length (and scale"
                " marker_length alike).\n")
        return head + yaml.safe_dump(self.to_dict(), sort_keys=False)


def parse_squares(text: str) -> tuple[int, int]:
    """``"7x5"`` -> ``(7, 5)``."""
    try:
        a, b = str(text).lower().split("x")
        return int(a), int(b)
    except ValueError:
        raise CalibrationError(f"--squares must look like 7x5 (across x down), got {text!r}") from None


def board_from_dict(d, where: str = "board") -> BoardSpec:
    """A :class:`BoardSpec` from the board file's mapping; unknown keys are an error naming them."""
    if not isinstance(d, dict):
        raise CalibrationError(f"{where}: a board file must be a mapping of {', '.join(BOARD_KEYS)}")
    from fidtrack.vision.config import check_keys

    check_keys(d, BOARD_KEYS, where, CalibrationError)
    if d.get("type", "charuco") != "charuco":
        raise CalibrationError(f"{where}: board type {d.get('type')!r} is not supported (charuco)")
    kw = {k: d[k] for k in BOARD_KEYS[1:] if k in d}
    try:
        return BoardSpec(**kw)
    except CalibrationError as e:
        raise CalibrationError(f"{where}: {e}") from None


def load_board(path: str | Path) -> BoardSpec:
    """Read a board YAML (written by ``fidtrack calibrate board``)."""
    from fidtrack.vision.config import read_mapping

    path = Path(path)
    d = read_mapping(path, "board file", CalibrationError,
                     hint="; write one with `fidtrack calibrate board --out board.pdf`")
    return board_from_dict(d, str(path))


# ---------------------------------------------------------------- detection
@dataclass(frozen=True, eq=False)
class BoardView:
    """The board found in one image.

    Attributes
    ----------
    ids : (N,) int array
        Charuco corner ids.
    corners : (N, 2) float array
        Detected corners, OpenCV pixels (centre of the top-left pixel at (0, 0)).
    object_points : (N, 3) float array
        The same corners in the board frame, metres.
    name : str
        Image name.
    """

    ids: np.ndarray
    corners: np.ndarray
    object_points: np.ndarray
    name: str = ""


def detect_board(gray: np.ndarray, board: BoardSpec, name: str = "", min_corners: int = 6,
                 detector=None) -> BoardView | None:
    """Detect the ChArUco board in one grey image (``cv2.aruco.CharucoDetector``, sub-pixel corners).

    Parameters
    ----------
    gray : (H, W) uint8 array (a colour (H, W, 3) BGR image is converted)
    board : BoardSpec
    min_corners : int
        Views with fewer corners, or with all corners on one line, give None.
    detector : cv2.aruco.CharucoDetector, optional
        Reuse one across images (built from ``board`` when omitted).

    Returns
    -------
    BoardView or None
    """
    import cv2

    g = np.asarray(gray)
    if g.ndim == 3:
        g = cv2.cvtColor(g, cv2.COLOR_BGR2GRAY)
    if g.dtype != np.uint8:
        raise CalibrationError(f"{name or 'image'}: calibration images must be 8-bit, got {g.dtype}")
    cvb = board.cv_board()
    det = detector if detector is not None else make_detector(board)
    cc, ci, _, _ = det.detectBoard(g)
    if ci is None or len(ci) < min_corners:
        return None
    ids = ci.reshape(-1).astype(int)
    if cvb.checkCharucoCornersCollinear(ci):
        return None
    obj = board.corners_3d[ids]
    return BoardView(ids=ids, corners=cc.reshape(-1, 2).astype(float), object_points=obj, name=name)


def make_detector(board: BoardSpec):
    """A ``cv2.aruco.CharucoDetector`` for ``board`` (sub-pixel corner refinement of the markers on)."""
    import cv2

    dp = cv2.aruco.DetectorParameters()
    dp.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.CharucoDetector(board.cv_board(), cv2.aruco.CharucoParameters(), dp)


# ---------------------------------------------------------------- coverage and view selection
def region_of(uv: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(N,) region index 0..8 (:data:`REGION_NAMES`) of (N, 2) pixels in a ``size = (W, H)`` image."""
    W, H = size
    uv = np.asarray(uv, float).reshape(-1, 2)
    col = np.clip(np.floor((uv[:, 0] + 0.5) * 3 / W), 0, 2).astype(int)
    row = np.clip(np.floor((uv[:, 1] + 0.5) * 3 / H), 0, 2).astype(int)
    return row * 3 + col


def region_view_counts(views, size, min_corners_in_region: int = 4) -> np.ndarray:
    """(9,) number of views with at least ``min_corners_in_region`` corners in each region."""
    counts = np.zeros(9, int)
    for v in views:
        n = np.bincount(region_of(v.corners, size), minlength=9)
        counts += n >= min_corners_in_region
    return counts


def select_views(views, size, grid: tuple[int, int] = (8, 6), per_cell: int = 4, max_views: int = 80) -> list[int]:
    """Indices of the views that add coverage, greedily in input order.

    The image is split into ``grid = (cols, rows)`` cells; a view is kept when
    some cell it puts a corner in has been hit by fewer than ``per_cell`` kept
    views, or when its board tilt (the homography's departure from a
    similarity) is beyond the tilts kept so far, until ``max_views``.
    A sequence of near-identical video frames thus keeps only a few.

    Returns
    -------
    list of int
        Indices into ``views``, increasing.
    """
    W, H = size
    gx, gy = grid
    hits = np.zeros(gx * gy, int)
    kept: list[int] = []
    tilts: list[float] = []
    for i, v in enumerate(views):
        if len(kept) >= max_views:
            break
        cx = np.clip(((v.corners[:, 0] + 0.5) * gx / W).astype(int), 0, gx - 1)
        cy = np.clip(((v.corners[:, 1] + 0.5) * gy / H).astype(int), 0, gy - 1)
        cells = np.unique(cy * gx + cx)
        tilt = _tilt(v)
        new_tilt = not tilts or min(abs(tilt - t) for t in tilts) > 0.08
        if np.any(hits[cells] < per_cell) or new_tilt:
            kept.append(i)
            hits[cells] += 1
            tilts.append(tilt)
    return kept


def _tilt(v: BoardView) -> float:
    """The board's perspective in the view (dimensionless): the homography's projective row times the
    observed board extent; 0 for a board parallel to the image plane."""
    import cv2

    if len(v.ids) < 4:
        return 0.0
    Hm, _ = cv2.findHomography(v.object_points[:, :2], v.corners, 0)
    if Hm is None or Hm[2, 2] == 0:
        return 0.0
    extent = float(np.ptp(v.object_points[:, :2], axis=0).max())
    return float(np.linalg.norm(Hm[2, :2] / Hm[2, 2]) * extent)


def parse_regions(text: str) -> tuple[str, ...]:
    """``"top-left,top"`` -> ``("top-left", "top")``; a name not in :data:`REGION_NAMES` is refused by name.

    Raises
    ------
    CalibrationError : an unknown region name (the known ones listed).
    """
    names = tuple(r.strip() for r in str(text).split(",") if r.strip())
    bad = [r for r in names if r not in REGION_NAMES]
    if bad:
        raise CalibrationError(f"unknown image region(s) {', '.join(map(repr, bad))}; the regions are "
                               f"{', '.join(REGION_NAMES)}")
    return names


def check_coverage(views, size, min_views: int = 10, min_views_per_region: int = 2,
                   min_corners_in_region: int = 4, allow_uncovered=()) -> None:
    """Refuse too few or too poorly spread views.

    Parameters
    ----------
    views : list of board views.
    size : (width, height) of the images, pixels.
    min_views : int, the fewest distinct views accepted.
    min_views_per_region : int, the fewest views each of the 3 x 3 regions needs.
    min_corners_in_region : int, the fewest board corners a view needs in a region to count for it.
    allow_uncovered : region names (:data:`REGION_NAMES`) accepted without views (a camera that cannot see
        them, e.g. its own body in the bottom of the image).

    Raises
    ------
    CalibrationViewsError
        Some of the 3 x 3 regions (other than ``allow_uncovered``) covered by fewer than
        ``min_views_per_region`` views (the message names them, with their counts, the views in all and the
        minimum; checked first), or fewer than ``min_views`` views.
    """
    n = len(views)
    counts = region_view_counts(views, size, min_corners_in_region)
    missing = [REGION_NAMES[r] for r in range(9) if counts[r] < min_views_per_region
               and REGION_NAMES[r] not in allow_uncovered]
    if n and missing:
        have = ", ".join(f"{REGION_NAMES[r]} {counts[r]}" for r in range(9) if REGION_NAMES[r] in missing)
        raise CalibrationViewsError(
            f"the views leave the {', '.join(missing)} of the image uncovered: each of the 3 x 3 regions needs "
            f"{min_views_per_region} views with {min_corners_in_region} board corners in it, and those have "
            f"{have}; {n} distinct view(s) of the board in all ({min_views} needed); take more photos with the "
            f"board in those parts of the image, or, for a camera that cannot see them, give --allow-uncovered "
            f"{','.join(missing)}")
    if n < min_views:
        raise CalibrationViewsError(f"only {n} distinct view(s) of the board (need >= {min_views}; near-repeats "
                                    "are dropped); take ~30 photos with the board over the whole image, tilted "
                                    "up to ~45 degrees")


# ---------------------------------------------------------------- calibration
@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """What :func:`calibrate` found.

    Attributes
    ----------
    model : str
        ``"pinhole"`` (k1 k2 p1 p2 k3), ``"rational"`` (+ k4 k5 k6) or ``"fisheye"`` (equidistant k1..k4).
    K : (3, 3) array
        Intrinsic matrix, pixels.
    dist : (n,) array
        Distortion coefficients, named by ``dist_names``.
    width, height : int
        Image size, pixels.
    rms : float
        RMS reprojection error over all corners (2-D distance), pixels.
    std : dict
        Standard deviation of each estimated parameter (``fx fy cx cy`` in
        pixels, distortion unitless); empty for fisheye (OpenCV gives none).
    per_view_rms : (V,) array
        RMS reprojection error of each used view, pixels.
    T_C_board : (V, 4, 4) array
        Board pose in the camera frame per used view (board -> camera, metres).
    residuals : list of (N_v, 2) arrays
        Detected minus reprojected corners per view, pixels.
    views : list of BoardView
        The views used, in order.
    """

    model: str
    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int
    rms: float
    std: dict
    per_view_rms: np.ndarray
    T_C_board: np.ndarray
    residuals: list
    views: list
    dist_names: tuple = field(default=())

    def camera(self, name: str = "camera", T_B_C=None) -> CameraModel:
        """The :class:`CameraModel` (not for fisheye, which the camera model does not represent)."""
        if self.model == "fisheye":
            raise CalibrationError("fidtrack's camera model has no fisheye (equidistant) distortion; "
                                   "calibrate with --model rational to use the camera in fidtrack")
        return CameraModel(K=self.K, width=self.width, height=self.height, dist=self.dist,
                           T_B_C=default_mount() if T_B_C is None else T_B_C, name=name)

    def summary(self) -> dict:
        """Plain numbers: intrinsics, distortion, RMS and standard deviations."""
        K = self.K
        return {"model": self.model, "width": self.width, "height": self.height, "views": len(self.views),
                "corners": int(sum(len(v.ids) for v in self.views)), "rms_px": float(self.rms),
                "fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2]),
                "dist": dict(zip(self.dist_names, map(float, self.dist))),
                "std": {k: float(v) for k, v in self.std.items()}}


_STD_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")


def calibrate(views, size, model: str = "pinhole", check: bool = True, **coverage) -> CalibrationResult:
    """Calibrate a camera from board views.

    Parameters
    ----------
    views : sequence of BoardView
    size : (W, H) ints
        Image size, pixels.
    model : ``"pinhole"`` | ``"rational"`` | ``"fisheye"``
        ``cv2.calibrateCameraExtended`` (5 or 8 coefficients) or ``cv2.fisheye.calibrate``.
    check : bool
        Run :func:`check_coverage` first (``coverage`` keywords go to it).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    CalibrationViewsError
        Too few or poorly spread views.
    CalibrationError
        Unknown model, or OpenCV's solver failed.
    """
    import cv2

    if model not in MODELS:
        raise CalibrationError(f"unknown camera model {model!r}; use one of {', '.join(MODELS)}")
    views = list(views)
    W, H = int(size[0]), int(size[1])
    if check:
        check_coverage(views, (W, H), **coverage)
    obj = [v.object_points.astype(np.float32).reshape(-1, 1, 3) for v in views]
    img = [v.corners.astype(np.float32).reshape(-1, 1, 2) for v in views]
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    std: dict = {}
    try:
        if model == "fisheye":
            flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
            K0 = np.array([[W / 2, 0, (W - 1) / 2], [0, W / 2, (H - 1) / 2], [0, 0, 1.0]])
            _, K, D, rvecs, tvecs = cv2.fisheye.calibrate(obj, img, (W, H), K0, np.zeros((4, 1)), flags=flags,
                                                            criteria=crit)
            dist = np.asarray(D, float).reshape(-1)
        else:
            flags = cv2.CALIB_RATIONAL_MODEL if model == "rational" else 0
            _, K, D, rvecs, tvecs, std_in, _, _ = cv2.calibrateCameraExtended(
                obj, img, (W, H), None, None, flags=flags, criteria=crit)
            n = 8 if model == "rational" else 5
            dist = np.asarray(D, float).reshape(-1)[:n]
            s = np.asarray(std_in, float).reshape(-1)
            std = {name: float(s[i]) for i, name in enumerate(_STD_NAMES[:4 + n])}
    except cv2.error as e:
        raise CalibrationError(f"OpenCV's calibration failed ({str(e).strip().splitlines()[-1]}); "
                               "check that --board matches the printed board") from None
    K = np.asarray(K, float)
    Ts, residuals, per_view = [], [], []
    for v, o, rv, tv in zip(views, obj, rvecs, tvecs):
        if model == "fisheye":
            proj, _ = cv2.fisheye.projectPoints(o, rv, tv, K, dist.reshape(4, 1))
        else:
            proj, _ = cv2.projectPoints(o, rv, tv, K, dist)
        r = v.corners - proj.reshape(-1, 2)
        residuals.append(r)
        per_view.append(math.sqrt(float(np.mean(np.sum(r * r, axis=1)))))
        Ts.append(T_from_rvec_tvec(rv, tv))
    allr = np.vstack(residuals)
    rms_all = math.sqrt(float(np.mean(np.sum(allr * allr, axis=1))))
    return CalibrationResult(model=model, K=K, dist=dist, width=W, height=H, rms=rms_all, std=std,
                             per_view_rms=np.asarray(per_view), T_C_board=np.asarray(Ts), residuals=residuals,
                             views=views, dist_names=DIST_NAMES[model])


# ---------------------------------------------------------------- the mount from one photo
def board_on_floor(x: float, y: float, yaw: float, height: float = 0.0) -> np.ndarray:
    """``T_B_board`` (4, 4) of a board lying printed side up on the ground in front of the robot.

    Parameters
    ----------
    x, y : float
        Position of the board's origin (the outer corner of the chessboard where its x and y edges meet:
        the top-left corner as the board is printed and read) in the robot frame B (x forward, y left), m.
    yaw : float
        Angle of the board's x axis (along its first row of squares, left to right as read) from B's
        forward axis, counter-clockwise seen from above, radians. A board lying "upright" for the
        camera (its top edge away from the robot, read left to right) has ``yaw = -pi/2``.
    height : float
        Height of the printed surface above the ground (the board's thickness), m.

    The board's z axis points into the board, so lying face up it points down (-z of B); its y axis
    completes the frame: ``y_board = z_board x x_board = (sin yaw, -cos yaw, 0)``.
    """
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:3, 0] = (c, s, 0.0)
    T[:3, 1] = (s, -c, 0.0)
    T[:3, 2] = (0.0, 0.0, -1.0)
    T[:3, 3] = (x, y, height)
    return T


@dataclass(frozen=True, eq=False)
class MountResult:
    """The camera mount from one photo of a board at a known place.

    Attributes
    ----------
    T_B_C : (4, 4) array
        Camera to robot body frame, metres.
    T_C_board : (4, 4) array
        The board's pose in the camera frame.
    rms_px : float
        RMS reprojection error of the board corners, pixels.
    corners : int
        Charuco corners used.
    """

    T_B_C: np.ndarray
    T_C_board: np.ndarray
    rms_px: float
    corners: int

    def angles_deg(self) -> dict:
        """The mount's rotation against a camera looking straight forward (:func:`default_mount`), as
        ``yaw`` (about B's z: to the left positive), ``pitch`` (about B's y: down positive) and ``roll``
        (about B's x: the camera's left side up positive), degrees, with
        ``R_B_C = Rz(yaw) Ry(pitch) Rx(roll) R_forward`` (docs/calibration.md, step 5)."""
        R = self.T_B_C[:3, :3] @ default_mount()[:3, :3].T
        pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
        yaw = math.atan2(R[1, 0], R[0, 0])
        roll = math.atan2(R[2, 1], R[2, 2])
        return {"yaw": math.degrees(yaw), "pitch": math.degrees(pitch), "roll": math.degrees(roll)}


def solve_mount(view: BoardView, camera: CameraModel, T_B_board: np.ndarray) -> MountResult:
    """``T_B_C = T_B_board @ inv(T_C_board)``, with the board's pose from its detected corners.

    The corners are undistorted to normalised coordinates through the camera model (distortion and skew),
    the pose solved by IPPE for a planar target (Collins and Bartoli, 2014) and refined by
    Levenberg-Marquardt on the normalised reprojection error (``cv2.solvePnPRefineLM``).

    Raises
    ------
    CalibrationError
        Fewer than 6 corners, or no pose.
    """
    import cv2

    from fidtrack.vision.geometry.transforms import apply_T, inv_T

    if len(view.ids) < 6:
        raise CalibrationError(f"{view.name or 'the photo'}: only {len(view.ids)} board corners found; "
                               "the mount needs at least 6 (the whole board in view, sharp, well lit)")
    obj = np.asarray(view.object_points, float).reshape(-1, 1, 3)
    xy = camera.pixels_to_normalised(view.corners).reshape(-1, 1, 2)
    I3 = np.eye(3)
    ok, rvec, tvec = cv2.solvePnP(obj, xy, I3, None, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise CalibrationError(f"{view.name or 'the photo'}: no board pose from {len(view.ids)} corners")
    rvec, tvec = cv2.solvePnPRefineLM(obj, xy, I3, None, rvec, tvec)
    T_C_board = T_from_rvec_tvec(rvec, tvec)
    uv = camera.project(apply_T(T_C_board, view.object_points))
    rms = float(np.sqrt(np.mean(np.sum((uv - view.corners) ** 2, axis=1))))
    T_B_C = np.asarray(T_B_board, float) @ inv_T(T_C_board)
    return MountResult(T_B_C=T_B_C, T_C_board=T_C_board, rms_px=rms, corners=len(view.ids))
