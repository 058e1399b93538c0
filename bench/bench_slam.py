"""fidtrack slam on the Intel Research Lab log (as recorded and with its odometry degraded), on varied
synthetic floor plans at several odometry degradations, and on a synthetic stand-in for the project's
second building; prints the tables of docs/slam.md and "met" / "not met" against issue 29's targets.

    python bench/bench_slam.py [--intel DIR] [--no-intel] [--length 200] [--seeds 3] [--plans office,...]
    # ~15 min on the shared 2-core machine

Intel: ATE RMSE after SE(2) alignment against intel-corrected.tum, relation error (Kuemmerle et al.) over
the relations whose both times are scans of the log, the mean NEES of the consecutive relative poses against
the reference, the rate on one core (process time, the whole run: front end, closures, graph, map). The
degraded runs add a heading error N(0, s^2) per scan step and a scale error to the odometry increments
(seeded). Synthetic: ATE against the truth, the closures checked against the truth (wrong ones counted), the
NEES of the consecutive relative poses, per floor plan and degradation, the worst of the seeds.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from bench_slam_lines import line_nees  # the extracted lines' NEES, shared with the lines bench

#: issue 29's acceptance targets
TARGETS = {
    "intel_rel_t": ("Intel relation error, translation mean", 0.030, "m"),
    "intel_rel_r": ("Intel relation error, rotation mean", 0.8, "deg"),
    "intel_ate": ("Intel ATE RMSE", 0.15, "m"),
    "intel_rate": ("Intel scans per second (one core)", 100.0, "1/s"),
    "intel_noisy": ("Intel relation error with 3 deg/step extra heading noise", 0.05, "m"),
    "syn_ate": ("synthetic ATE RMSE, every plan and level, worst seed", 0.05, "m"),
    "syn_wrong": ("wrong closures accepted on the synthetic worlds", 0, ""),
}

#: the synthetic degradation levels: (name, heading sd per step (deg), slip probability, slip fraction max)
LEVELS = (("1 deg", 1.0, 0.0, 0.0), ("3 deg", 3.0, 0.0, 0.0), ("5 deg", 5.0, 0.0, 0.0),
          ("5 deg + slip", 5.0, 0.1, 0.3))


def _scans(run):
    from fidtrack.vision.io.scans import Scan

    return [Scan(r, run.laser.angles, float(t), o, run.laser.max_range) for r, o, t in
            zip(run.ranges, run.odom, run.times)]


def run_mapper_timed(scans, **kw):
    """(mapper, poses, relative covariances, process seconds) of the scan front end over ``scans``."""
    from fidtrack.vision.slam.mapper import MapperParams, run_mapper

    t0 = time.process_time()
    m, (x, _, rel) = run_mapper(scans, MapperParams(**kw))
    return m, x, rel, time.process_time() - t0


def nees(x, ref, rel):
    from fidtrack.vision.slam import se2

    e = [se2.between(se2.between(ref[k - 1], ref[k]), se2.between(x[k - 1], x[k])) for k in range(1, len(x))]
    return float(np.mean([d @ np.linalg.solve(C, d) for d, C in zip(e, rel)]))


def synthetic(plan, level, seed, length, step=0.5, turn_deg=15.0, drift=None):
    """One synthetic run: a dict of ATE, odometry ATE, wrong closures, closures, NEES, rate."""
    from fidtrack.render.laser import OdometryNoise, simulate_floor
    from fidtrack.vision.app.slam_run import wrong_closures
    from fidtrack.vision.slam.metrics import ate_rmse

    _, hd, sp, sm = level
    noise = OdometryNoise(sigma_yaw=math.radians(hd), slip_prob=sp, slip_max=sm)
    if drift is not None:
        noise.drift_per_m = drift
    run = simulate_floor(plan, length, seed, noise=noise, step=step, turn_step=math.radians(turn_deg))
    m, x, rel, dt = run_mapper_timed(_scans(run))
    return {"ate": ate_rmse(x, run.truth), "odo": ate_rmse(run.odom, run.truth),
            "wrong": wrong_closures(m.closures, run.truth)["n"], "acc": m.counts["loop_accepted"],
            "cand": m.counts["loop_candidates"], "nees": nees(x, run.truth, rel), "rate": len(x) / dt,
            "n": len(x), "odo_steps": m.counts["odometry_steps"],
            "heading_med": float(np.degrees(np.median(np.abs(_heading_errors(run)))))}


def _heading_errors(run):
    from fidtrack.vision.slam import se2

    a = se2.between(run.odom[:-1], run.odom[1:])
    b = se2.between(run.truth[:-1], run.truth[1:])
    return np.angle(np.exp(1j * (a[:, 2] - b[:, 2])))


def degrade(scans, heading_deg, scale, seed=0):
    """The scans with their odometry re-integrated from increments with a heading error N(0, heading^2) per
    step and the translation scaled by ``scale``."""
    from dataclasses import replace

    from fidtrack.vision.slam import se2

    rng = np.random.default_rng(seed)
    odo = np.array([s.odom for s in scans])
    u = se2.between(odo[:-1], odo[1:])
    u[:, :2] *= scale
    u[:, 2] += rng.normal(0, math.radians(heading_deg), len(u)) if heading_deg > 0 else 0.0
    out = [odo[0]]
    for d in u:
        out.append(se2.compose(out[-1], d))
    return [replace(s, odom=np.asarray(o)) for s, o in zip(scans, out)]


def intel_rows(folder):
    """The Intel rows: (name, ATE, relation dict, NEES, rate, closures, odometry ATE, odometry relation)."""
    from fidtrack.vision.app.slam_run import relation_summary
    from fidtrack.vision.io.laser import read_log
    from fidtrack.vision.io.relations import read_relations
    from fidtrack.vision.io.tum import read_tum
    from fidtrack.vision.slam.metrics import ate_rmse, match_times

    L = read_log(folder / "intel.log")
    ref = read_tum(folder / "intel-corrected.tum")
    rel = read_relations(folder / "intel.relations")
    times = np.array([s.time for s in L.scans])
    idx = match_times(ref[:, 0], times, tol=1e-4)
    R = ref[idx, 1:4]
    rows = []
    variants = [("as recorded, gtsam", {}, 0.0, 1.0), ("as recorded, gauss-newton", {"optimizer": "gauss-newton"}, 0.0, 1.0)]
    variants += [(f"+{h:g} deg/step heading noise", {}, h, 1.0) for h in (1.0, 3.0, 5.0)]
    variants += [("scale error +5 %", {}, 0.0, 1.05), ("+3 deg/step and scale +5 %", {}, 3.0, 1.05)]
    for name, kw, h, sc in variants:
        scans = L.scans if (h == 0 and sc == 1.0) else degrade(L.scans, h, sc)
        odo = np.array([s.odom for s in scans])
        m, x, relc, dt = run_mapper_timed(scans, **kw)
        r = relation_summary(times, x, rel)
        ro = relation_summary(times, odo, rel)
        rows.append((name, ate_rmse(x, R), r, nees(x, R, relc), len(x) / dt,
                     (m.counts["loop_accepted"], m.counts["loop_candidates"]), ate_rmse(odo, R), ro))
        print(f"  intel {name}: ATE {rows[-1][1]:.3f} m, relation {r['trans_mean']:.4f} m", flush=True)
    return rows


#: the figure key of each Intel variant (``intel_rows`` order)
INTEL_KEYS = ("gtsam", "gn", "h1", "h3", "h5", "scale5", "h3_scale5")
#: a key per synthetic level (``LEVELS`` order)
LEVEL_KEYS = ("1deg", "3deg", "5deg", "5deg_slip")


def _row(cells):
    return "| " + " | ".join(str(c) for c in cells) + " |"


def verdict(key, value):
    name, target, unit = TARGETS[key]
    ok = value <= target if key != "intel_rate" else value >= target
    return f"{value:.3g} {unit} {'met' if ok else 'NOT MET'}".replace("  ", " ")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--intel", default=str(Path(__file__).resolve().parents[2] / "shared" / "data" / "real" /
                                          "intel-lab"), help="folder of intel.log, intel-corrected.tum, intel.relations")
    ap.add_argument("--no-intel", action="store_true")
    ap.add_argument("--length", type=float, default=200.0, help="metres driven per synthetic run")
    ap.add_argument("--seeds", type=int, default=3, help="synthetic runs with seeds 0 .. n-1")
    ap.add_argument("--plans", default="office,corridors,hall,building")
    a = ap.parse_args(argv)
    import os
    import sys

    from record import SKIP, Results  # here, not at the top: the tests load this script's helpers

    if not a.no_intel and not (Path(a.intel) / "intel.log").is_file():
        print(f"the Intel log is not in {a.intel} (../shared/data/real/intel-lab): nothing measured; "
              "--no-intel runs the synthetic worlds alone")
        sys.exit(SKIP)
    rec = Results(__file__)

    print(f"load: {os.getloadavg()[0]:.1f} (1-min average) on {os.cpu_count()} cores")
    res = {}
    plans = a.plans.split(",")
    print("### Synthetic floor plans (ATE RMSE against the truth, the worst of the seeds; odometry beside)\n")
    print("| plan | " + " | ".join(lv[0] for lv in LEVELS) + " | wrong closures | closures accepted | "
          "relative-pose NEES (median run) | scans/s |")
    print("|---" * (len(LEVELS) + 5) + "|")
    header = ["plan", *(lv[0] for lv in LEVELS), "wrong closures", "closures accepted",
              "relative-pose NEES (median run)", "scans/s"]
    worst, wrong_all, syn_rows = 0.0, 0, []
    for plan in plans:
        cells, wrong, acc, cand, nes, rates, odo = [], 0, 0, 0, [], [], []
        for lv, lk in zip(LEVELS, LEVEL_KEYS):
            runs = [synthetic(plan, lv, s, a.length) for s in range(a.seeds)]
            w = max(r["ate"] for r in runs)
            worst = max(worst, w)
            cells.append(f"{w:.4f} m (odometry {max(r['odo'] for r in runs):.1f} m)")
            rec.figure(f"{plan}_{lk}_ate", w, f"{plan}, {lv[0]}: SLAM ATE RMSE, worst seed", unit="m", fmt="{:.4f}")
            rec.figure(f"{plan}_{lk}_odo", max(r["odo"] for r in runs), f"{plan}, {lv[0]}: odometry ATE, worst seed",
                       unit="m", fmt="{:.1f}")
            wrong += sum(r["wrong"] for r in runs)
            acc += sum(r["acc"] for r in runs)
            cand += sum(r["cand"] for r in runs)
            nes += [r["nees"] for r in runs]
            rates += [r["rate"] for r in runs]
        wrong_all += wrong
        row = [plan, *cells, wrong, f"{acc} of {cand}", f"{np.median(nes):.2f}", f"{np.median(rates):.0f}"]
        syn_rows.append(row)
        print(_row(row), flush=True)
        ates = [rec.figures[f"{plan}_{lk}_ate"]["value"] for lk in LEVEL_KEYS]
        rec.figure(f"{plan}_ate_min", min(ates), f"{plan}: the least of the levels' worst-seed ATE", unit="m",
                   fmt="{:.3f}")
        rec.figure(f"{plan}_ate_max", max(ates), f"{plan}: the largest of the levels' worst-seed ATE", unit="m",
                   fmt="{:.3f}")
        rec.figure(f"{plan}_wrong", wrong, f"{plan}: wrong closures accepted, all levels and seeds", fmt="{:d}")
        rec.figure(f"{plan}_acc", acc, f"{plan}: closures accepted", fmt="{:d}")
        rec.figure(f"{plan}_cand", cand, f"{plan}: closure candidates", fmt="{:d}")
        rec.figure(f"{plan}_nees", float(np.median(nes)), f"{plan}: relative-pose NEES, median run", fmt="{:.2f}")
        rec.figure(f"{plan}_rate", float(np.median(rates)), f"{plan}: scans per second, median run (process time)",
                   unit="1/s", fmt="{:.0f}", kind="timing")
    rec.table("synthetic", header, syn_rows)
    res["syn_ate"], res["syn_wrong"] = worst, wrong_all
    print()
    # the stand-in for the second building: 361 beams over 180 deg, ~0.94 m per scan, heading sd 5.2 deg per step
    runs = [synthetic("building", ("sick", 5.2, 0.0, 0.0), s, 380.0, step=0.94, turn_deg=25.0, drift=0.0)
            for s in range(a.seeds)]
    print("### Stand-in for the second building (synthetic `building`, 361 beams over 180 deg, 380 m, one scan "
          "per 0.94 m or 25 deg, heading error sd 5.2 deg per step, no drift: a median 3.5 deg)\n")
    print("| seed | scans | median heading error per step | odometry ATE | SLAM ATE | closures accepted | wrong |")
    print("|---|---|---|---|---|---|---|")
    stand_rows = []
    for s, r in enumerate(runs):
        stand_rows.append([s, r["n"], f"{r['heading_med']:.2f} deg", f"{r['odo']:.2f} m", f"{r['ate']:.3f} m",
                           f"{r['acc']} of {r['cand']}", r["wrong"]])
        print(_row(stand_rows[-1]))
    rec.table("standin", ["seed", "scans", "median heading error per step", "odometry ATE", "SLAM ATE",
                          "closures accepted", "wrong"], stand_rows)
    for k, f, lab, fmt, unit in (("ate", min, "least SLAM ATE", "{:.3f}", "m"), ("ate", max, "largest SLAM ATE", "{:.3f}", "m"),
                                 ("odo", min, "least odometry ATE", "{:.1f}", "m"),
                                 ("odo", max, "largest odometry ATE", "{:.1f}", "m"),
                                 ("heading_med", min, "least median heading error per step", "{:.1f}", "deg"),
                                 ("heading_med", max, "largest median heading error per step", "{:.1f}", "deg")):
        rec.figure(f"standin_{k}_{f.__name__}", f(r[k] for r in runs), f"second-building stand-in: {lab} of the seeds",
                   unit=unit, fmt=fmt)
    rec.figure("standin_wrong", sum(r["wrong"] for r in runs), "second-building stand-in: wrong closures, all seeds",
               fmt="{:d}")
    print()
    line = line_nees(__import__("fidtrack.render.laser", fromlist=["x"]).simulate_office(a.length, 0),
                     __import__("fidtrack.vision.slam.lines", fromlist=["x"]).LineParams())
    print(f"Extracted-line NEES against the true walls (office seed 0, 2 dof, {line[2]} lines): mean {line[0]:.2f}, "
          f"median {line[1]:.2f}; 99 % band of the mean {line[3][0]:.2f} - {line[3][1]:.2f}: "
          f"{'in band' if line[3][0] <= line[0] <= line[3][1] else 'OUT OF BAND'}\n")
    rec.figure("line_n", line[2], "extracted lines compared with the true walls (office seed 0)", fmt="{:d}")
    rec.figure("line_nees_mean", line[0], "extracted-line NEES against the true walls, mean (2 dof)", fmt="{:.2f}")
    rec.figure("line_nees_median", line[1], "extracted-line NEES, median", fmt="{:.2f}")
    rec.figure("line_band_lo", line[3][0], "99 % band of the mean NEES, lower end", fmt="{:.2f}")
    rec.figure("line_band_hi", line[3][1], "99 % band of the mean NEES, upper end", fmt="{:.2f}")
    rec.figure("line_in_band", "in band" if line[3][0] <= line[0] <= line[3][1] else "OUT OF BAND",
               "the mean extracted-line NEES against its 99 % band")
    if not a.no_intel:
        rows = intel_rows(Path(a.intel))
        print("### Intel Research Lab (910 scans, 90 relations), as recorded and with its odometry degraded\n")
        print("| odometry | SLAM ATE | SLAM relation error (mean +- sd) | rotation | revisits | odometry ATE | "
              "odometry relation error | relative-pose NEES | closures accepted | scans/s |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        intel_table = []
        for key, (name, ate, r, ne, rate, (acc, cand), oate, ro) in zip(INTEL_KEYS, rows):
            intel_table.append([name, f"{ate:.3f} m", f"{r['trans_mean']:.4f} +- {r['trans_sd']:.4f} m",
                                f"{r['rot_mean_deg']:.3f} deg", f"{r['revisit']['trans_mean']:.3f} m", f"{oate:.2f} m",
                                f"{ro['trans_mean']:.3f} m", f"{ne:.1f}", f"{acc} of {cand}", f"{rate:.0f}"])
            print(_row(intel_table[-1]))
            for k, v, lab, fmt, unit in (("ate", ate, "SLAM ATE", "{:.3f}", "m"),
                                         ("rel_t", r["trans_mean"], "relation error, translation mean", "{:.4f}", "m"),
                                         ("rel_sd", r["trans_sd"], "relation error, translation sd", "{:.4f}", "m"),
                                         ("rel_r", r["rot_mean_deg"], "relation error, rotation mean", "{:.3f}", "deg"),
                                         ("revisit", r["revisit"]["trans_mean"], "relation error on the revisits",
                                          "{:.3f}", "m"),
                                         ("odo_ate", oate, "odometry ATE", "{:.2f}", "m"),
                                         ("odo_rel", ro["trans_mean"], "odometry relation error", "{:.3f}", "m"),
                                         ("nees", ne, "relative-pose NEES against the reference", "{:.1f}", ""),
                                         ("acc", acc, "closures accepted", "{:d}", ""),
                                         ("cand", cand, "closure candidates", "{:d}", "")):
                rec.figure(f"intel_{key}_{k}", v, f"Intel, {name}: {lab}", unit=unit, fmt=fmt)
            rec.figure(f"intel_{key}_rate", rate, f"Intel, {name}: scans per second (process time)", unit="1/s",
                       fmt="{:.0f}", kind="timing")
        rec.table("intel", ["odometry", "SLAM ATE", "SLAM relation error (mean +- sd)", "rotation", "revisits",
                            "odometry ATE", "odometry relation error", "relative-pose NEES", "closures accepted",
                            "scans/s"], intel_table)
        base = rows[0]
        res.update(intel_rel_t=base[2]["trans_mean"], intel_rel_r=base[2]["rot_mean_deg"], intel_ate=base[1],
                   intel_rate=base[4], intel_noisy=rows[3][2]["trans_mean"])
        print()
    print("### Acceptance\n")
    print("| target | measured |")
    print("|---|---|")
    acc_rows = []
    for k in TARGETS:
        if k in res:
            line = (f"| {TARGETS[k][0]} <= {TARGETS[k][1]:g} {TARGETS[k][2]} | {verdict(k, res[k])} |"
                    .replace("<= 100 1/s", ">= 100 1/s"))
            print(line)
            acc_rows.append([c.strip() for c in line.strip("|").split(" | ")])
            name, target, unit = TARGETS[k]
            rec.figure(k, res[k], name, unit=unit, fmt="{:.3g}" if k != "syn_wrong" else "{:d}", target=target,
                       op=">=" if k == "intel_rate" else "<=", kind="timing" if k == "intel_rate" else "exact")
    rec.table("acceptance", ["target", "measured"], acc_rows)
    print(f"\nload at the end: {os.getloadavg()[0]:.1f}")
    rec.write()


if __name__ == "__main__":
    main()
