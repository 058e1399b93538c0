"""Render-and-detect evaluation over the envelope (``fidtrack eval``).

Renders the envelope sweep (resumable, :mod:`fidtrack.vision.app.render_run`), detects and groups
the faces of every frame, solves each robot with every solver, joins with the
ground truth, and writes per distance / heading bin the detection rate, the
errors of e12, alpha12, theta12 and of the 6-DoF pose, and the time per solve:
``frames.csv`` (one row per frame and solver), ``table.md`` and ``table.csv``
(per bin and solver), ``summary.json`` (overall medians and 95th percentiles,
single-face frames, RMSE / sqrt(CRLB)) and PNG plots.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
from scipy.linalg import block_diag

from fidtrack.markers.registry import Registry
from fidtrack.markers.structure import StructureSpec
from fidtrack.render.scenes import DIST_EDGES, HEAD_EDGES
from fidtrack.vision.app.reports.evaluation import write_eval
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.pose.corner_noise import face_covariance
from fidtrack.vision.geometry.transforms import wrap_angle
from fidtrack.vision.results import stage_timings_ms
from fidtrack.vision.pipeline import Pipeline, RobotResult
from fidtrack.vision.pose.crlb import crlb, pose_error
from fidtrack.vision.pose.measurement import planar_measurement

EVAL_SOLVERS = ("lowe", "pra", "wls", "ci", "sqpnp", "iterative")


def evaluate(out_dir, count: int = 144, seed: int = 0, noise: float = 2.0, blur: float = 0.5,
             camera: CameraModel | None = None, spec: StructureSpec | None = None, solvers=EVAL_SOLVERS,
             corner_sigma_px: float | None = None, side_count: int | None = None, progress: bool = False,
             workers: int = 1, scheduler: str | None = None, profile=None) -> dict:
    """Render, detect and solve the ``envelope`` sweep (``count`` frames) and the ``side`` sweep
    (``side_count`` frames, default ``count``; its frames see one face: the planar-ambiguity test);
    write the tables, plots and ``summary.json`` to ``out_dir`` and return the summary.

    ``workers`` > 1 or ``scheduler``: chunks of frames are rendered, detected and solved on Dask workers
    (:func:`eval_chunk`, each worker with its own renderer and pipeline); the frames are written here from
    the PNG bytes they return. The rows equal a serial run's, but for the timing column ``ms``.

    ``profile`` (``fidtrack eval --effects``): the frames rendered through that camera profile instead of
    ``noise`` and ``blur`` (:func:`fidtrack.render.camera.render_frame`); with a rolling shutter the corner
    errors are against each corner's truth at its row's read-out time (``corners_shutter``).
    """
    from fidtrack.markers.structure import load_structure
    from fidtrack.render.effects import Effects
    from fidtrack.vision.app.cluster import uses_cluster
    from fidtrack.vision.app.render_run import render_to_dir

    cam = camera or CameraModel.default()
    spec = spec or load_structure()
    out = Path(out_dir)
    side_count = count if side_count is None else side_count
    effects = Effects(noise_sigma=noise, blur_sigma=blur)
    rows, corner_errs = [], []  # corner_errs: one row per decoded face (envelope), see score_frame
    sweeps = [(sweep, n, sub) for sweep, n, sub in (("envelope", count, "frames"), ("side", side_count, "frames_side"))
              if n > 0]
    if uses_cluster(workers, scheduler):
        _eval_on_cluster(out, sweeps, seed, cam, spec, effects, solvers, corner_sigma_px, rows, corner_errs,
                         workers, scheduler, progress, profile)
    else:
        pipe = eval_pipeline(cam, spec, corner_sigma_px)
        for sweep, n, sub in sweeps:
            render_to_dir(out / sub, sweep, n, seed, cam, spec, effects, progress=progress, profile=profile)
            _eval_frames(out / sub, n, sweep, spec, pipe, solvers, rows, corner_errs, progress)
    # the CRLB assumes N(0, sigma^2) on each pixel axis: sigma is the per-axis RMS over every decoded face
    # (grazing ones included), not the RMS of 2-D corner distances (sqrt(2) times larger)
    d = np.array([c for r in corner_errs for c in r["dxy"]]).reshape(-1, 2)
    sigma = float(np.sqrt(np.mean(d**2))) if len(d) else float("nan")
    summary, table = summarise(rows, solvers, sigma, count, side_count)
    summary["corners"] = corner_summary(corner_errs)
    summary["stages_ms"] = stage_medians(rows, solvers)
    write_eval(out, rows, summary, table, solvers, corner_errs)
    return summary


def eval_pipeline(cam: CameraModel, spec: StructureSpec, corner_sigma_px: float | None) -> Pipeline:
    """The pipeline eval scores with: independent frames (no warm start); ``None``: the per-face noise model."""
    return Pipeline(Registry(spec), cam, sigma_px=corner_sigma_px, warm_start=False)


def _eval_frames(frames_dir: Path, count: int, sweep: str, spec, pipe: Pipeline, solvers, rows: list,
                 corner_errs: list, progress: bool) -> None:
    """Score every frame of one rendered sweep (its images read back from ``frames_dir``), in frame order:
    one row per frame and solver in ``rows``, one row per decoded face in ``corner_errs`` (see
    :func:`score_frame`)."""
    import cv2

    recs = sorted((json.loads(line) for line in (frames_dir / "truth.jsonl").read_text().splitlines()),
                  key=lambda r: r["frame"])
    recs = [r for r in recs if r["frame"] < count]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(recs), unit="frame", desc=f"eval {sweep}")
    for rec in recs:
        img = cv2.imread(str(frames_dir / rec["image"]), cv2.IMREAD_UNCHANGED)
        r, c = score_frame(rec, img, sweep, spec, pipe, solvers)
        rows += r
        corner_errs += c
        if bar:
            bar.update()
    if bar:
        bar.close()


#: the solvers this process has already run once: their first call (numba compile, caches) is not timed
_WARM: set = set()


def _timed_solve(pipe: Pipeline, o, s: str):
    """``RobotResult.of(o, ...)`` with solver ``s`` and its time (s); a solver's first call in a process is run once untimed before
    (the WLS kernel's numba compile and first-call caches are no solve time)."""
    if s not in _WARM:
        RobotResult.of(o, pipe.camera, s, sigma_px=pipe.sigma_px)
        _WARM.add(s)
    t0 = time.perf_counter()
    res = RobotResult.of(o, pipe.camera, s, sigma_px=pipe.sigma_px)
    return res, time.perf_counter() - t0


def score_frame(rec: dict, img: np.ndarray | None, sweep: str, spec, pipe: Pipeline, solvers, detected=None,
                corners: bool | None = None) -> tuple[list, list]:
    """Score one frame against its truth line ``rec``: ``img`` is its BGR image (H, W, 3) uint8, or
    ``detected`` its ``pipe.detect`` result already; ``corners``: collect corner errors (default: envelope).

    Returns one row per solver (detected, errors of e12 (m), alpha12 and theta12 (deg), of the 6-DoF pose,
    NEES of the planar measurement, ``ms`` per solve) and, for the envelope, one row per decoded face whose
    id the truth knows (grazing ones included) with its per-axis corner errors ``dxy`` (4, 2) px, the truth's
    view angle, visibility and span.
    """
    rows, corner_errs = [], []
    tr = rec["robots"][0]
    T_true = np.asarray(tr["T_cam_robot"])
    tp = tr["planar"]
    d_cam = float(np.hypot(T_true[0, 3], T_true[2, 3]))
    det, groups = pipe.detect(img) if detected is None else detected
    truth_m = {m["marker_id"]: m for m in rec["markers"] if m.get("corners") is not None}
    corners = sweep == "envelope" if corners is None else corners  # the envelope's corner noise sets the CRLB
    for f in det.faces:
        m = truth_m.get(f.marker_id)
        if m is not None and corners:
            dxy = np.asarray(f.corners) - np.asarray(m.get("corners_shutter") or m["corners"])
            corner_errs.append({"image": rec["image"], "marker_id": f.marker_id,
                                "view_angle_deg": m.get("view_angle_deg"), "visible": m["visible"],
                                "span_px": m.get("span_px"), "dxy": dxy.tolist(),
                                "rms_axis_px": float(np.sqrt(np.mean(dxy**2)))})
    obs = [o for o in groups if o.robot_id == tr["robot_id"] and o.faces]
    st = stage_timings_ms(det.timings)  # where the frame's detection time went (the pose is each row's "ms")
    base = {"sweep": sweep, "image": rec["image"], "distance": d_cam, "theta12_true": tp["theta12"],
            "e12_true": tp["e12"], "visible_faces": len(tr["faces"]), "detect_ms": st["detect"],
            "refine_ms": st["refine"], "group_ms": st["group"]}
    if not obs:
        if tr["faces"]:  # no face visible: not a detection failure
            rows += [{**base, "solver": s, "detected": False} for s in solvers]
        return rows, corner_errs
    o = obs[0]
    P = np.concatenate([spec.code_corners(f.face_index) for f in o.faces])
    bound = np.diag(crlb(T_true, P, pipe.camera, 1.0))  # per unit pixel variance
    # the bound on the planar measurement at the truth with the corner-noise model's covariance of these faces
    # (the covariance the NEES columns check): where an efficient unbiased solver is expected on this frame
    S = block_diag(*[face_covariance(f.corners) for f in o.faces])
    _, Pc = planar_measurement(T_true, pipe.camera.T_B_C, crlb(T_true, P, pipe.camera, cov_px=S))
    sd_bound = np.sqrt(np.diag(Pc))
    for s in solvers:
        res, dt = _timed_solve(pipe, o, s)
        if res.pose is None:
            rows.append({**base, "solver": s, "detected": True, "faces_used": len(o.faces), "error": res.error,
                         "failure": _reason(res.error)})
            continue
        rp = res.pose
        z = rp.planar
        e6 = pose_error(rp.pose.T_cam_obj, T_true)
        ez = np.array([z[0] - tp["e12"], wrap_angle(z[1] - tp["alpha12"]), wrap_angle(z[2] - tp["theta12"])])
        Pz = np.asarray(rp.planar_cov)
        nees = float(ez @ np.linalg.solve(Pz, ez)) if np.all(np.isfinite(Pz)) and np.linalg.det(Pz) > 0 \
            else float("nan")
        sd = np.sqrt(np.diag(Pz)) if np.all(np.isfinite(Pz)) else np.full(3, np.nan)
        rows.append({"nees": nees, "fallback": rp.pose.fallback, "sd_e12": float(sd[0]),
                     "sd_alpha12_deg": math.degrees(sd[1]), "sd_theta12_deg": math.degrees(sd[2]), **base,
                     "solver": s, "detected": True, "faces_used": len(o.faces),
                     "e12_err": z[0] - tp["e12"], "alpha12_err_deg": math.degrees(wrap_angle(z[1] - tp["alpha12"])),
                     "theta12_err_deg": math.degrees(wrap_angle(z[2] - tp["theta12"])),
                     "rot_err_deg": math.degrees(float(np.linalg.norm(e6[:3]))),
                     "trans_err_m": float(np.linalg.norm(e6[3:])), "ms": 1000 * dt,
                     "crlb_sd_e12": float(sd_bound[0]), "crlb_sd_theta12_deg": math.degrees(sd_bound[2]),
                     "iterations": rp.pose.iterations, "ambiguous": rp.pose.ambiguous,
                     **{f"e6_{k}": float(e6[k]) for k in range(6)},
                     **{f"crlb1_{k}": float(bound[k]) for k in range(6)}})
    return rows, corner_errs


def worker_pipeline(ctx: dict) -> Pipeline:
    """This process's pipeline for the settings in ``ctx`` (built once, kept for the worker's life)."""
    from fidtrack.vision.app.cluster import worker_cached

    key = ("eval-pipeline", json.dumps([ctx["camera"].to_dict(), ctx["spec"].to_dict(), ctx["corner_sigma_px"]]))
    return worker_cached(key, lambda: eval_pipeline(ctx["camera"], ctx["spec"], ctx["corner_sigma_px"]))


def eval_chunk(ctx: dict, indices) -> list[dict]:
    """A worker's task: render frames ``indices`` of the scene set ``ctx['scenes']`` with the worker's renderer, score
    each with its pipeline; per frame ``{frame, name, png, truth, rows, corners}``."""
    import cv2

    from fidtrack.vision.app.render_run import encode_png, render_frames

    pipe = worker_pipeline(ctx)
    out = []
    for i, name, img, rec in render_frames(ctx, indices):
        rows, corners = score_frame(rec, cv2.cvtColor(img, cv2.COLOR_RGB2BGR), ctx["scenes"], ctx["spec"], pipe,
                                    ctx["solvers"])
        out.append({"frame": i, "name": name, "png": encode_png(img), "truth": rec, "rows": rows,
                    "corners": corners})
    return out


def _eval_on_cluster(out: Path, sweeps, seed, cam, spec, effects, solvers, corner_sigma_px, rows, corner_errs,
                     workers, scheduler, progress, profile=None) -> None:
    """Every sweep's frames in chunks on the cluster; the frames written under ``out`` (those not there yet),
    the rows collected in frame order (as a serial run has them)."""
    from fidtrack.vision.app.cluster import Engine, chunk_size, chunked
    from fidtrack.vision.app.render_run import prepare_dir, write_frame

    with Engine(workers, scheduler) as eng:
        for sweep, n, sub in sweeps:
            ctx = {"scenes": sweep, "seed": int(seed), "camera": cam, "spec": spec, "effects": effects,
                   "supersample": 2, "board": None, "solvers": tuple(solvers), "corner_sigma_px": corner_sigma_px,
                   "profile": profile}
            truth_path, done = prepare_dir(out / sub, ctx, n)
            bar = None
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=n, unit="frame", desc=f"eval {sweep} ({eng.n_workers} workers)")
            got = []
            with truth_path.open("a") as fh:
                for _, frames in eng.map(eval_chunk, chunked(range(n), chunk_size(n, eng.n_workers)), ctx):
                    for f in frames:
                        if f["name"] not in done:
                            write_frame(out / sub, f["name"], f["png"], f["truth"], fh)
                        got.append((f["frame"], f["rows"], f["corners"]))
                    if bar:
                        bar.update(len(frames))
            if bar:
                bar.close()
            for _, r, c in sorted(got, key=lambda g: g[0]):
                rows += r
                corner_errs += c


