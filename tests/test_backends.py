"""The hybrid backend's rules: which rejected candidates are retried, and OpenCV's two threshold windows (3, 13 px)."""

from __future__ import annotations

import numpy as np
import pytest

from fidtrack.markers.families import get_family
from fidtrack.vision.detect.backends import HybridBackend, OpenCVBackend, RawMarker, _boxes_for

FAM = get_family("tag36h11")


def _square(x, y, w, h=None):
    h = w if h is None else h
    return np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]], float)


def _marker(corners):
    return RawMarker(1, corners, 1.0, "confidence", None, "opencv")


def _retry_reference(rejected, shape, found, min_side, max_short_side, max_aspect=2.0):
    """The retry rule one candidate at a time (brute force): the boxes before merging."""
    H, W = shape
    boxes = []
    for q in rejected:
        sides = [float(np.hypot(*(q[(k + 1) % 4] - q[k]))) for k in range(4)]
        short, long_ = min(sides), max(sides)
        if short < min_side or (short >= max_short_side and long_ <= max_aspect * short):
            continue
        c = q.mean(0)
        if any(np.hypot(*(c - m.corners.mean(0))) < 0.5 * np.ptp(m.corners, axis=0).max() for m in found):
            continue
        lo, hi = q.min(0), q.max(0)
        m = 0.4 * float((hi - lo).max()) + 4
        boxes.append((max(0, int(lo[0] - m)), max(0, int(lo[1] - m)), min(W, int(hi[0] + m) + 1),
                      min(H, int(hi[1] + m) + 1)))
    return boxes


def test_retry_boxes_skip_small_big_frontal_and_decoded_candidates():
    found = [_marker(_square(300, 300, 60))]
    rejected = [_square(320, 320, 20),         # the inner square of the decoded marker
                _square(10, 10, 5),            # shorter side 5 px < 6.4 (0.8 px per cell): no code fits
                _square(100, 100, 40),         # big and frontal (>= 3 px per cell, aspect 1): OpenCV reads these
                _square(500, 100, 30, 100),    # as big but foreshortened (aspect 3.3): retried
                _square(200, 50, 10)]          # small (1.25 px per cell): retried
    boxes = _boxes_for(rejected, (480, 640), found, min_side=0.8 * FAM.cells, max_short_side=3.0 * FAM.cells)
    # margin 0.4 x the longest extent + 4 px: 44 px around the 30 x 100 one, 8 px around the 10 px one
    assert sorted(boxes) == [(192, 42, 219, 69), (456, 56, 575, 245)]
    for (x0, y0, x1, y1), q in zip(sorted(boxes), sorted([rejected[4], rejected[3]], key=lambda q: q[0, 0])):
        assert x0 <= q[:, 0].min() and q[:, 0].max() < x1 and y0 <= q[:, 1].min() and q[:, 1].max() < y1


def test_retry_boxes_match_the_rule_applied_one_candidate_at_a_time():
    rng = np.random.default_rng(3)
    for trial in range(200):
        rejected = []
        for _ in range(rng.integers(0, 8)):
            c, w, h = rng.uniform([0, 0], [640, 480]), *rng.uniform(2, 80, 2)
            rejected.append(_square(c[0], c[1], w, h) + rng.normal(0, 1.5, (4, 2)))
        found = [_marker(_square(*rng.uniform([0, 0], [600, 440]), rng.uniform(10, 80))) for _ in range(rng.integers(0, 3))]
        got = _boxes_for(rejected, (480, 640), found, min_side=6.4, max_short_side=24.0)
        ref = [b for b in _merge_reference(_retry_reference(rejected, (480, 640), found, 6.4, 24.0))
               if b[2] - b[0] >= 8 and b[3] - b[1] >= 8]
        assert sorted(got) == sorted(ref), trial


def _merge_reference(boxes):
    """Overlapping boxes merged until none overlap (brute force: a union-find over the final rectangles)."""
    boxes = [list(b) for b in boxes]
    changed = True
    while changed:
        changed = False
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                a, b = boxes[i], boxes[j]
                if a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]:
                    boxes[i] = [min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3])]
                    del boxes[j]
                    changed = True
                    break
            if changed:
                break
    return [tuple(b) for b in boxes]


def _tags_scene(px_per_cell, blur=0.8, seed=0):
    """Tags 10, 11, ... drawn at ``px_per_cell`` px per code cell (dark 30, white 150), blurred by ``blur`` px
    (Gaussian sigma), noise sigma 2."""
    import cv2

    img = np.full((480, 640), 255, np.float32)
    x, ids = 20, []
    for k, ppc in enumerate(px_per_cell):
        code = np.kron(FAM.code_image(10 + k, 1), np.ones((ppc, ppc))).astype(np.float32)
        n = code.shape[0]
        img[100:100 + n, x:x + n] = code
        ids.append(10 + k)
        x += n + 40
    img = 30 + 120 * img / 255
    img = cv2.GaussianBlur(img, (0, 0), blur) + 2.0 * np.random.default_rng(seed).standard_normal(img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), ids


@pytest.mark.parametrize("px_per_cell, one_window, lost, lost_by_hybrid", [
    ((2, 3, 4), {"adaptiveThreshWinSizeMin": 13, "adaptiveThreshWinSizeMax": 13}, {10}, {10}),  # 16 px: the 3 px one
    ((30, 40), {"adaptiveThreshWinSizeMax": 3}, {11}, {11}),  # a 320 px tag: the 13 px window
])
def test_each_of_the_hybrids_two_threshold_windows_is_needed(px_per_cell, one_window, lost, lost_by_hybrid):
    """The hybrid (windows 3 and 13 px) reads every drawn tag, as OpenCV's three default windows (3, 13, 23)
    do; with only one of its two windows OpenCV and the hybrid lose the tag named (measured: exactly it)."""
    gray, ids = _tags_scene(px_per_cell)
    assert sorted({m.marker_id for m in HybridBackend(FAM).detect(gray)}) == ids
    three = OpenCVBackend(FAM, adaptiveThreshWinSizeMin=3, adaptiveThreshWinSizeMax=23, adaptiveThreshWinSizeStep=10)
    assert sorted(m.marker_id for m in three.detect(gray)) == ids
    assert set(ids) - {m.marker_id for m in OpenCVBackend(FAM, **one_window).detect(gray)} == lost
    assert set(ids) - {m.marker_id for m in HybridBackend(FAM, opencv=one_window).detect(gray)} == lost_by_hybrid
