"""The tracking-region search (:class:`fidtrack.vision.detect.tracking.TrackingDetector`), alone and through
the pipeline: the same faces as the whole-frame search, counted fall-backs, the switch and the per-stage
timings of ``fidtrack live``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fidtrack.markers.registry import Registry
from fidtrack.render.effects import CAMERA_LIKE
from fidtrack.render.world import render_leader
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.pipeline import Pipeline, RoiConfig
from fidtrack.vision.track.kinematics import relative_state
from fidtrack.vision.track.scenarios import load_scenario
from fidtrack.vision.track.simulate import formation_step

VERIFY_TOL = 0.3  # px, the verified faces' corners against the whole-frame search's (measured 0.133 at most)


@pytest.fixture(scope="module")
def sequence(renderer, spec):
    """2 s of the ``standard`` tracking run as the follower's camera sees it: (t, BGR frame, u) per frame."""
    cam = CameraModel.default()
    renderer.set_camera(cam)
    sc = load_scenario("standard").with_(duration=2.0)
    dt = 1.0 / sc.camera_rate
    leader, follower = sc.start_poses()
    out = []
    for k in range(round(sc.duration * sc.camera_rate) + 1):
        u = (0.0, 0.0)
        if k:
            v1, w1 = sc.leader_vw(k * dt)
            leader, follower, u = formation_step(sc, leader, follower, relative_state(leader, follower), (v1, w1),
                                                 v1, w1, dt)
        out.append((k * dt, render_leader(renderer, spec, 0, leader, follower, CAMERA_LIKE,
                                          np.random.default_rng([0, k])), u))
    return cam, out


def _leader_poses(spec):
    """The ``standard`` run's first two frames as (leader, follower) planar poses and the true ``T_C_B``."""
    from fidtrack.vision.geometry.transforms import inv_T, planar_T

    cam = CameraModel.default()
    sc = load_scenario("standard")
    dt = 1.0 / sc.camera_rate
    leader, follower = sc.start_poses()
    out = [(leader, follower)]
    v1, w1 = sc.leader_vw(dt)
    leader, follower, _ = formation_step(sc, leader, follower, relative_state(leader, follower), (v1, w1), v1, w1,
                                         dt)
    out.append((leader, follower))
    return [(lf, inv_T(cam.T_B_C) @ inv_T(planar_T(*lf[1])) @ planar_T(*lf[0])) for lf in out], dt


def test_the_tracking_detector_verifies_faces_where_the_caller_predicts_them(renderer, spec):
    """TrackingDetector alone: the first frame is searched whole; given the true pose of the next frame as
    the prediction, every face it shows is verified at the prediction (no decoder run for it), with the ids
    and, within VERIFY_TOL, the corners of a whole-frame detection; given a prediction 0.3 m off, the robot
    is still found (its box decoded, or the whole frame searched), and the reason is counted."""
    from fidtrack.vision.detect.detector import Detector
    from fidtrack.vision.detect.tracking import TrackingDetector

    cam = CameraModel.default()
    renderer.set_camera(cam)
    reg = Registry(spec)
    ((p0, T0), (p1, T1)), _ = _leader_poses(spec)
    T_off = T1.copy()
    T_off[0, 3] += 0.3  # 0.3 m to the right of where the robot is
    imgs = [render_leader(renderer, spec, 0, *p, CAMERA_LIKE, np.random.default_rng([1, k]))
            for k, p in enumerate((p0, p1))]
    full = {f.marker_id: f.corners for f in Detector(registry=reg).detect(imgs[1]).faces}
    for T_pred, verified in ((T1, True), (T_off, False)):
        tracker = TrackingDetector(Detector(registry=reg), reg, cam)
        det, groups, info = tracker.detect(imgs[0], 0.0)
        assert info["mode"] == "full" and [g.robot_id for g in groups if g.faces] == [0]
        tracker.update(0.0, groups, {0: T0})
        assert tracker.tracked == [0]
        det, groups, info = tracker.detect(imgs[1], 1 / 30, {0: T_pred})
        got = {f.marker_id: f.corners for f in det.faces}
        assert set(got) == set(full), (info, sorted(got), sorted(full))
        assert {"convert", "roi", "decode", "refine", "verify", "reconcile", "group"} <= set(det.timings)
        if verified:
            assert info["mode"] == "roi" and info["verified"] == [0] and not info["box_decode"]
            assert all(f.backend == "verify" for f in det.faces)
            assert max(float(np.abs(got[m] - full[m]).max()) for m in full) < VERIFY_TOL
            assert tracker.counts["verified_frames"] == 1 and tracker.counts["box_decodes"] == 0
        else:
            assert not info["verified"] and (info["box_decode"] or info["fallback"]), info
            assert tracker.counts["box_decodes"] + tracker.counts["fallbacks"] >= 1
            assert sum(tracker.box_decode_reasons.values()) == tracker.counts["box_decodes"]
            assert sum(tracker.fallback_reasons.values()) == tracker.counts["fallbacks"]


