"""The detector's acceptance numbers: rendered envelope, marker-free frames, real photos."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fidtrack.render.effects import Effects, apply_effects
from fidtrack.render.scenes import clutter_world, envelope_world
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.detect.detector import Detector

#: ../shared beside the checkout (CI lays a copy there)
REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "duckietown"


def test_rendered_envelope_default_settings(renderer, spec):
    """Noise sigma 2, blur 0.5 px: robot found in >= 99 % of frames, >= 97 % of visible faces, no wrong id."""
    cam = CameraModel.default()
    renderer.set_camera(cam)
    det = Detector(registry=spec)
    fx = Effects(noise_sigma=2.0, blur_sigma=0.5)
    frames = found_robot = faces = decoded = 0
    wrong = []
    for i in range(144):
        fr = renderer.render(envelope_world(i, 0, cam, spec), fx, np.random.default_rng([0, i, 1]))
        got = {f.marker_id for f in det.detect(fr.image[:, :, ::-1]).faces}
        truth = {m["marker_id"] for m in fr.truth["markers"]}
        wrong += sorted(got - truth)
        frames += 1
        found_robot += any(spec.lookup(i) and spec.lookup(i).robot_id == 0 for i in got)
        vis = [m["marker_id"] for m in fr.truth["markers"] if m["visible"]]
        faces += len(vis)
        decoded += sum(v in got for v in vis)
    assert not wrong
    assert found_robot / frames >= 0.99
    assert faces > 300 and decoded / faces >= 0.97


def test_marker_free_frames_give_no_detection(renderer, spec):
    """300 rendered clutter frames (each with new boxes, loose non-family codes and textures): no id at all.
    The longer count (2,000 frames, each at a harsh camera effect) is ``bench/bench_robustness.py --clutter
    2000``'s, recorded in bench/results and quoted in docs/detection.md; 300 keep this check in CI's time."""
    cam = CameraModel.default()
    renderer.set_camera(cam, supersample=1)  # antialiasing does not matter here; speed does
    det = Detector(registry=spec)
    hits = []
    try:
        for i in range(300):
            fr = renderer.render(clutter_world(i, 11, cam, spec))
            img = apply_effects(fr.image, Effects(noise_sigma=2.0), np.random.default_rng(i))
            hits += [(i, f.marker_id) for f in det.detect(img[:, :, ::-1]).faces]
    finally:
        renderer.set_camera(cam, supersample=2)
    assert hits == []


@pytest.mark.skipif(not REAL.is_dir(), reason="real photos live in ../shared/data/real (not in this checkout)")
def test_real_photos_with_their_tags_painted_out_give_no_detection():
    import cv2

    for line in (REAL / "reference_apriltag3.jsonl").read_text().splitlines():
        ref = json.loads(line)
        img = cv2.imread(str(REAL / ref["image"]), cv2.IMREAD_GRAYSCALE)
        for t in ref["detections"]:
            c = np.asarray(t["corners"]) - 0.5
            ctr = c.mean(0)
            big = ctr + (c - ctr) * 1.6  # the tag and its quiet zone
            cv2.fillConvexPoly(img, np.rint(big).astype(np.int32), int(np.median(img)))
        faces = Detector(family="tag36h11").detect(img).faces
        assert faces == [], f"{ref['image']}: ids {[f.marker_id for f in faces]} in a tag-free photo"


@pytest.mark.skipif(not REAL.is_dir(), reason="real photos live in ../shared/data/real (not in this checkout)")
def test_real_duckietown_photos():
    """All 56 reference tags, corners within a median 0.3 px of AprilTag 3's, no id the reference lacks."""
    import cv2

    det = Detector(family="tag36h11")
    found, total, errs, extra = 0, 0, [], []
    for line in (REAL / "reference_apriltag3.jsonl").read_text().splitlines():
        ref = json.loads(line)
        img = cv2.imread(str(REAL / ref["image"]), cv2.IMREAD_UNCHANGED)
        got = {f.marker_id: f.corners for f in det.detect(img).faces}
        ids = {t["id"] for t in ref["detections"]}
        extra += sorted(set(got) - ids)
        for t in ref["detections"]:
            total += 1
            if t["id"] in got:
                found += 1
                c = np.asarray(t["corners"])[[1, 0, 3, 2]] - 0.5  # AprilTag order and pixel centres -> ours
                errs += list(np.linalg.norm(got[t["id"]] - c, axis=1))
    assert total == 56 and found == 56
    assert np.median(errs) <= 0.3
    assert extra == []
