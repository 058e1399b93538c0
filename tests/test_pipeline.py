"""The one per-frame pipeline: the same answer as the stages run by hand, state carried per robot, every
failure and filter outcome reported on the robot's result."""

import numpy as np
import pytest

from fidtrack.markers.registry import Registry
from fidtrack.render.effects import CAMERA_LIKE
from fidtrack.render.world import render_leader
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.detect.detector import Detector
from fidtrack.vision.detect.grouping import group_faces
from fidtrack.vision.pipeline import Pipeline, RobotResult
from fidtrack.vision.pose.robot import solve_robot
from fidtrack.vision.track.filters import Update, make_filter
from fidtrack.vision.track.kinematics import relative_state

#: bounds about 2-3x what the four frames measure (`-s` prints it): e12 error at most 0.36 mm, theta12 1.24 mrad,
#: the filtered e12 1.22 mm (the leader stands still: the filter's start spread is what is left)
E_MAX, THETA_MAX, FILTERED_E_MAX = 0.001, 0.003, 0.003


@pytest.fixture
def frames(renderer, spec):
    cam = CameraModel.default()
    renderer.set_camera(cam)
    rng = np.random.default_rng(7)
    follower = np.array([0.0, 0.0, 0.0])
    leaders = [np.array([1.2 + 0.01 * k, 0.05, 0.3 - 0.02 * k]) for k in range(4)]
    imgs = [render_leader(renderer, spec, 0, L, follower, CAMERA_LIKE, rng) for L in leaders]
    return cam, imgs, [relative_state(L, follower) for L in leaders]


def test_process_equals_the_stages_by_hand(spec, frames):
    cam, imgs, truth = frames
    reg = Registry(spec)
    pipe = Pipeline(reg, cam)
    det, T_prev = Detector(registry=reg), None
    for img, x in zip(imgs, truth):
        res = pipe.process(img, 0.0)
        obs = [o for o in group_faces(det.detect(img).faces, reg, cam) if o.faces]
        rp = solve_robot(obs[0], cam, "lowe", T_prev=T_prev)
        T_prev = rp.pose.T_cam_obj
        r = res.robot(0)
        assert r.error is None and r.observation.face_indices == obs[0].face_indices
        np.testing.assert_array_equal(r.z, rp.planar)  # the same code path, to the bit
        np.testing.assert_array_equal(r.R, rp.filter_R)
        print(f"e12 error {abs(r.z[0] - x[0]):.2e} m, theta12 {abs(r.z[2] - x[2]):.2e} rad")
        assert abs(r.z[0] - x[0]) < E_MAX and abs(r.z[2] - x[2]) < THETA_MAX  # and right (measured: see E_MAX)
        assert {"convert", "decode", "refine", "reconcile", "group", "pose"} <= set(res.timings)


def test_the_filter_runs_per_robot_and_says_what_it_did(spec, frames):
    cam, imgs, truth = frames
    pipe = Pipeline(Registry(spec), cam, filter_name="dukf")
    first = pipe.process(imgs[0], 0.0).robot(0)
    assert first.started and first.update is None
    second = pipe.process(imgs[1], 1 / 30).robot(0)
    assert second.update is Update.ACCEPTED
    # the robot out of view: the filter predicts only, and the frame still reports it
    blank = np.full_like(imgs[0], 200)
    gone = pipe.process(blank, 2 / 30)
    assert [(r.robot_id, r.observation, r.update) for r in gone.robots] == [(0, None, Update.NO_MEASUREMENT)]
    # a filter built by hand on the same measurements gives the same estimate
    f = make_filter("dukf", first.z)
    f.predict((0.0, 0.0), 1 / 30)
    f.update(second.z, second.R)
    f.predict((0.0, 0.0), 1 / 30)
    np.testing.assert_allclose(pipe.filters[0].x, f.x, atol=1e-12)
    print(f"filtered e12 error {abs(pipe.filters[0].x[0] - truth[1][0]):.2e} m")
    assert abs(pipe.filters[0].x[0] - truth[1][0]) < FILTERED_E_MAX  # and near the truth (measured: see E_MAX)


def test_a_failed_solve_is_a_result_with_its_reason(spec, frames):
    from fidtrack.vision.detect.grouping import RobotObservation

    cam, imgs, _ = frames
    pipe = Pipeline(Registry(spec), cam)
    obs = pipe.detect(imgs[0])[1][0]
    flagged = RobotObservation(obs.robot_id, obs.spec, [], [(f, "test: flagged") for f in obs.faces])
    r = RobotResult.of(flagged, pipe.camera, pipe.solver, sigma_px=pipe.sigma_px)
    assert r.pose is None and r.z is None and "no consistent face" in r.error


