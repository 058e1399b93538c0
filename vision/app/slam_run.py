"""``fidtrack slam`` runs: read a log, run the line-feature SLAM, write the trajectory, the map, plots,
per-scan JSON lines and a summary; score against a reference trajectory and relations when given."""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from fidtrack.vision.io.laser import read_log
from fidtrack.vision.io.relations import read_relations
from fidtrack.vision.io.scans import LaserLog, LogError
from fidtrack.vision.io.tum import read_tum, write_tum
from fidtrack.vision.slam import se2
from fidtrack.vision.slam.metrics import align_se2, ate_rmse, match_times, relation_errors
from fidtrack.vision.slam.mapper import MapperParams
from fidtrack.vision.slam.slam import LineSlam, SlamParams


def map_records(M) -> list[dict]:
    E = M.ends()
    return [{"id": int(M.ids[i]), "rho": float(M.rho[i]), "theta": float(M.theta[i]),
             "cov": M.cov[i].tolist(), "ends": E[i].round(6).tolist(), "length": float(M.t1[i] - M.t0[i]),
             "count": int(M.count[i]), "first_scan": int(M.first[i]), "last_scan": int(M.last[i])}
            for i in range(len(M))]


def relation_summary(times, poses, rel) -> dict:
    r = relation_errors(times, poses, rel, tol=1e-4)
    gap = np.abs(r["j"] - r["i"])
    out = {k: r[k] for k in ("n", "trans_mean", "trans_sd", "rot_mean", "rot_sd")}
    out["rot_mean_deg"], out["rot_sd_deg"] = math.degrees(r["rot_mean"]), math.degrees(r["rot_sd"])
    for name, m in (("consecutive", gap == 1), ("revisit", gap > 10)):
        out[name] = {"n": int(m.sum()), "trans_mean": float(r["trans"][m].mean()) if m.any() else None,
                     "rot_mean_deg": float(np.degrees(r["rot"][m].mean())) if m.any() else None}
    return out


def score_trajectory(times, est, odom, reference=None, relations=None) -> dict:
    """ATE (after SE(2) alignment, scans with a reference pose at their time) and relation errors."""
    out = {}
    if reference is not None:
        ref = read_tum(reference) if not isinstance(reference, np.ndarray) else reference
        idx = match_times(ref[:, 0], times, tol=1e-4) if len(ref) > 1 else np.zeros(len(times), int) - 1
        ok = idx >= 0
        if ok.sum() < 3:
            raise LogError(f"the reference has {int(ok.sum())} poses at the log's scan times (need 3)")
        R = ref[idx[ok], 1:4]
        out["ate"] = {"n": int(ok.sum()), "rmse": ate_rmse(est[ok], R), "odometry_rmse": ate_rmse(odom[ok], R)}
    if relations is not None:
        rel = read_relations(relations) if not isinstance(relations, np.ndarray) else relations
        out["relations"] = relation_summary(times, est, rel)
        out["relations_odometry"] = relation_summary(times, odom, rel)
    return out


