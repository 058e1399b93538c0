"""Writing a design sweep (``fidtrack sweep``): one row per cell and solver (``table.csv``, ``table.md``), the
distance and heading bins (``bins.csv``, in ``table.md`` too) and one plot per axis with more than one value
(``plot_<axis>.png``: the figures against the axis's values, a line per combination of the other axes)."""

from __future__ import annotations

import csv
import itertools
import math
from pathlib import Path

import numpy as np

#: the figures plotted against each axis: (column, axis label with its unit)
PLOTTED = (("face_recall", "face recall (decoded / visible)"), ("robot_rate", "leader found (fraction of frames)"),
           ("e12_err_pct_median", "|e12 error| median (% of e12)"),
           ("theta12_err_deg_median", "|theta12 error| median (deg)"), ("ms_per_frame_median", "detect + solve (ms)"),
           ("wrong_ids_per_frame", "wrong ids per frame"))


def _median_abs(v) -> float:
    v = [abs(x) for x in v if x is not None]
    return float(np.median(v)) if v else float("nan")


def cell_row(cell: dict, frames: list, solver: str) -> dict:
    """The figures of one cell for one solver, from its frames' scores (:func:`fidtrack.vision.app.sweep.score_sweep_frame`).

    face_recall: decoded / visible faces; robot_rate: frames where the leader was found / frames where it shows
    a face; corner_rms_axis_px: per-axis RMS corner error of the decoded faces (px); e12 error in % of e12,
    alpha12 and theta12 errors in deg (medians of |error|); NEES mean (planar, 3 dof); ms: detection and the
    solver's solve (rendering excluded), median per frame; wrong ids: decoded ids of no marker in view.
    """
    visible = sum(f["visible"] for f in frames)
    lead = [f for f in frames if f.get("has_faces")]
    sol = [f["solvers"].get(solver, {}) for f in frames if "solvers" in f]
    ok = [s for s in sol if "e12_rel" in s]
    nees = [s["nees"] for s in ok if s.get("nees") is not None]
    cn = sum(f["corner_n"] for f in frames)
    ms = [f["detect_ms"] + f["solvers"][solver]["ms"] for f in frames
          if "e12_rel" in f.get("solvers", {}).get(solver, {})]
    return {**{a: _text(v) for a, v in cell["values"].items()}, "cell": cell["id"], "solver": solver,
            "frames": len(frames), "visible_faces": visible,
            "face_recall": round(sum(f["decoded"] for f in frames) / visible, 4) if visible else float("nan"),
            "robot_rate": round(sum(bool(f["found"]) for f in lead) / len(lead), 4) if lead else float("nan"),
            "solved": len(ok), "failed": sum("failed" in s for s in sol),
            "corner_rms_axis_px": round(math.sqrt(sum(f["corner_sq"] for f in frames) / cn), 4) if cn else float("nan"),
            "e12_err_pct_median": round(100 * _median_abs([s["e12_rel"] for s in ok]), 4),
            "alpha12_err_deg_median": round(_median_abs([s["alpha_deg"] for s in ok]), 4),
            "theta12_err_deg_median": round(_median_abs([s["theta_deg"] for s in ok]), 4),
            "nees_mean": round(float(np.mean(nees)), 3) if nees else float("nan"),
            "ms_per_frame_median": round(float(np.median(ms)), 3) if ms else
            round(float(np.median([f["detect_ms"] for f in frames])), 3),
            "wrong_ids": sum(f["wrong"] for f in frames),
            "wrong_ids_per_frame": round(sum(f["wrong"] for f in frames) / len(frames), 4)}


def _text(v) -> str:
    return "x".join(str(x) for x in v) if isinstance(v, list) else str(v)


def bin_rows(cell: dict, frames: list, solver: str, edges, kind: str, key: str) -> list[dict]:
    """Per bin of ``key`` (``distance`` in m or ``heading_deg``): frames, face recall, leader found, theta12
    error median (deg); bins without a frame are listed with ``frames`` 0."""
    rows = []
    lead = [f for f in frames if key in f]
    for k, (lo, hi) in enumerate(itertools.pairwise(edges)):
        last = k == len(edges) - 2
        b = [f for f in lead if lo <= f[key] < hi or (last and f[key] == hi)]
        vis = sum(f["visible"] for f in b)
        ok = [f["solvers"][solver] for f in b if "e12_rel" in f["solvers"].get(solver, {})]
        rows.append({**{a: _text(v) for a, v in cell["values"].items()}, "cell": cell["id"], "solver": solver,
                     "kind": kind, "bin": f"{lo:g}..{hi:g}", "frames": len(b),
                     "face_recall": round(sum(f["decoded"] for f in b) / vis, 4) if vis else float("nan"),
                     "robot_rate": round(sum(bool(f["found"]) for f in b if f.get("has_faces")) /
                                         max(1, sum(bool(f.get("has_faces")) for f in b)), 4) if b else float("nan"),
                     "theta12_err_deg_median": round(_median_abs([s["theta_deg"] for s in ok]), 4)})
    return rows