def test_an_unknown_solver_is_refused_up_front(spec):
    from fidtrack.vision.errors import UsageError

    with pytest.raises(UsageError, match="unknown solver 'no-such-solver'"):
        Pipeline(Registry(spec), CameraModel.default(), solver="no-such-solver")


def test_without_a_camera_faces_are_grouped_not_solved(spec, frames):
    _, imgs, _ = frames
    r = Pipeline(Registry(spec)).process(imgs[0]).robot(0)
    assert r.observation.faces and r.pose is None and r.error is None


def test_independent_frames_carry_no_pose(spec, frames):
    cam, imgs, _ = frames
    pipe = Pipeline(Registry(spec), cam, warm_start=False)
    pipe.process(imgs[0])
    assert pipe.T_prev == {}
    warm = Pipeline(Registry(spec), cam)
    warm.process(imgs[0])
    assert set(warm.T_prev) == {0}


def test_the_frame_result_writes_the_json_line_of_docs_formats(spec, frames):
    """FrameResult.to_record against docs/formats.md's layout and the objects it reports: the measurement is
    the pose's, the filter's state the filter's own right after the frame, the counters add up over frames."""
    import json

    cam, imgs, _ = frames
    pipe = Pipeline(Registry(spec), cam, filter_name="dukf", roi=True)
    recs, states = [], []
    for k, img in enumerate([imgs[0], imgs[1], np.full_like(imgs[0], 200)]):
        res = pipe.process(img, k / 30)
        recs.append(json.loads(json.dumps(res.to_record(10 + k, f"f{k}.png", 0.002))))
        states.append(np.array(pipe.filters[0].x))
        last = res
    first, second, blank = recs
    assert list(first) == ["frame", "t", "name", "ok", "timings_ms", "robots", "roi"]
    assert (first["frame"], first["t"], first["name"], first["ok"]) == (10, 0.0, "f0.png", True)
    assert list(first["timings_ms"]) == ["image_decode", "detect", "refine", "group", "pose", "filter"]
    assert first["timings_ms"]["image_decode"] == 2.0
    assert list(first["roi"]) == ["mode", "scan", "fallback", "verified", "box_decode"]
    (r0,) = first["robots"]
    assert list(r0) == ["robot_id", "faces", "measurement", "filter"]
    assert r0["filter"]["update"] == "started" and r0["measurement"]["accepted"] is True
    assert list(r0["filter"]) == ["update", "x", "P", "w", "Pw", "gated"]
    (r1,) = second["robots"]
    assert r1["filter"]["update"] == "accepted"
    for rec, x in zip(recs, states):  # the state the filter had right after that frame
        assert rec["robots"][0]["filter"]["x"] == x.tolist()
    (rb,) = blank["robots"]  # the robot out of view: predicted only
    assert rb["measurement"] is None and rb["faces"] == [] and rb["filter"]["update"] == "no measurement"
    c = last.counts
    assert c["failed_solves"] == 0 and c["gated"] == 0 and c["roi"]["roi_frames"] + c["roi"]["full_frames"] == 3
    assert c["roi"]["full_frames"] >= 1  # the first frame has nothing tracked


def test_a_frame_of_another_size_rescales_the_camera_once_or_is_refused(spec, frames):
    import cv2

    from fidtrack.vision.results import FrameSizeError

    cam, imgs, _ = frames
    pipe = Pipeline(Registry(spec), cam, rescale_camera=True)
    assert not pipe.process(imgs[0]).rescaled
    half = cv2.resize(imgs[1], (320, 240), interpolation=cv2.INTER_AREA)
    r = pipe.process(half)
    assert r.rescaled and (r.camera.width, r.camera.height) == (320, 240)
    np.testing.assert_allclose(r.camera.K[:2], cam.resized(320, 240).K[:2])
    assert not pipe.process(half).rescaled  # the same size again: nothing new
    with pytest.raises(FrameSizeError, match="the frame is 300x240 but the calibration is for 640x480"):
        pipe.process(np.zeros((240, 300, 3), np.uint8))
    plain = Pipeline(Registry(spec), cam)  # without rescale_camera frames are not checked
    assert plain.process(half).camera is cam
