"""The main job end to end on the embedded default (``fidtrack demo``): a report folder.

1. **Tracking**: a 5 s leader-follower run of the ``standard`` scenario rendered by the synthetic camera;
   every frame detected, solved (Lowe) and fed to the DUKF, the joint UKF and the EKF
   (:func:`fidtrack.vision.app.track_run.run_track`, the frames kept); RMSE table, plots of the trajectory, the
   estimates and the errors.
2. **Pose solvers** on the same frames: Lowe, PRA (warm from the previous frame), WLS and ci against the
   ground truth, with time per solve.
3. **PRA convergence curves** (:func:`fidtrack.vision.app.pra_curves.run_curves`, a small Monte Carlo): PRA beside
   Lowe, cold and warm starts.
4. **Render-and-detect scenes**: envelope and random multi-robot scenes with distractor markers: recall,
   unknown ids, corner error, time per frame.
5. **Frames**: annotated tiles cropped around the robots.

The report is a :class:`fidtrack.vision.app.reports.document.Report`, written as ``report.md`` and as the
self-contained ``report.html``. Progress goes to the terminal (stderr): the stage, then a bar per stage.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from fidtrack.vision.app.reports.document import Figure, Para, Report, Section, Table, Terms

STAGES = ("tracking", "pose solvers", "PRA curves", "scenes", "frames")

#: The quantities the report uses, defined where they first appear.
TERMS = {
    "e12": "the horizontal distance from the follower's origin (on the ground under its centre) to the leader's, "
           "in mm in the tables and plots.",
    "alpha12": "the bearing of the leader seen from the follower, `atan2(y, x)` in the follower's frame (x forward, "
               "y left), in degrees.",
    "theta12": "the leader's heading relative to the follower's (leader yaw minus follower yaw), in degrees.",
    "v1, w1": "the leader's forward speed (m/s) and yaw rate (rad/s): the follower never measures them, the "
              "filters estimate them.",
    "RMSE": "root mean square error against the ground truth, over the frames after the filters' start-up time.",
    "NEES": "normalised estimation error squared, `err^T P^-1 err`, of the filter's (e12, alpha12, theta12) "
            "estimate against the truth with its own covariance P: about 3 (the number of quantities) when the "
            "covariance describes the errors, above when the filter is overconfident.",
    "gated": "a measurement the filter refused because its chi-square distance from the prediction exceeded "
             "its 99.9 % quantile (counted, never dropped in silence); on the second rejection in a row the filter takes the measurement as a manoeuvre (a re-lock).",
}


def _fmt_s(x: float) -> str:
    return f"{x:.3g} s"


def coinciding_rows(header, rows, skip=("ms",)) -> list[tuple[str, str]]:
    """The pairs of rows (by their first cell) equal in every column but the first and those whose header
    contains a word of ``skip`` (timings): rows a reader would take for a copy, each needing its sentence."""
    keep = [k for k, h in enumerate(header) if k and not any(w in str(h) for w in skip)]
    pairs = []
    for i, a in enumerate(rows):
        for b in rows[i + 1:]:
            if all(a[k] == b[k] for k in keep):
                pairs.append((a[0], b[0]))
    return pairs


def _coincide_paras(pairs, why: dict | None = None) -> list:
    """One paragraph of :func:`coincide_text` sentences for ``pairs`` (none when no rows coincide)."""
    why = {**_WHY, **(why or {})}
    text = " ".join(coincide_text(a, b, why.get((a, b), "the two gave the same estimates on these frames."))
                    for a, b in pairs)
    return [Para(text)] if pairs else []


def coincide_text(a: str, b: str, why: str) -> str:
    """The sentence a table needs where rows ``a`` and ``b`` coincide (``why``: the reason, one clause)."""
    return f"Rows {a} and {b} coincide in every error column to the digits shown: {why}"


#: why rows of the demo's tables coincide, by the pair of rows
_WHY = {
    ("ukf", "ekf"): "the joint UKF and the EKF estimate the same five-state model (e12, alpha12, theta12, v1, w1) "
                    "with the same noises, the measurement is three of those states exactly (z = H x, H = [I 0], "
                    "linear), and over one 33 ms step the unicycle motion is so close to linear that the EKF's "
                    "linearised prediction and the UKF's sigma points agree; they differ in cost (ms / step).",
}


class _Progress:
    """``[k/5] stage ...`` lines and the stage's own bars, on stderr."""

    def __init__(self, enabled: bool):
        self.enabled, self.t = enabled, time.perf_counter()

    def stage(self, name: str, what: str) -> None:
        if self.enabled:
            print(f"[{STAGES.index(name) + 1}/{len(STAGES)}] {name}: {what}", file=sys.stderr, flush=True)
        self.t = time.perf_counter()

    def done(self) -> float:
        dt = time.perf_counter() - self.t
        if self.enabled:
            print(f"      done in {dt:.0f} s", file=sys.stderr, flush=True)
        return dt


