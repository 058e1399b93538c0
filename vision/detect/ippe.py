"""Single-face IPPE pose candidates: both closed-form poses of one planar face, with their reprojection errors
(used by the grouping; the refined pose of one marker alone is :mod:`fidtrack.vision.pose.marker`).

A square seen alone has two poses of near-equal error (tilted towards or
away from the camera); both are returned, best first, as AprilTag 3 does.
Corners are undistorted through the camera model (skew included) and solved
on normalised coordinates, so skew and distortion are handled once.

Marker frame of :func:`marker_object_points` (and of :func:`fidtrack.vision.pose.marker.marker_pose`,
``T_cam_marker``): OpenCV's ArUco
convention, origin at the code's centre, x to the right, y up, z out of the
code towards the viewer; corners TL, TR, BR, BL at (-s/2, s/2), (s/2, s/2),
(s/2, -s/2), (-s/2, -s/2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.errors import GeometryError
from fidtrack.vision.geometry.transforms import T_from_rvec_tvec, apply_T


@dataclass(frozen=True, eq=False)
class PoseCandidate:
    """``T_cam_obj`` and its reprojection RMS in pixels."""

    T_cam_obj: np.ndarray
    rms_px: float


def planar_pose_candidates(object_pts, corners_px, camera: CameraModel, square: bool = False,
                           rms: bool = True) -> list[PoseCandidate]:
    """Both IPPE poses of coplanar ``object_pts`` (N, 3) seen at ``corners_px`` (N, 2), best first.

    ``square=True`` uses IPPE_SQUARE, which needs the 4 corners in the marker
    frame order above. ``rms=False``: the reprojection errors are not computed (``rms_px`` NaN, the
    candidates in IPPE's order), for a caller that uses every candidate alike.
    """
    import cv2

    obj = np.asarray(object_pts, np.float64).reshape(-1, 3)
    img = np.asarray(corners_px, np.float64).reshape(-1, 2)
    if len(obj) != len(img) or len(obj) < 4:
        raise GeometryError(f"need >= 4 matching points, got {len(obj)} object and {len(img)} image points")
    if not (np.all(np.isfinite(obj)) and np.all(np.isfinite(img))):
        raise GeometryError("points must be finite")
    xy = camera.pixels_to_normalised(img)
    if not np.all(np.isfinite(xy)):
        raise GeometryError("corners cannot be undistorted (outside the lens model's range)")
    flag = cv2.SOLVEPNP_IPPE_SQUARE if square else cv2.SOLVEPNP_IPPE
    try:
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, xy.reshape(-1, 1, 2), np.eye(3), None, flags=flag)
    except cv2.error as e:
        raise GeometryError(f"planar pose failed: {str(e).strip().splitlines()[-1]}") from None
    out = []
    for rv, tv in zip(rvecs[:n], tvecs[:n]):
        T = T_from_rvec_tvec(rv, tv)
        if not rms:
            out.append(PoseCandidate(T, float("nan")))
            continue
        uv = camera.project(apply_T(T, obj))
        rms = float(np.sqrt(np.mean(np.sum((uv - img) ** 2, axis=1)))) if np.all(np.isfinite(uv)) else np.inf
        out.append(PoseCandidate(T, rms))
    if not out:
        raise GeometryError("planar pose: no solution")
    return sorted(out, key=lambda c: c.rms_px) if rms else out


def marker_object_points(size: float) -> np.ndarray:
    """The 4 corners (4, 3) of a square code of side ``size`` metres in its marker frame, TL TR BR BL."""
    s = size / 2
    return np.array([[-s, s, 0], [s, s, 0], [s, -s, 0], [-s, -s, 0]], float)
