"""Single-marker heading on the seven real turntable photos (``../shared/data/real/dt-rotation``): fidtrack
against AprilTag 3's own ``estimate_tag_pose``, with the same intrinsics.

Per photo the heading (rotation about the camera's vertical axis, the photos' convention: truth = -angle in
the file name) from: fidtrack's corners with IPPE alone, fidtrack (IPPE refined by Lowe: what ``detect
--marker-size`` writes), AprilTag 3's corners with the same refinement, and AprilTag 3's pose. Prints the
table, the mean absolute errors and whether fidtrack's is within AprilTag 3's.

    python bench/bench_marker_pose.py
"""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "dt-rotation"


def heading(R) -> float:
    """Degrees about the camera's vertical axis of a marker (fidtrack's frame: z out of the code)."""
    return (math.degrees(math.atan2(R[0, 2], R[2, 2])) + 360.0) % 360.0 - 180.0


def run(folder: Path = DATA) -> dict:
    import cv2

    from fidtrack.vision.camera.files import load_camera
    from fidtrack.vision.detect.backends import APRILTAG_TO_FIDTRACK, _safe_apriltag_detector
    from fidtrack.vision.detect.detector import Detector
    from fidtrack.vision.pose.marker import marker_pose

    cam = load_camera(folder / "camera.yaml")
    K = cam.K
    det = Detector(family="tag36h11")
    at = _safe_apriltag_detector()(families="tag36h11")
    rows = []
    for f in sorted(folder.glob("test_image_rotation_*.png"), key=lambda p: int(re.findall(r"(-?\d+)$", p.stem)[0])):
        truth = -int(re.findall(r"(-?\d+)$", f.stem)[0])
        img = cv2.imread(str(f))
        ours = next(x for x in det.detect(img).faces if x.marker_id == 76)
        d = next(x for x in at.detect(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), estimate_tag_pose=True,
                                      camera_params=(K[0, 0], K[1, 1], K[0, 2], K[1, 2]), tag_size=0.065)
                 if x.tag_id == 76)
        at_corners = np.asarray(d.corners, float)[list(APRILTAG_TO_FIDTRACK)] - 0.5
        rows.append({"photo": f.name, "truth_deg": truth,
                     "ippe": heading(marker_pose(ours.corners, cam, 0.065, refine=False)[0].T_cam_obj[:3, :3]) - truth,
                     "fidtrack": heading(marker_pose(ours.corners, cam, 0.065)[0].T_cam_obj[:3, :3]) - truth,
                     "at3_corners_refined": heading(marker_pose(at_corners, cam, 0.065)[0].T_cam_obj[:3, :3]) - truth,
                     "apriltag3": math.degrees(math.atan2(d.pose_R[0, 2], d.pose_R[2, 2])) - truth})
    keys = ("ippe", "fidtrack", "at3_corners_refined", "apriltag3")
    return {"rows": rows, "mae": {k: float(np.mean([abs(r[k]) for r in rows])) for k in keys}}