def _faces(pipe, frames):
    got = []
    for t, img, u in frames:
        res = pipe.process(img, t, u)
        got.append({f.marker_id: f.corners for f in res.detections.faces})
    return got


@pytest.mark.parametrize("filter_name", [None, "dukf"])
def test_roi_finds_the_same_faces_as_the_whole_frame(sequence, spec, filter_name):
    """The box-decode ROI (``verify=False``): same ids in every frame, corners within 0.03 px (measured
    0.012 px: a crop can decode a slightly different raw quad, and the refinement stops once a pass moves
    under 0.02 px), nearly every frame searched in ROIs (the first is whole), a scan every 15 frames; with a
    filter the prediction is the filter's motion, without one the pose's constant velocity."""
    cam, frames = sequence
    full = _faces(Pipeline(Registry(spec), cam, filter_name=filter_name), frames)
    pipe = Pipeline(Registry(spec), cam, filter_name=filter_name, roi=RoiConfig(verify=False))
    roi = _faces(pipe, frames)
    assert [sorted(a) for a in full] == [sorted(b) for b in roi]
    assert sum(len(a) for a in full) >= 2 * len(frames)  # the leader's faces are seen
    diff = max(np.abs(a[m] - b[m]).max() for a, b in zip(full, roi) for m in a)
    assert diff <= 0.03, diff
    c = pipe.tracking.counts
    assert c["roi_frames"] == len(frames) - 1 and c["full_frames"] == 1 and c["fallbacks"] == 0
    assert c["scan_frames"] == (len(frames) - 1) // 15  # frames 15, 30, ... (frame 0 is searched whole)
    assert c["verified_frames"] == 0 and c["box_decodes"] == 0


@pytest.mark.parametrize("filter_name", [None, "dukf"])
def test_verified_faces_are_the_whole_frames_faces(sequence, spec, filter_name):
    """Verification at the prediction (the default): the same ids as the whole-frame search in every frame,
    the verified faces' corners within VERIFY_TOL px of its (measured: median 8e-4 px, largest 0.133 px
    with and without a filter (first-moment edges; 1.4e-4 / 0.073 px with half-level crossings), on a 17 px wide foreshortened face: refined from the prediction instead of
    the decoder's quad, the refinement stops within its 0.02 px settling step of its fixed point, and on a
    narrow face the fixed point depends on the start), and the decoder run in no tracked robot's box on
    this sequence: every frame after the first verified (faces under 2 px a cell decoded in their own box)."""
    cam, frames = sequence
    full = _faces(Pipeline(Registry(spec), cam, filter_name=filter_name), frames)
    pipe = Pipeline(Registry(spec), cam, filter_name=filter_name, roi=True)
    got, backends = [], []
    for t, img, u in frames:
        res = pipe.process(img, t, u)
        got.append({f.marker_id: f.corners for f in res.detections.faces})
        backends.append({f.marker_id: f.backend for f in res.detections.faces})
    assert [sorted(a) for a in full] == [sorted(b) for b in got]
    verified = [np.abs(a[m] - b[m]).max() for a, b, k in zip(full, got, backends) for m in a if k[m] == "verify"]
    print(f"verified {len(verified)} of {sum(len(a) for a in full[1:])} faces, largest corner difference "
          f"{max(verified):.4f} px, median {np.median(verified):.1e}")
    assert len(verified) >= 0.8 * sum(len(a) for a in full[1:])  # most faces are verified (measured 0.89)
    assert max(verified) <= VERIFY_TOL, max(verified)
    assert np.median(verified) <= 2e-3  # measured 8e-4 px
    c = pipe.tracking.counts
    assert c["verified_frames"] == len(frames) - 1 and c["box_decodes"] == 0 and c["fallbacks"] == 0
    assert c["roi_frames"] == len(frames) - 1 and c["scan_frames"] == (len(frames) - 1) // 15