def _roi_speed(out: Path, cam, spec) -> dict:
    """ms per frame of the per-frame pipeline (detection, refinement, grouping, pose; image decode excluded)
    on the tracking run's saved frames, with regions of interest and with the whole frame, in this process;
    and how many frames gave the same face ids."""
    import cv2

    from fidtrack.markers.registry import Registry
    from fidtrack.vision.pipeline import Pipeline
    from fidtrack.vision.results import StageStats, stage_timings_ms

    frames = [(float(p.stem), cv2.imread(str(p))) for p in sorted((out / "frames").iterdir())]
    ms, ids, stages = {}, {}, {}
    for mode in (True, False):
        pipe = Pipeline(Registry(spec), cam, robots={0}, roi=mode)
        ms[mode], ids[mode], stages[mode] = [], [], StageStats()
        for t, img in frames:
            fr = pipe.process(img, t)
            ms[mode].append(1000 * sum(fr.timings.values()))
            ids[mode].append(sorted(f.marker_id for f in fr.detections.known))
            stages[mode].add({k: v for k, v in stage_timings_ms(fr.timings).items() if k != "image_decode"})
    return {"roi_ms": float(np.mean(ms[True])), "full_ms": float(np.mean(ms[False])), "frames": len(frames),
            "same_ids": sum(a == b for a, b in zip(ids[True], ids[False])),
            "stages_roi": stages[True].summary(), "stages_full": stages[False].summary()}


def _speed_text(sp: dict, roi: bool) -> str:
    from fidtrack.vision.results import stages_text

    return (f"The run used {'regions of interest' if roi else 'the whole frame (--no-roi)'}; on its {sp['frames']} "
            f"frames the pipeline (detection, refinement, grouping, pose; image decode excluded) takes "
            f"{sp['roi_ms']:.2f} ms per frame with regions of interest and {sp['full_ms']:.2f} ms with the whole "
            f"frame ({sp['full_ms'] / sp['roi_ms']:.1f}x; same face ids in {sp['same_ids']} of {sp['frames']} "
            "frames; one process, timings under whatever else the machine runs). Where a frame's time goes, "
            f"with regions of interest: {stages_text(sp['stages_roi'])}; with the whole frame: "
            f"{stages_text(sp['stages_full'])}.")