def main() -> int:
    if not DATA.is_dir():
        print(f"no turntable photos at {DATA}", file=sys.stderr)
        return 75  # bench/record.py's SKIP: the data is absent, nothing measured
    from record import Results  # here, not at the top: the tests load this script's helpers

    res = Results(__file__)
    s = run()
    print("| photo | truth (deg) | IPPE alone | fidtrack (IPPE + Lowe) | AprilTag 3 corners + Lowe | AprilTag 3 |")
    print("|---|---|---|---|---|---|")
    for r in s["rows"]:
        print(f"| {r['photo']} | {r['truth_deg']} | {r['ippe']:+.2f} | {r['fidtrack']:+.2f} | "
              f"{r['at3_corners_refined']:+.2f} | {r['apriltag3']:+.2f} |")
    m = s["mae"]
    print(f"| mean abs error | | {m['ippe']:.3f} | {m['fidtrack']:.3f} | {m['at3_corners_refined']:.3f} | "
          f"{m['apriltag3']:.3f} |")
    met = m["fidtrack"] <= m["apriltag3"]
    print(f"fidtrack's heading MAE {m['fidtrack']:.3f} deg vs AprilTag 3's {m['apriltag3']:.3f} deg: target (<=) "
          f"{'met' if met else 'NOT met'} ({m['fidtrack'] - m['apriltag3']:+.3f} deg)")
    # Is the difference resolvable by seven photos? Per photo |fidtrack| - |AprilTag 3|, its sign count and a
    # paired bootstrap of the mean difference (10,000 resamples of the photos, fixed seed).
    d = np.array([abs(r["fidtrack"]) - abs(r["apriltag3"]) for r in s["rows"]])
    boot = np.random.default_rng(0).choice(d, (10_000, len(d))).mean(1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    print(f"per photo: fidtrack closer on {int((d < 0).sum())} of {len(d)}, AprilTag 3 on {int((d > 0).sum())}; "
          f"mean |error| difference {d.mean():+.3f} deg, paired bootstrap 95 % interval [{lo:+.3f}, {hi:+.3f}] deg"
          f" ({'contains 0: not resolved by these photos' if lo <= 0 <= hi else 'excludes 0'})")
    signed = {k: float(np.mean([r[k] for r in s["rows"]])) for k in ("fidtrack", "apriltag3")}
    print(f"mean signed error: fidtrack {signed['fidtrack']:+.2f}, AprilTag 3 {signed['apriltag3']:+.2f} deg "
          "(both share it: it comes from the scene or its truth, not from one detector)")
    res.figure("photos", len(s["rows"]), "turntable photos", fmt="{:d}")
    for k, label in (("ippe", "IPPE alone"), ("fidtrack", "fidtrack (IPPE + Lowe)"),
                     ("at3_corners_refined", "AprilTag 3's corners + Lowe"), ("apriltag3", "AprilTag 3")):
        res.figure(f"mae_{k}", m[k], f"heading MAE, {label}", unit="deg", fmt="{:.3f}",
                   **({"target": m["apriltag3"], "op": "<="} if k == "fidtrack" else {}))
    res.figure("diff", m["fidtrack"] - m["apriltag3"], "fidtrack's MAE minus AprilTag 3's", unit="deg", fmt="{:+.3f}")
    res.figure("closer", int((d < 0).sum()), "photos where fidtrack is closer", fmt="{:d}")
    res.figure("boot_lo", lo, "paired bootstrap 95 % interval, low", unit="deg", fmt="{:+.2f}")
    res.figure("boot_hi", hi, "paired bootstrap 95 % interval, high", unit="deg", fmt="{:+.2f}")
    res.figure("boot_zero", "contains 0" if lo <= 0 <= hi else "excludes 0", "the interval and 0")
    res.figure("signed_fidtrack", signed["fidtrack"], "mean signed error, fidtrack", unit="deg", fmt="{:+.1f}")
    res.figure("signed_apriltag3", signed["apriltag3"], "mean signed error, AprilTag 3", unit="deg", fmt="{:+.1f}")
    res.table("photos", ["photo", "truth (deg)", "IPPE alone", "fidtrack (IPPE + Lowe)", "AprilTag 3 corners + Lowe",
                         "AprilTag 3"],
              [[r["photo"], r["truth_deg"], f"{r['ippe']:+.2f}", f"{r['fidtrack']:+.2f}",
                f"{r['at3_corners_refined']:+.2f}", f"{r['apriltag3']:+.2f}"] for r in s["rows"]]
              + [["mean abs error", "", f"{m['ippe']:.3f}", f"{m['fidtrack']:.3f}", f"{m['at3_corners_refined']:.3f}",
                  f"{m['apriltag3']:.3f}"]], exact=True)
    res.write()
    return 0


if __name__ == "__main__":
    sys.exit(main())