def _paint_code(img: np.ndarray, quad: np.ndarray, marker_id: int, px: int = 16) -> np.ndarray:
    """``img`` with the code of ``marker_id`` (tag36h11) drawn into ``quad`` (TL, TR, BR, BL, the outer
    corners of the black border, OpenCV pixels)."""
    import cv2

    from fidtrack.markers.families import get_family

    code = np.asarray(get_family("tag36h11").code_image(marker_id, px))
    n = code.shape[0]
    src = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]], np.float32)
    Hm = cv2.getPerspectiveTransform(src, quad.astype(np.float32))
    H, W = img.shape[:2]
    warped = cv2.warpPerspective(cv2.cvtColor(code, cv2.COLOR_GRAY2BGR), Hm, (W, H), flags=cv2.INTER_AREA)
    mask = cv2.warpPerspective(np.full((n, n), 255, np.uint8), Hm, (W, H), flags=cv2.INTER_NEAREST) > 0
    out = img.copy()
    out[mask] = warped[mask]
    return out


def test_verification_accepts_the_right_code_only(sequence, spec):
    """On rendered frames, against the decoder's ids and corners (the whole-frame search): every decoded face
    of 2 px a cell or more is accepted under its own id (measured: 0 disagreeing cells, contrast 145-214
    grey levels) and refused under each of the family's 586 other ids (measured: >= 11 disagreeing cells of
    64, the family's minimum distance), turned by 90, 180 or 270 degrees (its corners rolled: >= 16) and
    shifted by half a cell along either side (>= 11); the compiled test gives the numpy reference's counts
    (contrast within 0.5 grey levels: the reference's ``cv2.remap`` quantises positions to 1/32 px)."""
    import cv2

    from fidtrack.vision.detect.verify import MAX_DISAGREE, expected_cells, read_cells, verify_cells, verify_quads

    cam, frames = sequence
    ref = Pipeline(Registry(spec), cam, warm_start=False)
    others = np.arange(587)
    n = 0
    stats = {"own": [], "contrast": [], "wrong": [], "turned": [], "shifted": []}
    for _, img, _ in frames[::6]:
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        for f in ref.process(img).detections.faces:
            side = np.linalg.norm(f.corners - np.roll(f.corners, -1, axis=0), axis=1).min()
            if side < 16:  # under 2 px per cell: such faces are decoded, not verified (RoiConfig)
                continue
            n += 1
            q = f.corners[None]
            ok, bad, con = verify_quads(gray, q, [f.marker_id], "tag36h11")
            assert ok[0], (f.marker_id, bad, con)
            stats["own"].append(int(bad[0]))
            stats["contrast"].append(float(con[0]))
            ids = others[others != f.marker_id]
            ok, bad, _ = verify_quads(gray, np.repeat(q, len(ids), axis=0), ids, "tag36h11")
            assert not ok.any() and bad.min() > 4 * MAX_DISAGREE
            stats["wrong"].append(int(bad.min()))
            for k in (1, 2, 3):
                ok, bad, _ = verify_quads(gray, np.roll(f.corners, k, axis=0)[None], [f.marker_id], "tag36h11")
                assert not ok[0]
                stats["turned"].append(int(bad[0]))
            c = f.corners
            for step in ((c[1] - c[0]) / 16, (c[3] - c[0]) / 16, -(c[1] - c[0]) / 16, -(c[3] - c[0]) / 16):
                ok, bad, con = verify_quads(gray, (c + step)[None], [f.marker_id], "tag36h11")
                assert not ok[0], (bad, con)
                stats["shifted"].append(int(bad[0]))
            # the compiled test against the numpy reference, on the true and a shifted quad
            for quad in (c, c + (c[1] - c[0]) / 16):
                v = read_cells(gray, quad[None], 8)
                rok, rbad, rcon = verify_cells(v, expected_cells("tag36h11", f.marker_id))
                ok, bad, con = verify_quads(gray, quad[None], [f.marker_id], "tag36h11")
                assert bad[0] == rbad[0] and ok[0] == rok[0] and abs(con[0] - rcon[0]) <= 0.5
    assert n >= 20
    print({k: (min(v), max(v)) for k, v in stats.items()})


