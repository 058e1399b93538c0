"""The corner-noise model's quality terms (vision/pose/corner_noise.py): the unrefined corners' noise and the
edge-scatter gain.

On the rendered envelope (``bench/bench_roi.py``'s frames, noise sigma 2, blur 0.5 px):

* ``UNREFINED_SIGMA_PX``: the per-axis RMS corner error of the faces decoded without refinement (what a face
  whose refinement failed or ran away keeps);
* ``EDGE_RMS0_PX``: the 95th percentile of the refined faces' edge scatter (``FaceDetection.edge_rms_px``) on
  the clean frames;
* ``EDGE_GAIN``: the maximum-likelihood gain ``a`` of ``sigma^2 = sigma_model^2 + a^2 max(e^2 - e0^2, 0)``
  (each face's 8 per-axis errors Gaussian) on the frames degraded by every effect of ``bench/degrade.py`` at
  every severity, and the clean ones; then measured / predicted mean squared error per effect.

    python bench/corner_quality_fit.py [--frames 48]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main(argv=None) -> int:
    import bench_roi
    import degrade
    from scipy.optimize import minimize_scalar

    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.detect.detector import Detector
    from fidtrack.vision.pose.corner_noise import face_sigma

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--cache", type=Path, default=None)
    args = ap.parse_args(argv)
    frames = bench_roi.envelope_frames(args.frames, args.cache)
    spec = load_structure()
    det, raw = Detector(registry=spec), Detector(registry=spec, refine=False)
    e = [((m.corners - f["markers"][m.marker_id]) ** 2).mean() for f in frames for m in raw.detect(f["gray"]).faces
         if m.marker_id in f["markers"]]
    print(f"unrefined corners: per-axis RMS {np.sqrt(np.mean(e)):.3f} px ({len(e)} faces)  -> UNREFINED_SIGMA_PX")
    rows = []  # (effect, model sigma, edge scatter, mean squared per-axis error)
    for eff in ("clean",) + degrade.EFFECTS:
        for sev in (0,) if eff == "clean" else degrade.SEVERITIES[eff]:
            for i, f in enumerate(frames):
                g = f["gray"] if eff == "clean" else degrade.degrade(f["gray"], eff, sev, np.random.default_rng([27, i]),
                                                                    list(f["markers"].values()))
                for m in det.detect(g).faces:
                    if m.marker_id in f["markers"] and m.refine == "refined":
                        rows.append((eff, face_sigma(m.corners), m.edge_rms_px,
                                     float(((m.corners - f["markers"][m.marker_id]) ** 2).mean())))
    eff = np.array([r[0] for r in rows])
    s, ed, msq = (np.array([r[k] for r in rows]) for k in (1, 2, 3))
    e0 = float(np.percentile(ed[eff == "clean"], 95))
    ex = np.maximum(ed**2 - e0**2, 0)

    def nll(la):
        s2 = s**2 + np.exp(2 * la) * ex
        return float(np.sum(msq / s2 + np.log(s2)))

    a = float(np.exp(minimize_scalar(nll, bounds=(-6, 4), method="bounded").x))
    print(f"clean edge scatter p95 {e0:.4f} px -> EDGE_RMS0_PX; gain {a:.2f} -> EDGE_GAIN ({len(rows)} faces)")
    s2 = s**2 + a**2 * ex
    print(f"{'effect':14s} {'faces':>6s} {'meas/model':>10s} {'meas/with quality':>17s}  (mean squared error ratios)")
    for k in ("clean",) + degrade.EFFECTS:
        sel = eff == k
        print(f"{k:14s} {int(sel.sum()):6d} {np.mean(msq[sel] / s[sel] ** 2):10.2f} {np.mean(msq[sel] / s2[sel]):17.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