def plot_map(path_base: Path, M, est, odom=None, ref=None, title: str = "") -> None:
    """map.png and map.svg: map lines, the estimate, odometry and the reference (both SE(2)-aligned onto
    the estimate)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    fig, ax = plt.subplots(figsize=(9, 9))
    ax.add_collection(LineCollection(M.ends(), colors="0.15", linewidths=1.0, label=f"map ({len(M)} lines)"))
    for tr, style, lab in ((odom, dict(color="tab:orange", lw=0.6, alpha=0.7), "odometry"),
                           (ref, dict(color="tab:green", lw=0.8), "reference")):
        if tr is not None and len(tr) >= 3:
            R, t = align_se2(tr[:, :2], est[:, :2])
            a = tr[:, :2] @ R.T + t
            ax.plot(a[:, 0], a[:, 1], label=lab + " (aligned)", **style)
    ax.plot(est[:, 0], est[:, 1], color="tab:red", lw=0.8, label="SLAM")
    lo = np.r_[est[:, :2].min(0), M.ends().reshape(-1, 2).min(0) if len(M) else est[:, :2].min(0)]
    ax.set_aspect("equal")
    ax.autoscale()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    del lo
    fig.tight_layout()
    fig.savefig(path_base.with_suffix(".png"), dpi=120)
    fig.savefig(path_base.with_suffix(".svg"))
    plt.close(fig)


def run_log(log, out_dir, reference=None, relations=None, fusion: str = "ekf", params: SlamParams | None = None,
            progress: bool = False, plots: bool = True, backend: str = "graph", graph_options: dict | None = None,
            frontend: str = "scan", mapper: MapperParams | None = None, truth=None, observer=None) -> dict:
    """Run SLAM on a log (path or :class:`LaserLog`) and write everything to ``out_dir``; returns the
    summary (also ``summary.json``).

    ``frontend="scan"`` (the default): :mod:`fidtrack.vision.slam.mapper` (correlative scan-to-submap matching,
    loop closures, the pose graph of ``mapper.optimizer``), the line map built over the optimised poses with
    ``params``' line settings; ``backend="none"`` turns the loop closures off. ``frontend="lines"``: the seed's
    line-feature loop (``fusion``, ``params``), with ``backend="graph"`` the loop closures of
    :mod:`fidtrack.vision.slam.graph` (``graph_options``); its trajectory is kept as ``trajectory_frontend.tum``.
    ``truth`` (N, 3), the true poses of a synthetic log: each accepted closure is checked against it
    (``closures.wrong``). Neither ``params`` nor ``mapper`` is modified. ``observer``: called after every
    scan, outside its timing, ``observer(scan, step, seconds, counts, closures[, record])`` (the live view of
    ``--serve``, :meth:`fidtrack.vision.app.view.server.SlamView.publish`: the front end's step, its time,
    its counters, the closures tried so far, the scans.jsonl line when the loop writes it); it changes nothing.
    """
    from fidtrack.vision.errors import UsageError

    if backend not in ("none", "graph"):
        raise UsageError(f"unknown backend {backend!r}; use none or graph")
    if frontend not in ("scan", "lines"):
        raise UsageError(f"unknown front end {frontend!r}; use scan or lines")
    mp = replace(mapper or MapperParams())
    if frontend == "scan" and mp.optimizer == "gtsam":
        from fidtrack.vision.slam.backend import require_gtsam

        require_gtsam()                     # exit 3 with the install line before any work
    L = log if isinstance(log, LaserLog) else read_log(log)
    check_log(L)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if frontend == "lines":
        return _run_lines(L, out, reference, relations, fusion, params, progress, plots, backend, graph_options,
                          observer)
    if backend == "none":
        mp = replace(mp, loop_every=0)
    p = replace(params or SlamParams(), fusion=fusion)
    from fidtrack.vision.app.warmup import warm_up
    from fidtrack.vision.slam.graph import rebuild_map
    from fidtrack.vision.slam.mapper import ScanMapper

    warm_up(slam=True)  # the scan matcher's kernels compiled (once) in no scan's time and before the bar
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(L.scans), unit="scan", desc="slam")
    m = ScanMapper(mp)
    dts = []
    c0 = time.process_time()
    for sc in L.scans:
        t0 = time.perf_counter()
        st = m.step(sc)
        dts.append(time.perf_counter() - t0)
        if observer is not None:
            observer(sc, st, dts[-1], m.counts, m.closures)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    t0 = time.perf_counter()
    est, cov, rel_cov = m.finish()
    M = rebuild_map(L.scans, est, p).map
    t_end = time.perf_counter() - t0
    cpu = time.process_time() - c0
    times = np.array([s.time for s in L.scans])
    odom = np.array([s.odom for s in L.scans])
    front = np.array([st.pose for st in m.steps])
    write_tum(out / "trajectory.tum", times, est)
    write_tum(out / "trajectory_frontend.tum", times, front)
    with open(out / "scans.jsonl", "w", encoding="utf-8") as fh:
        for st, sc, x, C, dt in zip(m.steps, L.scans, est, cov, dts):
            fh.write(json.dumps({"k": st.k, "time": st.time, "line_no": sc.line_no, "pose": [float(v) for v in x],
                                 "cov": np.asarray(C).round(12).tolist(), "source": st.source, "reason": st.reason,
                                 "inliers": round(st.inliers, 4), "score": round(st.score, 4),
                                 "window_m": round(st.window[0], 3), "window_deg": round(math.degrees(st.window[1]), 2),
                                 "seconds": round(dt, 6)}) + "\n")
    wrong = None
    if truth is not None:
        wrong = wrong_closures(m.closures, np.asarray(truth, float))
    with open(out / "closures.jsonl", "w", encoding="utf-8") as fh:
        for c in m.closures:
            d = c.as_dict()
            if wrong is not None:
                d["wrong"] = (c.i, c.j) in wrong["pairs"]
            fh.write(json.dumps(d) + "\n")
    with open(out / "map.json", "w", encoding="utf-8") as fh:
        json.dump({"frame": "world (the first scan's odometry frame)", "convention":
                   "x cos(theta) + y sin(theta) = rho; the observer on the negative side", "lines": map_records(M)},
                  fh)
    path_len = float(np.hypot(*np.diff(est[:, :2], axis=0).T).sum()) if len(est) > 1 else 0.0
    cnt = m.counts
    closures = {"candidates": cnt["loop_candidates"], "accepted": cnt["loop_accepted"],
                "partial": cnt["loop_partial"],
                "rejected": dict(cnt["loop_rejected"])}
    if wrong is not None:
        closures["wrong"] = wrong["n"]
    total = float(np.sum(dts)) + t_end
    summary = {
        "log": L.path, "method": "scan", "backend": backend, "optimizer": mp.optimizer, "scans": len(L.scans),
        "log_counts": L.counts, "skipped_lines": [{"line": n, "reason": why} for n, why in L.skipped[:100]],
        "skipped": len(L.skipped),
        "counts": {"scans": cnt["scans"], "matched": cnt["matched"], "odometry_steps": cnt["odometry_steps"],
                   "match_failed": cnt["match_failed"], "match_refused": cnt["match_refused"],
                   "dead_reckoning": cnt["odometry_steps"]},
        "closures": closures, "graph": dict(m.graph.counts),
        "odometry_steps": [{"k": st.k, "reason": st.reason} for st in m.steps if st.source == "odometry"][:200],
        "seconds": total, "cpu_seconds": cpu, "scans_per_second": len(L.scans) / max(total, 1e-9),
        "scans_per_cpu_second": len(L.scans) / max(cpu, 1e-9),
        "map_lines": len(M), "map_length_m": M.total_length(), "path_length_m": path_len,
        "lines_per_metre": len(M) / path_len if path_len > 0 else None,
        "params": {"mapper": vars(mp), "lines": vars(p.lines)},
    }
    ref_arr = read_tum(reference) if reference is not None else None
    summary.update(score_trajectory(times, est, odom, ref_arr, relations))
    ref_xy = None
    if ref_arr is not None:
        idx = match_times(ref_arr[:, 0], times, tol=1e-4)
        if (idx >= 0).sum() >= 3:
            ref_xy = ref_arr[idx[idx >= 0], 1:4]
            summary["pose_nees"] = relative_nees(est[idx >= 0], ref_xy, rel_cov, idx >= 0)
    if ref_arr is not None or relations is not None:
        summary["frontend"] = score_trajectory(times, front, odom, ref_arr, relations)
    with open(out / "summary.json", "w", encoding="utf-8") as fh:
        json.dump(summary, fh, indent=1, default=float)
    if plots:
        name = Path(L.path).name
        plot_map(out / "map", M, est, odom, ref_xy, title=f"{name}: line map over the optimised poses")
        plot_graph(out / "graph", est, m.closures, title=f"{name}: pose graph")
        if ref_xy is not None:
            plot_errors(out / "errors", times[idx >= 0], est[idx >= 0], odom[idx >= 0], ref_xy,
                        title=f"{name}: error along the trajectory")
    return summary


def check_log(L: LaserLog) -> None:
    """Refuse a log the SLAM cannot use (LogError, exit 2): a ROS bag without odometry (every pose would be
    the origin). (A scan with fewer beams than its log states is refused by the readers: a CARMEN line is
    malformed, skipped and counted, a ROS LaserScan an error.)"""
    if L.counts.get("Odometry", None) == 0:
        raise LogError(f"{L.path}: no nav_msgs/Odometry message: the SLAM needs the robot's odometry with its scans")


def wrong_closures(closures, truth, max_xy: float = 0.2, max_yaw: float = math.radians(2.0)) -> dict:
    """The accepted closures whose measured relative pose is off the truth's by more than ``max_xy`` m or
    ``max_yaw`` rad and, with its own covariance, beyond chi2_3(0.999) (a partial closure, widened along a
    corridor, is wrong only when it is off where it constrains): ``{"n": count, "pairs": set of (i, j)}``."""
    from scipy.stats import chi2

    bound = float(chi2.ppf(0.999, 3))
    pairs = set()
    for c in closures:
        if c.accepted:
            e = se2.between(se2.between(truth[c.i], truth[c.j]), np.asarray(c.z))
            far = math.hypot(e[0], e[1]) > max_xy or abs(e[2]) > max_yaw
            if far and (c.cov is None or e @ np.linalg.solve(np.asarray(c.cov), e) > bound):
                pairs.add((c.i, c.j))
    return {"n": len(pairs), "pairs": pairs}


def relative_nees(est, ref, rel_cov, ok) -> dict:
    """Mean NEES (3 dof) of the consecutive relative poses ``x_{k-1}^-1 (+) x_k`` of ``est`` (N, 3) against
    ``ref`` (N, 3), with their covariances ``rel_cov`` (K - 1, 3, 3) of the full run (``ok`` (K,) marks the
    scans kept in est and ref); the 95 % band of the mean of a consistent covariance."""
    from scipy.stats import chi2

    full = np.flatnonzero(ok)
    vals = []
    for a in range(1, len(est)):
        if full[a] != full[a - 1] + 1:
            continue
        e = se2.between(se2.between(ref[a - 1], ref[a]), se2.between(est[a - 1], est[a]))
        vals.append(float(e @ np.linalg.solve(rel_cov[full[a] - 1], e)))
    n = len(vals)
    lo, hi = (chi2.ppf([0.025, 0.975], 3 * n) / n) if n else (float("nan"), float("nan"))
    return {"n": n, "mean": float(np.mean(vals)) if n else float("nan"),
            "median": float(np.median(vals)) if n else float("nan"), "band95": [float(lo), float(hi)]}


def plot_graph(path_base: Path, est, closures, title: str = "") -> None:
    """graph.png: the optimised poses, the consecutive edges, the accepted closures (green) and the rejected
    candidates (grey, dotted)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    fig, ax = plt.subplots(figsize=(9, 9))
    ax.plot(est[:, 0], est[:, 1], color="tab:blue", lw=0.6, label=f"poses ({len(est)})")
    acc = [(est[c.i, :2], est[c.j, :2]) for c in closures if c.accepted]
    rej = [(est[c.i, :2], est[c.j, :2]) for c in closures if not c.accepted]
    if rej:
        ax.add_collection(LineCollection(rej, colors="0.6", linewidths=0.5, linestyles=":",
                                         label=f"rejected candidates ({len(rej)})"))
    if acc:
        ax.add_collection(LineCollection(acc, colors="tab:green", linewidths=0.8,
                                         label=f"accepted closures ({len(acc)})"))
    ax.set_aspect("equal")
    ax.autoscale()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path_base.with_suffix(".png"), dpi=120)
    plt.close(fig)


