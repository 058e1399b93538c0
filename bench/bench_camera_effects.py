"""The standard tracking run through a camera profile, and what each effect costs (issue 27's tracking target).

Runs ``fidtrack track --measurements render``'s scenario (``standard``, or ``--duration`` seconds of it) in one
process: without effects (today's rendering), through the profile, and through the profile with one effect
taken out at a time (the rolling shutter as a global one; the frame-time pose on the rolling shutter's
frames; the motion blur: a 0.1 ms exposure with 100 times the light, no auto-exposure; JPEG; the sensor
noise: 1e4 times the electrons, no read noise; the gamma: linear output), so each effect's share of the error is measured on the same motion. Printed per run: the
DUKF's e12, alpha12, theta12 RMSE after 2 s and their ratio to the run without effects, the mean planar NEES
with its 95 % band, frames with a measurement, sub-frames and milliseconds per rendered frame. The target:
RMSE within 1.5x of the run without effects and the NEES inside its band.

    python bench/bench_camera_effects.py [--profile webcam] [--duration 20] [--only base,profile]
    python bench/bench_camera_effects.py --corners      # each effect's corner error and code-size bias

``--corners``: three frames of a leader 1.1 m ahead while the follower drives at 0.3 m/s and turns at
0.3-0.5 rad/s, through the profile and through it with one effect out; the detector's corners against the
truth (each corner at its row's time), and the detected code's perimeter against the truth's (the code-size
bias that turns into an e12 bias).
"""

from __future__ import annotations

import argparse
import os
import time


def variants(p):
    yield "profile", p
    if p.shutter.line_delay_s > 0:
        yield "frame-time pose", p  # the rolling shutter, solved as one instant
        yield "global shutter", p.with_(shutter={"line_delay_s": 0.0})
    if p.exposure.time_s > 0 or p.exposure.auto is not None:
        # a 0.1 ms exposure with 100 times the light: the electrons of a 10 ms one, without its blur
        yield "no motion blur", p.with_(exposure={"time_s": 1e-4, "auto": None},
                                        sensor={} if p.sensor.white_e_per_s is None else
                                        {"white_e_per_s": p.sensor.white_e_per_s * 100})
    if p.output.jpeg_quality is not None:
        yield "no JPEG", p.with_(output={"jpeg_quality": None})
    if p.output.gamma != 1:
        yield "linear output", p.with_(output={"gamma": 1.0})
    if p.sensor.white_e_per_s is not None:
        yield "no sensor noise", p.with_(sensor={"read_noise_e": 0.0, "white_e_per_s": p.sensor.white_e_per_s * 1e4,
                                                 "full_well_e": p.sensor.full_well_e * 1e4,
                                                 "gain_dn_per_e": p.sensor.gain_dn_per_e * 1e-4})


