"""Tracking regions of interest: the same faces as the whole-frame search, counted fall-backs, the switch
and the per-stage timings of ``fidtrack live``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from markers.registry import Registry
from render.effects import CAMERA_LIKE
from render.world import render_leader
from vision.camera.model import CameraModel
from vision.pipeline import Pipeline, RoiConfig
from vision.track.kinematics import relative_state
from vision.track.scenarios import load_scenario
from vision.track.simulate import formation_step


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


def _faces(pipe, frames):
    got = []
    for t, img, u in frames:
        res = pipe.process(img, t, u)
        got.append({f.marker_id: f.corners for f in res.detections.faces})
    return got


@pytest.mark.parametrize("filter_name", [None, "dukf"])
def test_roi_finds_the_same_faces_as_the_whole_frame(sequence, spec, filter_name):
    """Same ids in every frame, corners within 0.03 px (measured 0.012 px: a crop can decode a slightly
    different raw quad, and the refinement stops once a pass moves under 0.02 px), nearly every frame searched in ROIs (the first is whole), a scan every 15 frames; with
    a filter the prediction is the filter's motion, without one the faces' image velocity."""
    cam, frames = sequence
    full = _faces(Pipeline(Registry(spec), cam, filter_name=filter_name), frames)
    pipe = Pipeline(Registry(spec), cam, filter_name=filter_name, roi=True)
    roi = _faces(pipe, frames)
    assert [sorted(a) for a in full] == [sorted(b) for b in roi]
    assert sum(len(a) for a in full) >= 2 * len(frames)  # the leader's faces are seen
    diff = max(np.abs(a[m] - b[m]).max() for a, b in zip(full, roi) for m in a)
    assert diff <= 0.03, diff
    c = pipe.roi_counts
    assert c["roi_frames"] == len(frames) - 1 and c["full_frames"] == 1 and c["fallbacks"] == 0
    assert c["scan_frames"] == (len(frames) - 1) // 15  # frames 15, 30, ... (frame 0 is searched whole)


def test_a_jump_falls_back_to_the_whole_frame_and_is_counted(sequence, spec):
    """The leader jumps (the frame shifted 250 px): not in its region, so the whole frame is searched, the
    faces are still found, and the fall-back is counted with its reason."""
    cam, frames = sequence
    pipe = Pipeline(Registry(spec), cam, roi=True)
    for t, img, u in frames[:5]:
        pipe.process(img, t, u)
    t, img, u = frames[5]
    jumped = np.roll(img, 250, axis=1)
    res = pipe.process(jumped, t, u)
    ref = Pipeline(Registry(spec), cam).process(jumped, t, u)
    assert res.roi["mode"] == "full" and "not found in its region of interest" in res.roi["fallback"]
    assert sorted(f.marker_id for f in res.detections.faces) == sorted(f.marker_id for f in ref.detections.faces)
    assert len(ref.detections.faces) >= 2
    assert pipe.roi_counts["fallbacks"] == 1
    assert pipe.roi_fallbacks == {"not found in its region of interest": 1}
    nxt = pipe.process(np.roll(frames[6][1], 250, axis=1), frames[6][0])  # tracked again, from the new place
    assert nxt.roi["mode"] == "roi" and nxt.roi["fallback"] is None


def test_regions_too_large_fall_back_with_their_reason(sequence, spec):
    cam, frames = sequence
    pipe = Pipeline(Registry(spec), cam, roi=RoiConfig(max_area=0.01))
    for t, img, u in frames[:3]:
        res = pipe.process(img, t, u)
    assert res.roi["mode"] == "full" and "of the frame (limit 1%)" in res.roi["fallback"]
    assert pipe.roi_counts["fallbacks"] == 2 and len(res.detections.faces) >= 2


def test_a_robot_that_leaves_is_dropped_and_the_frame_searched_whole(sequence, spec):
    cam, frames = sequence
    pipe = Pipeline(Registry(spec), cam, roi=True)
    for t, img, u in frames[:3]:
        pipe.process(img, t, u)
    blank = np.full_like(frames[3][1], 128)
    r1 = pipe.process(blank, frames[3][0])  # the fall-back searches the whole frame: nothing
    r2 = pipe.process(blank, frames[4][0])  # nothing tracked: the whole frame, not a fall-back
    assert r1.roi["fallback"] and r2.roi == {"mode": "full", "scan": False, "boxes": [], "fallback": None}
    assert pipe.roi_counts["fallbacks"] == 1 and not r2.detections.faces


def test_bad_roi_settings_are_refused():
    from vision.errors import UsageError

    with pytest.raises(UsageError, match="bad ROI settings"):
        RoiConfig(scan_every=0)


@pytest.mark.parametrize("no_roi", [False, True])
def test_live_lines_carry_stage_timings_and_no_roi_is_honoured(tmp_path, sequence, spec, no_roi):
    import cv2

    from vision.app.cli import main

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
