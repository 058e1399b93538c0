"""Writing a tracking run: ``steps.csv`` (one row per frame), ``summary.json``, the plots, and its TUM tracks."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from fidtrack.vision.app.reports.axes import finish_axes
from fidtrack.vision.geometry.transforms import wrap_angle
from fidtrack.vision.io.tum import TumWriter
from fidtrack.vision.track.simulate import VARS, TrackRun


def write_track(out_dir, run: TrackRun, plots: bool = True) -> dict:
    """Write ``run`` to ``out_dir`` (created); return its summary."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    keys = list(dict.fromkeys(k for r in run.rows for k in r))
    with (out / "steps.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(run.rows)
    (out / "summary.json").write_text(json.dumps(run.summary, indent=1))
    if plots:
        plot_track(out, run.rows, run.filters)
    return run.summary


#: How each variable is plotted: its label with the unit of the tables, and the factor from SI.
_AXES = {"e": ("e12 (mm)", 1000.0), "alpha": ("alpha12 (deg)", 180 / math.pi),
         "theta": ("theta12 (deg)", 180 / math.pi), "v1": ("v1 (m/s)", 1.0), "w1": ("w1 (rad/s)", 1.0)}
#: One look per filter, told apart by line style as well as colour (the joint UKF and the EKF often overlap).
_STYLE = {"dukf": dict(color="C0", ls="-", lw=1.4), "ukf": dict(color="C1", ls="--", lw=2.0),
          "ekf": dict(color="C2", ls=":", lw=2.2)}



def write_track_tum(folder, rows, filters) -> list[Path]:
    """``truth.tum``, ``measured.tum`` and ``<filter>.tum`` (:class:`fidtrack.vision.io.tum.TumWriter`) from the
    rows of a tracking run; returns the files written."""
    w = TumWriter(folder)
    try:
        for r in rows:
            w.write("truth", r["t"], (r["true_e"], r["true_alpha"], r["true_theta"]))
            if r["meas_e"] != "":
                w.write("measured", r["t"], (r["meas_e"], r["meas_alpha"], r["meas_theta"]))
            for f in filters:
                if f"{f}_e" in r:
                    w.write(f, r["t"], (r[f"{f}_e"], r[f"{f}_alpha"], r[f"{f}_theta"]))
    finally:
        w.close()
    return sorted(Path(folder).glob("*.tum"))

def _style(name: str, k: int) -> dict:
    return _STYLE.get(name, dict(color=f"C{3 + k}", ls="-.", lw=1.4))


def plot_track(out: Path, rows, filters) -> None:
    """``estimates.png``, ``errors.png`` and ``trajectory.png`` of a tracking run, in the tables' units
    (mm, deg, m/s, rad/s), legends outside the axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([r["t"] for r in rows])
    for kind in ("estimates", "errors"):
        fig, axes = plt.subplots(5, 1, figsize=(10, 12), sharex=True)
        for ax, v in zip(axes, VARS):
            label, f_si = _AXES[v]
            truth = np.array([r[f"true_{v}"] for r in rows], float)
            if kind == "estimates":
                ax.plot(t, f_si * truth, "k-", lw=2.4, label="truth")
            m = [(r["t"], r[f"meas_{v}"]) for r in rows if v in ("e", "alpha", "theta") and r[f"meas_{v}"] != ""]
            if m:
                tm, zm = np.array(m, float).T
                if kind == "errors":
                    zm = zm - np.interp(tm, t, truth)
                    zm = wrap_angle(zm) if v != "e" else zm
                ax.plot(tm, f_si * zm, ".", ms=2.5, color="0.55", label="measured")
            for k, f in enumerate(filters):
                y = np.array([r.get(f"{f}_{v}", np.nan) for r in rows], float)
                if kind == "errors":
                    y = y - truth
                    y = wrap_angle(y) if v in ("alpha", "theta") else y
                ax.plot(t, f_si * y, label=f, **_style(f, k))
            ax.set_ylabel(label if kind == "estimates" else label.replace(" (", " error ("))
            ax.grid(alpha=0.3)
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="upper center", ncol=len(labels), frameon=False, bbox_to_anchor=(0.5, 1.0))
        axes[-1].set_xlabel("t (s)")
        finish_axes(fig)
        fig.tight_layout(rect=(0, 0, 1, 0.97))
        fig.savefig(out / f"{kind}.png", dpi=100)
        plt.close(fig)
    fig, ax = plt.subplots(figsize=(8, 6))
    ax.plot([r["leader_X"] for r in rows], [r["leader_Y"] for r in rows], "-", color="k", lw=2, label="leader")
    ax.plot([r["follower_X"] for r in rows], [r["follower_Y"] for r in rows], "--", color="C3", lw=2,
            label="follower")
    f0 = filters[0] if filters else None
    if f0 and f"{f0}_e" in rows[-1]:  # the leader where the first filter puts it, seen from the true follower
        est = [(r["follower_X"] + r[f"{f0}_e"] * math.cos(r["follower_yaw"] + r[f"{f0}_alpha"]),
                r["follower_Y"] + r[f"{f0}_e"] * math.sin(r["follower_yaw"] + r[f"{f0}_alpha"]))
               for r in rows if f"{f0}_e" in r]
        ax.plot(*zip(*est), ".", ms=3, color="C0", label=f"leader from the {f0} estimate")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)
    finish_axes(fig)
    fig.tight_layout()
    fig.savefig(out / "trajectory.png", dpi=100)
    plt.close(fig)