def stage_medians(rows, solvers) -> dict:
    """Per frame, where the time went: the medians (ms) over the frames of the detection stages (``detect``,
    ``refine``, ``group``: each frame once) and of each solver's solve (``pose_<solver>``: its rows' ``ms``)."""
    frames = {(r["sweep"], r["image"]): r for r in rows if "detect_ms" in r}
    out = {k: float(np.median([r[f"{k}_ms"] for r in frames.values()])) if frames else float("nan")
           for k in ("detect", "refine", "group")}
    for s in solvers:
        ms = [r["ms"] for r in rows if r["solver"] == s and "ms" in r]
        out[f"pose_{s}"] = float(np.median(ms)) if ms else float("nan")
    return out


def _stats(v):
    v = np.abs(np.asarray(v, float))
    return (float(np.median(v)), float(np.percentile(v, 95))) if len(v) else (float("nan"), float("nan"))


def _single_face(rows) -> dict:
    single = [r for r in rows if r.get("faces_used") == 1 and "theta12_err_deg" in r]
    err = np.abs([r["theta12_err_deg"] for r in single])
    return {"frames": len(single), "theta_within_10deg": float(np.mean(err <= 10)) if single else None,
            "theta12_err_deg_median": float(np.median(err)) if single else None,
            "theta12_err_deg_p95": float(np.percentile(err, 95)) if single else None,
            "ambiguous": int(sum(bool(r["ambiguous"]) for r in single))}


