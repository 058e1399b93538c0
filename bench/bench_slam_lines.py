"""The seed's line-feature front end (fidtrack slam --frontend lines) on the Intel Research Lab log and on a synthetic office, both fusion
modes (the front end before issue 29's, kept for comparison); prints the tables of docs/slam.md's last section and computes "met" / "not met" against the issue's targets.

    python bench/bench_slam_lines.py [--intel DIR] [--no-intel] [--length 200] [--seeds 5]    # ~20 min on the shared 2-core machine

Intel: ATE RMSE after SE(2) alignment against intel-corrected.tum, relation error (Kuemmerle et al.) over
the relations whose both times are scans of the log (split into consecutive scans and revisits more than
ten scans apart), processing rate on one core (process time). Synthetic office: ATE against the truth,
the mapped lines against the true walls (median), and the NEES of the extracted lines against the true
walls seen from the true pose (the extraction covariance on the run's own scans).
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

TARGETS = {  # (name, value, unit, comparison)
    "syn_ate": ("synthetic office ATE RMSE", 0.05, "m"),
    "syn_rho": ("synthetic mapped lines, median rho error", 0.03, "m"),
    "syn_theta": ("synthetic mapped lines, median theta error", 0.5, "deg"),
    "intel_rel_t": ("Intel relation error, translation mean", 0.10, "m"),
    "intel_rel_r": ("Intel relation error, rotation mean", 1.5, "deg"),
    "intel_ate": ("Intel ATE RMSE", 0.5, "m"),
    "intel_rate": ("Intel scans per second (one core)", 50.0, "1/s"),
}


def line_nees(run, params) -> tuple[float, float, int]:
    """Mean NEES of extracted lines against the true walls seen from the true pose, and its 99 % band."""
    from scipy.stats import chi2

    from fidtrack.vision.slam.linemap import to_local
    from fidtrack.vision.slam.lines import extract_lines

    S = run.world.segments
    d = S[:, 1] - S[:, 0]
    n = np.column_stack([d[:, 1], -d[:, 0]]) / np.linalg.norm(d, axis=1, keepdims=True)
    rho_w, th_w = np.einsum("ij,ij->i", n, S[:, 0]), np.arctan2(n[:, 1], n[:, 0])
    vals = []
    for r, pose in zip(run.ranges, run.truth):
        L = extract_lines(r, run.laser.angles, params)
        rl, tl, _, _ = to_local(rho_w, th_w, pose)
        flip = rl < 0
        rl, tl = np.abs(rl), np.where(flip, tl + math.pi, tl)
        for i in range(len(L)):
            e = np.column_stack([L.rho[i] - rl, np.angle(np.exp(1j * (L.theta[i] - tl)))])
            m = np.einsum("ni,ij,nj->n", e, np.linalg.inv(L.cov[i]), e)
            j = int(np.argmin(m))
            if np.abs(e[j, 0]) < 0.1 and np.abs(e[j, 1]) < 0.05:      # a true wall (not an unmodelled corner)
                vals.append(m[j])
    vals = np.array(vals)
    lo, hi = chi2.ppf([0.005, 0.995], 2 * len(vals)) / len(vals)
    return float(vals.mean()), float(np.median(vals)), len(vals), (float(lo), float(hi))


class _Scan:
    def __init__(self, r, a, o, t):
        self.ranges, self.angles, self.odom, self.time, self.laser_offset = r, a, o, t, np.zeros(3)


def synthetic(length, seed, fusion, refine):
    """One synthetic run: the front-end's and the graph back-end's results."""
    from fidtrack.render.laser import simulate_office
    from fidtrack.vision.slam.graph import close_loops, rebuild_map
    from fidtrack.vision.slam.metrics import ate_rmse, map_line_errors
    from fidtrack.vision.slam.slam import LineSlam, SlamParams

    run = simulate_office(length, seed)
    s = LineSlam(SlamParams(fusion=fusion, refine=refine))
    t0 = time.process_time()
    res = [s.step(r, run.laser.angles, o, t) for r, o, t in zip(run.ranges, run.odom, run.times)]
    rate = len(res) / (time.process_time() - t0)
    est = np.array([r.pose for r in res])
    path = float(np.hypot(*np.diff(run.truth[:, :2], axis=0).T).sum())
    me = map_line_errors(s.map.rho, s.map.theta, s.map.ends(), run.world.segments, run.world.is_wall)
    e = est - run.truth
    e[:, 2] = np.angle(np.exp(1j * e[:, 2]))
    P = np.array([r.cov for r in res])
    nees = float(np.einsum("ni,nij,nj->n", e, np.linalg.inv(P), e).mean())
    scans = [_Scan(r, run.laser.angles, o, t) for r, o, t in zip(run.ranges, run.odom, run.times)]
    xg, gi = close_loops(scans, est, s)
    mg = rebuild_map(scans, xg, s.p).map
    meg = map_line_errors(mg.rho, mg.theta, mg.ends(), run.world.segments, run.world.is_wall)
    return {"run": run, "params": s.p, "scans": len(res), "odo_ate": ate_rmse(run.odom, run.truth), "rate": rate,
            "none": {"ate": ate_rmse(est, run.truth), "rho": me["median_rho"], "theta": math.degrees(me["median_theta"]),
                     "map": len(s.map), "per_m": len(s.map) / path},
            "graph": {"ate": ate_rmse(xg, run.truth), "rho": meg["median_rho"],
                      "theta": math.degrees(meg["median_theta"]), "map": len(mg), "per_m": len(mg) / path},
            "loops": gi["loops"], "pose_nees": nees, "dr": s.counts["dead_reckoning"]}


def intel(folder, fusion, refine, backend, graph_options=None):
    from fidtrack.vision.app.slam_run import run_log
    from fidtrack.vision.io.carmen import read_carmen
    from fidtrack.vision.slam.slam import SlamParams

    L = read_carmen(folder / "intel.log")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.process_time()
        s = run_log(L, tmp, folder / "intel-corrected.tum", folder / "intel.relations", fusion,
                    SlamParams(refine=refine), plots=False, backend=backend, graph_options=graph_options,
                    frontend="lines")
        cpu = time.process_time() - t0
    s["cpu_rate"] = s["scans"] / cpu
    return s


def _row(cells):
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _key(f, r, b):
    """A configuration's figure key: ``ekf_norefine_graph``."""
    return f"{f}_{'refine' if r else 'norefine'}_{b}"


