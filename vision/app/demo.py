"""The main job end to end on the embedded default (``fidtrack demo``): a report folder.

1. **Tracking**: a 5 s leader-follower run of the ``standard`` scenario rendered
   by the synthetic camera; every frame detected, solved (Lowe) and fed to the
   DUKF, the joint UKF and the EKF (:func:`vision.track.simulate.run_track`, the frames
   kept); tables of RMSE, plots of the trajectory, estimates and errors.
2. **Pose solvers** on the same frames: Lowe, PRA (warm from the previous
   frame) and WLS against the ground truth, with time per solve.
3. **PRA convergence curves** (:func:`vision.app.pra_curves.run_curves`, a small
   Monte Carlo): PRA beside Lowe, cold and warm starts.
4. **Render-and-detect scenes**: envelope and random multi-robot scenes with
   distractor markers: recall, unknown ids, corner error, time per frame.
5. Annotated frames.
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

import numpy as np


def _tile(images, cols=4, scale=0.5):
    import cv2

    h, w = images[0].shape[:2]
    h2, w2 = int(h * scale), int(w * scale)
    rows = -(-len(images) // cols)
    sheet = np.full((rows * h2, cols * w2, 3), 255, np.uint8)
    for k, im in enumerate(images):
        r, c = divmod(k, cols)
        sheet[r * h2:(r + 1) * h2, c * w2:(c + 1) * w2] = cv2.resize(im, (w2, h2), interpolation=cv2.INTER_AREA)
    return sheet


def _roi_speed(out: Path, cam, spec) -> dict:
    """ms per frame of the per-frame pipeline (detection, refinement, grouping, pose; image decode excluded)
    on the tracking run's saved frames, with regions of interest and with the whole frame, in this process;
    and how many frames gave the same face ids."""
    import cv2

    from markers.registry import Registry
    from vision.pipeline import Pipeline

    frames = [(float(p.stem), cv2.imread(str(p))) for p in sorted((out / "frames").iterdir())]
    ms, ids = {}, {}
    for mode in (True, False):
        pipe = Pipeline(Registry(spec), cam, robots={0}, roi=mode)
        ms[mode], ids[mode] = [], []
        for t, img in frames:
            fr = pipe.process(img, t)
            ms[mode].append(1000 * sum(fr.timings.values()))
            ids[mode].append(sorted(f.marker_id for f in fr.detections.known))
    return {"roi_ms": float(np.mean(ms[True])), "full_ms": float(np.mean(ms[False])), "frames": len(frames),
            "same_ids": sum(a == b for a, b in zip(ids[True], ids[False]))}


def _tracking(out: Path, renderer, cam, spec, seed: int, duration: float, roi: bool = True):
    from vision.app.rendered import RenderedMeasurements
    from vision.app.track import run_track
    from vision.track.scenarios import load_scenario

    sc = load_scenario("standard").with_(duration=duration, seed=seed)
    src = RenderedMeasurements(renderer, cam, spec, save_dir=out / "frames", roi=roi)
    s = run_track(sc, out / "tracking", ("dukf", "ukf", "ekf"), source=src, skip=min(2.0, duration / 3))
    lines = ["## 1. Tracking: a rendered leader-follower run", "",
             f"`standard` scenario, {duration:g} s at {sc.camera_rate:g} Hz: leader at {sc.leader_v:g} m/s, yaw rate "
             f"{sc.w_amplitude:g} sin(2 pi t / {sc.w_period:g}) rad/s; follower {sc.separation:g} m from it on its "
             f"controller. Every frame rendered, detected, "
             f"solved (Lowe) and filtered; {src.report()}. RMSE after "
             f"{s['skip_s']:g} s. " + _speed_text(_roi_speed(out, cam, spec), roi), "",
             "| | e (mm) | alpha (deg) | theta (deg) | v1 (m/s) | w1 (rad/s) | NEES (3 dof) | gated | ms / step |",
             "|---|---|---|---|---|---|---|---|---|"]
    raw = s["raw_rmse"]
    lines.append(f"| raw measurements | {1000 * raw['e']:.2f} | {math.degrees(raw['alpha']):.4f} | "
                 f"{math.degrees(raw['theta']):.3f} | - | - | - | - | - |")
    for name, v in s["filters"].items():
        r = v["rmse"]
        lines.append(f"| {name} | {1000 * r['e']:.2f} | {math.degrees(r['alpha']):.4f} | "
                     f"{math.degrees(r['theta']):.3f} | {r['v1']:.4f} | {r['w1']:.4f} | {v['nees_mean']:.2f} | "
                     f"{v['gated']} | {v['ms_per_step']:.2f} |")
    lines += ["", "![trajectory](tracking/trajectory.png)", "", "![estimates](tracking/estimates.png)", "",
              "![errors](tracking/errors.png)", ""]
    return lines, s


def _speed_text(sp: dict, roi: bool) -> str:
    return (f"The run used {'regions of interest' if roi else 'the whole frame (--no-roi)'}; on its {sp['frames']} "
            f"frames the pipeline (detection, refinement, grouping, pose; image decode excluded) takes "
            f"{sp['roi_ms']:.2f} ms per frame with regions of interest and {sp['full_ms']:.2f} ms with the whole "
            f"frame ({sp['full_ms'] / sp['roi_ms']:.1f}x; same face ids in {sp['same_ids']} of {sp['frames']} "
            "frames; one process, timings under whatever else the machine runs).")


def _solvers(out: Path, cam, spec, every: int = 3):
    import cv2

    from markers.registry import Registry
    from vision.geometry.transforms import wrap_angle
    from vision.pipeline import Pipeline

    truth = {round(float(r["t"]), 6): r for r in csv.DictReader((out / "tracking" / "steps.csv").open())}
    pipe = Pipeline(Registry(spec), cam, warm_start=False)
    errs = {s: [] for s in ("lowe", "pra", "wls", "ci")}
    ms = {s: [] for s in errs}
    failed = {s: 0 for s in errs}
    reasons: dict = {}  # (solver, why) -> count: failed solves and ci's fallbacks to Lowe
    no_truth = no_leader = 0
    T_prev = None
    files = sorted((out / "frames").iterdir())
    for p in files[::every]:
        tr = truth.get(round(float(p.stem), 6))
        if tr is None:
            no_truth += 1
            continue
        obs = [o for o in pipe.detect(cv2.imread(str(p)))[1] if o.faces]
        if not obs:
            no_leader += 1
            continue
        z_true = np.array([float(tr["true_e"]), float(tr["true_alpha"]), float(tr["true_theta"])])
        for s in errs:
            t0 = time.perf_counter()
            res = pipe.solve(obs[0], s, T_prev=T_prev)
            if res.pose is None:
                failed[s] += 1
                reasons[(s, f"failed: {res.error}")] = reasons.get((s, f"failed: {res.error}"), 0) + 1
                continue
            rp = res.pose
            if rp.pose.fallback:
                reasons[(s, f"fallback to {rp.pose.fallback}")] = reasons.get((s, f"fallback to {rp.pose.fallback}"), 0) + 1
            ms[s].append(1000 * (time.perf_counter() - t0))
            d = rp.planar - z_true
            errs[s].append([d[0], float(wrap_angle(d[1])), float(wrap_angle(d[2]))])
            if s == "lowe":
                T_prev = rp.pose.T_cam_obj
    lines = ["## 2. Pose solvers on the same frames", "",
             f"One frame in {every} of the run ({len(errs['lowe'])} frames); PRA warm-started from the previous "
             "solved frame's pose as in tracking; errors against the ground truth. Failed solves: "
             + ", ".join(f"{s} {n}" for s, n in failed.items()) + f"; frames with no truth row {no_truth}, "
             f"frames where no face of the leader was found {no_leader}."
             + "".join(f" {s}: {n} x {why}." for (s, why), n in sorted(reasons.items())), "",
             "| solver | e12 error median / p95 (mm) | alpha12 (deg) | theta12 (deg) | ms / solve |",
             "|---|---|---|---|---|"]
    for s, e in errs.items():
        if not e:
            continue
        a = np.abs(np.array(e))
        lines.append(f"| {s} | {1000 * np.median(a[:, 0]):.2f} / {1000 * np.percentile(a[:, 0], 95):.2f} | "
                     f"{math.degrees(np.median(a[:, 1])):.4f} / {math.degrees(np.percentile(a[:, 1], 95)):.4f} | "
                     f"{math.degrees(np.median(a[:, 2])):.3f} / {math.degrees(np.percentile(a[:, 2], 95)):.3f} | "
                     f"{np.median(ms[s]):.2f} |")
    return lines + [""]


def _curves(out: Path, trials: int):
    from vision.app.pra_curves import run_curves

    s = run_curves(out / "pra_curves", trials=trials, pra_iter=2000)
    med = s["overall_median_iterations"]
    ratios = [med[f"pra/{st}"] / med[f"lowe/{st}"] for st in ("cold", "warm")
              if med.get(f"pra/{st}") and med.get(f"lowe/{st}")]
    verdict = (f"PRA needs {min(ratios):.0f}-{max(ratios):.0f}x Lowe's iterations: the formation paper's claim "
               "that it needs far more holds." if ratios and min(ratios) > 10 else
               "The formation paper's claim that PRA needs far more iterations than Lowe is not borne out here."
               if ratios
               else "")
    lines = ["## 3. PRA convergence curves", "",
             f"Synthetic correspondences, {trials} trials per distance bin and pixel-noise level; PRA (thin) beside "
             "Lowe (thick), cold start (solid) and warm start from the previous frame (dashed). Median iterations "
             "to converge: " + ", ".join(f"{k} {v:g}" for k, v in med.items()) + ". " + verdict, ""]
    for png in sorted((out / "pra_curves").glob("curves_noise_*px.png")):
        lines += [f"![{png.stem}](pra_curves/{png.name})", ""]
    return lines


def _scenes(out: Path, renderer, cam, spec, seed: int):
    import cv2

    from markers.registry import Registry
    from render.effects import CAMERA_LIKE
    from vision.app.annotate import annotate
    from vision.app.render_run import render_to_dir
    from vision.geometry.transforms import wrap_angle
    from vision.pipeline import Pipeline

    sets = {"envelope": 12, "random": 6}
    for name, n in sets.items():
        render_to_dir(out / "scenes" / name, name, n, seed, cam, spec, CAMERA_LIKE, renderer=renderer)
    pipe = Pipeline(Registry(spec), cam, warm_start=False)
    lines = ["## 4. Render-and-detect scenes", "",
             "The envelope sweep (one leader) and random scenes (2-4 robots, clutter, distractor markers whose ids "
             "no robot carries); noise sigma 2, blur 0.5 px.", ""]
    tiles = []
    for name in sets:
        visible = decoded = unknown = 0
        errs, ms, planar, failed = [], [], [], 0
        for raw in (out / "scenes" / name / "truth.jsonl").read_text().splitlines():
            rec = json.loads(raw)
            img = cv2.imread(str(out / "scenes" / name / rec["image"]))
            t1 = time.perf_counter()
            d, grouped = pipe.detect(img)
            groups = {g.robot_id: g for g in grouped}
            ms.append(1000 * (time.perf_counter() - t1))
            got = {f.marker_id: f for f in d.faces}
            unknown += len(d.unknown)
            for m in rec["markers"]:
                if m["visible"] and m["robot_id"] is not None:
                    visible += 1
                    if m["marker_id"] in got:
                        decoded += 1
                        errs += list(np.linalg.norm(got[m["marker_id"]].corners - np.asarray(m["corners"]), axis=1))
            for rb in rec["robots"]:
                g = groups.get(rb["robot_id"])
                if g is not None and g.faces:
                    res = pipe.solve(g)
                    if res.pose is None:
                        failed += 1
                        continue
                    z = res.z
                    p = rb["planar"]
                    planar.append([abs(z[0] - p["e12"]), abs(float(wrap_angle(z[2] - p["theta12"])))])
            if len(tiles) < 8:
                tiles.append(annotate(img, [f.to_dict() for f in d.faces]))
        pl = np.array(planar) if planar else np.full((1, 2), np.nan)
        lines.append(f"- **{name}** ({sets[name]} frames): {decoded} of {visible} visible robot faces decoded, "
                     f"{unknown} unknown ids (distractors, correctly not taken for robots); corner error median "
                     f"{np.median(errs) if errs else float('nan'):.3f} px; Lowe e12 error median "
                     f"{1000 * np.median(pl[:, 0]):.1f} mm, theta12 {math.degrees(np.median(pl[:, 1])):.2f} deg over "
                     f"{len(planar)} robots ({failed} failed solves); {np.mean(ms):.1f} ms per frame "
                     "(detection + grouping).")
    return lines + [""], tiles


def run_demo(out_dir, seed: int = 0, duration: float = 5.0, curve_trials: int = 2, roi: bool = True) -> Path:
    """Write the report folder; return the path of ``report.md``. ``roi``: the tracking run's pipeline
    searches the leader in a region of interest (False: whole frames); the report gives both modes' speed."""
    import cv2

    from markers.registry import Registry
    from markers.structure import load_structure
    from render.renderer import SceneRenderer
    from vision.app.annotate import annotate
    from vision.camera.model import CameraModel
    from vision.detect.detector import Detector

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cam, spec = CameraModel.default(), load_structure()
    t0 = time.perf_counter()
    times = {}
    with SceneRenderer(cam) as r:
        t = time.perf_counter()
        track_lines, _ = _tracking(out, r, cam, spec, seed, duration, roi)
        times["tracking"] = time.perf_counter() - t
        t = time.perf_counter()
        solver_lines = _solvers(out, cam, spec)
        times["solvers"] = time.perf_counter() - t
        t = time.perf_counter()
        curve_lines = _curves(out, curve_trials)
        times["curves"] = time.perf_counter() - t
        t = time.perf_counter()
        scene_lines, tiles = _scenes(out, r, cam, spec, seed)
        times["scenes"] = time.perf_counter() - t
    det = Detector(registry=Registry(spec))
    frames = sorted((out / "frames").iterdir())
    seq = []
    for p in frames[:: max(1, len(frames) // 8)][:8]:
        img = cv2.imread(str(p))
        seq.append(annotate(img, [f.to_dict() for f in det.detect(img).faces]))
    cv2.imwrite(str(out / "sequence_frames.png"), _tile(seq))
    cv2.imwrite(str(out / "scene_frames.png"), _tile(tiles))
    head = ["# fidtrack demo", "",
            f"Camera {cam.width}x{cam.height}, fx = {cam.K[0, 0]:g} px, mounted {cam.T_B_C[2, 3]:g} m above the "
            f"ground; structure `{spec.name}` ({spec.faces_per_robot} coded faces, {spec.family}, code "
            f"{1000 * spec.code_size:g} mm); detector backend {det.backend_name}. Total "
            f"{time.perf_counter() - t0:.0f} s (" + ", ".join(f"{k} {v:.0f} s" for k, v in times.items()) + ").", ""]
    frames_md = ["## 5. Frames", "", "The tracking run (every few frames) and the scenes; green: robot faces with "
                 "marker id, robot and face; red: unknown ids; blue dot: corner TL.", "",
                 "![sequence](sequence_frames.png)", "", "![scenes](scene_frames.png)", ""]
    report = out / "report.md"
    report.write_text("\n".join(head + track_lines + solver_lines + curve_lines + scene_lines + frames_md))
    return report