def _tracking(out: Path, renderer, cam, spec, seed: int, duration: float, progress: bool,
              roi: bool = True) -> Section:
    from fidtrack.vision.app.rendered_measurements import RenderedMeasurements
    from fidtrack.vision.app.track_run import run_track
    from fidtrack.vision.track.scenarios import load_scenario

    sc = load_scenario("standard").with_(duration=duration, seed=seed)
    src = RenderedMeasurements(renderer, cam, spec, save_dir=out / "frames", roi=roi)
    s = run_track(sc, out / "tracking", ("dukf", "ukf", "ekf"), source=src, skip=min(2.0, duration / 3),
                  progress=progress)
    raw = s["raw_rmse"]
    rows = [["raw measurements (Lowe)", f"{1000 * raw['e']:.2f}", f"{math.degrees(raw['alpha']):.4f}",
             f"{math.degrees(raw['theta']):.3f}", "-", "-", "-", "-", "-"]]
    for name, v in s["filters"].items():
        r = v["rmse"]
        rows.append([name, f"{1000 * r['e']:.2f}", f"{math.degrees(r['alpha']):.4f}", f"{math.degrees(r['theta']):.3f}",
                     f"{r['v1']:.4f}", f"{r['w1']:.4f}", f"{v['nees_mean']:.2f}", str(v["gated"]),
                     f"{v['ms_per_step']:.2f}"])
    header = ["", "e12 (mm)", "alpha12 (deg)", "theta12 (deg)", "v1 (m/s)", "w1 (rad/s)", "NEES", "gated",
              "ms / step"]
    same = coinciding_rows(header, rows)
    return Section(
        "1. Tracking: a rendered leader-follower run",
        "How well each filter follows the leader: the table gives each quantity's error (lower is better, the "
        "filters against the raw measurements they smooth), the plots show it over time.",
        [Terms([(k, TERMS[k]) for k in ("e12", "alpha12", "theta12", "v1, w1", "RMSE", "NEES", "gated")]),
         Para(f"The `standard` scenario, {duration:g} s at {sc.camera_rate:g} Hz: the leader drives at "
              f"{sc.leader_v:g} m/s with a yaw rate of {sc.w_amplitude:g} sin(2 pi t / {sc.w_period:g}) rad/s; the "
              f"follower keeps {sc.separation:g} m behind it on its own controller. Every frame is rendered by the "
              f"synthetic camera, detected, solved (Lowe) and filtered by the DUKF (dual unscented Kalman filter: "
              f"one UKF for e12, alpha12, theta12, one for v1, w1), a joint UKF and an EKF on the same "
              f"measurements; {src.report()}. " + _speed_text(_roi_speed(out, cam, spec), roi)),
         Table(header, rows, f"RMSE after the first {_fmt_s(s['skip_s'])}:")]
        + _coincide_paras(same) + [
         Figure("tracking/trajectory.png", "trajectory",
                "The two robots seen from above: the leader (solid), the follower (dashed) and the leader where "
                "the DUKF puts it (dots)."),
         Figure("tracking/estimates.png", "estimates",
                "Each quantity over time: the truth (black), the raw measurements (grey dots) and each filter."),
         Figure("tracking/errors.png", "errors",
                "Each filter's error against the truth over time; the raw measurements' error in grey.")]), s


