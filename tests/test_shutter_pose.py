"""The shutter-aware pose (vision/pose/shutter.py) on corners made the way a rolling shutter sees them.

The corners come from this file's own model of the scene (each robot moved along its arc by a time step
integration of the unicycle, and each corner's row time found by iteration), not from the module under
test; the reference is the noise-free planar truth at the middle row's time.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fidtrack.markers.structure import load_structure
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.detect.detector import FaceDetection
from fidtrack.vision.detect.grouping import RobotObservation
from fidtrack.vision.geometry.transforms import apply_T, inv_T, planar_T, wrap_angle
from fidtrack.vision.pose.robot import solve_robot
from fidtrack.vision.pose.shutter import FrameMotion, RollingShutter, arc, solve_shutter_aware


def _pose_at(p, v, w, t, steps=100):
    """A unicycle pose (X, Y, yaw) after ``t`` s, by many small Euler steps (a second integration, not the arc)."""
    X, Y, yaw = p
    h = t / steps
    for _ in range(steps):
        X += v * h * math.cos(yaw + w * h / 2)
        Y += v * h * math.sin(yaw + w * h / 2)
        yaw += w * h
    return X, Y, yaw


def _observe(cam, spec, leader, follower, m: FrameMotion, ld, faces=(1, 2, 3)):
    """Each face's corners where the rolling shutter sees them, the row time found by fixed-point iteration."""
    rid = spec.robot_ids[0]
    out = []
    for f in faces:
        uv = np.zeros((4, 2))
        for c in range(4):
            t = 0.0
            for _ in range(8):
                L = _pose_at(leader, m.v1, m.w1, t)
                F = _pose_at(follower, m.v2, m.w2, t)
                T_C_B = inv_T(planar_T(*F) @ cam.T_B_C) @ planar_T(*L)
                uv[c] = cam.project(apply_T(T_C_B, spec.code_corners(f)[c:c + 1]))[0]
                t = (uv[c, 1] - (cam.height - 1) / 2) * ld
        out.append(FaceDetection(spec.marker_id(rid, f), uv, 1.0, "confidence", None, "test", rid, f))
    return RobotObservation(rid, spec, out)


def _planar_truth(leader, follower):
    T = inv_T(planar_T(*follower)) @ planar_T(*leader)
    x, y = T[0, 3], T[1, 3]
    return np.array([math.hypot(x, y), math.atan2(y, x), wrap_angle(math.atan2(T[1, 0], T[0, 0]))])


@pytest.mark.parametrize("m", [FrameMotion(w1=1.0), FrameMotion(v1=0.3, w1=0.5, v2=0.3, w2=-0.8)],
                         ids=["leader turning", "both moving"])
def test_shutter_aware_pose_recovers_the_middle_rows_truth(m):
    cam, spec = CameraModel.default(), load_structure()
    ld = 60e-6
    leader, follower = (1.0, -0.15, 0.2), (0.0, 0.0, 0.0)
    obs = _observe(cam, spec, leader, follower, m, ld)
    rs = RollingShutter(ld, cam.height)
    plain = solve_robot(obs, cam, "lowe", sigma_px=0.1)
    aware = solve_shutter_aware(plain, obs, cam, rs, m, sigma_px=0.1)
    z = _planar_truth(leader, follower)
    e_plain = np.abs(plain.planar - z)
    e_aware = np.abs(aware.planar - z)
    # noise-free: the shutter-aware pose is right to 1e-15 (the leader's motion alone is exact) and 6e-7
    # (the follower's motion moved onto the model with the estimate, second order); the frame-time pose is
    # off by the rows' spread of times (measured largest errors 2.5e-4 and 4.1e-3)
    assert e_aware.max() < 2e-6
    assert e_plain.max() > 100 * e_aware.max()


def test_no_motion_gives_the_frame_time_pose():
    cam, spec = CameraModel.default(), load_structure()
    obs = _observe(cam, spec, (1.2, 0.1, -0.1), (0, 0, 0), FrameMotion(), 30e-6)
    plain = solve_robot(obs, cam, "lowe", sigma_px=0.1)
    aware = solve_shutter_aware(plain, obs, cam, RollingShutter(30e-6, cam.height), FrameMotion(), sigma_px=0.1)
    assert np.allclose(aware.planar, plain.planar, atol=1e-9)


def test_arc_against_small_steps():
    for v, w, t in ((0.3, 1.0, 0.02), (0.2, 0.0, 0.05), (-0.1, -2.0, 0.01)):
        T = arc(v, w, t)
        X, Y, yaw = _pose_at((0, 0, 0), v, w, t)
        assert np.allclose([T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])], [X, Y, yaw], atol=1e-9)


def test_pipeline_counts_why_a_frame_time_pose_was_kept():
    """Without a filter yet the pipeline keeps the frame-time pose and says so in its counts."""
    from fidtrack.markers.registry import Registry
    from fidtrack.vision.pipeline import Pipeline

    cam, spec = CameraModel.default(), load_structure()
    p = Pipeline(Registry(spec), cam, filter_name="dukf", shutter=RollingShutter(30e-6, cam.height))
    assert p.counts()["shutter"] == {}
    obs = _observe(cam, spec, (1.0, 0.0, 0.1), (0, 0, 0), FrameMotion(w1=1.0), 30e-6)
    from fidtrack.vision.results import RobotResult

    res = RobotResult.of(obs, cam, "lowe")
    p._shutter_aware(obs, res, (0.0, 0.0))
    assert p.counts()["shutter"] == {"frame-time pose: no filter yet": 1}
    p.filters.step(obs.robot_id, 0.0, res.z, res.R)
    p._shutter_aware(obs, res, (0.0, 0.0))
    assert p.counts()["shutter"]["shutter-aware"] == 1
