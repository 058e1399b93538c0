"""Fit and check the per-face corner-noise model (vision/pose/corner_noise.py) on rendered frames.

    PYTHONPATH=. python bench/corner_noise_fit.py --count 144 --seed 1 --out /tmp/cn

Renders the envelope sweep (noise 2, blur 0.5, as ``fidtrack eval``), detects every frame and, for every decoded
face the truth knows (grazing ones included), records the per-axis corner error against the truth with the face's
size in pixels and its foreshortening as the image shows them, and the truth's view angle. Prints the fit of the
model's coefficients and the predicted / measured RMS by view-angle bin; then the correlation templates of a
face's eight corner errors by view-angle bin (``TEMPLATES`` in the module: errors in the face's edge frame, in
units of its predicted sigma^2, symmetrised) as the Python literal the module holds.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def collect(out: Path, count: int, seed: int, noise: float = 2.0, blur: float = 0.5):
    import cv2

    from fidtrack.markers.registry import Registry
    from fidtrack.markers.structure import load_structure
    from fidtrack.render.effects import Effects
    from fidtrack.vision.app.render_run import render_to_dir
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.pose.corner_noise import face_geometry, local_errors, predicted_sigma
    from fidtrack.vision.pipeline import Pipeline

    cam, spec = CameraModel.default(), load_structure()
    render_to_dir(out / "frames", "envelope", count, seed, cam, spec, Effects(noise_sigma=noise, blur_sigma=blur))
    pipe = Pipeline(Registry(spec), cam, warm_start=False)
    rows = []
    for line in (out / "frames" / "truth.jsonl").read_text().splitlines()[:count]:
        rec = json.loads(line)
        img = cv2.imread(str(out / "frames" / rec["image"]), cv2.IMREAD_UNCHANGED)
        det, _ = pipe.detect(img)
        truth = {m["marker_id"]: m for m in rec["markers"] if m.get("corners") is not None}
        for f in det.faces:
            m = truth.get(f.marker_id)
            if m is None:
                continue
            side, cos_v = face_geometry(f.corners)
            d = np.asarray(f.corners) - np.asarray(m["corners"])
            loc = local_errors(f.corners, d) / float(predicted_sigma(side, cos_v))
            rows.append((side, cos_v, m["view_angle_deg"], float(np.mean(d**2)), bool(m["visible"]), *loc))
    return np.array(rows, float)


def templates(cos_v, loc) -> np.ndarray:
    """(bins, 8, 8): per view-angle bin (by the corners' cos v), the symmetrised mean outer product of ``loc``."""
    from fidtrack.vision.pose.corner_noise import symmetrised, template_bin

    b = np.array([template_bin(c) for c in cos_v])
    out = []
    for k in range(int(b.max()) + 1):
        v = loc[b == k]
        out.append(symmetrised(v.T @ v / max(len(v), 1)))
    return np.array(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=144)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default="/tmp/corner_noise")
    a = ap.parse_args()
    from fidtrack.vision.pose.corner_noise import fit, predicted_sigma

    R = collect(Path(a.out), a.count, a.seed)
    np.save(Path(a.out) / "faces.npy", R)
    side, cos_v, ang, msq = R[:, 0], R[:, 1], R[:, 2], R[:, 3]
    print(f"{len(R)} faces; fitted coefficients (s0 px, k px^2, c px, p): {fit(side, cos_v, msq)}")
    pred = predicted_sigma(side, cos_v)
    print("| view angle (truth, deg) | faces | measured per-axis RMS (px) | predicted (px) |\n|---|---|---|---|")
    for lo, hi in ((0, 30), (30, 45), (45, 55), (55, 65), (65, 75), (75, 90)):
        m = (ang >= lo) & (ang < hi)
        if m.any():
            print(f"| {lo}-{hi} | {m.sum()} | {np.sqrt(msq[m].mean()):.3f} | {np.sqrt(np.mean(pred[m]**2)):.3f} |")
    T = templates(cos_v, R[:, 5:13])
    from fidtrack.vision.pose.corner_noise import template_bin

    counts = np.bincount([template_bin(c) for c in cos_v], minlength=len(T))
    print(f"\ncorrelation templates (faces per bin: {', '.join(map(str, counts))}):")
    print("TEMPLATES = np.array([")
    for M in T:
        print("    [" + ",\n     ".join("[" + ", ".join(f"{v:.3f}" for v in row) + "]" for row in M) + "],")
    print("])")


if __name__ == "__main__":
    main()