def _solvers(out: Path, cam, spec, every: int = 3, progress: bool = False) -> Section:
    import cv2

    from fidtrack.markers.registry import Registry
    from fidtrack.vision.geometry.transforms import wrap_angle
    from fidtrack.vision.pipeline import Pipeline, RobotResult

    truth = {round(float(r["t"]), 6): r for r in csv.DictReader((out / "tracking" / "steps.csv").open())}
    pipe = Pipeline(Registry(spec), cam, warm_start=False)
    errs = {s: [] for s in ("lowe", "pra", "wls", "ci")}
    ms = {s: [] for s in errs}
    failed = {s: 0 for s in errs}
    reasons: dict = {}  # (solver, why) -> count: failed solves and ci's fallbacks to Lowe
    no_truth = no_leader = 0
    T_prev = None
    both = []  # per frame where lowe, wls and ci all solved: {solver: (planar, planar_cov)}
    files = sorted((out / "frames").iterdir())[::every]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(files), unit="frame", desc="solvers")
    for p in files:
        if bar:
            bar.update()
        tr = truth.get(round(float(p.stem), 6))
        if tr is None:
            no_truth += 1
            continue
        obs = [o for o in pipe.detect(cv2.imread(str(p)))[1] if o.faces]
        if not obs:
            no_leader += 1
            continue
        z_true = np.array([float(tr["true_e"]), float(tr["true_alpha"]), float(tr["true_theta"])])
        solved = {}
        for s in errs:
            t0 = time.perf_counter()
            res = RobotResult.of(obs[0], pipe.camera, s, T_prev=T_prev, sigma_px=pipe.sigma_px)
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
            solved[s] = (np.asarray(rp.planar, float), np.asarray(rp.planar_cov, float))
            if s == "lowe":
                T_prev = rp.pose.T_cam_obj
        if all(k in solved for k in ("lowe", "wls", "ci")):
            both.append(solved)
    if bar:
        bar.close()
    rows = []
    for s, e in errs.items():
        if not e:
            continue
        a = np.abs(np.array(e))
        # the first solve of each solver may compile or warm caches: per-solve times are medians
        rows.append([s, f"{1000 * np.median(a[:, 0]):.2f} / {1000 * np.percentile(a[:, 0], 95):.2f}",
                     f"{math.degrees(np.median(a[:, 1])):.4f} / {math.degrees(np.percentile(a[:, 1], 95)):.4f}",
                     f"{math.degrees(np.median(a[:, 2])):.3f} / {math.degrees(np.percentile(a[:, 2], 95)):.3f}",
                     f"{np.median(ms[s]):.2f}"])
    fails = ", ".join(f"{s} {n}" for s, n in failed.items())
    notes = "".join(f" {s}: {n} x {why}." for (s, why), n in sorted(reasons.items()))
    header = ["solver", "e12 error median / p95 (mm)", "alpha12 (deg)", "theta12 (deg)", "ms / solve (median)"]
    same = coinciding_rows(header, rows)
    why = {}
    if both:
        from fidtrack.vision.estimation2d.covariance_intersection import ci_pair

        eps = np.eye(3) * 1e-15  # as the ci solver adds
        zs = np.array([ci_pair(f["lowe"][0], f["lowe"][1] + eps, f["wls"][0], f["wls"][1] + eps, angles=(1, 2))[2]
                       for f in both])
        ratio = np.median([np.trace(f["wls"][1]) / np.trace(f["lowe"][1]) for f in both])
        gap = np.array([np.abs(f["ci"][0] - f["lowe"][0]) for f in both])
        why[("lowe", "ci")] = (
            "ci fuses Lowe's and WLS's planar results with the weight z (0 to 1) on Lowe's that minimises the "
            f"trace of the fused covariance; WLS's covariance is the larger (trace {ratio:.1f}x Lowe's, median over "
            f"these {len(both)} frames; WLS uses each face's centre and base line only) and the smallest trace "
            f"lies at the end z = 1 (z >= {zs.min():.4f} in every frame), so the fused estimate is Lowe's "
            f"(largest difference {1000 * gap[:, 0].max():.2g} mm in e12, {math.degrees(gap[:, 2].max()):.2g} deg "
            "in theta12).")
    return Section(
        "2. Pose solvers on the same frames",
        "Each pose solver on single frames of the run, without a filter: the median and 95th percentile of its "
        "error against the ground truth (lower is better) and its time per solve.",
        [Para(f"One frame in {every} of the run ({len(errs['lowe'])} frames with the leader found). Lowe: Lowe's "
              "Gauss-Newton on the reprojection error; PRA: the formation paper's pose retrieval, started from "
              "the previous frame's pose as a tracker would; WLS: the planar weighted least squares pose of "
              "Borges and Aldon from each face's centre and base line; ci: Lowe's and WLS's planar results fused "
              f"by covariance intersection. Failed solves: {fails}; frames without a truth row {no_truth}, frames "
              f"where no face of the leader was found {no_leader}.{notes}"),
         Table(header, rows)] + _coincide_paras(same, why))


