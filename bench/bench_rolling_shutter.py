"""Rolling shutter: the shutter-aware pose against the frame-time pose (issue 27, point 3).

A leader turning in place at 1 rad/s, 1 m ahead of a still follower (its origin; the default camera, 640x480,
mounted 0.10 m forward and 0.20 m up), seen by a 30 us rolling shutter (480 rows: 14.4 ms from the first row
to the last) through the machine-vision profile's sensor (``assets/cameras/profiles/machine-vision.yaml``:
3 ms exposure, shot and read noise) with its global shutter replaced by the rolling one. Frames at 30 Hz are
rendered with :func:`fidtrack.render.camera.render_frame` (each row at its own read-out time) and go through
two pipelines with the DUKF, on the same frames:

* **frame-time**: the frame solved as one instant (:func:`fidtrack.vision.pose.robot.solve_robot`); its
  measurement is stamped with the frame's timestamp, the first row's read-out (a UVC/V4L2 camera's start-of-
  frame stamp); also shown against the truth at the middle row (the best stamp a frame-time pose can have);
* **shutter-aware**: :func:`fidtrack.vision.pose.shutter.solve_shutter_aware`, each corner at its row's
  time, the motion from the pipeline's DUKF prediction; its measurement time is the middle row.

Printed: theta12 (and e12, alpha12) error median and p95 of each per-frame measurement against the truth at
its own time, the first 10 frames (the filter settling) left out, and the target: shutter-aware p95 <= 0.5x
the frame-time p95.

    python bench/bench_rolling_shutter.py [--frames 90] [--line-delay 30e-6] [--rate 1.0]
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--line-delay", type=float, default=30e-6, help="s per row")
    ap.add_argument("--rate", type=float, default=1.0, help="the leader's turn rate, rad/s")
    ap.add_argument("--distance", type=float, default=1.0, help="m")
    ap.add_argument("--skip", type=int, default=10, help="frames left out while the filter settles")
    a = ap.parse_args(argv)
    from record import Results  # bench/ is on sys.path when this script runs

    rec = Results(__file__)

    from fidtrack.markers.registry import Registry
    from fidtrack.markers.structure import load_structure
    from fidtrack.render.camera import effects_rng, load_profile, moving_world, render_frame
    from fidtrack.render.renderer import SceneRenderer
    from fidtrack.render.world import Robot, World
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.geometry.transforms import planar_T, wrap_angle
    from fidtrack.vision.pipeline import Pipeline
    from fidtrack.vision.pose.shutter import RollingShutter

    cam, spec = CameraModel.default(), load_structure()
    prof = load_profile("machine-vision").with_(shutter={"line_delay_s": a.line_delay})
    rs = RollingShutter(a.line_delay, cam.height)
    rid = spec.robot_ids[0]
    r = SceneRenderer(cam)
    pipes = {"frame-time": Pipeline(Registry(spec), cam, robots={rid}, filter_name="dukf", roi=True),
             "shutter-aware": Pipeline(Registry(spec), cam, robots={rid}, filter_name="dukf", roi=True, shutter=rs)}
    errs = {k: [] for k in ("frame-time (first-row stamp)", "frame-time (middle-row truth)", "shutter-aware")}
    dt, t_render = 1 / 30, 0.0
    subs = []
    for i in range(a.frames):
        t = i * dt  # the middle row's read-out time
        yaw = a.rate * t
        world = World(robots=(Robot(rid, planar_T(a.distance, 0.0, yaw), spec),), T_W_follower=np.eye(4))
        t0 = time.perf_counter()
        fr = render_frame(r, moving_world(world, (0.0, 0.0), (0.0, a.rate)), prof, effects_rng(0, i, prof), cam, t=t)
        t_render += time.perf_counter() - t0
        subs.append(fr.subframes)
        img = np.ascontiguousarray(fr.image[:, :, ::-1])

        def truth(tt):
            return np.array([a.distance, 0.0, wrap_angle(a.rate * tt)])  # e12, alpha12, theta12 (follower at 0)

        for name, p in pipes.items():
            stamp = t - rs.half_span_s if name == "frame-time" else t
            res = p.process(img, stamp).robot(rid)
            if i < a.skip or res is None or res.pose is None:
                continue
            z = res.z
            if name == "frame-time":
                for key, tt in (("frame-time (first-row stamp)", stamp), ("frame-time (middle-row truth)", t)):
                    d = z - truth(tt)
                    errs[key].append([d[0], wrap_angle(d[1]), wrap_angle(d[2])])
            else:
                d = z - truth(t)
                errs["shutter-aware"].append([d[0], wrap_angle(d[1]), wrap_angle(d[2])])
    load = os.getloadavg()[0]
    print(f"leader turning at {a.rate:g} rad/s at {a.distance:g} m; line delay {a.line_delay * 1e6:g} us x "
          f"{cam.height} rows ({(cam.height - 1) * a.line_delay * 1e3:.1f} ms); {a.frames} frames "
          f"({a.skip} left out), {np.mean(subs):.1f} sub-frames and {1000 * t_render / a.frames:.0f} ms a frame "
          f"to render (load {load:.1f})")
    print(f"{'pose':32s} {'n':>4s} {'theta12 med':>12s} {'theta12 p95':>12s} {'alpha12 p95':>12s} {'e12 p95':>10s}"
          "   (mrad, mrad, mrad, mm)")
    rec.figure("rate", a.rate, "the leader's turn rate", unit="rad/s", fmt="{:g}")
    rec.figure("distance", a.distance, "the leader's distance", unit="m", fmt="{:g}")
    rec.figure("line_delay_us", a.line_delay * 1e6, "line delay", unit="us", fmt="{:g}")
    rec.figure("rows", cam.height, "rows", fmt="{:d}")
    rec.figure("span_ms", (cam.height - 1) * a.line_delay * 1e3, "first row to last", unit="ms", fmt="{:.1f}")
    rec.figure("frames", a.frames, "frames", fmt="{:d}")
    rec.figure("skip", a.skip, "frames left out while the filter settles", fmt="{:d}")
    rec.figure("subframes", float(np.mean(subs)), "sub-frames per frame, mean", fmt="{:.1f}")
    rec.figure("render_ms", 1000 * t_render / a.frames, "render time per frame", unit="ms", fmt="{:.0f}",
               kind="timing")
    p95, rows = {}, []
    keys = {"frame-time (first-row stamp)": "first", "frame-time (middle-row truth)": "mid", "shutter-aware": "aware"}
    for k, v in errs.items():
        v = np.abs(np.asarray(v))
        if not len(v):
            print(f"{k:32s} no measurement")
            continue
        p95[k] = np.percentile(v[:, 2], 95)
        print(f"{k:32s} {len(v):4d} {1e3 * np.median(v[:, 2]):12.2f} {1e3 * p95[k]:12.2f} "
              f"{1e3 * np.percentile(v[:, 1], 95):12.2f} {1e3 * np.percentile(v[:, 0], 95):10.2f}")
        kk = keys[k]
        figs = (("n", len(v), "measurements", "{:d}", ""),
                ("theta_med", 1e3 * np.median(v[:, 2]), "theta12 error median", "{:.2f}", "mrad"),
                ("theta_p95", 1e3 * p95[k], "theta12 error p95", "{:.2f}", "mrad"),
                ("alpha_p95", 1e3 * np.percentile(v[:, 1], 95), "alpha12 error p95", "{:.2f}", "mrad"),
                ("e_p95", 1e3 * np.percentile(v[:, 0], 95), "e12 error p95", "{:.2f}", "mm"))
        for fk, val, lab, fmt, unit in figs:
            rec.figure(f"{kk}_{fk}", val, f"{k}: {lab}", unit=unit, fmt=fmt)
        rows.append([k, str(len(v)), *(f"{rec.figures[f'{kk}_{fk}']['text']} {u}".rstrip()
                                      for fk, _, _, _, u in figs[1:])])
    rec.table("poses", ["pose", "n", "theta12 error median", "theta12 p95", "alpha12 p95", "e12 p95"], rows)
    sa, ft = p95.get("shutter-aware"), p95.get("frame-time (first-row stamp)")
    if sa is not None and ft is not None:
        ratio = sa / ft
        print(f"target: shutter-aware theta12 p95 <= 0.5x the frame-time pose's: {ratio:.2f}x "
              f"({'met' if ratio <= 0.5 else 'not met'}); against the frame-time pose with a middle-row truth: "
              f"{sa / p95['frame-time (middle-row truth)']:.2f}x")
        rec.figure("ratio", ratio, "shutter-aware theta12 p95 over the frame-time pose's (first-row stamp)",
                   unit="x", fmt="{:.2f}", target=0.5, op="<=")
        rec.figure("ratio_mid", sa / p95["frame-time (middle-row truth)"],
                   "shutter-aware theta12 p95 over the frame-time pose's against the middle row's truth", unit="x",
                   fmt="{:.2f}")
    rec.write()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