def _csv(path: Path, rows: list) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _md(rows: list, cols: list) -> list[str]:
    return ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)] + \
        ["| " + " | ".join(_cell(r[c]) for c in cols) + " |" for r in rows]


def _cell(v) -> str:
    """A Markdown table entry: '-' for a figure with nothing to measure (NaN)."""
    return "-" if isinstance(v, float) and not math.isfinite(v) else str(v)


def write_sweep(out: Path, cfg, cells: list, frames: dict) -> dict:
    """``table.csv``, ``bins.csv``, ``table.md`` and ``plot_<axis>.png``; returns their paths."""
    rows, bins = [], []
    for c in cells:
        fr = frames[c["id"]]
        for s in cfg.solvers:
            rows.append(cell_row(c, fr, s))
            bins += bin_rows(c, fr, s, cfg.distance_bins, "distance (m)", "distance")
            bins += bin_rows(c, fr, s, cfg.heading_bins_deg, "heading (deg)", "heading_deg")
    _csv(out / "table.csv", rows)
    _csv(out / "bins.csv", bins)
    vary = cfg.varying
    fixed = [a for a in cfg.axes if a not in vary]
    figures = [k for k in rows[0] if k not in cfg.axes and k not in ("cell", "solver")]
    md = [f"# fidtrack sweep: {cfg.name}", "",
          f"{len(cells)} cells x {len(cfg.solvers)} solver(s), {cfg.frames} frames a cell, seed {cfg.seed}; fixed: "
          + ", ".join(f"{a} {_text(cfg.axes[a][0])}" for a in fixed) + ".", "",
          "e12 error in % of e12; alpha12, theta12 errors in deg (medians of |error|); corner error per axis, px; "
          "ms: detection + solve per frame (rendering excluded; each solver's first call in a process untimed).",
          ""] + _md(rows, vary + ["solver"] + figures)
    empty = [b for b in bins if b["frames"] == 0 and b["solver"] == cfg.solvers[0]]
    md += ["", "## Bins (distance camera to leader, relative heading)", ""]
    if empty:
        md += [f"**{len(empty)} of {len(bins) // len(cfg.solvers)} bins have no frame** (frames {cfg.frames} a "
               "cell): their figures are empty.", ""]
    md += _md(bins, vary + ["solver", "kind", "bin", "frames", "face_recall",
                                                                "robot_rate", "theta12_err_deg_median"])
    (out / "table.md").write_text("\n".join(md) + "\n")
    plots = [plot_axis(out, cfg, rows, a) for a in vary]
    return {"table": str(out / "table.md"), "csv": str(out / "table.csv"), "bins": str(out / "bins.csv"),
            "plots": [str(p) for p in plots]}


def plot_axis(out: Path, cfg, rows: list, axis: str) -> Path:
    """``plot_<axis>.png``: each figure of :data:`PLOTTED` against the axis's values (in the config's order),
    one line per combination of the other varying axes and the solver; the legend outside the axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = [_text(v) for v in cfg.axes[axis]]
    others = [a for a in cfg.varying if a != axis]
    lines: dict = {}
    for r in rows:
        lines.setdefault(tuple(r[a] for a in others) + (r["solver"],), {})[r[axis]] = r
    fig, axes = plt.subplots(1, len(PLOTTED), figsize=(3.4 * len(PLOTTED), 3.6))
    styles = ["-o", "--s", ":^", "-.v"]
    for k, (label, pts) in enumerate(sorted(lines.items())):
        name = ", ".join(f"{a} {v}" for a, v in zip(others + ["solver"], label))
        for ax, (col, _) in zip(axes, PLOTTED):
            y = [float(pts[x][col]) if x in pts else float("nan") for x in xs]
            ax.plot(range(len(xs)), y, styles[k % len(styles)], color=f"C{k % 10}",
                    label=name if ax is axes[0] else None)
    for ax, (_, ylab) in zip(axes, PLOTTED):
        ax.set_xticks(range(len(xs)))
        ax.set_xticklabels(xs, rotation=30, ha="right", fontsize=8)
        ax.set_xlabel(axis)
        ax.set_ylabel(ylab, fontsize=9)
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"sweep {cfg.name}: the figures against {axis}")
    fig.tight_layout(rect=(0, 0, 0.86, 1))
    fig.legend(loc="center left", bbox_to_anchor=(0.86, 0.5), fontsize=7, frameon=False)
    path = out / f"plot_{axis}.png"
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return path