def corner_attribution(prof, rec=None) -> None:
    import numpy as np

    from fidtrack.markers.registry import Registry
    from fidtrack.markers.structure import load_structure
    from fidtrack.render.camera import effects_rng, moving_world, render_frame, sensor_camera
    from fidtrack.render.renderer import SceneRenderer
    from fidtrack.render.world import Robot, World
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.detect.detector import Detector
    from fidtrack.vision.geometry.transforms import planar_T

    cam, spec = CameraModel.default(), load_structure()
    det, rid = Detector(registry=Registry(spec)), spec.robot_ids[0]
    runs = [("profile", prof)] + [(n, p) for n, p in variants(prof) if n not in ("profile", "frame-time pose")]
    if prof.optics.f_number is not None:
        runs.append(("no defocus", prof.with_(optics={"f_number": None})))

    def perimeter(q):
        return float(np.sum(np.linalg.norm(q - np.roll(q, -1, 0), axis=1)))

    print(f"{'run':18s} {'faces':>5s} {'corner err median':>18s} {'p95':>7s} {'code size bias':>15s}")
    rows = []
    for name, p in runs:
        r = SceneRenderer(sensor_camera(cam, p))
        errs, size = [], []
        for k, (yaw, w2) in enumerate([(0.3, 0.5), (-0.4, -0.5), (0.1, 0.3)]):
            world = World(robots=(Robot(rid, planar_T(1.1, 0.05 * k, yaw), spec),), T_W_follower=np.eye(4))
            fr = render_frame(r, moving_world(world, (0.3, w2), (0.3, 0.0)), p, effects_rng(0, k, p), cam)
            truth = {m["marker_id"]: m for m in fr.truth["markers"] if m["visible"]}
            for f in det.detect(np.ascontiguousarray(fr.image[:, :, ::-1])).faces:
                m = truth.get(f.marker_id)
                if m is None:
                    continue
                t, c = np.array(m.get("corners_shutter") or m["corners"]), np.asarray(f.corners)
                errs.append(np.linalg.norm(c - t, axis=1))
                size.append(perimeter(c) / perimeter(t) - 1)
        e = np.concatenate(errs) if errs else np.array([np.nan])
        print(f"{name:18s} {len(size):5d} {np.median(e):15.3f} px {np.percentile(e, 95):7.3f} "
              f"{100 * np.mean(size):+14.2f} %", flush=True)
        r.close()
        if rec is not None:
            k = _key(name)
            rec.figure(f"{k}_faces", len(size), f"{name}: faces", fmt="{:d}")
            rec.figure(f"{k}_median", float(np.median(e)), f"{name}: corner error median", unit="px", fmt="{:.3f}")
            rec.figure(f"{k}_p95", float(np.percentile(e, 95)), f"{name}: corner error p95", unit="px", fmt="{:.3f}")
            rec.figure(f"{k}_bias", 100 * float(np.mean(size)), f"{name}: code size bias", unit="%", fmt="{:+.2f}")
            rows.append([name, str(len(size)), f"{np.median(e):.3f} px", f"{np.percentile(e, 95):.3f} px",
                         f"{100 * np.mean(size):+.2f} %"])
    print(f"(load {os.getloadavg()[0]:.1f})")
    if rec is not None:
        rec.table("corners", ["run", "faces", "corner error median", "p95", "code size bias"], rows)