def plot_errors(path_base: Path, times, est, odom, ref, title: str = "") -> None:
    """errors.png: the position error of each scan against the reference after SE(2) alignment (m), of the
    SLAM and of the raw odometry, and the heading error (deg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for tr, col, lab in ((odom, "tab:orange", "odometry"), (est, "tab:red", "SLAM")):
        R, t = align_se2(tr[:, :2], ref[:, :2])
        d = np.hypot(*(tr[:, :2] @ R.T + t - ref[:, :2]).T)
        dyaw = np.degrees(np.angle(np.exp(1j * (tr[:, 2] + math.atan2(R[1, 0], R[0, 0]) - ref[:, 2]))))
        a1.plot(times - times[0], d, color=col, lw=0.8, label=f"{lab} (RMSE {np.sqrt((d ** 2).mean()):.3f} m)")
        a2.plot(times - times[0], dyaw, color=col, lw=0.8, label=lab)
    a1.set_yscale("log")
    a1.set_ylabel("position error [m]")
    a2.set_ylabel("heading error [deg]")
    a2.set_xlabel("time [s]")
    a1.legend(fontsize=8)
    a1.set_title(title)
    fig.tight_layout()
    fig.savefig(path_base.with_suffix(".png"), dpi=120)
    plt.close(fig)


def _run_lines(L, out, reference=None, relations=None, fusion: str = "ekf", params: SlamParams | None = None,
               progress: bool = False, plots: bool = True, backend: str = "graph", graph_options: dict | None = None,
               observer=None) -> dict:
    """Run SLAM on a log (path or :class:`LaserLog`) and write everything to ``out_dir``; returns the
    summary (also ``summary.json``). ``backend="graph"`` adds loop closures and a pose-graph optimisation
    after the incremental loop and rebuilds the map at the optimised poses (:mod:`fidtrack.vision.slam.graph`);
    the front-end's trajectory is then kept as ``trajectory_frontend.tum`` and scored beside it;
    ``graph_options`` are passed to :func:`fidtrack.vision.slam.graph.close_loops` (the bench's sensitivity runs)."""
    p = replace(params or SlamParams(), fusion=fusion)
    slam = LineSlam(p)
    from fidtrack.vision.app.warmup import warm_up

    warm_up()  # the WLS kernel's compile (once) in no scan's time and before the bar
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(L.scans), unit="scan", desc=f"slam {fusion}")
    res, dts = [], []
    with open(out / "scans.jsonl", "w", encoding="utf-8") as fh:
        for sc in L.scans:
            t0 = time.perf_counter()
            r = slam.step(sc.ranges, sc.angles, sc.odom, sc.time, sc.laser_offset)
            dt = time.perf_counter() - t0
            res.append(r)
            dts.append(dt)
            d = r.as_dict()
            d["line_no"], d["seconds"] = sc.line_no, round(dt, 6)
            fh.write(json.dumps(d) + "\n")
            if observer is not None:
                observer(sc, r, dt, slam.counts, None, d)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    times = np.array([s.time for s in L.scans])
    est = np.array([r.pose for r in res])
    odom = np.array([s.odom for s in L.scans])
    M = slam.map
    graph_info, front = None, None
    if backend == "graph":
        from fidtrack.vision.slam.graph import close_loops, rebuild_map

        t0 = time.perf_counter()
        if progress:  # the back end runs after the bar's 100 %: say so, and when it is done
            print(f"slam: back end: loop closures and the pose graph over {len(L.scans)} scans, then the map "
                  "rebuilt ...", file=sys.stderr, flush=True)
        front = est
        est, graph_info = close_loops(L.scans, est, slam, **(graph_options or {}))
        M = rebuild_map(L.scans, est, p).map
        graph_info["seconds"] = time.perf_counter() - t0
        if progress:
            print(f"slam: back end done in {graph_info['seconds']:.1f} s", file=sys.stderr, flush=True)
        dts.append(graph_info["seconds"])
        write_tum(out / "trajectory_frontend.tum", times, front)
    write_tum(out / "trajectory.tum", times, est)
    with open(out / "map.json", "w", encoding="utf-8") as fh:
        json.dump({"frame": "world (the first scan's odometry frame)", "convention":
                   "x cos(theta) + y sin(theta) = rho; the observer on the negative side", "lines": map_records(M)},
                  fh)
    path_len = float(np.hypot(*np.diff(est[:, :2], axis=0).T).sum()) if len(est) > 1 else 0.0
    summary = {
        "log": L.path, "method": "lines", "fusion": fusion, "backend": backend, "graph": graph_info, "scans": len(L.scans),
        "log_counts": L.counts,
        "skipped_lines": [{"line": n, "reason": why} for n, why in L.skipped[:100]],
        "skipped": len(L.skipped), "counts": slam.counts,
        "seconds": float(np.sum(dts)), "scans_per_second": len(dts) / max(float(np.sum(dts)), 1e-9),
        "map_lines": len(M), "map_length_m": M.total_length(), "path_length_m": path_len,
        "lines_per_metre": len(M) / path_len if path_len > 0 else None,
        "fallbacks": [{"k": r.k, "reason": r.reason} for r in res if r.pose_source == "dr"][:200],
        "params": {k: (v if not hasattr(v, "__dict__") else vars(v)) for k, v in vars(p).items()},
    }
    ref_arr = read_tum(reference) if reference is not None else None
    summary.update(score_trajectory(times, est, odom, ref_arr, relations))
    if front is not None and (ref_arr is not None or relations is not None):
        summary["frontend"] = score_trajectory(times, front, odom, ref_arr, relations)
    with open(out / "summary.json", "w", encoding="utf-8") as fh:
        json.dump(summary, fh, indent=1, default=float)
    if plots:
        ref_xy = None
        if ref_arr is not None:
            idx = match_times(ref_arr[:, 0], times, tol=1e-4)
            ref_xy = ref_arr[idx[idx >= 0], 1:4] if (idx >= 0).sum() >= 3 else None
        plot_map(out / "map", M, est, odom, ref_xy, title=f"{Path(L.path).name}: line map ({fusion}, backend {backend})")
    return summary