def _predicted(sd) -> list:
    """[median, p95] of |e| for e ~ N(0, sd_i^2) pooled over the frames (400 draws a frame, fixed seed)."""
    sd = np.asarray([v for v in sd if np.isfinite(v)], float)
    if not len(sd):
        return [float("nan"), float("nan")]
    e = np.abs(np.random.default_rng(0).normal(size=(len(sd), 400)) * sd[:, None])
    return [float(np.median(e)), float(np.percentile(e, 95))]


def _reason(msg) -> str:
    """A failure message without its numbers (robot ids, counts), to count failures by reason."""
    import re

    return re.sub(r"[-+]?\d[\d.e+-]*", "#", str(msg))[:120]


def nees_band(n: int, dof: int = 3, level: float = 0.95) -> tuple[float, float]:
    """The two-sided chi-square band of the mean NEES of ``n`` independent ``dof``-dimensional errors."""
    from scipy.stats import chi2

    if n <= 0:
        return float("nan"), float("nan")
    a = (1 - level) / 2
    return float(chi2.ppf(a, dof * n) / n), float(chi2.ppf(1 - a, dof * n) / n)


def _nees(rows) -> dict:
    v = np.array([r["nees"] for r in rows if np.isfinite(r.get("nees", np.nan))])
    lo, hi = nees_band(len(v))
    mean = float(np.mean(v)) if len(v) else float("nan")
    return {"n": len(v), "no_covariance": int(len(rows) - len(v)), "mean": mean,
            "median": float(np.median(v)) if len(v) else float("nan"), "band95": [lo, hi],
            "inside": bool(lo <= mean <= hi)}


