"""`fidtrack calibrate mount` against the synthetic camera's known mount: the error of T_B_C from one photo.

For each camera mount (height, pitch, yaw, roll) and board placement, renders the default ChArUco board
(7 x 5 squares of 35 mm) lying on the ground (3 mm thick) before a 640x480 camera with distortion
(k1 = -0.12, k2 = 0.03) and the CAMERA_LIKE look (noise, blur), with ``--seeds`` noise draws each; solves
the mount with ``fidtrack.vision.camera.calibration.solve_mount`` (what the command runs) and prints the translation
error (mm) and rotation error (deg) against the true mount, and the corner RMS.

Run::

    PYTHONPATH=. python bench/bench_mount.py [--seeds 0 1 2]
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from record import Results

#: (forward, left, up m; pitch down, yaw left, roll deg)
MOUNTS = [(0.08, -0.02, 0.22, 25.0, 3.0, 1.0), (0.10, 0.0, 0.20, 15.0, 0.0, 0.0), (0.05, 0.03, 0.30, 35.0, -4.0, -2.0)]
#: board origin (x, y m) and yaw (deg): upright for the camera, and turned 90 deg
PLACES = [(0.55, 0.12, -90.0), (0.40, -0.09, 0.0)]


def main(argv=None) -> int:
    import cv2

    from fidtrack.render.calibration import floor_world
    from fidtrack.render.effects import CAMERA_LIKE
    from fidtrack.render.renderer import SceneRenderer
    from fidtrack.vision.camera.calibration import BoardSpec, board_on_floor, detect_board, solve_mount
    from fidtrack.vision.camera.model import CameraModel, default_mount

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    a = ap.parse_args(argv)
    rec = Results(__file__)

    def rot(axis, deg):
        return cv2.Rodrigues(np.asarray(axis, float) * math.radians(deg))[0]

    board = BoardSpec()
    K = np.array([[520.0, 0, 322.0], [0, 518.0, 236.0], [0, 0, 1]])
    r = None
    dts, dRs = [], []
    print(f"{'mount (fwd, left, up m; pitch, yaw, roll deg)':48s} {'board (x, y m; yaw)':22s} seed  corners  "
          "rms px  dt mm  dR deg")
    try:
        for fwd, left, up, pitch, yaw, roll in MOUNTS:
            T = np.eye(4)
            T[:3, :3] = rot((0, 0, 1), yaw) @ rot((0, 1, 0), pitch) @ rot((1, 0, 0), roll) @ default_mount()[:3, :3]
            T[:3, 3] = (fwd, left, up)
            cam = CameraModel(K=K, width=640, height=480, dist=np.array([-0.12, 0.03, 0, 0, 0]), T_B_C=T)
            if r is None:
                r = SceneRenderer(cam)
            r.set_camera(cam)
            for bx, by, byaw in PLACES:
                T_B_board = board_on_floor(bx, by, math.radians(byaw), 0.003)
                for seed in a.seeds:
                    img = r.render(floor_world(board, T_B_board), CAMERA_LIKE, np.random.default_rng(seed)).image
                    gray = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)
                    view = detect_board(gray, board)
                    label = f"({fwd:.2f}, {left:+.2f}, {up:.2f}; {pitch:.0f}, {yaw:+.0f}, {roll:+.0f})"
                    where = f"({bx:.2f}, {by:+.2f}; {byaw:+.0f})"
                    if view is None:
                        print(f"{label:48s} {where:22s} {seed:4d}  board not found")
                        continue
                    res = solve_mount(view, cam.with_(T_B_C=default_mount()), T_B_board)
                    dt = 1000 * np.linalg.norm(res.T_B_C[:3, 3] - T[:3, 3])
                    dR = math.degrees(np.linalg.norm(cv2.Rodrigues(res.T_B_C[:3, :3] @ T[:3, :3].T)[0]))
                    dts.append(dt)
                    dRs.append(dR)
                    print(f"{label:48s} {where:22s} {seed:4d}  {res.corners:7d}  {res.rms_px:6.3f}  {dt:5.2f}  "
                          f"{dR:6.3f}")
    finally:
        if r is not None:
            r.close()
    print(f"\n{len(dts)} photos: translation error median {np.median(dts):.2f} mm, max {max(dts):.2f} mm; "
          f"rotation error median {np.median(dRs):.3f} deg, max {max(dRs):.3f} deg")
    rec.figure("photos", len(dts), "rendered photos solved", fmt="{:d}")
    rec.figure("dt_median_mm", float(np.median(dts)), "translation error, median", unit="mm", fmt="{:.2f}")
    rec.figure("dt_max_mm", float(max(dts)), "translation error, worst", unit="mm", fmt="{:.2f}")
    rec.figure("dR_median_deg", float(np.median(dRs)), "rotation error, median", unit="deg", fmt="{:.3f}")
    rec.figure("dR_max_deg", float(max(dRs)), "rotation error, worst", unit="deg", fmt="{:.3f}")
    rec.write()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
