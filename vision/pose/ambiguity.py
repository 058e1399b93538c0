"""The planar ambiguity of one face: which of its two IPPE candidates is the robot's pose.

Four corners of one planar face admit two poses of near-equal reprojection error (the face tilted
towards or away from the camera). :func:`choose_planar_candidate` decides, in this order: reprojection
error when one candidate is clearly worse (RMS ratio > 3); agreement with the other faces (a candidate
under which another populated face would face the camera squarely, in the image, although no such face
was decoded is dropped: :func:`unseen_faces`); the ground-plane prior (with the camera mount known the
true candidate stands upright: its tilt from the follower's up axis is the smaller); the previous frame's
pose when both tilts are within ``upright_deg``. The result is marked ambiguous when neither reprojection
nor the prior separated them clearly (docs/methods.md, "Planar ambiguity").
"""

from __future__ import annotations

import math

import numpy as np

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.detect.ippe import planar_pose_candidates
from fidtrack.vision.geometry.so3 import rotation_angle
from fidtrack.vision.geometry.transforms import apply_T
from fidtrack.vision.pose.measurement import tilt_of


def unseen_faces(T_C_B1: np.ndarray, spec, camera: CameraModel, seen: set, max_angle_deg: float = 50.0) -> int:
    """How many populated faces not in ``seen`` would face the camera squarely, in the image, under this pose."""
    n = 0
    for f in range(spec.faces_per_robot):
        if f in seen:
            continue
        c = apply_T(T_C_B1, spec.code_corners(f))
        centre = c.mean(0)
        normal = T_C_B1[:3, :3] @ spec.face_normal(f)
        cosang = -normal @ centre / np.linalg.norm(centre)
        if cosang > math.cos(math.radians(max_angle_deg)) and np.all(c[:, 2] > 0):
            if np.all(camera.in_image(camera.project(c))):
                n += 1
    return n


def choose_planar_candidate(cands, T_B2_C, T_prev=None, upright_deg: float = 15.0, unseen=None):
    """(best, other, ambiguous) among two single-face candidates (list of PoseCandidate).

    ``unseen(T)`` (optional) counts faces a candidate predicts in plain view that were not decoded.
    """
    if len(cands) == 1:
        return cands[0], None, True
    a, b = sorted(cands, key=lambda c: c.rms_px)
    if b.rms_px > 3 * max(a.rms_px, 1e-3):
        return a, b, False
    if unseen is not None:
        ua, ub = unseen(a.T_cam_obj), unseen(b.T_cam_obj)
        if ua != ub:
            return (a, b, False) if ua < ub else (b, a, False)
    ta, tb = tilt_of(a.T_cam_obj, T_B2_C), tilt_of(b.T_cam_obj, T_B2_C)
    lim = math.radians(upright_deg)
    if min(ta, tb) < lim <= max(ta, tb):
        return (a, b, False) if ta < tb else (b, a, False)
    if T_prev is not None:
        da = rotation_angle(a.T_cam_obj[:3, :3], T_prev[:3, :3])
        db = rotation_angle(b.T_cam_obj[:3, :3], T_prev[:3, :3])
        return (a, b, False) if da <= db else (b, a, False)
    return (a, b, True) if ta <= tb else (b, a, True)


def start_from_faces(obs, camera: CameraModel, T_B2_C) -> np.ndarray:
    """Lowe's start for several faces: the upright IPPE candidate of the largest face."""
    spec = obs.spec
    big = max(obs.faces, key=lambda f: float(np.ptp(f.corners, axis=0).prod()))
    cands = planar_pose_candidates(spec.code_corners(big.face_index), big.corners, camera)
    return choose_planar_candidate(cands, T_B2_C)[0].T_cam_obj
