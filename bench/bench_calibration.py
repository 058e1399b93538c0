"""Calibration against the synthetic camera's known intrinsics: measured figures vs the issue's targets.

Renders ``--count`` views of the default ChArUco board (``fidtrack render
--scenes calibration``: random poses, the camera's distortion applied by an
exact inverse remap) with a 1280x960 camera (skew 0, k1 = -0.2, k2 = 0.05),
detects the board, and compares:

* the rendered corner noise, measured independently of any calibration: the
  detected corners against the true board corners projected with the true
  camera (RMS of the 2-D distance, px);
* the calibration (``fidtrack.vision.camera.calibration.calibrate``, pinhole model)
  against the true K and k1, and its RMS against that noise.

Run::

    PYTHONPATH=. python bench/bench_calibration.py [--count 36] [--seeds 0 1 2] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from record import Results

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fidtrack.vision.camera.calibration import (
    BoardSpec,
    calibrate,
    detect_board,
    make_detector,
    select_views,
)
from fidtrack.vision.camera.model import CameraModel

TRUE_K = [[1000.0, 0.0, 641.3], [0.0, 1003.0, 477.8], [0.0, 0.0, 1.0]]
TRUE_DIST = [-0.2, 0.05, 0.0, 0.0, 0.0]
TARGETS = {"fx_rel_pct": 0.2, "fy_rel_pct": 0.2, "cx_px": 0.5, "cy_px": 0.5, "k1_rel_pct": 3.0, "rms_over_noise": 1.5}


def true_camera() -> CameraModel:
    return CameraModel(K=TRUE_K, width=1280, height=960, dist=TRUE_DIST, name="truth")


def measure(folder: Path, board: BoardSpec, cam: CameraModel, model: str = "pinhole") -> dict:
    """Detect, measure the corner noise against the truth, calibrate, compare. ``folder`` holds a render."""
    import cv2

    det = make_detector(board)
    views, errs = [], []
    for line in (folder / "truth.jsonl").read_text().splitlines():
        rec = json.loads(line)
        gray = cv2.imread(str(folder / rec["image"]), cv2.IMREAD_GRAYSCALE)
        v = detect_board(gray, board, name=rec["image"], detector=det)
        if v is None:
            continue
        true_uv = np.asarray(rec["boards"][0]["corners"], float)[v.ids]
        errs.append(v.corners - true_uv)
        views.append(v)
    e = np.vstack(errs)
    noise = float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
    keep = select_views(views, cam.size)
    res = calibrate([views[i] for i in keep], cam.size, model=model)
    K, Kt = res.K, cam.K
    return {
        "views": len(keep), "detected": len(views), "corners": len(e),
        "noise_rms_px": noise, "noise_bias_px": e.mean(0).tolist(), "rms_px": float(res.rms),
        "fx_rel_pct": 100 * abs(K[0, 0] / Kt[0, 0] - 1), "fy_rel_pct": 100 * abs(K[1, 1] / Kt[1, 1] - 1),
        "cx_px": abs(K[0, 2] - Kt[0, 2]), "cy_px": abs(K[1, 2] - Kt[1, 2]),
        "k1_rel_pct": 100 * abs(res.dist[0] / cam.dist[0] - 1), "rms_over_noise": float(res.rms) / noise,
        "std": res.std,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=36)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--supersample", type=int, default=2)
    ap.add_argument("--out", default=None, help="render here (kept; a rerun reuses the frames)")
    args = ap.parse_args(argv)
    rec = Results(__file__)
    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.app.render_run import render_to_dir

    board, cam = BoardSpec(), true_camera()
    base = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_calib_"))
    rows = []
    for seed in args.seeds:
        t0 = time.perf_counter()
        folder = base / f"seed{seed}"
        render_to_dir(folder, "calibration", args.count, seed, cam, load_structure(), supersample=args.supersample,
                      board=board)
        t1 = time.perf_counter()
        m = measure(folder, board, cam)
        m["seed"], m["render_s"], m["calib_s"] = seed, t1 - t0, time.perf_counter() - t1
        rows.append(m)
        print(f"seed {seed}: {m['views']} views of {m['detected']} detected, {m['corners']} corners; corner noise "
              f"{m['noise_rms_px']:.4f} px RMS (bias {m['noise_bias_px'][0]:+.4f}, {m['noise_bias_px'][1]:+.4f}); "
              f"render {m['render_s']:.0f} s, detect+calibrate {m['calib_s']:.1f} s")
    print(f"\n{'figure':<16}{'target':>10}" + "".join(f"{'seed ' + str(r['seed']):>12}" for r in rows) + "   verdict")
    all_met = True
    table = []
    for key, target in TARGETS.items():
        vals = [r[key] for r in rows]
        met = all(v <= target for v in vals)
        all_met &= met
        unit = {"fx_rel_pct": "%", "fy_rel_pct": "%", "k1_rel_pct": "%", "cx_px": "px", "cy_px": "px"}.get(key, "x")
        print(f"{key:<16}{'<= ' + str(target) + unit:>10}" + "".join(f"{v:>12.4f}" for v in vals)
              + f"   {'met' if met else 'NOT MET'}")
        f = rec.figure(f"{key}_worst", max(vals), f"{key}, the worst seed", unit=unit, fmt="{:.4f}", target=target)
        table.append([key, f"<= {target}{unit}", *(f"{v:.4f}" for v in vals), f["verdict"]])
    rec.table("targets", ["figure", "target", *(f"seed {r['seed']}" for r in rows), "verdict (worst seed)"], table,
              exact=True)
    rec.figure("seeds", len(rows), "seeds", fmt="{:d}")
    rec.figure("views", ", ".join(str(r["views"]) for r in rows), "views kept per seed")
    rec.figure("noise_rms_px", max(r["noise_rms_px"] for r in rows), "corner noise RMS, the largest seed's",
               unit="px", fmt="{:.3f}")
    rec.figure("all_met", "met" if all_met else "missed", "every target on every seed")
    rec.write()
    print(f"{'rms_px':<16}{'':>10}" + "".join(f"{r['rms_px']:>12.4f}" for r in rows))
    print(f"{'noise_rms_px':<16}{'':>10}" + "".join(f"{r['noise_rms_px']:>12.4f}" for r in rows))
    print(f"{'std cx (px)':<16}{'':>10}" + "".join(f"{r['std']['cx']:>12.4f}" for r in rows))
    print(f"\nall targets {'met' if all_met else 'NOT met'} ({base})")
    return 0 if all_met else 1


if __name__ == "__main__":
    sys.exit(main())