def _key(name: str) -> str:
    """A run's name as a figure key: "no JPEG" -> no_jpeg."""
    return "".join(c if c.isalnum() else "_" for c in name.lower()).strip("_")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="webcam")
    ap.add_argument("--duration", type=float, default=None, help="s of the standard scenario (default: all 20)")
    ap.add_argument("--only", default=None, help="comma-separated run names besides base (profile, 'no JPEG', ...)")
    ap.add_argument("--corners", action="store_true", help="each effect's corner error and code-size bias")
    a = ap.parse_args(argv)
    from record import Results  # bench/ is on sys.path when this script runs

    # one results file per kind of run: the corners, the profile against no effects, the effects taken out
    tag = "_corners" if a.corners else "" if a.only in (None, "profile") else "_variants"
    rec = Results(__file__, "bench_camera_effects" + tag + ("" if a.profile == "webcam" else f"_{_key(a.profile)}"))
    if a.corners:
        from fidtrack.render.camera import load_profile as _lp

        corner_attribution(_lp(a.profile), rec)
        rec.write()
        return 0

    from fidtrack.markers.structure import load_structure
    from fidtrack.render.camera import load_profile, sensor_camera
    from fidtrack.render.renderer import SceneRenderer
    from fidtrack.vision.app.evaluate import nees_band
    from fidtrack.vision.app.rendered_measurements import RenderedMeasurements
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.track.scenarios import load_scenario
    from fidtrack.vision.track.simulate import simulate

    sc = load_scenario("standard")
    if a.duration:
        sc = sc.with_(duration=a.duration)
    cam, spec = CameraModel.default(), load_structure()
    prof = load_profile(a.profile)
    only = None if a.only is None else set(a.only.split(","))
    runs = [("base", None)] + list(variants(prof))
    base, rows = None, []
    rec.figure("duration", sc.duration, "s of the standard scenario", unit="s", fmt="{:g}")
    print(f"standard scenario, {sc.duration:g} s at {sc.camera_rate:g} Hz; profile {prof.name}")
    print(f"{'run':18s} {'e12 RMSE':>10s} {'alpha12':>9s} {'theta12':>9s}  {'ratio e/a/t':>17s} {'NEES':>6s} "
          f"{'band95':>11s} {'found':>9s} {'sub':>5s} {'ms/frame':>9s}")
    for name, p in runs:
        if only is not None and name not in only and name != "base":
            continue
        r = SceneRenderer(cam if p is None else sensor_camera(cam, p))
        src = RenderedMeasurements(r, cam, spec, profile=p, seed=sc.seed, shutter_aware=name != "frame-time pose")
        t0 = time.perf_counter()
        run = simulate(sc, ("dukf",), source=src)
        wall = time.perf_counter() - t0
        d = run.summary["filters"]["dukf"]
        rm = d["rmse"]
        n = sum(1 for row in run.rows if row["t"] > run.summary["skip_s"])
        lo, hi = nees_band(n, 3)
        ratio = "" if base is None else "/".join(f"{rm[k] / base[k]:.2f}" for k in ("e", "alpha", "theta"))
        if name == "base":
            base = rm
        sub = "1" if p is None else f"{src.seq.counts['subframes'] / max(src.seq.counts['frames'], 1):.1f}"
        print(f"{name:18s} {rm['e']:10.5f} {rm['alpha']:9.6f} {rm['theta']:9.6f}  {ratio:>17s} {d['nees_mean']:6.2f} "
              f"{lo:5.2f}-{hi:<5.2f} {src.found:4d}/{src.frames:<4d} {sub:>5s} {1000 * wall / max(src.frames, 1):9.0f}",
              flush=True)
        r.close()
        k = _key(name)
        for fk, v, lab, fmt, unit in (("e", 1e3 * rm["e"], "e12 RMSE", "{:.2f}", "mm"),
                                      ("alpha", 1e3 * rm["alpha"], "alpha12 RMSE", "{:.3f}", "mrad"),
                                      ("theta", 1e3 * rm["theta"], "theta12 RMSE", "{:.3f}", "mrad"),
                                      ("nees", d["nees_mean"], "mean planar NEES (3 dof)", "{:.2f}", "")):
            rec.figure(f"{k}_{fk}", v, f"{name}: {lab}", unit=unit, fmt=fmt,
                       **({"target": (lo, hi), "op": "in"} if fk == "nees" else {}))
        rec.figure(f"{k}_band_lo", lo, f"{name}: the NEES's 95 % band, lower end", fmt="{:.2f}")
        rec.figure(f"{k}_band_hi", hi, f"{name}: the NEES's 95 % band, upper end", fmt="{:.2f}")
        rec.figure(f"{k}_found", src.found, f"{name}: frames with a measurement", fmt="{:d}")
        rec.figure(f"{k}_frames", src.frames, f"{name}: frames", fmt="{:d}")
        rec.figure(f"{k}_sub", float(sub), f"{name}: sub-frames per frame", fmt="{:.1f}" if p is not None else "{:g}")
        rec.figure(f"{k}_ms", 1000 * wall / max(src.frames, 1), f"{name}: ms per frame", unit="ms", fmt="{:.0f}",
                   kind="timing")
        if name != "base":
            for q, lab in (("e", "e12"), ("alpha", "alpha12"), ("theta", "theta12")):
                rec.figure(f"{k}_ratio_{q}", rm[q] / base[q], f"{name}: {lab} RMSE over the run without effects",
                           unit="x", fmt="{:.2f}", target=1.5, op="<=")
        rows.append([name, f"{1e3 * rm['e']:.2f} mm", f"{1e3 * rm['alpha']:.3f} mrad", f"{1e3 * rm['theta']:.3f} mrad",
                     ratio.replace("/", " / "), f"{d['nees_mean']:.2f}", f"{lo:.2f}-{hi:.2f}", f"{src.found} of {src.frames}",
                     sub, f"{1000 * wall / max(src.frames, 1):.0f}"])
    rec.table("runs", ["run", "e12 RMSE", "alpha12", "theta12", "ratio to no effects (e / a / t)", "mean NEES",
                       "95 % band", "frames found", "sub-frames", "ms/frame"], rows)
    rec.write()
    print(f"(m, rad; NEES: the DUKF's mean over the frames after 2 s, 3 dof; ms/frame: render + pipeline + filter, "
          f"load {os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
