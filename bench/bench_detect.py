"""Detection speed: fidtrack (detection + grouping) against AprilTag 3 and a bare OpenCV ArucoDetector.

Same frames, one process, one thread each. Frames: the rendered envelope
(default camera, structure and family, noise sigma 2, blur 0.5 px) and the
real Duckietown photos in ../shared/data/real. Recall is printed beside each
time, since a faster detector that finds less is no win.

    python bench/bench_detect.py [--frames 144]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "duckietown"


def rendered(n: int):
    import cv2

    from fidtrack.markers.structure import load_structure
    from fidtrack.render.effects import Effects, apply_effects
    from fidtrack.render.renderer import SceneRenderer
    from fidtrack.render.scenes import envelope_world
    from fidtrack.vision.camera.model import CameraModel

    cam, spec = CameraModel.default(), load_structure()
    imgs, truth = [], []
    with SceneRenderer(cam) as r:
        for i in range(n):
            fr = r.render(envelope_world(i, 0, cam, spec))
            img = apply_effects(fr.image, Effects(noise_sigma=2.0, blur_sigma=0.5), np.random.default_rng([0, i, 1]))
            imgs.append(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
            truth.append({m["marker_id"] for m in fr.truth["markers"] if m["visible"]})
    return imgs, truth


def real():
    import cv2

    imgs, truth = [], []
    for line in (REAL / "reference_apriltag3.jsonl").read_text().splitlines():
        ref = json.loads(line)
        imgs.append(cv2.imread(str(REAL / ref["image"]), cv2.IMREAD_GRAYSCALE))
        truth.append({t["id"] for t in ref["detections"]})
    return imgs, truth


def timeit(fn, imgs, truth, repeats=3):
    best, found = np.inf, 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        ids = [fn(g) for g in imgs]
        best = min(best, (time.perf_counter() - t0) / len(imgs))
    found = sum(len(t & i) for t, i in zip(truth, ids))
    return best * 1000, found / max(1, sum(len(t) for t in truth))


def main() -> None:
    import cv2

    from fidtrack.markers.registry import Registry
    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.detect.backends import _safe_apriltag_detector
    from fidtrack.vision.detect.detector import Detector
    from fidtrack.vision.detect.grouping import group_faces

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=144)
    a = ap.parse_args()
    spec = load_structure()
    reg = Registry(spec)
    cam = CameraModel.default()
    sets = {"rendered envelope": rendered(a.frames)}
    if REAL.is_dir():
        sets["real photos"] = real()

    ours_det = Detector(registry=reg)
    fam_det = Detector(family="tag36h11")
    at_default = _safe_apriltag_detector()(families="tag36h11", nthreads=1)  # quad_decimate=2.0
    at_full = _safe_apriltag_detector()(families="tag36h11", nthreads=1, quad_decimate=1.0)
    cv_bare = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11),
                                      cv2.aruco.DetectorParameters())

    def ours(g, det):
        d = det.detect(g)
        if det.registry is not None:
            group_faces(d.faces, det.registry, cam)
        return {f.marker_id for f in d.faces}

    def cv(g):
        _, ids, _ = cv_bare.detectMarkers(g)
        return set() if ids is None else set(ids.ravel().tolist())

    for name, (imgs, truth) in sets.items():
        det = ours_det if name == "rendered envelope" else fam_det
        rows = [
            (f"fidtrack ({det.backend_name}, + grouping)", timeit(lambda g: ours(g, det), imgs, truth)),
            ("AprilTag 3 default (quad_decimate 2)", timeit(lambda g: {d.tag_id for d in at_default.detect(g)},
                                                           imgs, truth)),
            ("AprilTag 3 quad_decimate 1", timeit(lambda g: {d.tag_id for d in at_full.detect(g)}, imgs, truth)),
            ("OpenCV ArucoDetector (defaults)", timeit(cv, imgs, truth)),
        ]
        ref = rows[0][1][0]
        print(f"\n{name}: {len(imgs)} frames, {imgs[0].shape[1]}x{imgs[0].shape[0]}")
        print(f"{'detector':42s} {'ms/frame':>9s} {'recall':>7s} {'ours / this':>12s}")
        for label, (ms, rec) in rows:
            print(f"{label:42s} {ms:9.2f} {rec:7.3f} {ref / ms:12.2f}")


if __name__ == "__main__":
    main()
