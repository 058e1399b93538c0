"""Writing PRA convergence curves (``fidtrack pra-curves``): ``trials.csv``, ``curves.csv``,
``summary.json`` and one plot per pixel-noise level."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from fidtrack.vision.app.reports.axes import finish_axes
from fidtrack.vision.pose.convergence import DIST_BINS, NOISE_PX, Curves


def write_curves(out_dir, c: Curves) -> dict:
    """Write ``c`` to ``out_dir`` (created); return its summary."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with (out / "trials.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(c.trials[0]))
        w.writeheader()
        w.writerows(c.trials)
    curve_rows = []
    for key, med in c.median.items():
        n = len(med["objective"])
        step = max(1, n // 400)  # keep the CSV a few hundred rows per case
        for i in list(range(0, min(n, 50))) + list(range(50, n, step)):
            curve_rows.append({"dist_bin": key[0], "noise_px": key[1], "start": key[2], "solver": key[3],
                               "iteration": i, "objective": med["objective"][i], "rms_px": med["rms_px"][i],
                               "rot_err_deg": math.degrees(med["rot_err"][i]), "trans_err_m": med["trans_err"][i]})
    with (out / "curves.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(curve_rows[0]))
        w.writeheader()
        w.writerows(curve_rows)
    (out / "summary.json").write_text(json.dumps(c.summary, indent=1))
    plot_curves(c.median, out)
    return c.summary


def plot_curves(curves, out: Path) -> None:
    """``curves_noise_<sigma>px.png`` per pixel-noise level (see :func:`curves_figure`)."""
    import matplotlib.pyplot as plt

    for sigma in NOISE_PX:
        fig = curves_figure(curves, sigma)
        fig.savefig(Path(out) / f"curves_noise_{sigma:g}px.png", dpi=110, bbox_inches="tight")
        plt.close(fig)


def curves_figure(curves, sigma: float):
    """The median curves of one pixel-noise level against the iteration: PRA's objective F (m^2, object space,
    its own axis), Lowe's E (px^2, image space, its own axis), the reprojection RMS (px) and the rotation error
    (deg); the legend outside the axes (colour: distance bin, line: start, width: solver)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig, axes = plt.subplots(1, 4, figsize=(18, 4.2))
    ax_f, ax_e, ax_rms, ax_rot = axes
    bins = [f"{a:g}-{b:g}" for a, b in DIST_BINS]
    colour = dict(zip(bins, ["C0", "C1", "C2", "C3"]))
    for key, med in curves.items():
        if key[1] != sigma:
            continue
        ls = "-" if key[2] == "cold" else "--"
        lw, alpha = (1.6, 1.0) if key[3] == "pra" else (2.4, 0.55)
        it = np.arange(len(med["objective"])) + 1
        style = {"color": colour[key[0]], "lw": lw, "alpha": alpha}
        if key[3] == "pra":
            ax_f.loglog(it, np.maximum(med["objective"], 1e-30), ls, **style)
        else:  # a few iterations: a linear iteration axis
            ax_e.semilogy(it, np.maximum(med["objective"], 1e-30), ls, **style)
        ax_rms.loglog(it, np.maximum(med["rms_px"], 1e-12), ls, **style)
        ax_rot.loglog(it, np.maximum(np.degrees(med["rot_err"]), 1e-12), ls, **style)
    ax_f.set_ylabel("PRA objective F (m^2)")
    ax_f.set_title("PRA (object space)")
    ax_e.set_ylabel("Lowe objective E (px^2)")
    ax_e.set_title("Lowe (image space)")
    ax_rms.set_ylabel("reprojection RMS (px)")
    ax_rot.set_ylabel("rotation error (deg)")
    for ax in axes:
        ax.set_xlabel("iteration + 1 (count)")  # finish_axes adds "log scale" where the axis is logarithmic
        ax.grid(True, which="both", alpha=0.3)
    finish_axes(fig)
    ax_e.xaxis.get_major_locator().set_params(integer=True)
    handles = ([Line2D([], [], color=colour[b], lw=2, label=f"{b} m") for b in bins]
               + [Line2D([], [], color="k", ls="-", label="cold start"), Line2D([], [], color="k", ls="--",
                                                                                 label="warm start"),
                  Line2D([], [], color="k", lw=1.6, label="PRA (thin)"),
                  Line2D([], [], color="k", lw=2.4, alpha=0.55, label="Lowe (thick)")])
    fig.suptitle(f"PRA and Lowe convergence, median of trials, pixel noise {sigma:g} px")
    fig.tight_layout(rect=(0, 0, 0.9, 1))
    fig.legend(handles=handles, loc="center left", bbox_to_anchor=(0.9, 0.5), fontsize=8, frameon=False)
    return fig