def _curves(out: Path, trials: int, progress: bool) -> Section:
    from fidtrack.vision.app.pra_curves import run_curves

    cap = PRA_ITER
    s = run_curves(out / "pra_curves", trials=trials, pra_iter=cap, progress=progress)
    med = s["overall_median_iterations"]
    stopped = not_converged(out / "pra_curves" / "trials.csv")
    ratios = [med[f"pra/{st}"] / med[f"lowe/{st}"] for st in ("cold", "warm")
              if med.get(f"pra/{st}") and med.get(f"lowe/{st}")]
    bound = " at least" if stopped["pra"]["n"] else ""
    verdict = (f"Here PRA needs{bound} {min(ratios):.0f}-{max(ratios):.0f}x Lowe's iterations"
               + (" (its stopped trials count at the cap)" if bound else "")
               + ": the formation paper's statement that it needs far more holds." if ratios and min(ratios) > 10
               else "The formation paper's statement that PRA needs far more iterations than Lowe is not borne out "
               "here." if ratios else "")
    figs = [Figure(f"pra_curves/{png.name}", png.stem,
                   f"Pixel noise {png.stem.removeprefix('curves_noise_').removesuffix('px')} px.")
            for png in sorted((out / "pra_curves").glob("curves_noise_*px.png"))]
    return Section(
        "3. PRA convergence curves",
        "How fast PRA and Lowe converge: each curve is the median over trials of a quantity against the "
        "iteration; a curve that drops to its floor early converges fast.",
        [Para(f"Synthetic correspondences (exact projections plus pixel noise), {trials} trials per distance bin "
              "and noise level, PRA (thin lines) beside Lowe (thick), cold start (solid) and warm start from the "
              "previous frame of a moving leader (dashed). Iterations, the median over the cases (distance bin x "
              "noise level) of each case's median over its trials: "
              + ", ".join(f"{k} {v:g}" for k, v in med.items())
              + f". PRA's iteration cap in this demo is {cap} (`fidtrack pra-curves` defaults to "
              f"{PRA_CURVES_DEFAULT_ITER}); a trial that stops there has not converged and counts at the cap. "
              + _stopped_text(stopped, cap) + " " + verdict)] + figs)


#: the demo's PRA iteration cap (the curves' Monte Carlo; ``fidtrack pra-curves --max-iter``)
PRA_ITER = 2000
PRA_CURVES_DEFAULT_ITER = 5000


def not_converged(trials_csv) -> dict:
    """Per solver, the trials of ``trials.csv`` that did not converge: ``{"n", "of", "by_start": {start: (n,
    of)}, "from_m": the smallest distance (m) among them or None}``."""
    out: dict = {}
    for r in csv.DictReader(open(trials_csv, newline="")):
        d = out.setdefault(r["solver"], {"n": 0, "of": 0, "by_start": {}, "from_m": None})
        bad = r["converged"] not in ("True", "true", "1")
        d["of"] += 1
        n, of = d["by_start"].get(r["start"], (0, 0))
        d["by_start"][r["start"]] = (n + bad, of + 1)
        if bad:
            d["n"] += 1
            dist = float(r["distance"])
            d["from_m"] = dist if d["from_m"] is None else min(d["from_m"], dist)
    return out


def _stopped_text(stopped: dict, cap: int) -> str:
    parts = []
    for solver, name in (("pra", "PRA"), ("lowe", "Lowe")):
        d = stopped.get(solver)
        if not d:
            continue
        starts = ", ".join(f"{st} {n} of {of}" for st, (n, of) in sorted(d["by_start"].items()))
        if d["n"]:
            parts.append(f"{name} did not converge in {d['n']} of {d['of']} trials ({starts}), all from "
                         f"{d['from_m']:.2f} m out" + (f" (stopped at the cap of {cap})" if solver == "pra" else ""))
        else:
            parts.append(f"{name} converged in all {d['of']} trials")
    return "; ".join(parts) + "." if parts else ""


