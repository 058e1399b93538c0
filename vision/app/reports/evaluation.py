"""Writing an evaluation (``fidtrack eval``): per-frame rows, the per-bin table, the summary and a plot."""

from __future__ import annotations

import csv
import json
from pathlib import Path

#: which single-face candidate choice each solver makes (vision/pose/robot.py)
CHOICE = {"lowe": "fidtrack", "pra": "fidtrack", "wls": "fidtrack", "ci": "fidtrack", "sqpnp": "own",
          "ippe": "own", "ippe_square": "own", "iterative": "own"}


def write_eval(out: Path, rows, summary: dict, table: list, solvers, corner_errs=()) -> None:
    """``frames.csv``, ``corners.csv``, ``table.csv``, ``table.md``, ``summary.json`` and
    ``errors_vs_distance.png``."""
    count, side_count, sigma = summary["frames"], summary["side_frames"], summary["corner_sigma_axis_px"]
    with (out / "corners.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["image", "marker_id", "view_angle_deg", "visible", "span_px", "rms_axis_px"])
        for c in corner_errs:
            w.writerow([c["image"], c["marker_id"], c["view_angle_deg"], c["visible"], c["span_px"],
                        round(c["rms_axis_px"], 5)])
    keys = sorted({k for r in rows for k in r})
    with (out / "frames.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    with (out / "table.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(table[0]))
        w.writeheader()
        w.writerows(table)
    md = ["# fidtrack eval: render-and-detect over the envelope", "",
          f"{count} frames; corner error per axis (RMS against the camera model, every decoded face, grazing "
          f"ones included) {sigma:.3f} px: the CRLB uses this sigma.", "",
          "| solver | detection | e12 err median (% of e12) | p95 | alpha12 err median (deg) | p95 | "
          "theta12 err median (deg) | p95 | rot err median (deg) | trans err median (mm) | ms / solve | "
          "RMSE / sqrt(CRLB) (rx, ry, rz, tx, ty, tz) |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s, v in summary["solvers"].items():
        md.append(f"| {s} | {v['detection_rate']:.3f} | {100 * v['e12_rel_err_median']:.3f} | "
                  f"{100 * v['e12_rel_err_p95']:.3f} | {v['alpha12_err_deg_median']:.4f} | "
                  f"{v['alpha12_err_deg_p95']:.4f} | {v['theta12_err_deg_median']:.3f} | "
                  f"{v['theta12_err_deg_p95']:.3f} | {v['rot_err_deg_median']:.3f} | "
                  f"{1000 * v['trans_err_m_median']:.2f} | {v['ms_per_solve_median']:.3f} | "
                  f"{', '.join(f'{x:.2f}' for x in v['rmse_over_sqrt_crlb'])} |")
    md += ["", "## Covariance consistency: NEES of the planar measurement (e12, alpha12, theta12) against the truth",
           "", "Mean NEES over the envelope's solved frames and its chi-square 95 % band (3 dof).", "",
           "| solver | frames | mean NEES (all) | band | inside | multi-face frames | mean | band | inside | "
           "single-face frames | mean | no covariance | failed solves | fallbacks |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s, v in summary["solvers"].items():
        a, m, sf = v["nees_planar"]["all"], v["nees_planar"]["multi_face"], v["nees_planar"]["single_face"]
        md.append(f"| {s} | {a['n']} | {a['mean']:.2f} | {a['band95'][0]:.2f}-{a['band95'][1]:.2f} | "
                  f"{'yes' if a['inside'] else 'no'} | {m['n']} | {m['mean']:.2f} | "
                  f"{m['band95'][0]:.2f}-{m['band95'][1]:.2f} | {'yes' if m['inside'] else 'no'} | {sf['n']} | "
                  f"{sf['mean']:.2f} | {a['no_covariance']} | {v['failed_solves']} | {v['fallbacks']} |")
    md += ["", "Measured errors against what each solver's own covariance predicts (median and p95 of |N(0, sd^2)| "
           "pooled over the frames):", "",
           "| solver | e12 err median / p95 (% of e12) | predicted | at the CRLB | theta12 err median / p95 (deg) | "
           "predicted | at the CRLB |", "|---|---|---|---|---|---|---|"]
    for s, v in summary["solvers"].items():
        pe, pt = v["e12_rel_err_predicted"], v["theta12_err_deg_predicted"]
        be, bt = v["e12_rel_err_crlb"], v["theta12_err_deg_crlb"]
        md.append(f"| {s} | {100 * v['e12_rel_err_median']:.3f} / {100 * v['e12_rel_err_p95']:.3f} | "
                  f"{100 * pe[0]:.3f} / {100 * pe[1]:.3f} | {100 * be[0]:.3f} / {100 * be[1]:.3f} | "
                  f"{v['theta12_err_deg_median']:.3f} / {v['theta12_err_deg_p95']:.3f} | {pt[0]:.3f} / {pt[1]:.3f} | "
                  f"{bt[0]:.3f} / {bt[1]:.3f} |")
    md += ["", "\"At the CRLB\": the same statistics for an unbiased estimator at the Cramer-Rao bound of each frame "
           "(the true pose, the decoded faces, the corner-noise model's covariance: docs/methods.md, \"Corner noise "
           "per face\")."]
    if summary.get("targets"):
        md += ["", "## Targets (computed)", "", "| solver | target | measured | at the CRLB | |",
               "|---|---|---|---|---|"]
        for t in summary["targets"]:
            pct = "%" in t["target"]
            fmt = (lambda x: f"{100 * x:.3f} %") if pct else (lambda x: f"{x:.3f}")
            verdict = "met" if t["met"] else ("not met: below the CRLB" if t["below_crlb"] else "not met")
            md.append(f"| {t['solver']} | {t['target']} | {fmt(t['measured'])} | "
                      f"{fmt(t['crlb']) if t['crlb'] is not None else '-'} | {verdict} |")
    md += ["", "The `side` sweep (mostly one face; the envelope NEES above is over multi-face frames):", "",
           "| solver | frames | mean NEES | median | band |", "|---|---|---|---|---|"]
    for s, v in summary["solvers"].items():
        sd = v["nees_planar"]["side_sweep"]
        if sd["n"]:
            md.append(f"| {s} | {sd['n']} | {sd['mean']:.2f} | {sd['median']:.2f} | "
                      f"{sd['band95'][0]:.2f}-{sd['band95'][1]:.2f} |")
    for s, v in summary["solvers"].items():
        for k, n in list(v["failure_reasons"].items()) + list(v["fallback_reasons"].items()):
            md.append(f"- {s}: {n} x {k}")
    cs = summary.get("corners", {})
    if cs.get("bins"):
        md += ["", "## Corner error by view angle (every decoded face; `corners.csv` per face)", "",
               f"{cs['faces']} faces, {cs['grazing_faces']} of them beyond the truth's visibility (view angle > 65 "
               f"deg, or partly occluded); per-axis RMS {cs['rms_axis_px']:.3f} px (visible "
               f"{cs['rms_axis_px_visible']:.3f}, the others {cs['rms_axis_px_grazing']:.3f}).", "",
               "| view angle (deg) | faces | per-axis RMS (px) | p95 abs (px) |", "|---|---|---|---|"]
        md += [f"| {b['view_angle_deg']} | {b['faces']} | {b['rms_axis_px']:.3f} | {b['p95_abs_px']:.3f} |"
               for b in cs["bins"]]
    md += ["", "## Frames where only one face is seen", "",
           f"The `side` sweep ({side_count} frames: the leader seen from its front quarter) and the envelope's own "
           "single-face frames; the planar ambiguity is resolved as docs/methods.md, \"Single-face candidates\", "
           "says, by lowe, pra, wls and ci (\"fidtrack\" below); the OpenCV baselines each make their own "
           "choice among their own solutions (lowest reprojection RMS), with their own RMS and covariance.", "",
           "| solver | choice | sweep | single-face frames | theta12 err <= 10 deg | median (deg) | p95 (deg) | "
           "ambiguous |", "|---|---|---|---|---|---|---|---|"]
    for s, v in summary["solvers"].items():
        for sw, sf in v["single_face"].items():
            if sf["frames"]:
                md.append(f"| {s} | {CHOICE.get(s, 'own')} | {sw} | {sf['frames']} | {sf['theta_within_10deg']:.4f} | "
                          f"{sf['theta12_err_deg_median']:.3f} | {sf['theta12_err_deg_p95']:.3f} | {sf['ambiguous']} |")
    md += ["", "## Per bin (envelope)", ""]
    if summary.get("empty_bins"):
        md += [f"**{empty_bins_text(summary)}**", ""]
    md += ["| " + " | ".join(table[0]) + " |", "|" + "---|" * len(table[0])]
    md += ["| " + " | ".join(str(v) for v in row.values()) + " |" for row in table]
    (out / "table.md").write_text("\n".join(md) + "\n")
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    plot_errors(out, rows, solvers)


def empty_bins_text(summary: dict) -> str:
    """The warning for distance x heading bins the envelope left without a frame ('' when none is empty)."""
    empty = summary.get("empty_bins", [])
    if not empty:
        return ""
    per_head: dict = {}
    for b in empty:
        per_head[b["heading_deg"]] = per_head.get(b["heading_deg"], 0) + 1
    n_dist = summary["bins"] // summary.get("heading_bins", 6)
    whole = sorted((h for h, n in per_head.items() if n == n_dist), key=lambda h: float(h.split("..")[0]))
    return (f"{len(empty)} of the {summary['bins']} distance x heading bins have no frame "
            f"(envelope frame i falls in distance bin i % 6 and heading bin (i // 6) % 6: --count {summary['bins']} "
            f"or more fills every bin)" + (f"; no frame at all at headings {', '.join(whole)} deg" if whole else ""))


def plot_errors(out: Path, rows, solvers) -> None:
    """``errors_vs_distance.png``: each solver's e12, alpha12 and theta12 errors against the distance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for s in solvers:
        ok = [r for r in rows if r["solver"] == s and "e12_err" in r]
        d = [r["distance"] for r in ok]
        axes[0].semilogy(d, [abs(r["e12_err"]) / r["e12_true"] * 100 + 1e-6 for r in ok], ".", label=s, alpha=0.6)
        axes[1].semilogy(d, [abs(r["alpha12_err_deg"]) + 1e-6 for r in ok], ".", alpha=0.6)
        axes[2].semilogy(d, [abs(r["theta12_err_deg"]) + 1e-6 for r in ok], ".", alpha=0.6)
    for ax, lab in zip(axes, ("|e12 error| (% of e12)", "|alpha12 error| (deg)", "|theta12 error| (deg)")):
        ax.set_xlabel("camera to leader (m)")
        ax.set_ylabel(lab)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(out / "errors_vs_distance.png", dpi=110)
    plt.close(fig)