def graph_note(g) -> str:
    """`` (N loop closures, M steps re-measured by ICP of which R replaced the front-end's)`` or ``""``."""
    if not g:
        return ""
    return (f" ({g['loops']} loop closures, {g.get('sequential_matched', 0)} steps re-measured by scan-to-scan ICP, "
            f"{g.get('sequential_replaced', 0)} of them replacing a front-end step)")


def format_summary(s: dict) -> str:
    if s.get("method") == "scan":
        c, g = s["counts"], s["closures"]
        rej = ", ".join(f"{v} {k}" for k, v in g["rejected"].items() if v) or "none"
        lines = [f"{s['scans']} scans ({s['skipped']} malformed lines skipped), scan-to-map front end "
                 f"({c['matched']} matched, {c['odometry_steps']} on odometry), {s['optimizer']} pose graph: "
                 f"{s['scans_per_cpu_second']:.0f} scans/s (process time); loop closures {g['accepted']} accepted "
                 f"of {g['candidates']} candidates (rejected: {rej})"
                 + (f", {g['wrong']} wrong" if "wrong" in g else "")
                 + f"; map {s['map_lines']} lines ({s['lines_per_metre'] or 0:.2f} per metre of path)"]
    else:
        lines = [f"{s['scans']} scans ({s['skipped']} malformed lines skipped), fusion {s['fusion']}, backend "
             f"{s['backend']}{graph_note(s['graph'])}: "
             f"{s['scans_per_second']:.0f} scans/s; map {s['map_lines']} lines "
             f"({s['lines_per_metre'] or 0:.2f} per metre of path); "
             f"{s['counts']['dead_reckoning']} scans on dead reckoning"]
    if "ate" in s:
        lines.append(f"ATE RMSE {s['ate']['rmse']:.3f} m (odometry {s['ate']['odometry_rmse']:.3f} m) over "
                     f"{s['ate']['n']} poses")
    if "relations" in s:
        r, o = s["relations"], s["relations_odometry"]
        lines.append(f"relation error over {r['n']} relations: {r['trans_mean']:.3f} +- {r['trans_sd']:.3f} m, "
                     f"{r['rot_mean_deg']:.2f} deg (odometry {o['trans_mean']:.3f} m, {o['rot_mean_deg']:.2f} deg)")
    if "pose_nees" in s:
        q = s["pose_nees"]
        lines.append(f"pose covariance: mean NEES {q['mean']:.2f} of {q['n']} consecutive relative poses (3 dof; a "
                     f"consistent covariance: {q['band95'][0]:.2f}-{q['band95'][1]:.2f})")
    return "\n".join(lines)


__all__ = ["format_summary", "run_log", "score_trajectory", "se2"]
