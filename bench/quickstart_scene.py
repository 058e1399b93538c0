"""The README quick-start scene (one leader at (1.2, 0.1) m, heading 30 deg): every decoded face with its
view angle, corner error and predicted sigma, and each solver's e12 / theta12 error, with the per-face
corner-noise model (default) and with one sigma for every face (0.25 px, the old behaviour).

    PYTHONPATH=. python bench/quickstart_scene.py
"""

from __future__ import annotations

import math

import numpy as np


def main():
    from fidtrack.markers import load_structure
    from fidtrack.render import Robot, SceneRenderer, World
    from fidtrack.vision import CameraModel
    from fidtrack.vision.pose.corner_noise import face_sigma
    from fidtrack.vision.detect.detector import Detector
    from fidtrack.vision.detect.grouping import group_faces
    from fidtrack.vision.geometry.transforms import wrap_angle
    from fidtrack.vision.pose.robot import solve_robot

    spec, cam = load_structure(), CameraModel.default()
    world = World(robots=(Robot.at(0, 1.2, 0.1, np.radians(30), spec),))
    with SceneRenderer(cam) as r:
        frame = r.render(world)
    tp = frame.truth["robots"][0]["planar"]
    det = Detector(registry=spec)
    robot = group_faces(det.detect(frame.image[:, :, ::-1]).faces, det.registry, cam)[0]
    truth = {m["marker_id"]: m for m in frame.truth["markers"]}
    print("| face | view angle (deg) | truth visible | corner error per axis (px) | predicted sigma (px) |\n"
          "|---|---|---|---|---|")
    for f in robot.faces:
        m = truth[f.marker_id]
        d = f.corners - np.asarray(m["corners"])
        print(f"| {f.face_index} | {m['view_angle_deg']:.1f} | {m['visible']} | {np.sqrt(np.mean(d**2)):.3f} | "
              f"{face_sigma(f.corners):.3f} |")
    print("\n| solver | corner sigma | faces used | e12 error (mm) | theta12 error (deg) |\n|---|---|---|---|---|")
    for s in ("lowe", "wls", "ci", "sqpnp", "iterative"):
        for sp in (None, 0.25):
            p = solve_robot(robot, cam, s, sigma_px=sp)
            print(f"| {s} | {'per-face model' if sp is None else '0.25 px, every face'} | {p.faces} | "
                  f"{1000 * (p.planar[0] - tp['e12']):.2f} | "
                  f"{math.degrees(wrap_angle(p.planar[2] - tp['theta12'])):.3f} |")


if __name__ == "__main__":
    main()