def intel_odometry_stats(folder, rec=None):
    """Per-step odometry errors against the corrected reference, and lines per scan (the numbers behind the
    synthetic odometry model and the prediction noise of docs/slam.md)."""
    from fidtrack.vision.slam import se2
    from fidtrack.vision.slam.lines import extract_lines
    from fidtrack.vision.io.carmen import read_carmen
    from fidtrack.vision.io.tum import read_tum

    L = read_carmen(folder / "intel.log")
    ref = read_tum(folder / "intel-corrected.tum")[:, 1:]
    od = np.array([s.odom for s in L.scans])
    ur, uo = se2.between(ref[:-1], ref[1:]), se2.between(od[:-1], od[1:])
    e = se2.between(ur, uo)
    d = np.hypot(ur[:, 0], ur[:, 1])
    coef = np.linalg.lstsq(np.column_stack([d, ur[:, 2], np.ones_like(d)]), e[:, 2], rcond=None)[0]
    n = [len(extract_lines(s.ranges, s.angles)) for s in L.scans]
    print(f"Intel odometry against the reference, per step (median {np.median(d):.2f} m, "
          f"{math.degrees(np.median(np.abs(ur[:, 2]))):.0f} deg): heading error sd "
          f"{math.degrees(e[:, 2].std()):.2f} deg, drift {coef[0]:.4f} rad per metre driven, {coef[1] * 100:.1f} % "
          f"of the turn; translation error sd {e[:, 0].std():.3f} m (forward), {e[:, 1].std():.3f} m (lateral). "
          f"Lines per scan: median {np.median(n):.0f}, 10-90 % {np.percentile(n, 10):.0f}-{np.percentile(n, 90):.0f}\n")
    if rec is not None:
        for k, v, lab, fmt, unit in (
                ("odo_step_m", np.median(d), "Intel reference step length, median", "{:.2f}", "m"),
                ("odo_step_deg", math.degrees(np.median(np.abs(ur[:, 2]))), "Intel reference step turn, median",
                 "{:.0f}", "deg"),
                ("odo_heading_sd", math.degrees(e[:, 2].std()), "Intel odometry heading error sd per step", "{:.2f}",
                 "deg"),
                ("odo_drift", coef[0], "Intel odometry heading drift per metre driven", "{:.4f}", "rad/m"),
                ("odo_turn_pct", coef[1] * 100, "Intel odometry heading error, share of the turn", "{:.1f}", "%"),
                ("odo_fwd_sd", e[:, 0].std(), "Intel odometry translation error sd, forward", "{:.3f}", "m"),
                ("odo_lat_sd", e[:, 1].std(), "Intel odometry translation error sd, lateral", "{:.3f}", "m"),
                ("lines_median", np.median(n), "Intel lines per scan, median", "{:.0f}", ""),
                ("lines_p10", np.percentile(n, 10), "Intel lines per scan, 10th percentile", "{:.0f}", ""),
                ("lines_p90", np.percentile(n, 90), "Intel lines per scan, 90th percentile", "{:.0f}", "")):
            rec.figure(k, float(v), lab, unit=unit, fmt=fmt)


