"""``fidtrack slam`` runs: read a log, run the line-feature SLAM, write the trajectory, the map, plots,
per-scan JSON lines and a summary; score against a reference trajectory and relations when given."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from fidtrack.vision.io.laser import read_log
from fidtrack.vision.io.relations import read_relations
from fidtrack.vision.io.scans import LaserLog, LogError
from fidtrack.vision.io.tum import read_tum, write_tum
from fidtrack.vision.slam import se2
from fidtrack.vision.slam.metrics import align_se2, ate_rmse, match_times, relation_errors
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
            progress: bool = False, plots: bool = True, backend: str = "graph", graph_options: dict | None = None) -> dict:
    """Run SLAM on a log (path or :class:`LaserLog`) and write everything to ``out_dir``; returns the
    summary (also ``summary.json``). ``backend="graph"`` adds loop closures and a pose-graph optimisation
    after the incremental loop and rebuilds the map at the optimised poses (:mod:`fidtrack.vision.slam.graph`);
    the front-end's trajectory is then kept as ``trajectory_frontend.tum`` and scored beside it;
    ``graph_options`` are passed to :func:`fidtrack.vision.slam.graph.close_loops` (the bench's sensitivity runs)."""
    from fidtrack.vision.errors import UsageError

    if backend not in ("none", "graph"):
        raise UsageError(f"unknown backend {backend!r}; use none or graph")
    L = log if isinstance(log, LaserLog) else read_log(log)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    p = params or SlamParams()
    p.fusion = fusion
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
        "log": L.path, "fusion": fusion, "backend": backend, "graph": graph_info, "scans": len(L.scans),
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
    return "\n".join(lines)


__all__ = ["format_summary", "run_log", "score_trajectory", "se2"]