def corner_summary(corner_errs) -> dict:
    """Per-axis corner error RMS of every decoded face, and by view-angle bin (the truth's angle)."""
    out = {"faces": len(corner_errs), "bins": []}
    if not corner_errs:
        return out
    d = np.array([c["dxy"] for c in corner_errs]).reshape(len(corner_errs), -1)
    ang = np.array([c["view_angle_deg"] if c["view_angle_deg"] is not None else np.nan for c in corner_errs])
    vis = np.array([bool(c["visible"]) for c in corner_errs])
    out.update({"rms_axis_px": float(np.sqrt(np.mean(d**2))),
                "rms_axis_px_visible": float(np.sqrt(np.mean(d[vis]**2))) if vis.any() else float("nan"),
                "rms_axis_px_grazing": float(np.sqrt(np.mean(d[~vis]**2))) if (~vis).any() else float("nan"),
                "grazing_faces": int((~vis).sum())})
    for lo, hi in ((0, 30), (30, 45), (45, 55), (55, 65), (65, 75), (75, 90)):
        m = (ang >= lo) & (ang < hi)
        if m.any():
            out["bins"].append({"view_angle_deg": f"{lo}-{hi}", "faces": int(m.sum()),
                                "rms_axis_px": float(np.sqrt(np.mean(d[m]**2))),
                                "p95_abs_px": float(np.percentile(np.abs(d[m]), 95))})
    return out