def _scenes(out: Path, renderer, cam, spec, seed: int, progress: bool):
    import cv2

    from fidtrack.markers.registry import Registry
    from fidtrack.render.effects import CAMERA_LIKE
    from fidtrack.vision.app.render_run import render_to_dir
    from fidtrack.vision.geometry.transforms import wrap_angle
    from fidtrack.vision.pipeline import Pipeline, RobotResult

    sets = {"envelope": 12, "random": 6}
    for name, n in sets.items():
        render_to_dir(out / "scenes" / name, name, n, seed, cam, spec, CAMERA_LIKE, renderer=renderer,
                      progress=progress)
    pipe = Pipeline(Registry(spec), cam, warm_start=False)
    rows, tiles = [], {name: [] for name in sets}
    pick = {name: {k * n // 4 for k in range(4)} for name, n in sets.items()}
    for name in sets:
        visible = decoded = unknown = distractors = wrong = 0
        errs, ms, planar, failed = [], [], [], 0
        for k_frame, raw in enumerate((out / "scenes" / name / "truth.jsonl").read_text().splitlines()):
            rec = json.loads(raw)
            img = cv2.imread(str(out / "scenes" / name / rec["image"]))
            t1 = time.perf_counter()
            d, grouped = pipe.detect(img)
            ms.append(1000 * (time.perf_counter() - t1))
            groups = {g.robot_id: g for g in grouped}
            got = {f.marker_id: f for f in d.faces}
            unknown += len(d.unknown)
            true_ids = {m["marker_id"] for m in rec["markers"]}
            wrong += sum(f.marker_id not in true_ids for f in d.faces)
            for m in rec["markers"]:
                if m["robot_id"] is None:
                    distractors += bool(m["visible"])
                elif m["visible"]:
                    visible += 1
                    if m["marker_id"] in got:
                        decoded += 1
                        errs += list(np.linalg.norm(got[m["marker_id"]].corners - np.asarray(m["corners"]), axis=1))
            for rb in rec["robots"]:
                g = groups.get(rb["robot_id"])
                if g is not None and g.faces:
                    res = RobotResult.of(g, pipe.camera, pipe.solver, sigma_px=pipe.sigma_px)
                    if res.pose is None:
                        failed += 1
                        continue
                    p = rb["planar"]
                    planar.append([abs(res.z[0] - p["e12"]), abs(float(wrap_angle(res.z[2] - p["theta12"])))])
            if k_frame in pick[name]:  # four frames spread over the set
                tiles[name].append(_crop_tile(img, pipe.process(img), cam, pipe.registry, whole=name == "random"))
        pl = np.array(planar) if planar else np.full((1, 2), np.nan)
        distr = (f"{unknown} of {distractors} visible distractors decoded as unknown ids, none taken for a robot"
                 if distractors else "no distractor markers")
        rows.append([name, str(sets[name]), f"{decoded} / {visible}", str(wrong), distr,
                     f"{np.median(errs) if errs else float('nan'):.3f}", f"{1000 * np.median(pl[:, 0]):.1f}",
                     f"{math.degrees(np.median(pl[:, 1])):.2f}", f"{len(planar)} ({failed} failed)",
                     f"{np.mean(ms):.1f}"])
    sec = Section(
        "4. Render-and-detect scenes",
        "The detector and Lowe's pose on independent rendered scenes: how many of the faces in view were "
        "decoded, whether any id was wrong, and the corner and pose errors against the renderer's truth.",
        [Para("The envelope sweep (one leader, 0.3-2 m, headings -90..90 deg) and random scenes (2-4 robots, "
              "clutter boxes and distractor markers whose ids no robot carries); image noise sigma 2 grey levels, "
              "blur 0.5 px. A face is in view when it faces the camera and no part of its code is hidden."),
         Table(["scenes", "frames", "faces decoded / in view", "wrong ids", "distractors", "corner error median (px)",
                "e12 error median (mm)", "theta12 error median (deg)", "robots solved", "ms / frame (detect + group)"],
               rows)])
    return sec, tiles


def _crop_tile(img, result, camera, registry, whole: bool = False, size=(480, 360)):
    """The part of ``img`` around the faces of ``result`` (a :class:`fidtrack.vision.pipeline.FrameResult`; the whole
    frame when ``whole``), resized to ``size`` first and annotated after (faces, and per solved robot its
    axes and label through the camera of the crop), so the labels are drawn at a readable size."""
    import dataclasses

    import cv2

    from fidtrack.vision.app.annotate import annotate, frame_robots

    markers = [f.to_dict() for f in result.detections.faces]
    h, w = img.shape[:2]
    x0, y0, x1, y1 = 0.0, 0.0, float(w), float(h)
    if markers and not whole:
        c = np.concatenate([np.asarray(m["corners"], float) for m in markers])
        cx, cy = (c.min(0) + c.max(0)) / 2
        half_w = max(0.8 * (c[:, 0].max() - c[:, 0].min()), 0.8 * (c[:, 1].max() - c[:, 1].min()) * 4 / 3, 80.0)
        half_w = min(half_w, w / 2)
        cx = min(max(cx, half_w), w - half_w)  # keep the crop's size at the image edges
        cy = min(max(cy - 0.25 * half_w, half_w * 3 / 4), h - half_w * 3 / 4)  # room for the label above
        x0, x1, y0, y1 = int(cx - half_w), int(cx + half_w), int(cy - half_w * 3 / 4), int(cy + half_w * 3 / 4)
    s = min(size[0] / (x1 - x0), size[1] / (y1 - y0))
    crop = img[int(y0):int(y1), int(x0):int(x1)]
    crop = cv2.resize(crop, (round(s * crop.shape[1]), round(s * crop.shape[0])),
                      interpolation=cv2.INTER_LINEAR if s > 1 else cv2.INTER_AREA)

    def to_crop(uv):  # pixel centres map as cv2.resize maps them
        return s * (np.asarray(uv, float) - [int(x0), int(y0)] + 0.5) - 0.5

    K = camera.K.copy()
    K[:2, :] *= s
    K[0, 2], K[1, 2] = to_crop([camera.K[0, 2], camera.K[1, 2]])
    cam = dataclasses.replace(camera, K=K, width=crop.shape[1], height=crop.shape[0])
    moved = [{**m, "corners": to_crop(m["corners"]).tolist()} for m in markers]
    tile = np.full((size[1], size[0], 3), 255, np.uint8)
    an = annotate(crop, moved, camera=cam, robots=frame_robots(result), structure=registry)
    tile[:an.shape[0], :an.shape[1]] = an[:size[1], :size[0]]
    return tile


def _grid(tiles, cols: int = 2, gap: int = 8):
    h, w = tiles[0].shape[:2]
    rows = -(-len(tiles) // cols)
    sheet = np.full((rows * (h + gap) - gap, cols * (w + gap) - gap, 3), 255, np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, cols)
        sheet[r * (h + gap):r * (h + gap) + h, c * (w + gap):c * (w + gap) + w] = t
    return sheet


def run_demo(out_dir, seed: int = 0, duration: float = 5.0, curve_trials: int = 2,
             progress: bool = True, roi: bool = True) -> tuple[Path, Path]:
    """Write the report folder; return the paths of ``report.md`` and ``report.html``. ``roi``: the tracking
    run's pipeline searches the leader in regions of interest (False: whole frames); the report gives both
    modes' speed."""
    import cv2

    from fidtrack.markers.registry import Registry
    from fidtrack.markers.structure import load_structure
    from fidtrack.render.renderer import SceneRenderer
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.detect.detector import Detector
    from fidtrack.vision.pipeline import Pipeline

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cam, spec = CameraModel.default(), load_structure()
    t0 = time.perf_counter()
    from fidtrack.vision.app.warmup import warm_up

    warm_s = warm_up(spec.family, quiet=not progress)  # the kernels' compile (once): before every timed stage
    times, pr = {}, _Progress(progress)
    n_frames = int(round(duration * 30))
    with SceneRenderer(cam) as r:
        pr.stage("tracking", f"rendering, detecting, solving and filtering {n_frames + 1} frames")
        track, _ = _tracking(out, r, cam, spec, seed, duration, progress, roi)
        times["tracking"] = pr.done()
        pr.stage("pose solvers", "Lowe, PRA, WLS and ci on every third frame")
        solvers = _solvers(out, cam, spec, progress=progress)
        times["pose solvers"] = pr.done()
        pr.stage("PRA curves", f"a Monte Carlo of {curve_trials} trials per case")
        curves = _curves(out, curve_trials, progress)
        times["PRA curves"] = pr.done()
        pr.stage("scenes", "rendering and detecting envelope and random scenes")
        scenes, scene_tiles = _scenes(out, r, cam, spec, seed, progress)
        times["scenes"] = pr.done()
    pr.stage("frames", "annotated tiles")
    det = Detector(registry=Registry(spec))
    pipe = Pipeline(det.registry, cam, warm_start=False, detector=det)
    frames = sorted((out / "frames").iterdir())
    seq = []
    for p in frames[:: max(1, len(frames) // 6)][:6]:
        img = cv2.imread(str(p))
        seq.append(_crop_tile(img, pipe.process(img), cam, det.registry))
    cv2.imwrite(str(out / "sequence_frames.png"), _grid(seq))
    cv2.imwrite(str(out / "scene_frames.png"), _grid(scene_tiles["envelope"] + scene_tiles["random"]))
    times["frames"] = pr.done()
    frames_sec = Section(
        "5. Frames",
        "What the detector saw: each tile is a frame, cropped around the robots and enlarged, with every "
        "decoded face outlined and labelled.",
        [Para("Green outline: a face of a registered robot, labelled `marker id rR fF` (robot R, face F) on a box "
              "of the outline's colour under its top edge; orange: a face decoded but left out of its robot by the "
              "consistency checks; red: an id that belongs to no robot (a distractor); blue dot: the face's "
              "top-left corner (corner order TL, TR, BR, BL). Each solved robot has its body axes drawn at the "
              "structure's centre (x forward red, y left green, z up blue) and a dark box with its id and its e12, "
              "alpha12, theta12 as Lowe solved them in that frame, above the robot, or in a free corner of the "
              "tile where its axes leave no room around it; a value that rounds to zero reads 0.0."),
         Figure("sequence_frames.png", "sequence", "Six frames of the tracking run, in time order."),
         Figure("scene_frames.png", "scenes",
                "Four envelope scenes (cropped around the leader), then four random scenes (whole frames).")])
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    intro = (f"**Run time: {time.perf_counter() - t0:.0f} s** (" + ", ".join(
                 [f"kernels compiled or loaded {warm_s:.0f} s"] * bool(round(warm_s))
                 + [f"{k} {v:.0f} s" for k, v in times.items()]) + f"), finished {stamp}. "
             f"What fidtrack does on its embedded default, from rendering to filtering, in one run: camera "
             f"{cam.width}x{cam.height} px, fx = {cam.K[0, 0]:g} px, mounted {cam.T_B_C[2, 3]:g} m above the "
             f"ground; structure `{spec.name}` ({spec.faces_per_robot} coded faces, family {spec.family}, code "
             f"{1000 * spec.code_size:g} mm); detector backend {det.backend_name}. "
             "Every figure here is computed by this run.")
    rep = Report("fidtrack demo", intro, [track, solvers, curves, scenes, frames_sec])
    return rep.write(out)
