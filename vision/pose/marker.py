"""The pose of one square marker seen alone (``detect --calib --marker-size``): both planar candidates, each
refined to the maximum-likelihood pose.

IPPE (Collins & Bartoli, IJCV 2014) solves the plane's homography in closed form; its two poses are close to,
but not at, the minimum of the reprojection error: on the seven real turntable photos of
``../shared/data/real/dt-rotation`` its heading error averages 3.18 deg, and Lowe's method started from
each candidate (the pixel reprojection error, the maximum-likelihood objective under Gaussian corner
noise) brings it to 2.27 deg, where AprilTag 3's own ``estimate_tag_pose`` (homography, then orthogonal
iteration on the object-space error) gives 2.25 deg (``python bench/bench_marker_pose.py``). The two
candidates come back best first by their refined reprojection RMS.
"""

from __future__ import annotations

import numpy as np

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.detect.ippe import PoseCandidate, marker_object_points, planar_pose_candidates
from fidtrack.vision.errors import GeometryError
from fidtrack.vision.geometry.transforms import apply_T
from fidtrack.vision.pose.lowe import lowe


def marker_pose(corners_px, camera: CameraModel, size: float, refine: bool = True) -> list[PoseCandidate]:
    """``T_cam_marker`` candidates of one square code of side ``size`` metres seen at ``corners_px`` (4, 2;
    TL, TR, BR, BL), best first; ``refine=False`` returns IPPE's closed-form poses."""
    if not (np.isfinite(size) and size > 0):
        raise GeometryError(f"marker size must be positive, got {size}")
    P = marker_object_points(size)
    cands = planar_pose_candidates(P, corners_px, camera, square=True)
    if not refine:
        return cands
    xy = camera.pixels_to_normalised(np.asarray(corners_px, float))
    out = []
    for c in cands:
        T = lowe(P, xy, c.T_cam_obj, A=camera.K[:2, :2]).T_cam_obj
        uv = camera.project(apply_T(T, P))
        out.append(PoseCandidate(T, float(np.sqrt(np.mean(np.sum((uv - corners_px) ** 2, axis=1))))))
    return sorted(out, key=lambda c: c.rms_px)
