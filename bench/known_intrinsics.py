"""Known intrinsics proved on the image: the corners the camera model projects against the corners found in
noise-free 1280x960 renders (OpenCV's ArucoDetector, then fidtrack's edge-line refinement), for the three
cameras of ``tests/test_render.py`` (which asserts mean <= 0.15 px and max <= 0.5 px on the same frames).

    PYTHONPATH=. python bench/known_intrinsics.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from record import Results


def main():
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_render import INTRINSICS, detect_ids, gray

    from fidtrack.markers.structure import load_structure
    from fidtrack.render import Robot, SceneRenderer, World
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.detect.refine import refine_quad_edges

    spec = load_structure()
    res, rows = Results(__file__), []
    print("| camera | corners | mean 2-D distance (px) | max (px) | per-axis RMS (px) |\n|---|---|---|---|---|")
    with SceneRenderer(CameraModel.default()) as r:
        for name, K in INTRINSICS.items():
            cam = CameraModel(K=K, width=1280, height=960)
            r.set_camera(cam)
            rng = np.random.default_rng(7)
            d = []
            for k in range(8):  # the test's frames
                world = World(robots=(Robot.at(0, 0.5 + 0.25 * k, rng.uniform(-0.1, 0.1), rng.uniform(-1.3, 1.3),
                                               spec),))
                frame = r.render(world)
                g = gray(frame.image)
                found = detect_ids(g, spec.marker_family)
                for m in frame.truth["markers"]:
                    if m["visible"] and m["span_px"] >= 20 and m["marker_id"] in found:
                        refined = refine_quad_edges(g, found[m["marker_id"]], cells=spec.marker_family.cells)
                        d.append(refined - np.asarray(m["corners"]))
            d = np.concatenate(d)
            dist = np.linalg.norm(d, axis=1)
            print(f"| {name} | {len(d)} | {dist.mean():.3f} | {dist.max():.3f} | {np.sqrt(np.mean(d**2)):.3f} |")
            rows.append([name, str(len(d)), f"{dist.mean():.3f}", f"{dist.max():.3f}", f"{np.sqrt(np.mean(d**2)):.3f}"])
            res.figure(f"{name}_mean_px", dist.mean(), f"{name}: mean 2-D corner distance", unit="px", fmt="{:.3f}",
                       target=0.15)
            res.figure(f"{name}_max_px", dist.max(), f"{name}: largest corner distance", unit="px", fmt="{:.3f}",
                       target=0.5)
            res.figure(f"{name}_corners", len(d), f"{name}: corners", fmt="{:d}")
    res.table("cameras", ["camera", "corners", "mean 2-D distance (px)", "max (px)", "per-axis RMS (px)"], rows,
              exact=True)
    res.write()


if __name__ == "__main__":
    main()