def summarise(rows, solvers, sigma, count, side_count=0) -> tuple[dict, list]:
    """The summary (per solver: detection rate, error medians and p95, single-face frames, RMSE / sqrt(CRLB))
    and the per-bin table rows, from the rows of :func:`_eval_frames`; ``sigma``: the corner noise (px)."""
    summary = {"frames": count, "side_frames": side_count, "corner_sigma_axis_px": sigma,
               "rmse_over_sqrt_crlb_note": "per parameter (rx, ry, rz, tx, ty, tz), envelope, CRLB with the "
               "per-axis corner sigma", "solvers": {},
               "bins": (len(DIST_EDGES) - 1) * (len(HEAD_EDGES) - 1), "heading_bins": len(HEAD_EDGES) - 1,
               "empty_bins": []}
    table = []
    for s in solvers:
        every = [r for r in rows if r["solver"] == s]
        rs = [r for r in every if r["sweep"] == "envelope"]
        ok = [r for r in rs if r.get("detected") and "e12_err" in r]
        rel = [r["e12_err"] / r["e12_true"] for r in ok]
        e6 = np.array([[r[f"e6_{k}"] for k in range(6)] for r in ok]) if ok else np.zeros((0, 6))
        cr = np.array([[r[f"crlb1_{k}"] for k in range(6)] for r in ok]) if ok else np.zeros((0, 6))
        ratio = (np.sqrt(np.mean(e6**2, axis=0)) / np.sqrt(np.mean(cr, axis=0) * sigma**2)).tolist() if ok else []
        # the same per frame: sqrt(mean(e^2 / CRLB)) (a frame with a huge bound does not hide the others)
        ratio_n = np.sqrt(np.mean(e6**2 / (cr * sigma**2), axis=0)).tolist() if ok else []
        failed = [r for r in every if r.get("detected") and "error" in r]
        reasons: dict = {}
        for r in failed:
            key = f"{r['sweep']}: {r['failure']}"
            reasons[key] = reasons.get(key, 0) + 1
        fb: dict = {}
        for r in every:
            if r.get("fallback"):
                fb[r["fallback"]] = fb.get(r["fallback"], 0) + 1
        multi = [r for r in ok if r.get("faces_used", 0) >= 2]
        summary["solvers"][s] = {
            "failed_solves": len(failed), "failure_reasons": reasons,
            "fallbacks": sum(fb.values()), "fallback_reasons": fb,
            "nees_planar": {"all": _nees(ok), "multi_face": _nees(multi),
                            "single_face": _nees([r for r in ok if r.get("faces_used") == 1]),
                            "side_sweep": _nees([r for r in every if r["sweep"] == "side" and "e12_err" in r])},
            "detection_rate": len(ok) / max(len(rs), 1),
            "e12_rel_err_median": _stats(rel)[0], "e12_rel_err_p95": _stats(rel)[1],
            "alpha12_err_deg_median": _stats([r["alpha12_err_deg"] for r in ok])[0],
            "alpha12_err_deg_p95": _stats([r["alpha12_err_deg"] for r in ok])[1],
            "theta12_err_deg_median": _stats([r["theta12_err_deg"] for r in ok])[0],
            "theta12_err_deg_p95": _stats([r["theta12_err_deg"] for r in ok])[1],
            # what the solver's own covariance predicts for those statistics: the median and p95 of |N(0, sd^2)|
            # pooled over the frames (each frame's sd from its planar covariance)
            "e12_rel_err_predicted": _predicted([r["sd_e12"] / r["e12_true"] for r in ok]),
            "theta12_err_deg_predicted": _predicted([r["sd_theta12_deg"] for r in ok]),
            # the same statistics for an estimator at the CRLB (the truth, the corner-noise model's covariance)
            "e12_rel_err_crlb": _predicted([r["crlb_sd_e12"] / r["e12_true"] for r in ok]),
            "theta12_err_deg_crlb": _predicted([r["crlb_sd_theta12_deg"] for r in ok]),
            "rot_err_deg_median": _stats([r["rot_err_deg"] for r in ok])[0],
            "trans_err_m_median": _stats([r["trans_err_m"] for r in ok])[0],
            "ms_per_solve_median": _stats([r["ms"] for r in ok])[0],
            "single_face": {"all": _single_face(every), "envelope": _single_face(rs),
                            "side": _single_face([r for r in every if r["sweep"] == "side"])},
            "rmse_over_sqrt_crlb": ratio, "rms_normalised_by_crlb": ratio_n,
        }
        for i in range(len(DIST_EDGES) - 1):
            for j in range(len(HEAD_EDGES) - 1):
                lo, hi = DIST_EDGES[i], DIST_EDGES[i + 1]
                hl, hh = math.degrees(HEAD_EDGES[j]), math.degrees(HEAD_EDGES[j + 1])
                b = [r for r in rs if lo <= r["distance"] < hi + (1e-9 if i == len(DIST_EDGES) - 2 else 0)
                     and hl <= math.degrees(r["theta12_true"]) <= hh]
                bo = [r for r in b if "e12_err" in r]
                if not b:
                    if s == solvers[0]:
                        summary["empty_bins"].append({"distance": f"{lo:g}-{hi:g}",
                                                      "heading_deg": f"{hl:.0f}..{hh:.0f}"})
                    continue
                table.append({"solver": s, "distance": f"{lo:g}-{hi:g}", "heading_deg": f"{hl:.0f}..{hh:.0f}",
                              "frames": len(b), "detection_rate": round(len(bo) / len(b), 3),
                              # % of e12, as in the summary (one unit per quantity across the tables)
                              "e12_err_pct_median": round(100 * _stats([r["e12_err"] / r["e12_true"] for r in bo])[0],
                                                          3),
                              "alpha12_err_deg_median": round(_stats([r["alpha12_err_deg"] for r in bo])[0], 4),
                              "theta12_err_deg_median": round(_stats([r["theta12_err_deg"] for r in bo])[0], 3),
                              "rot_err_deg_median": round(_stats([r["rot_err_deg"] for r in bo])[0], 3),
                              "trans_err_mm_median": round(1000 * _stats([r["trans_err_m"] for r in bo])[0], 2),
                              "ms_median": round(_stats([r["ms"] for r in bo])[0], 3)})
    summary["targets"] = targets(summary)
    return summary, table