def test_a_face_of_another_id_is_refused_and_its_box_decoded(sequence, spec):
    """A tracked face repainted with another marker's code (id 100, no registered robot's) where the
    prediction expects face 1: verification refuses it, the robot's box is decoded instead (counted with its
    reason), the decoder reads id 100 there, unknown, and the robot's other faces are still found."""
    cam, frames = sequence
    pipe = Pipeline(Registry(spec), cam, filter_name="dukf", roi=True)
    for t, img, u in frames[:10]:
        res = pipe.process(img, t, u)
    t, img, u = frames[10]
    truth = Pipeline(Registry(spec), cam).process(img, t, u)
    face = next(f for f in truth.detections.faces if f.marker_id == 1)
    painted = _paint_code(img, face.corners, 100)
    res = pipe.process(painted, t, u)
    assert res.roi["mode"] == "roi" and res.roi["verified"] == [] and res.roi["fallback"] is None
    assert res.roi["box_decode"] == {0: "a face seen in the last frame failed verification"}
    assert pipe.tracking.counts["box_decodes"] == 1
    assert pipe.tracking.box_decode_reasons == {"a face seen in the last frame failed verification": 1}
    ids = {f.marker_id: f for f in res.detections.faces}
    assert 1 not in ids and 100 in ids and ids[100].unknown
    assert set(ids) - {100} == {f.marker_id for f in truth.detections.faces} - {1}
    assert all(f.backend != "verify" for f in res.detections.faces)


@pytest.mark.parametrize("verify", [False, True])
def test_a_jump_falls_back_to_the_whole_frame_and_is_counted(sequence, spec, verify):
    """The leader jumps (the frame shifted 250 px): not where predicted, so (with verification) its box is
    decoded, and not in its region, so the whole frame is searched; the faces are still found, and each
    fall-back is counted with its reason."""
    cam, frames = sequence
    pipe = Pipeline(Registry(spec), cam, roi=RoiConfig(verify=verify))
    for t, img, u in frames[:5]:
        pipe.process(img, t, u)
    t, img, u = frames[5]
    jumped = np.roll(img, 250, axis=1)
    res = pipe.process(jumped, t, u)
    ref = Pipeline(Registry(spec), cam).process(jumped, t, u)
    assert res.roi["mode"] == "full" and "not found in its region of interest" in res.roi["fallback"]
    assert sorted(f.marker_id for f in res.detections.faces) == sorted(f.marker_id for f in ref.detections.faces)
    assert len(ref.detections.faces) >= 2
    assert pipe.tracking.counts["fallbacks"] == 1
    assert pipe.tracking.fallback_reasons == {"not found in its region of interest": 1}
    if verify:  # the faces predicted where the leader was: the refinement finds no edge there
        assert res.roi["box_decode"] == {0: "the refinement failed on a predicted face"}
        assert pipe.tracking.counts["box_decodes"] == 1
        assert pipe.tracking.box_decode_reasons == {"the refinement failed on a predicted face": 1}
    nxt = pipe.process(np.roll(frames[6][1], 250, axis=1), frames[6][0])  # tracked again, from the new place
    assert nxt.roi["mode"] == "roi" and nxt.roi["fallback"] is None


def test_regions_too_large_fall_back_with_their_reason(sequence, spec):
    cam, frames = sequence
    pipe = Pipeline(Registry(spec), cam, roi=RoiConfig(max_area=0.01))
    for t, img, u in frames[:3]:
        res = pipe.process(img, t, u)
    assert res.roi["mode"] == "full" and "of the frame (limit 1%)" in res.roi["fallback"]
    assert pipe.tracking.counts["fallbacks"] == 2 and len(res.detections.faces) >= 2