def _icp(g):
    return f"{g['sequential_matched']} ({g['sequential_replaced']})" if g else ""


SENSITIVITY = [("no sequential ICP edges (the back-end before)", {"sequential": False}),
               ("ICP accepted at 30 % inliers", {"seq_inlier": 0.3}),
               ("ICP accepted at 50 % inliers", {"seq_inlier": 0.5}),
               ("ICP accepted at 60 % inliers (default: the loop closures' own test)", {}),
               ("ICP floor doubled (0.02 m, 0.01 rad)", {"seq_floor": (0.02, 0.01)})]


SENSITIVITY_KEYS = ("noseq", "in30", "in50", "in60", "floor2")


def sensitivity(folder, rec=None):
    """The back-end's sequential ICP edges, varied (EKF, no refinement, graph) on the Intel log."""
    print("\nSensitivity of the back-end's sequential ICP edges (Intel, ekf, no refine, graph):\n")
    header = ["back-end variant", "ATE RMSE", "relation error", "rotation mean", "revisits", "ICP steps (replaced)"]
    print(_row(header))
    print("|---|---|---|---|---|---|")
    rows = []
    for key, (name, opt) in zip(SENSITIVITY_KEYS, SENSITIVITY):
        s = intel(folder, "ekf", False, "graph", opt)
        r = s["relations"]
        rows.append([name, f"{s['ate']['rmse']:.3f} m", f"{r['trans_mean']:.3f} m", f"{r['rot_mean_deg']:.2f} deg",
                     f"{r['revisit']['trans_mean']:.3f} m", _icp(s["graph"])])
        print(_row(rows[-1]))
        if rec is not None:
            rec.figure(f"sens_{key}_ate", s["ate"]["rmse"], f"sensitivity, {name}: ATE RMSE", unit="m", fmt="{:.3f}")
            rec.figure(f"sens_{key}_rel_t", r["trans_mean"], f"sensitivity, {name}: relation error", unit="m",
                       fmt="{:.3f}")
            rec.figure(f"sens_{key}_rel_r", r["rot_mean_deg"], f"sensitivity, {name}: rotation mean", unit="deg",
                       fmt="{:.2f}")
            rec.figure(f"sens_{key}_revisit", r["revisit"]["trans_mean"], f"sensitivity, {name}: revisits",
                       unit="m", fmt="{:.3f}")
    if rec is not None:
        rec.table("sensitivity", header, rows)


def cell(key, value):
    name, target, unit = TARGETS[key]
    ok = value <= target if key != "intel_rate" else value >= target
    return f"{value:.3g} {unit} {'met' if ok else 'NOT MET'}"


CONFIGS = [(f, r, b) for f in ("ci", "ekf") for r in (True, False) for b in ("none", "graph")]