#: the envelope's accuracy targets (issue 14): (solver, summary key, limit, what); medians are of |error|
TARGETS = (("lowe", "e12_rel_err_p95", 0.001, "e12 error p95 <= 0.10 % of e12"),
           ("lowe", "theta12_err_deg_p95", 0.15, "theta12 error p95 <= 0.15 deg"),
           ("lowe", "e12_rel_err_median", 0.01, "e12 error median <= 1 %"),
           ("lowe", "alpha12_err_deg_median", 0.3, "alpha12 error median <= 0.3 deg"),
           ("lowe", "theta12_err_deg_median", 2.0, "theta12 error median <= 2 deg"))
#: for a target on an error statistic, the summary key of the same statistic at the CRLB ([median, p95])
_BOUND = {"e12_rel_err_p95": ("e12_rel_err_crlb", 1), "theta12_err_deg_p95": ("theta12_err_deg_crlb", 1),
          "e12_rel_err_median": ("e12_rel_err_crlb", 0), "theta12_err_deg_median": ("theta12_err_deg_crlb", 0)}


def targets(summary: dict) -> list[dict]:
    """Each target of :data:`TARGETS` and the mean-NEES bands of lowe, wls and ci, computed: the measured value,
    met or not, and, for an error statistic, what an efficient unbiased estimator at the CRLB is expected to
    reach on the same frames (a target below it asks for more than these corners are expected to give)."""
    out = []
    for s, key, limit, what in TARGETS:
        v = summary["solvers"].get(s)
        if v is None:
            continue
        b = _BOUND.get(key)
        bound = v[b[0]][b[1]] if b else None
        out.append({"solver": s, "target": what, "limit": limit, "measured": v[key], "met": bool(v[key] <= limit),
                    "crlb": bound, "below_crlb": bool(bound is not None and limit < bound)})
    for s in ("lowe", "wls", "ci"):
        v = summary["solvers"].get(s)
        if v is not None:
            n = v["nees_planar"]["all"]
            out.append({"solver": s, "target": f"mean planar NEES inside {n['band95'][0]:.2f}-{n['band95'][1]:.2f}",
                        "limit": n["band95"], "measured": n["mean"], "met": bool(n["inside"]), "crlb": None,
                        "below_crlb": False})
    return out