def test_a_robot_that_leaves_is_dropped_and_the_frame_searched_whole(sequence, spec):
    cam, frames = sequence
    pipe = Pipeline(Registry(spec), cam, roi=True)
    for t, img, u in frames[:3]:
        pipe.process(img, t, u)
    blank = np.full_like(frames[3][1], 128)
    r1 = pipe.process(blank, frames[3][0])  # the fall-back searches the whole frame: nothing
    r2 = pipe.process(blank, frames[4][0])  # nothing tracked: the whole frame, not a fall-back
    assert r1.roi["fallback"] and r2.roi == {"mode": "full", "scan": False, "boxes": [], "fallback": None,
                                             "verified": [], "box_decode": {}}
    assert pipe.tracking.counts["fallbacks"] == 1 and not r2.detections.faces


def test_bad_roi_settings_are_refused():
    from fidtrack.vision.errors import UsageError

    with pytest.raises(UsageError, match="bad ROI settings"):
        RoiConfig(scan_every=0)
    with pytest.raises(UsageError, match="min_decode_px_per_cell <= min_verify_px_per_cell"):
        RoiConfig(min_verify_px_per_cell=0.5, min_decode_px_per_cell=1.0)
    with pytest.raises(UsageError, match="margins >= 0"):
        RoiConfig(face_margin=-1)


@pytest.mark.parametrize("no_roi", [False, True])
def test_live_lines_carry_stage_timings_and_no_roi_is_honoured(tmp_path, sequence, spec, no_roi):
    import cv2

    from fidtrack.vision.app.cli import main

    _, frames = sequence
    folder = tmp_path / "frames"
    folder.mkdir()
    for t, img, _ in frames[:20]:
        cv2.imwrite(str(folder / f"{t:015.9f}.png"), img)
    out = tmp_path / "r.jsonl"
    assert main(["live", "--source", str(folder), "--out", str(out)] + (["--no-roi"] if no_roi else [])) == 0
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert len(lines) == 20
    for r in lines:
        tm = r["timings_ms"]
        assert set(tm) == {"image_decode", "detect", "refine", "group", "pose", "filter"}
        assert all(v >= 0 for v in tm.values()) and tm["image_decode"] > 0 and tm["detect"] > 0
        assert ("roi" in r) != no_roi
    if not no_roi:
        assert sum(r["roi"]["mode"] == "roi" for r in lines) == 19
        assert [k for k, r in enumerate(lines) if r["roi"]["scan"]] == [15]


def test_verification_allows_disagreements_by_the_familys_code_distance():
    """The families' design distances are in their names (tag36h11: 11, tag16h5: 5): min_distance, computed
    from the codes and their rotations, finds them; a family whose codes come closer than 4 cells is not
    verified (allowed < 0)."""
    from fidtrack.vision.detect.verify import allowed_disagreements, min_distance

    assert min_distance("tag36h11") == 11 and min_distance("tag16h5") == 5
    assert allowed_disagreements("tag36h11") == 1 and allowed_disagreements("tag16h5") == 1
    assert allowed_disagreements("DICT_4X4_1000") < 0


def test_verify_quads_refuses_bad_input_and_twisted_quads():
    from fidtrack.vision.detect.verify import verify_quads
    from fidtrack.vision.errors import GeometryError

    g = np.full((60, 80), 128, np.uint8)
    q = np.array([[[10, 10], [40, 10], [40, 40], [10, 40.0]]] * 2)
    with pytest.raises(GeometryError, match="2 quads but 1 marker ids"):
        verify_quads(g, q, [1], "tag36h11")
    with pytest.raises(GeometryError, match="grey"):
        verify_quads(np.zeros((0, 0), np.uint8), q, [1, 2], "tag36h11")
    with pytest.raises(GeometryError, match="grey"):
        verify_quads(np.zeros((60, 80, 3), np.uint8), q, [1, 2], "tag36h11")
    bow = np.array([[[10, 10], [40, 40], [40, 10], [10, 40.0]]])  # a bow tie: the homography's w crosses 0
    ok, bad, contrast = verify_quads(g, bow, [1], "tag36h11")
    assert not ok.any()
