"""Check the per-face corner-noise model (vision/pose/corner_noise.py) on the real photos.

    PYTHONPATH=. python bench/corner_noise_real.py

Duckietown (11 photos, 56 tags): fidtrack's corners against AprilTag 3's (reference_apriltag3.jsonl, shifted by
-0.5 px to OpenCV's pixel centres). Neither is the truth: if both detectors' corners carried the predicted
noise, their difference would have a per-axis RMS of sqrt(2) x the predicted sigma (a difference larger than
that is noise or a systematic disagreement between the two detectors; this check cannot tell which). The
turntable photos (dt-rotation) are not used: their published intrinsics are nominal (single-tag reprojection
0.2-1.7 px), which swamps a corner-noise model of ~0.1 px.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"


def _match(c, ref):
    """``ref``'s corners in ``c``'s order: the cyclic shift (either direction) nearest ``c``."""
    best = None
    for r in (ref, ref[::-1]):
        for k in range(4):
            rr = np.roll(r, k, axis=0)
            d = float(np.abs(rr - c).sum())
            if best is None or d < best[0]:
                best = (d, rr)
    return best[1]


def duckietown():
    import cv2

    from fidtrack.vision.pose.corner_noise import face_geometry, predicted_sigma
    from fidtrack.vision.detect.detector import Detector

    det = Detector(family="tag36h11")
    rows = []
    for line in (REAL / "duckietown" / "reference_apriltag3.jsonl").read_text().splitlines():
        ref = json.loads(line)
        img = cv2.imread(str(REAL / "duckietown" / ref["image"]), cv2.IMREAD_GRAYSCALE)
        ours = {f.marker_id: np.asarray(f.corners) for f in det.detect(img).faces}
        for t in ref["detections"]:
            if t["id"] not in ours:
                continue
            c = ours[t["id"]]
            r = _match(c, np.asarray(t["corners"]) - 0.5)
            side, cos_v = face_geometry(c)
            rows.append((float(np.sqrt(np.mean((c - r) ** 2))), float(predicted_sigma(side, cos_v)), side, cos_v))
    return np.array(rows)


def main():
    R = duckietown()
    d, p, side, cv = R.T
    print(f"Duckietown: {len(R)} tags matched; fidtrack - AprilTag 3 per-axis RMS {np.sqrt(np.mean(d**2)):.3f} px, "
          f"sqrt(2) x predicted sigma (RMS) {math.sqrt(2) * np.sqrt(np.mean(p**2)):.3f} px\n")
    print("| cos(view angle) from the image | tags | side px (median) | difference per-axis RMS (px) | "
          "sqrt(2) x predicted (px) |\n|---|---|---|---|---|")
    for lo, hi in ((0.0, 0.5), (0.5, 0.8), (0.8, 0.95), (0.95, 1.01)):
        m = (cv >= lo) & (cv < hi)
        if m.any():
            print(f"| {lo:.2f}-{min(hi, 1):.2f} | {m.sum()} | {np.median(side[m]):.0f} | {np.sqrt(np.mean(d[m]**2)):.3f} | "
                  f"{math.sqrt(2) * np.sqrt(np.mean(p[m]**2)):.3f} |")


if __name__ == "__main__":
    main()
