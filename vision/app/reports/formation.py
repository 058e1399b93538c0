"""Writing a formation run: ``steps.jsonl`` (one line per mode and step), ``summary.json``, the plots (the top
view, formation error against time, occlusions) and ``report.md`` / ``report.html`` (docs/formats.md,
"formation")."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from fidtrack.vision.app.reports.axes import finish_axes
from fidtrack.vision.app.sweep import _finite  # NaN and infinities as None: a JSON file has no NaN
from fidtrack.vision.app.reports.document import Figure, Para, Report, Section, Table, Terms
from fidtrack.vision.io.jsonl import JsonlWriter


def write_formation(out: Path, form, results: list, summary: dict) -> dict:
    """Write every output of a run into ``out``; returns the paths (``steps``, ``summary``, ``plots``,
    ``report``)."""
    steps = out / "steps.jsonl"
    if steps.exists():
        steps.unlink()
    with JsonlWriter(steps) as w:
        for res in results:
            for row in res["rows"]:
                w.write({"mode": res["mode"], **row})
    (out / "summary.json").write_text(json.dumps(_finite(summary), indent=1))
    (out / "formation.json").write_text(json.dumps(formation_record(form), indent=1))
    plots = plot_formation(out, form, results)
    md, page = formation_report(out, form, summary, plots).write(out)
    return {"steps": steps, "summary_path": out / "summary.json", "plots": plots, "report": page}


def formation_record(form) -> dict:
    """The formation as run (every robot's control and start, the settings), for ``formation.json``."""
    import dataclasses

    robots = []
    for r in form.robots:
        d = {"id": r.id, "control": r.control, "follows": list(r.follows)}
        if r.motion is not None:
            d["motion"] = {k: v for k, v in dataclasses.asdict(r.motion).items() if v != ()}
        if len(r.follows) == 1:
            d.update(separation=r.separation, bearing_deg=math.degrees(r.bearing))
        elif r.follows:
            d.update(distances=list(r.distances), offset=r.offset)
        robots.append(d)
    return {"name": form.name, "duration": form.duration, "rate": form.rate, "seed": form.seed,
            "structure": form.structure, "camera": form.camera, "effects": form.effects, "hold_s": form.hold_s,
            "stop_decel": form.stop_decel, "skip_s": form.skip_s, "velocity_window_s": form.velocity_window_s,
            "modes": list(form.modes),
            "start_poses": {str(k): [float(x) for x in v] for k, v in form.start_poses().items()},
            "robots": robots}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_formation(out: Path, form, results: list) -> list[Path]:
    """``topview.png`` (every robot's path in the first rendered mode, the formation's links at five
    instants), ``errors.png`` (each follower's formation error against time, every mode) and
    ``occlusions.png`` (each follower's leader: hidden fraction, and the frames with a measurement)."""
    plt = _plt()
    paths = []
    by = {r["mode"]: r["rows"] for r in results}
    main = next((m for m in ("vision", "raw", "truth") if m in by), results[0]["mode"])
    rows = by[main]
    ids = form.order
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    P = np.array([[row["poses"][str(r)] for r in ids] for row in rows])
    for j, rid in enumerate(ids):
        ax.plot(P[:, j, 0], P[:, j, 1], lw=1.0, color=f"C{j % 10}", label=f"robot {rid}")
    for k in np.linspace(0, len(rows) - 1, 5).astype(int):
        for rid in form.followers:
            for lead in form.robot(rid).follows:
                a, b = P[k, ids.index(rid)], P[k, ids.index(lead)]
                ax.plot([a[0], b[0]], [a[1], b[1]], color="0.3", lw=0.8)
        for j, rid in enumerate(ids):
            X, Y, yaw = P[k, j]
            ax.plot(X, Y, "o", ms=5, color=f"C{j % 10}")
            ax.arrow(X, Y, 0.15 * math.cos(yaw), 0.15 * math.sin(yaw), head_width=0.04, color=f"C{j % 10}")
        ax.annotate(f"t = {rows[k]['t']:.0f} s", P[k, 0, :2], textcoords="offset points", xytext=(6, 6), fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    ax.set_title(f"{form.name}: paths ({main} mode), links at five instants")
    ax.legend(fontsize=8, loc="best")
    finish_axes(fig)
    paths.append(out / "topview.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fol = form.followers
    fig, axes = plt.subplots(len(fol), 2, figsize=(11, 1.9 * len(fol) + 0.6), squeeze=False, sharex=True)
    for i, rid in enumerate(fol):
        for m, rr in by.items():
            ts = [r["t"] for r in rr]
            err = [r["followers"][str(rid)]["error"] for r in rr]
            style = {"vision": "-", "truth": "--", "raw": ":"}[m]
            if "separation" in err[0]:
                axes[i, 0].plot(ts, [1000 * e["separation"] for e in err], style, lw=1, label=m)
                axes[i, 1].plot(ts, [math.degrees(e["bearing"]) for e in err], style, lw=1, label=m)
            else:
                axes[i, 0].plot(ts, [1000 * e["distances"][0] for e in err], style, lw=1, label=f"{m} d1")
                axes[i, 1].plot(ts, [1000 * e["distances"][1] for e in err], style, lw=1, label=f"{m} d2")
        kind = "separation" if form.robot(rid).control == "separation-bearing" else "distance 1"
        axes[i, 0].set_ylabel(f"robot {rid}\n{kind} err (mm)", fontsize=8)
        axes[i, 1].set_ylabel("bearing err (deg)" if kind == "separation" else "distance 2 err (mm)", fontsize=8)
        axes[i, 0].axvline(form.skip_s, color="0.6", lw=0.6)
    axes[0, 0].legend(fontsize=7, ncol=3)
    axes[-1, 0].set_xlabel("t (s)")
    axes[-1, 1].set_xlabel("t (s)")
    fig.suptitle(f"{form.name}: formation error against time (error RMS counted after the grey line)")
    finish_axes(fig)
    paths.append(out / "errors.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(len(fol), 1, figsize=(11, 1.5 * len(fol) + 0.6), squeeze=False, sharex=True)
    for i, rid in enumerate(fol):
        ax = axes[i, 0]
        ts = [r["t"] for r in rows]
        for j, lead in enumerate(form.robot(rid).follows):
            f = [r["followers"][str(rid)] for r in rows]
            ax.plot(ts, [x["sight"][str(lead)]["hidden"] for x in f], color=f"C{j}", lw=1,
                    label=f"robot {lead} hidden (geometry)")
            got = [x["outcome"][str(lead)] in ("accepted", "relocked", "started", "measured") for x in f]
            ax.fill_between(ts, 0, [0.15 * (not g) for g in got], color="C3", alpha=0.5, step="mid",
                            label=f"robot {lead} not measured ({main})")
        stop = [r["followers"][str(rid)]["status"] == "stopped" for r in rows]
        if any(stop):
            ax.fill_between(ts, 0, [1.0 * s for s in stop], color="0.5", alpha=0.25, step="mid", label="stopped")
        ax.set_ylim(-0.02, 1.05)
        ax.set_ylabel(f"robot {rid}", fontsize=8)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle(f"{form.name}: each follower's leader, fraction hidden by other robots (top-view geometry)")
    finish_axes(fig)
    paths.append(out / "occlusions.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths


def _f(x, nd=4):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}g}"


def formation_report(out: Path, form, summary: dict, plots: list) -> Report:
    """The run as a :class:`~fidtrack.vision.app.reports.document.Report` (like the demo's)."""
    modes = summary["modes"]
    rows = []
    for rid in form.followers:
        key = str(rid)
        r = [f"robot {rid}", form.robot(rid).control, ", ".join(map(str, form.robot(rid).follows))]
        for m in form.modes:
            s = modes[m]["followers"][key]
            r.append(f"{1000 * s['separation_rmse_m']:.1f} mm" + (f", {s['bearing_rmse_deg']:.2f} deg"
                                                                   if "bearing_rmse_deg" in s else ""))
        ov = summary["over_truth"].get(key, {}).get("vision")
        r.append("-" if not ov else " / ".join(_f(v, 3) for v in ov.values()))
        rows.append(r)
    err = Section("1. Formation error", "Each follower's formation error RMS after the start-up transient, in every "
                  "mode, and the vision mode's over the truth baseline's.",
                  [Table(["follower", "control", "leader(s)"] + [f"RMS {m}" for m in form.modes]
                         + ["vision / truth (separation / bearing)"], rows,
                         f"Error RMS after {form.skip_s:g} s; separation-separation followers: the RMS of both distances."),
                   Figure("errors.png", "errors", "Formation error against time per follower: vision solid, truth "
                          "dashed, raw dotted.")])
    main = "vision" if "vision" in modes else form.modes[0]
    occ = []
    for rid in form.followers:
        s = modes[main]["followers"][str(rid)]
        hid = [e for v in s["leaders_seen"].values() for e in v["hidden_events"]]
        rel = [e["relock_frames"] for e in hid if e["relock_frames"] is not None]
        occ.append([f"robot {rid}", s["occlusions"], s["wholly_hidden"],
                    f"{s['longest_gap_s']:.2f} s", "-" if not rel else max(rel), len(s["stops"]),
                    s["status_frames"]["predicting"], s["status_frames"]["stopped"]])
    ca = modes[main]["closest_approach"]
    sight = Section("2. Occlusions and losses", f"How often another robot hid (part of) each follower's leader (the "
                    f"top-view geometry), the longest time without a measurement, and the stops ({main} mode).",
                    [Table(["follower", "occlusions", "wholly hidden", "longest gap", "re-lock (frames, worst)",
                            "stops", "frames predicting", "frames stopped"], occ),
                     Terms([("occlusion", "a time interval in which a robot nearer the camera covers part of the "
                             "leader's angular interval"),
                            ("re-lock", "frames from the leader's return to view (half of it unhidden) to the "
                             "filter's next measurement taken (0: taken before)")]),
                     Para(f"Closest approach of any two robots: {ca['distance_m']:.3f} m (robots "
                          f"{ca['robots']}, t = {_f(ca['t'])} s) against a body diameter of "
                          f"{ca['body_diameter_m']:.3f} m: {'clear' if ca['clear'] else '**closer than a body**'}."),
                     Figure("occlusions.png", "occlusions", "Per follower: the fraction of its leader hidden "
                            "(line), the frames without a measurement (red), stopped (grey).")])
    top = Section("3. Paths", "Every robot's path and the formation's links at five instants.",
                  [Figure("topview.png", "top view", "Top view, world frame.")])
    secs = [err, sight, top]
    links = modes[main]["string_stability"]
    if links:
        secs.append(Section("4. String stability", "Each link's error RMS over its leader's link: above 1, errors "
                            "grow down the chain.",
                            [Table(["follower", "leader", "separation ratio", "bearing ratio"],
                                   [[l_["follower"], l_["leader"], _f(l_["separation_ratio"], 3),
                                     _f(l_["bearing_ratio"], 3)] for l_ in links])]))
    tm = summary["timings"]
    intro = (f"Formation `{form.name}`: {len(form.ids)} robots, {form.duration:g} s at {form.rate:g} Hz, modes "
             f"{', '.join(form.modes)}; every follower's camera rendered from its own pose with every other robot "
             f"in view, through the per-frame pipeline. Run time {tm['total_wall_s']:.0f} s.")
    return Report(f"fidtrack formation: {form.name}", intro, secs)
