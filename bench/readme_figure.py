"""The README's picture: a frame of the synthetic camera with the overlay of ``fidtrack live --record``.

    python bench/readme_figure.py [--out docs/images/overlay.png]

Two robots in front of the default camera (rendered at 960x720, the same field of view), clutter behind,
camera-like noise and blur; the frame goes through :class:`fidtrack.vision.pipeline.Pipeline` (detect, group, Lowe)
and :func:`fidtrack.vision.app.annotate.annotate` draws each face and, per robot, its axes and its e12, alpha12,
theta12. Prints what was solved against the renderer's truth.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "images" / "overlay.png"))
    args = ap.parse_args()
    import cv2

    from fidtrack.markers.registry import Registry
    from fidtrack.markers.structure import load_structure
    from fidtrack.render import Robot, SceneRenderer, World
    from fidtrack.render.effects import CAMERA_LIKE
    from fidtrack.render.world import Box
    from fidtrack.vision.app.annotate import annotate, frame_robots
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.geometry.transforms import planar_T
    from fidtrack.vision.pipeline import Pipeline

    spec = load_structure()
    cam = CameraModel.default().resized(960, 720)
    world = World(robots=(Robot.at(0, 0.75, 0.17, math.radians(-35), spec),
                          Robot.at(1, 1.3, -0.33, math.radians(25), spec)),
                  boxes=(Box(planar_T(3.2, 0.9, 0.3), (0.4, 0.4, 0.5), (0.55, 0.7, 0.6)),
                         Box(planar_T(3.0, -0.9, -0.2), (0.5, 0.3, 0.35), (0.7, 0.6, 0.45))))
    with SceneRenderer(cam) as r:
        frame = r.render(world, CAMERA_LIKE, np.random.default_rng(0))
    img = np.ascontiguousarray(frame.image[:, :, ::-1])  # RGB -> BGR
    pipe = Pipeline(Registry(spec), cam, warm_start=False)
    res = pipe.process(img)
    out = annotate(img, [f.to_dict() for f in res.detections.faces], camera=cam, robots=frame_robots(res),
                   structure=pipe.registry)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(args.out, out)
    for rb in frame.truth["robots"]:
        got = res.robot(rb["robot_id"])
        z = None if got is None or got.pose is None else got.z
        p = rb["planar"]
        print(f"robot {rb['robot_id']}: truth e12 {p['e12']:.3f} m, theta12 {math.degrees(p['theta12']):+.1f} deg; "
              + ("not solved" if z is None else f"solved {z[0]:.3f} m, {math.degrees(z[2]):+.1f} deg"))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
