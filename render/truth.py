"""Ground truth of a synthetic frame.

For every robot: ``T_cam_robot``, the planar ``(e12, alpha12, theta12)`` seen
from the follower, and every populated face with its projected code corners
(TL, TR, BR, BL, OpenCV pixels) and visibility. A face is ``visible`` when it
faces the camera at a view angle (between its outward normal and the ray to
the camera) of at most :data:`MAX_VIEW_ANGLE_DEG`, its four corners are
inside the image, and none of a grid of points over its code is hidden in the
depth buffer (occlusion-aware). Beyond that angle a code is foreshortened to
under 40 % of its width: physically in sight, not legible (DESIGN: "a follower
behind the leader sees 1 to 3 faces"). ``facing``, ``view_angle_deg``,
``visible_fraction`` and ``in_image`` keep the raw facts; ``span_px`` is the
shortest projected side of the code.
"""

from __future__ import annotations

import numpy as np

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.geometry.transforms import apply_T, inv_T, planar_from_T

from .world import World

#: faces seen more obliquely than this are not counted as visible (cos 65 deg = 0.42)
MAX_VIEW_ANGLE_DEG = 65.0
_GRID = np.linspace(-0.48, 0.48, 7)  # sample points over the code square, fraction of its side


def _depth_visibility(pts_C: np.ndarray, depth: np.ndarray, depth_cam: CameraModel) -> np.ndarray:
    """Per point: unoccluded in the depth buffer (depth rendered with the pinhole ``depth_cam``)."""
    uv = depth_cam.project(pts_C)
    ok = depth_cam.in_image(uv)
    out = np.zeros(len(pts_C), bool)
    if not ok.any():
        return out
    iu = np.clip(np.rint(uv[ok, 0]).astype(int), 0, depth.shape[1] - 1)
    iv = np.clip(np.rint(uv[ok, 1]).astype(int), 0, depth.shape[0] - 1)
    z_buf = depth[iv, iu]
    z = pts_C[ok, 2]
    out[ok] = (z_buf > 0) & (np.abs(z_buf - z) <= 2e-3 + 2e-3 * z)
    return out


def _square_samples(corners: np.ndarray) -> np.ndarray:
    """Grid points inside a 3D quad given as TL, TR, BR, BL."""
    c = corners.mean(0)
    ex = (corners[1] - corners[0] + corners[2] - corners[3]) / 2
    ey = (corners[3] - corners[0] + corners[2] - corners[1]) / 2
    a, b = np.meshgrid(_GRID, _GRID)
    return c + a.reshape(-1, 1) * ex + b.reshape(-1, 1) * ey


def _marker_truth(corners_C: np.ndarray, normal_C: np.ndarray, camera: CameraModel, depth, depth_cam) -> dict:
    uv = camera.project(corners_C)
    centre = corners_C.mean(0)
    cosang = float(-normal_C @ centre / np.linalg.norm(centre))
    facing = cosang > 1e-6
    inside = bool(np.all(camera.in_image(uv))) and bool(np.all(corners_C[:, 2] > 0))
    frac = 0.0
    if facing and depth is not None and np.all(corners_C[:, 2] > 0):
        frac = float(_depth_visibility(_square_samples(corners_C), depth, depth_cam).mean())
    sides = np.linalg.norm(uv - np.roll(uv, -1, axis=0), axis=1)
    angle = float(np.degrees(np.arccos(np.clip(cosang, -1, 1))))
    return {
        "corners": np.round(uv, 4).tolist() if np.all(np.isfinite(uv)) else None,
        "visible": bool(facing and angle <= MAX_VIEW_ANGLE_DEG and inside and frac == 1.0),
        "visible_fraction": round(frac, 4),
        "in_image": inside,
        "facing": bool(facing),
        "view_angle_deg": round(angle, 3),
        "span_px": round(float(np.min(sides)), 3) if np.all(np.isfinite(sides)) else 0.0,
    }


def frame_truth(world: World, camera: CameraModel, depth: np.ndarray | None = None,
                depth_cam: CameraModel | None = None) -> dict:
    """Ground-truth record of one frame (the fields of DESIGN.md's detection lines)."""
    T_W_C = world.T_W_follower @ camera.T_B_C
    T_C_W = inv_T(T_W_C)
    depth_cam = depth_cam or camera
    robots, markers = [], []
    for rb in world.robots:
        T_C_B = T_C_W @ rb.T_W_B
        T_B2_B1 = inv_T(world.T_W_follower) @ rb.T_W_B
        e12, a12, t12 = planar_from_T(T_B2_B1)
        faces_vis = []
        for f in range(rb.spec.faces_per_robot):
            corners_C = apply_T(T_C_B, rb.spec.code_corners(f))
            n_C = T_C_B[:3, :3] @ rb.spec.face_normal(f)
            rec = _marker_truth(corners_C, n_C, camera, depth, depth_cam)
            mid = rb.spec.marker_id(rb.robot_id, f)
            markers.append({"marker_id": mid, "robot_id": rb.robot_id, "face_index": f, **rec})
            if rec["visible"]:
                faces_vis.append(f)
        robots.append({
            "robot_id": rb.robot_id,
            "T_cam_robot": np.round(T_C_B, 9).tolist(),
            "planar": {"e12": round(e12, 9), "alpha12": round(a12, 9), "theta12": round(t12, 9)},
            "faces": faces_vis,
        })
    for lm in world.loose_markers:
        T_C_M = T_C_W @ lm.T_W_M
        s = lm.code_size / 2
        sq = np.array([[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0]])
        rec = _marker_truth(apply_T(T_C_M, sq), T_C_M[:3, :3] @ np.array([0, 0, -1.0]), camera, depth, depth_cam)
        markers.append({"marker_id": lm.marker_id, "robot_id": None, "face_index": None, "unknown": True,
                        "T_cam_marker": np.round(T_C_M, 9).tolist(), **rec})
    out = {"robots": robots, "markers": markers}
    if world.boards:
        from .calibration import board_truth

        out["boards"] = board_truth(world, camera)
    return out