def _name(f, r, b):
    return f"{f}, {'refine' if r else 'no refine'}, {b}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--intel", default=str(Path(__file__).resolve().parents[2] / "shared" / "data" / "real" /
                                           "intel-lab"))
    ap.add_argument("--no-intel", action="store_true")
    ap.add_argument("--length", type=float, default=200.0)
    ap.add_argument("--seeds", type=int, default=5, help="synthetic runs with seeds 0 .. n-1")
    a = ap.parse_args(argv)
    from record import Results  # here, not at the top: bench_slam and the tests load this script's helpers

    rec = Results(__file__)
    syn = {(seed, f, r): synthetic(a.length, seed, f, r) for seed in range(a.seeds) for f in ("ci", "ekf")
           for r in (True, False)}
    r0 = syn[(0, "ci", True)]
    odo = ", ".join(f"{syn[(k, 'ci', True)]['odo_ate']:.1f}" for k in range(a.seeds))
    print(f"### Synthetic office ({a.length:g} m, {r0['scans']} scans, seeds 0-{a.seeds - 1}; odometry ATE {odo} m)\n")
    print("ATE RMSE and the mapped lines' median rho / theta errors against the true walls, without and with the "
          "graph back-end\n")
    print("| seed | fusion | refine | ATE | map rho / theta err | lines / m | ATE, graph | map err, graph | "
          "loops | pose NEES (3 dof) | DR fallbacks | scans/s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    syn_rows = []
    for (seed, f, rf), r in syn.items():
        n, g = r["none"], r["graph"]
        syn_rows.append([seed, f, "on" if rf else "off", f"{n['ate']:.4f} m",
                         f"{n['rho']:.4f} m / {n['theta']:.3f} deg", f"{n['per_m']:.2f}", f"{g['ate']:.4f} m",
                         f"{g['rho']:.4f} m / {g['theta']:.3f} deg", r["loops"], f"{r['pose_nees']:.1f}", r["dr"],
                         f"{r['rate']:.0f}"])
        print(_row(syn_rows[-1]))
    rec.table("synthetic", ["seed", "fusion", "refine", "ATE", "map rho / theta err", "lines / m", "ATE, graph",
                            "map err, graph", "loops", "pose NEES (3 dof)", "DR fallbacks", "scans/s"], syn_rows)
    rec.figure("length", a.length, "metres driven per synthetic run", unit="m", fmt="{:g}")
    rec.figure("seeds", a.seeds, "synthetic seeds", fmt="{:d}")
    rec.figure("syn_scans", r0["scans"], "scans per synthetic run", fmt="{:d}")
    rec.figure("syn_odo", odo, "odometry ATE of each synthetic seed", unit="m")
    for c in CONFIGS:
        f, rf, b = c
        rs = [r for (seed, g, q), r in syn.items() if g == f and q == rf]
        k = _key(*c)
        rec.figure(f"syn_{k}_ate_min", min(r[b]["ate"] for r in rs), f"synthetic, {_name(*c)}: ATE, best seed",
                   unit="m", fmt="{:.4f}")
        rec.figure(f"syn_{k}_per_m_min", min(r[b]["per_m"] for r in rs),
                   f"synthetic, {_name(*c)}: map lines per metre, least seed", fmt="{:.2f}")
        rec.figure(f"syn_{k}_per_m_max", max(r[b]["per_m"] for r in rs),
                   f"synthetic, {_name(*c)}: map lines per metre, largest seed", fmt="{:.2f}")
        if b == "none":
            rec.figure(f"syn_{f}_{'refine' if rf else 'norefine'}_nees_min", min(r["pose_nees"] for r in rs),
                       f"synthetic, {f}, {'refine' if rf else 'no refine'}: pose NEES, least seed", fmt="{:.1f}")
            rec.figure(f"syn_{f}_{'refine' if rf else 'norefine'}_nees_max", max(r["pose_nees"] for r in rs),
                       f"synthetic, {f}, {'refine' if rf else 'no refine'}: pose NEES, largest seed", fmt="{:.1f}")
    m, med, n, band = line_nees(r0["run"], r0["params"].lines)
    print(f"\nExtracted-line NEES against the true walls (seed 0, 2 dof, {n} lines): mean {m:.2f}, median {med:.2f}; "
          f"99 % band of the mean for a consistent covariance {band[0]:.2f} - {band[1]:.2f}: "
          f"{'in band' if band[0] <= m <= band[1] else 'OUT of band'}\n")
    rec.figure("line_n", n, "extracted lines compared with the true walls (seed 0)", fmt="{:d}")
    rec.figure("line_nees_mean", m, "extracted-line NEES against the true walls, mean (2 dof)", fmt="{:.2f}")
    rec.figure("line_nees_median", med, "extracted-line NEES, median", fmt="{:.2f}")
    rec.figure("line_band_lo", band[0], "99 % band of the mean NEES, lower end", fmt="{:.2f}")
    rec.figure("line_band_hi", band[1], "99 % band of the mean NEES, upper end", fmt="{:.2f}")
    rec.figure("line_in_band", "in band" if band[0] <= m <= band[1] else "OUT of band",
               "the mean extracted-line NEES against its 99 % band")
    folder = Path(a.intel)
    res = {}
    if not a.no_intel and (folder / "intel.log").is_file():
        res = {c: intel(folder, *c) for c in CONFIGS}
        o = res[CONFIGS[0]]
        print(f"### Intel Research Lab ({o['scans']} scans, {o['relations']['n']} relations: "
              f"{o['relations']['consecutive']['n']} consecutive, {o['relations']['revisit']['n']} revisits)\n")
        rec.figure("intel_scans", o["scans"], "Intel scans", fmt="{:d}")
        rec.figure("intel_relations", o["relations"]["n"], "Intel relations whose both times are scans", fmt="{:d}")
        rec.figure("intel_consecutive", o["relations"]["consecutive"]["n"], "of which between consecutive scans",
                   fmt="{:d}")
        rec.figure("intel_revisits", o["relations"]["revisit"]["n"], "of which revisits", fmt="{:d}")
        intel_odometry_stats(folder, rec)
        header = ["trajectory (fusion, refinement, back-end)", "ATE RMSE", "relation error (mean +- sd)",
                  "rotation mean", "consecutive", "revisits", "map lines", "lines / m", "DR fallbacks", "loops",
                  "ICP steps (replaced)", "scans/s"]
        print(_row(header))
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        ro = o["relations_odometry"]
        rows = [["raw odometry", f"{o['ate']['odometry_rmse']:.2f} m", f"{ro['trans_mean']:.3f} +- {ro['trans_sd']:.3f} m",
                 f"{ro['rot_mean_deg']:.2f} deg", f"{ro['consecutive']['trans_mean']:.3f} m",
                 f"{ro['revisit']['trans_mean']:.3f} m", "", "", "", "", "", ""]]
        # printed as before: the empty cells of the odometry row without padding
        print(f"| raw odometry | {o['ate']['odometry_rmse']:.2f} m | {ro['trans_mean']:.3f} +- {ro['trans_sd']:.3f} m | "
              f"{ro['rot_mean_deg']:.2f} deg | {ro['consecutive']['trans_mean']:.3f} m | "
              f"{ro['revisit']['trans_mean']:.3f} m | | | | | | |")
        for c, s in res.items():
            r = s["relations"]
            rows.append([f"SLAM, {_name(*c)}", f"{s['ate']['rmse']:.3f} m", f"{r['trans_mean']:.3f} +- {r['trans_sd']:.3f} m",
                         f"{r['rot_mean_deg']:.2f} deg", f"{r['consecutive']['trans_mean']:.3f} m",
                         f"{r['revisit']['trans_mean']:.3f} m", s["map_lines"], f"{s['lines_per_metre']:.2f}",
                         s["counts"]["dead_reckoning"], s["graph"]["loops"] if s["graph"] else "", _icp(s["graph"]),
                         f"{s['cpu_rate']:.0f}"])
            print(_row(rows[-1]))
            k = _key(*c)
            for fk, v, lab, fmt, unit in (("ate", s["ate"]["rmse"], "ATE RMSE", "{:.3f}", "m"),
                                          ("rel_t", r["trans_mean"], "relation error, translation mean", "{:.3f}", "m"),
                                          ("rel_sd", r["trans_sd"], "relation error, translation sd", "{:.3f}", "m"),
                                          ("rel_r", r["rot_mean_deg"], "relation error, rotation mean", "{:.2f}", "deg"),
                                          ("revisit", r["revisit"]["trans_mean"], "relation error on the revisits",
                                           "{:.3f}", "m"),
                                          ("per_m", s["lines_per_metre"], "map lines per metre of path", "{:.2f}", ""),
                                          ("dr", s["counts"]["dead_reckoning"], "dead-reckoning fallbacks", "{:d}", "")):
                rec.figure(f"intel_{k}_{fk}", v, f"Intel, {_name(*c)}: {lab}", unit=unit, fmt=fmt)
            rec.figure(f"intel_{k}_rate", s["cpu_rate"], f"Intel, {_name(*c)}: scans per second (process time)",
                       unit="1/s", fmt="{:.0f}", kind="timing")
            if s["graph"]:
                rec.figure(f"intel_{k}_loops", s["graph"]["loops"], f"Intel, {_name(*c)}: loop edges", fmt="{:d}")
                rec.figure(f"intel_{k}_icp", s["graph"]["sequential_matched"],
                           f"Intel, {_name(*c)}: steps re-measured by ICP", fmt="{:d}")
                rec.figure(f"intel_{k}_icp_replaced", s["graph"]["sequential_replaced"],
                           f"Intel, {_name(*c)}: ICP steps differing beyond chi2_3(0.999)", fmt="{:d}")
        rec.table("intel", header, rows)
        sensitivity(folder, rec)
    else:
        print(f"(Intel log not found in {folder}: skipped)\n")
    print("\n### Acceptance (synthetic: the worst of the seeds)\n")
    print("| configuration | synthetic ATE <= 0.05 m | map rho err <= 0.03 m | map theta err <= 0.5 deg | "
          "Intel relation translation <= 0.10 m | Intel relation rotation <= 1.5 deg | Intel ATE <= 0.5 m | "
          "Intel >= 50 scans/s |")
    print("|---|---|---|---|---|---|---|---|")
    met, acc_rows = {}, []
    for c in CONFIGS:
        f, rf, b = c
        rs = [r[b] for (seed, g, q), r in syn.items() if g == f and q == rf]
        vals = {"syn_ate": max(r["ate"] for r in rs), "syn_rho": max(r["rho"] for r in rs),
                "syn_theta": max(r["theta"] for r in rs)}
        if c in res:
            s = res[c]
            vals.update(intel_rel_t=s["relations"]["trans_mean"], intel_rel_r=s["relations"]["rot_mean_deg"],
                        intel_ate=s["ate"]["rmse"], intel_rate=s["cpu_rate"])
        row = [cell(t, v) for t, v in vals.items()]
        for t, v in vals.items():
            name, target, unit = TARGETS[t]
            rec.figure(f"{_key(*c)}_{t}", v, f"{_name(*c)}: {name}" + (" (synthetic: worst seed)" if t.startswith("syn")
                                                                      else ""),
                       unit=unit, fmt="{:.3g}", target=target, op=">=" if t == "intel_rate" else "<=",
                       kind="timing" if t == "intel_rate" else "exact")
        acc_rows.append([_name(*c), *row])
        print(_row(acc_rows[-1]))
        met[c] = (sum(" met" in x for x in row), len(row))
    rec.table("acceptance", ["configuration", "synthetic ATE <= 0.05 m", "map rho err <= 0.03 m",
                             "map theta err <= 0.5 deg", "Intel relation translation <= 0.10 m",
                             "Intel relation rotation <= 1.5 deg", "Intel ATE <= 0.5 m", "Intel >= 50 scans/s"][
                  :1 + len(acc_rows[0]) - 1], acc_rows)
    print("\n### Both fusion modes: the configuration of each that meets the most targets\n")
    print("| fusion | configuration | targets met |")
    print("|---|---|---|")
    best_rows = []
    for f in ("ci", "ekf"):
        c = max((c for c in CONFIGS if c[0] == f), key=lambda c: met[c][0])
        best_rows.append([f, _name(*c), f"{met[c][0]} of {met[c][1]}{' (all met)' if met[c][0] == met[c][1] else ''}"])
        print(_row(best_rows[-1]))
        rec.figure(f"best_{f}", _name(*c), f"{f}: the configuration that meets the most targets")
        rec.figure(f"best_{f}_met", met[c][0], f"{f}: targets its best configuration meets", fmt="{:d}")
        rec.figure(f"best_{f}_of", met[c][1], f"{f}: targets counted", fmt="{:d}")
    rec.table("best", ["fusion", "configuration", "targets met"], best_rows)
    rec.write()


if __name__ == "__main__":
    main()
