"""Backend table: recall, corner error and time of each detector backend, rendered envelope and real photos.

Corner error: rendered frames against the camera model's projected corners;
real photos against the AprilTag 3 reference in ../shared/data/real
(converted to fidtrack's corner order and pixel convention). ``refine`` is
fidtrack's edge-fit stage; without it each backend's own corners are used
(OpenCV: none / CORNER_REFINE_SUBPIX; AprilTag 3: its refine_edges).

    python bench/backend_table.py [--frames 144]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from record import Results

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "duckietown"


def rendered(n):
    """(grey image, visible faces' true corners) of the first ``n`` envelope frames: bench_roi's frames."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_roi import envelope_frames

    return [(f["gray"], f["markers"]) for f in envelope_frames(n)]


def real():
    import cv2

    out = []
    for line in (REAL / "reference_apriltag3.jsonl").read_text().splitlines():
        ref = json.loads(line)
        out.append((cv2.imread(str(REAL / ref["image"]), cv2.IMREAD_GRAYSCALE),
                    {t["id"]: np.asarray(t["corners"])[[1, 0, 3, 2]] - 0.5 for t in ref["detections"]}))
    return out


def measure(det, frames):
    t, errs, found, total = 0.0, [], 0, 0
    for g, truth in frames:
        t0 = time.perf_counter()
        faces = det.detect(g).faces
        t += time.perf_counter() - t0
        got = {f.marker_id: f.corners for f in faces}
        for i, c in truth.items():
            total += 1
            if i in got:
                found += 1
                errs += list(np.linalg.norm(got[i] - c, axis=1))
    return found / total, np.median(errs), np.percentile(errs, 95), 1000 * t / len(frames)


def main():
    import cv2

    from fidtrack.vision.detect.detector import Detector

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=144)
    a = ap.parse_args()
    res = Results(__file__)
    sets = {"rendered envelope (noise 2, blur 0.5)": rendered(a.frames)}
    if REAL.is_dir():
        sets["real Duckietown photos (56 tags)"] = real()
    configs = [
        ("opencv", True, {}), ("opencv", False, {}),
        ("opencv", False, {"cornerRefinementMethod": cv2.aruco.CORNER_REFINE_SUBPIX}),
        ("apriltag3", True, {}), ("apriltag3", False, {}),
        ("hybrid", True, {}),
    ]
    for (name, frames), tag in zip(sets.items(), ("rendered", "real")):
        rows = []
        print(f"\n{name}, family tag36h11\n")
        print("| backend | corner refinement | recall | corner error median (px) | p95 (px) | ms / frame |")
        print("|---|---|---|---|---|---|")
        for backend, refine, opts in configs:
            det = Detector(family="tag36h11", backend=backend, refine=refine, backend_options=opts)
            rec, med, p95, ms = measure(det, frames)
            how = "fidtrack edge fit" if refine else ("SUBPIX" if opts else ("refine_edges" if backend == "apriltag3"
                                                                             else "none"))
            print(f"| {backend} | {how} | {rec:.3f} | {med:.3f} | {p95:.3f} | {ms:.1f} |")
            rows.append([f"**{backend}**" if backend == "hybrid" else backend, how, f"{rec:.3f}", f"{med:.3f}",
                         f"{p95:.3f}", f"{ms:.1f}"])
            key = f"{tag}_{backend}_{how.replace(' ', '_').lower()}"
            res.figure(f"{key}_recall", rec, f"{name}: {backend}, {how}: recall", fmt="{:.3f}")
            res.figure(f"{key}_median_px", med, f"{name}: {backend}, {how}: corner error median", unit="px",
                       fmt="{:.3f}")
            res.figure(f"{key}_ms", ms, f"{name}: {backend}, {how}: per frame", unit="ms", fmt="{:.1f}",
                       kind="timing")
        res.figure(f"{tag}_frames", len(frames), f"{name}: frames", fmt="{:d}")
        res.table(tag, ["backend", "corner refinement", "recall", "corner error median (px)", "p95 (px)",
                        "ms / frame"], rows)
    res.write()


if __name__ == "__main__":
    main()
