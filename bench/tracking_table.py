"""The README's tracking table from ``fidtrack track`` output folders, with each target computed.

    fidtrack track --scenario standard --measurements render --out t_standard      (and the other runs)
    PYTHONPATH=. python bench/tracking_table.py t_standard t_drop t_steps t_closed t_syn_standard t_syn_steps \
        --clean t_standard

Per run and filter: v1 / w1 RMSE, filtered / raw RMSE of e12, alpha12 and theta12, the mean NEES of the
relative state (3 dof; successive steps are correlated, so no band), w1 recovery after each step; then the targets
(rendered runs) as met / not met with the measured value. ``--clean`` names the clean run the dropout run is
compared with.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

TARGETS = {"v1": 0.03, "w1": 0.05, "ratio": 0.6, "recovery_s": 1.5}


def load(d):
    return json.loads((Path(d) / "summary.json").read_text())


HEADER = ["run", "filter", "v1 / w1 RMSE", "filtered / raw e12, alpha12, theta12", "the same on frames taken",
          "state NEES (3 dof)", "w1 recovery (s)", "gated / relocks"]


def tables(runs, clean_run=None, out=print):
    """The per-run table's rows (strings, :data:`HEADER`) printed through ``out``, and the targets:
    ``(rows, [(run, target, value, met)])``."""
    rows = []
    out("| " + " | ".join(HEADER) + " |\n|" + "---|" * len(HEADER))
    verdicts = []
    clean = load(clean_run) if clean_run else None
    a = argparse.Namespace(clean=clean_run)
    for d in runs:
        s = load(d)
        name = f"{s['scenario']}{', closed loop' if s['closed_loop'] else ''} ({Path(d).name})"
        for f, v in s["filters"].items():
            r, q = v["rmse"], v["rmse_over_raw"]
            rec = ", ".join("-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.2f}"
                            for x in v["recovery_s_w1"]) or "-"
            qt = v.get("rmse_over_raw_taken", {})
            row = [name, f, f"{r['v1']:.4f} / {r['w1']:.4f}",
                   f"{q.get('e', float('nan')):.2f}, {q.get('alpha', float('nan')):.2f}, "
                   f"{q.get('theta', float('nan')):.2f}", f"{qt.get('e', float('nan')):.2f}, "
                   f"{qt.get('alpha', float('nan')):.2f}, {qt.get('theta', float('nan')):.2f}", f"{v['nees_mean']:.2f}",
                   rec, f"{v['gated']} / {v['relocks']}"]
            rows.append(row)
            out("| " + " | ".join(row) + " |")
        if "render" not in Path(d).name and "syn" in Path(d).name:
            continue
        dk = s["filters"].get("dukf")
        ek = s["filters"].get("ekf")
        if dk is None:
            continue
        checks = [("DUKF v1 RMSE <= 0.03 m/s", dk["rmse"]["v1"], dk["rmse"]["v1"] <= TARGETS["v1"]),
                  ("DUKF w1 RMSE <= 0.05 rad/s", dk["rmse"]["w1"], dk["rmse"]["w1"] <= TARGETS["w1"])]
        if ek is not None:
            checks.append(("DUKF w1 no worse than the EKF's", dk["rmse"]["w1"] / ek["rmse"]["w1"],
                           dk["rmse"]["w1"] <= ek["rmse"]["w1"]))
        if s["outliers_sent"] == 0:
            for k in ("e", "alpha", "theta"):
                if k in dk["rmse_over_raw"]:
                    val = dk["rmse_over_raw"][k]
                    lim = 1.0 if k == "theta" else TARGETS["ratio"]
                    checks.append((f"DUKF filtered / raw {k} <= {lim}", val, val <= lim))
        for x in dk["recovery_s_w1"]:
            checks.append(("w1 recovery after a step <= 1.5 s", x, x is not None and x <= TARGETS["recovery_s"]))
        if clean is not None and s["outliers_sent"] and d != a.clean:
            worst = max(dk["rmse"][k] / clean["filters"]["dukf"]["rmse"][k] for k in ("e", "alpha", "v1", "w1"))
            checks.append(("dropouts and outliers within 1.5x the clean RMSE", worst, worst <= 1.5))
        if "formation" in s:
            fm = s["formation"]
            checks.append(("closed loop separation RMSE <= 0.1 m", fm["separation_rmse_m"], fm["separation_rmse_m"] <= 0.1))
            checks.append(("closed loop bearing RMSE <= 5 deg", fm["bearing_rmse_deg"], fm["bearing_rmse_deg"] <= 5))
        verdicts += [(name, *c) for c in checks]
    return rows, verdicts


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--clean", default=None, help="the clean run the dropout / outlier run is compared with")
    a = ap.parse_args()
    _, verdicts = tables(a.runs, a.clean)
    print("\n| run | target | measured | verdict |\n|---|---|---|---|")
    for name, what, val, ok in verdicts:
        vs = "-" if val is None else f"{val:.4g}"
        print(f"| {name} | {what} | {vs} | {'met' if ok else '**not met**'} |")


if __name__ == "__main__":
    main()
