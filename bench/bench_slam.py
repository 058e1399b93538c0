"""Line-feature SLAM (fidtrack slam) on the Intel Research Lab log and on a synthetic office, both fusion
modes; prints the table of docs/slam.md and computes "met" / "not met" against the issue's targets.

    python bench/bench_slam.py [--intel DIR] [--no-intel] [--length 200] [--seeds 5]    # ~20 min on the shared 2-core machine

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
from record import Results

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
                    SlamParams(refine=refine), plots=False, backend=backend, graph_options=graph_options)
        cpu = time.process_time() - t0
    s["cpu_rate"] = s["scans"] / cpu
    return s


def intel_odometry_stats(folder):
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


def _icp(g):
    return f"{g['sequential_matched']} ({g['sequential_replaced']})" if g else ""


SENSITIVITY = [("no sequential ICP edges (the back-end before)", {"sequential": False}),
               ("ICP accepted at 30 % inliers", {"seq_inlier": 0.3}),
               ("ICP accepted at 50 % inliers", {"seq_inlier": 0.5}),
               ("ICP accepted at 60 % inliers (default: the loop closures' own test)", {}),
               ("ICP floor doubled (0.02 m, 0.01 rad)", {"seq_floor": (0.02, 0.01)})]


def sensitivity(folder):
    """The back-end's sequential ICP edges, varied (EKF, no refinement, graph) on the Intel log."""
    print("\nSensitivity of the back-end's sequential ICP edges (Intel, ekf, no refine, graph):\n")
    print("| back-end variant | ATE RMSE | relation error | rotation mean | revisits | ICP steps (replaced) |")
    print("|---|---|---|---|---|---|")
    for name, opt in SENSITIVITY:
        s = intel(folder, "ekf", False, "graph", opt)
        r = s["relations"]
        print(f"| {name} | {s['ate']['rmse']:.3f} m | {r['trans_mean']:.3f} m | {r['rot_mean_deg']:.2f} deg | "
              f"{r['revisit']['trans_mean']:.3f} m | {_icp(s['graph'])} |")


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
    for (seed, f, rf), r in syn.items():
        n, g = r["none"], r["graph"]
        print(f"| {seed} | {f} | {'on' if rf else 'off'} | {n['ate']:.4f} m | {n['rho']:.4f} m / {n['theta']:.3f} deg | "
              f"{n['per_m']:.2f} | {g['ate']:.4f} m | {g['rho']:.4f} m / {g['theta']:.3f} deg | {r['loops']} | "
              f"{r['pose_nees']:.1f} | {r['dr']} | {r['rate']:.0f} |")
    m, med, n, band = line_nees(r0["run"], r0["params"].lines)
    print(f"\nExtracted-line NEES against the true walls (seed 0, 2 dof, {n} lines): mean {m:.2f}, median {med:.2f}; "
          f"99 % band of the mean for a consistent covariance {band[0]:.2f} - {band[1]:.2f}: "
          f"{'in band' if band[0] <= m <= band[1] else 'OUT of band'}\n")
    folder = Path(a.intel)
    res = {}
    if not a.no_intel and (folder / "intel.log").is_file():
        res = {c: intel(folder, *c) for c in CONFIGS}
        o = res[CONFIGS[0]]
        print(f"### Intel Research Lab ({o['scans']} scans, {o['relations']['n']} relations: "
              f"{o['relations']['consecutive']['n']} consecutive, {o['relations']['revisit']['n']} revisits)\n")
        intel_odometry_stats(folder)
        print("| trajectory (fusion, refinement, back-end) | ATE RMSE | relation error (mean +- sd) | rotation mean | "
              "consecutive | revisits | map lines | lines / m | DR fallbacks | loops | ICP steps (replaced) | "
              "scans/s |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        ro = o["relations_odometry"]
        print(f"| raw odometry | {o['ate']['odometry_rmse']:.2f} m | {ro['trans_mean']:.3f} +- {ro['trans_sd']:.3f} m | "
              f"{ro['rot_mean_deg']:.2f} deg | {ro['consecutive']['trans_mean']:.3f} m | "
              f"{ro['revisit']['trans_mean']:.3f} m | | | | | | |")
        for c, s in res.items():
            r = s["relations"]
            print(f"| SLAM, {_name(*c)} | {s['ate']['rmse']:.3f} m | {r['trans_mean']:.3f} +- {r['trans_sd']:.3f} m | "
                  f"{r['rot_mean_deg']:.2f} deg | {r['consecutive']['trans_mean']:.3f} m | "
                  f"{r['revisit']['trans_mean']:.3f} m | {s['map_lines']} | {s['lines_per_metre']:.2f} | "
                  f"{s['counts']['dead_reckoning']} | {s['graph']['loops'] if s['graph'] else ''} | "
                  f"{_icp(s['graph'])} | {s['cpu_rate']:.0f} |")
        sensitivity(folder)
    else:
        print(f"(Intel log not found in {folder}: skipped)\n")
    if res:
        for c, s in res.items():
            k = "intel_" + "_".join(_name(*c).replace("no refine", "norefine").split(", "))
            rec.figure(f"{k}_ate", s["ate"]["rmse"], f"Intel, {_name(*c)}: ATE RMSE", unit="m", fmt="{:.3f}",
                       target=TARGETS["intel_ate"][1])
            rec.figure(f"{k}_rel_t", s["relations"]["trans_mean"], f"Intel, {_name(*c)}: relation error, translation",
                       unit="m", fmt="{:.3f}", target=TARGETS["intel_rel_t"][1])
            rec.figure(f"{k}_rel_r", s["relations"]["rot_mean_deg"], f"Intel, {_name(*c)}: relation error, rotation",
                       unit="deg", fmt="{:.2f}", target=TARGETS["intel_rel_r"][1])
            rec.figure(f"{k}_rate", s["cpu_rate"], f"Intel, {_name(*c)}: scans per second of process time",
                       unit="1/s", fmt="{:.0f}", target=TARGETS["intel_rate"][1], op=">=", kind="timing")
        rec.figure("intel_scans", o["scans"], "Intel log: scans", fmt="{:d}")
        rec.figure("intel_relations", o["relations"]["n"], "Intel log: relations", fmt="{:d}")
        rec.figure("odometry_ate", o["ate"]["odometry_rmse"], "Intel log: raw odometry ATE", unit="m", fmt="{:.2f}")
    rec.figure("line_nees", m, "extracted-line NEES against the true walls, seed 0 (2 dof)", fmt="{:.2f}")
    rec.figure("line_nees_in_band", "in band" if band[0] <= m <= band[1] else "OUT of band", "the NEES in its band")
    rec.figure("line_nees_lo", band[0], "its 99 % band, low", fmt="{:.2f}")
    rec.figure("line_nees_hi", band[1], "its 99 % band, high", fmt="{:.2f}")
    acc, best = [], []
    print("\n### Acceptance (synthetic: the worst of the seeds)\n")
    print("| configuration | synthetic ATE <= 0.05 m | map rho err <= 0.03 m | map theta err <= 0.5 deg | "
          "Intel relation translation <= 0.10 m | Intel relation rotation <= 1.5 deg | Intel ATE <= 0.5 m | "
          "Intel >= 50 scans/s |")
    print("|---|---|---|---|---|---|---|---|")
    met = {}
    for c in CONFIGS:
        f, rf, b = c
        rs = [r[b] for (seed, g, q), r in syn.items() if g == f and q == rf]
        row = [cell("syn_ate", max(r["ate"] for r in rs)), cell("syn_rho", max(r["rho"] for r in rs)),
               cell("syn_theta", max(r["theta"] for r in rs))]
        if c in res:
            s = res[c]
            row += [cell("intel_rel_t", s["relations"]["trans_mean"]), cell("intel_rel_r", s["relations"]["rot_mean_deg"]),
                    cell("intel_ate", s["ate"]["rmse"]), cell("intel_rate", s["cpu_rate"])]
        print(f"| {_name(*c)} | " + " | ".join(row) + " |")
        acc.append([_name(*c), *row])
        met[c] = (sum(" met" in x for x in row), len(row))
    print("\n### Both fusion modes: the configuration of each that meets the most targets\n")
    print("| fusion | configuration | targets met |")
    print("|---|---|---|")
    for f in ("ci", "ekf"):
        c = max((c for c in CONFIGS if c[0] == f), key=lambda c: met[c][0])
        print(f"| {f} | {_name(*c)} | {met[c][0]} of {met[c][1]}{' (all met)' if met[c][0] == met[c][1] else ''} |")
        best.append([f, _name(*c), f"{met[c][0]} of {met[c][1]}{' (all met)' if met[c][0] == met[c][1] else ''}"])
    rec.table("acceptance", ["configuration", "synthetic ATE <= 0.05 m", "map rho err <= 0.03 m",
                             "map theta err <= 0.5 deg", "Intel relation translation <= 0.10 m",
                             "Intel relation rotation <= 1.5 deg", "Intel ATE <= 0.5 m",
                             "Intel >= 50 scans/s"][:len(acc[0])], acc)
    rec.table("best", ["fusion", "configuration", "targets met"], best)
    rec.write()


if __name__ == "__main__":
    main()
