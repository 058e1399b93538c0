"""The shipped formations run as ``fidtrack formation`` runs them, and issue 28's targets computed from their
``summary.json``: the 5-robot wedge on the figure eight (60 s at 30 Hz), the 8-robot column on the same path
and the follower whose leader a crossing robot hides for 2 s.

    python bench/bench_formation_runs.py [--out DIR] [--only wedge5 column8 occlusion] [--workers 2]

Each formation runs with every setting of its file (``assets/formations/``) but the lengths of
:data:`DURATIONS`; its outputs (steps.jsonl, summary.json, plots, report) go to ``DIR/<name>`` (default: a
temporary folder, removed at the end; :func:`run_dir`). A formation whose ``DIR/<name>/summary.json``
exists from an earlier run of the same file is read back, not run again, so an interrupted bench resumes
where it stopped (the same file: its text and every source file of the package, by their hashes,
:func:`stamp`). The figures are the runs' own (deterministic:
the same on a rerun), so they are recorded as exact; only the wall clock is a timing.

What is computed, per formation:

* wedge5: per follower, the separation and bearing error RMS with vision over the truth baseline's (target
  <= 1.3), the closest approach of any two robots against the body diameter, the occlusions counted, the
  longest time a follower went without a measurement of its leader (target <= 1 s), and the separation
  measurement's own mean error against the truth (a bias no filter removes: the floor under the vision
  mode's error);
* column8: per link, the separation error RMS over its leader link's (string stability; above 1 the error
  grows down the chain) and the last follower's separation RMS beside the first's;
* occlusion, for each of ``--seeds`` (the frames' noise draws): the follower's wholly hidden interval, the
  frames from its leader's reappearance to the next measurement (target <= 3), its separation RMS while
  hidden over its steady value (target < 2 on the worst seed), and whether it stopped.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FORMATIONS = ("wedge5", "column8", "occlusion")
#: run shorter than their files say (s): the column's 7 cameras over 60 s are 12,600 rendered frames; issue 28
#: asks for the column's per-link amplification, not for its 60 s
DURATIONS = {"column8": 20.0}
#: issue 28's bound on every wedge follower's separation and bearing error RMS, vision over truth
RATIO_TARGET = 1.3


def stamp(path: Path) -> str:
    """What a run's outputs depend on: the formation file's text and the SHA-256 of every file of the package
    (vision/, render/, markers/, assets/)."""
    import hashlib

    h = hashlib.sha256(path.read_bytes())
    for d in ("vision", "render", "markers", "assets"):
        for f in sorted((ROOT / d).rglob("*")):
            if f.is_file() and "__pycache__" not in f.parts:
                h.update(str(f.relative_to(ROOT)).encode() + hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


def run_dir(name: str, out: Path, seed: int | None = None, window: float | None = None) -> Path:
    """Where :func:`run_or_resume` runs ``name``: ``out/<name>[-seed<seed>][-window<window>][-<duration>s]``."""
    return out / (name + ("" if seed is None else f"-seed{seed}") + ("" if window is None else f"-window{window:g}")
                  + (f"-{DURATIONS[name]:g}s" if name in DURATIONS else ""))


def run_or_resume(name: str, out: Path, workers: int, seed: int | None = None,
                  window: float | None = None) -> dict:
    """The summary of ``assets/formations/<name>.yaml`` (with ``seed`` and ``velocity_window_s = window`` in
    place of its own, if given) run into :func:`run_dir`, or an earlier run's
    summary of the same file and sources read back (its wall clock is in its ``timings``)."""
    from fidtrack.vision.app.formation_run import run_formation
    from fidtrack.vision.formation.model import load_formation

    path = ROOT / "assets" / "formations" / f"{name}.yaml"
    form = load_formation(path)
    if seed is not None:
        form = form.with_(seed=seed)
    if window is not None:
        form = form.with_(velocity_window_s=window)
    d = run_dir(name, out, seed, window)
    now = stamp(path) + f" seed {seed} window {window}"
    if name in DURATIONS:
        form = form.with_(duration=DURATIONS[name])
        now += f" duration {DURATIONS[name]}"
    done, mark = d / "summary.json", d / "stamp.txt"
    if done.is_file() and mark.is_file() and mark.read_text() == now:
        print(f"{name}: read back from {done} (an earlier run of the same file and sources)", flush=True)
        return json.loads(done.read_text())
    res = run_formation(form, d, workers=workers, progress=True)
    mark.write_text(now)
    return res["summary"]


def _vision(s: dict) -> dict:
    return s["modes"]["vision"]


def measurement_error(run_dir: Path, skip_s: float) -> dict:
    """Per follower of the vision mode, the pipeline's separation measurement ``e12`` against the true one
    after ``skip_s`` (from ``steps.jsonl``): ``(mean, std)`` in m. The mean is the measurement's bias, a floor
    under the vision mode's separation error that no filter removes."""
    errs: dict = {}
    with open(run_dir / "steps.jsonl") as fh:
        for line in fh:
            row = json.loads(line)
            if row["mode"] != "vision" or row["t"] <= skip_s:
                continue
            for key, f in row["followers"].items():
                for lead, z in f["meas"].items():
                    if z is not None:
                        errs.setdefault(key, []).append(z[0] - f["truth"][lead][0])
    import numpy as np

    return {k: (float(np.mean(v)), float(np.std(v))) for k, v in errs.items()}


def wedge(res, s: dict, run_dir: Path) -> None:
    v = _vision(s)
    bias = measurement_error(run_dir, s["skip_s"])
    ok_ratio = True
    rows = []
    for key, f in v["followers"].items():
        tr = s["modes"]["truth"]["followers"][key]
        ov = s["over_truth"][key]["vision"]
        for what, unit in (("separation", "m"), ("bearing", "deg")):
            r = ov[what]
            res.figure(f"wedge5_f{key}_{what}_ratio", r if r is not None else float("nan"),
                       f"wedge5, robot {key}: {what} error RMS, vision / truth", unit="x", fmt="{:.2f}",
                       target=RATIO_TARGET, op="<=")
            ok_ratio &= r is not None and r <= RATIO_TARGET
        mb, sb = bias.get(key, (float("nan"), float("nan")))
        res.figure(f"wedge5_f{key}_meas_bias_mm", 1000 * mb, f"wedge5, robot {key}: the separation measurement's "
                   "mean error (bias)", unit="mm", fmt="{:.2f}")
        rows.append([key, ", ".join(map(str, f["leaders"])),
                     f"{1000 * f['separation_rmse_m']:.2f} / {1000 * tr['separation_rmse_m']:.2f}",
                     _r(ov["separation"]), f"{1000 * mb:+.2f} / {1000 * sb:.2f}",
                     f"{f['bearing_rmse_deg']:.3f} / {tr['bearing_rmse_deg']:.3f}", _r(ov["bearing"]),
                     f"{f['longest_gap_s']:.2f}", str(f["occlusions"]), str(f["wholly_hidden"])])
        print(f"wedge5 robot {key}: separation {1000 * f['separation_rmse_m']:.2f} mm / truth "
              f"{1000 * tr['separation_rmse_m']:.2f} mm ({_r(ov['separation'])}), measurement bias "
              f"{1000 * mb:+.2f} mm (std {1000 * sb:.2f}), bearing "
              f"{f['bearing_rmse_deg']:.3f} / {tr['bearing_rmse_deg']:.3f} deg ({_r(ov['bearing'])}), longest gap "
              f"{f['longest_gap_s']:.2f} s, occlusions {f['occlusions']}")
    res.table("wedge5", ["follower", "leader", "separation RMS mm, vision / truth", "ratio",
                         "measured separation error mm, mean / std",
                         "bearing RMS deg, vision / truth", "ratio", "longest gap s", "occlusions",
                         "wholly hidden"], rows)
    res.figure("wedge5_ratio_met", int(ok_ratio),
               f"wedge5: every follower's vision / truth ratios <= {RATIO_TARGET} (1 yes, 0 no)",
               fmt="{:d}", target=1, op="==")
    gap = max(f["longest_gap_s"] for f in v["followers"].values())
    res.figure("wedge5_longest_gap_s", gap, "wedge5: the longest time a follower had no measurement of its leader",
               unit="s", fmt="{:.2f}", target=1.0, op="<=")
    occl = sum(f["occlusions"] for f in v["followers"].values())
    res.figure("wedge5_occlusions", occl, "wedge5: occlusions (a robot hiding part of a follower's leader), counted",
               fmt="{:d}", target=1, op=">=")
    res.figure("wedge5_wholly_hidden", sum(f["wholly_hidden"] for f in v["followers"].values()),
               "wedge5: intervals with a leader wholly hidden", fmt="{:d}")
    ca = v["closest_approach"]
    res.figure("wedge5_closest_m", ca["distance_m"], f"wedge5: closest approach of two robots (robots "
               f"{ca['robots'][0]} and {ca['robots'][1]})", unit="m", fmt="{:.3f}", target=ca["body_diameter_m"],
               op=">")
    res.figure("wedge5_body_diameter_m", ca["body_diameter_m"], "the body diameter", unit="m", fmt="{:.3f}")
    res.figure("wedge5_stops", sum(len(f["stops"]) for f in v["followers"].values()), "wedge5: stops", fmt="{:d}")
    print(f"wedge5: longest gap {gap:.2f} s, occlusions {occl}, closest approach {ca['distance_m']:.3f} m "
          f"(body diameter {ca['body_diameter_m']:.3f} m)")


def _r(x) -> str:
    return "n/a" if x is None else f"{x:.2f}"


def column(res, s: dict) -> None:
    v = _vision(s)
    tr = s["modes"]["truth"]
    rows = []
    truth_links = {(x["follower"], x["leader"]): x for x in tr["string_stability"]}
    for x in v["string_stability"]:
        t = truth_links.get((x["follower"], x["leader"]), {})
        rows.append([f"{x['leader']} -> {x['follower']}", f"{x['separation_ratio']:.2f}",
                     _r(t.get("separation_ratio"))])
        res.figure(f"column8_link{x['follower']}_amplification", x["separation_ratio"],
                   f"column8, link {x['leader']} -> {x['follower']}: separation RMS over its leader link's (vision)",
                   unit="x", fmt="{:.2f}")
        print(f"column8 link {x['leader']} -> {x['follower']}: separation RMS over its leader link's, vision "
              f"{x['separation_ratio']:.2f}, truth {_r(t.get('separation_ratio'))}")
    res.table("column8_links", ["link", "vision", "truth"], rows)
    fol = s["followers"]
    first, last = v["followers"][str(fol[0])], v["followers"][str(fol[-1])]
    res.figure("column8_first_sep_mm", 1000 * first["separation_rmse_m"],
               f"column8: the first follower's (robot {fol[0]}) separation error RMS, vision", unit="mm", fmt="{:.2f}")
    res.figure("column8_last_sep_mm", 1000 * last["separation_rmse_m"],
               f"column8: the last follower's (robot {fol[-1]}) separation error RMS, vision", unit="mm", fmt="{:.2f}")
    res.figure("column8_last_over_first", last["separation_rmse_m"] / first["separation_rmse_m"],
               "column8: the last follower's separation RMS over the first's", unit="x", fmt="{:.2f}")
    ca = v["closest_approach"]
    res.figure("column8_closest_m", ca["distance_m"], "column8: closest approach of two robots", unit="m",
               fmt="{:.3f}", target=ca["body_diameter_m"], op=">")
    print(f"column8: first follower {1000 * first['separation_rmse_m']:.2f} mm, last "
          f"{1000 * last['separation_rmse_m']:.2f} mm; closest approach {ca['distance_m']:.3f} m")


def velocity_scatter(run_dir: Path, skip_s: float, t_end: float) -> tuple:
    """The DUKF's leader-velocity estimates of the vision mode's first follower in ``run_dir`` (a run with
    ``velocity_window_s: 0``, so ``est`` is the filter's own), frames taken between ``skip_s`` and ``t_end``
    (before its leader is first hidden): the std of ``v1`` (m/s) and ``w1`` (rad/s) and the lag-1
    autocorrelation of ``v1``. The true leader is straight at constant speed, so the std is the scatter."""
    import numpy as np

    W = []
    with open(run_dir / "steps.jsonl") as fh:
        for line in fh:
            row = json.loads(line)
            if row["mode"] != "vision" or not skip_s < row["t"] < t_end:
                continue
            f = next(iter(row["followers"].values()))
            (lead, e), = f["est"].items()
            if e is not None and f["outcome"][lead] in ("accepted", "relocked"):
                W.append(e["w"])
    W = np.array(W)
    v = W[:, 0] - W[:, 0].mean()
    return float(W[:, 0].std()), float(W[:, 1].std()), float(np.sum(v[1:] * v[:-1]) / np.sum(v * v))


def occlusion(res, runs: dict, baseline: dict, baseline_dir: Path) -> None:
    """``runs``: seed -> summary of occlusion.yaml run with that seed (the frames' noise draws differ);
    ``baseline``: the first seed's run with ``velocity_window_s: 0`` (the filter's own prediction), its
    outputs in ``baseline_dir``."""
    rows, worst = [], None
    for seed, s in sorted(runs.items()):
        v = _vision(s)
        (key, f), = [(k, x) for k, x in v["followers"].items() if any(
            ls["hidden_events"] for ls in x["leaders_seen"].values())][:1]
        (lead, seen), = [(k, x) for k, x in f["leaders_seen"].items() if x["hidden_events"]][:1]
        h = seen["hidden_events"][0]
        rows.append([str(seed), f"{h['duration_s']:.2f}", f"{seen['longest_gap_s']:.2f}",
                     "never" if h["relock_frames"] is None else str(h["relock_frames"]),
                     f"{1000 * h['separation_rms_m']:.2f}", f"{1000 * f['steady_separation_rms_m']:.2f}",
                     f"{h['separation_over_steady']:.2f}", "stopped" if h["stopped"] else "bridged"])
        print(f"occlusion, seed {seed}: robot {key}'s leader {lead} hidden {h['duration_s']:.2f} s, longest gap "
              f"{seen['longest_gap_s']:.2f} s, re-lock {h['relock_frames']} frames, separation RMS hidden "
              f"{1000 * h['separation_rms_m']:.2f} mm over steady {1000 * f['steady_separation_rms_m']:.2f} mm "
              f"({h['separation_over_steady']:.2f}x), {'stopped' if h['stopped'] else 'bridged'}")
        if worst is None or h["separation_over_steady"] > worst[1]["separation_over_steady"]:
            worst = (seed, h, seen)
    res.table("occlusion", ["seed", "wholly hidden s", "longest gap s", "re-lock frames", "separation RMS hidden mm",
                            "steady mm", "hidden / steady", "follower"], rows)
    seed, h, seen = worst
    res.figure("occlusion_seeds", len(runs), "occlusion: seeds run", fmt="{:d}")
    res.figure("occlusion_hidden_s", h["duration_s"], "occlusion: the leader wholly hidden (worst seed)", unit="s",
               fmt="{:.2f}")
    res.figure("occlusion_relock_frames", max(_relock(s) for s in runs.values()), "occlusion: frames from the "
               f"leader's reappearance to the next measurement, most over the seeds ({NEVER}: never)", fmt="{:d}",
               target=3, op="<=")
    res.figure("occlusion_over_steady", h["separation_over_steady"], "occlusion: separation RMS while hidden over "
               "the steady value, worst seed", unit="x", fmt="{:.2f}", target=2.0, op="<")
    res.figure("occlusion_worst_seed", seed, "occlusion: the worst seed", fmt="{:d}")
    first = min(ev["t0"] for f in _vision(baseline)["followers"].values() for ls in f["leaders_seen"].values()
                for ev in ls["occlusion_events"])
    sv, sw, rho = velocity_scatter(baseline_dir, baseline["skip_s"], first)
    res.figure("occlusion_v1_std_mm_s", 1000 * sv, "occlusion, velocity_window_s 0: the DUKF's v1 estimate's std "
               "before the leader is first hidden (a straight leader at constant speed)", unit="mm/s", fmt="{:.1f}")
    res.figure("occlusion_w1_std", sw, "the same for w1", unit="rad/s", fmt="{:.3f}")
    res.figure("occlusion_v1_lag1", rho, "the same: the v1 estimates' lag-1 autocorrelation", fmt="{:.2f}")
    print(f"occlusion, velocity_window_s 0: the DUKF's v1 estimate scatters by {1000 * sv:.1f} mm/s, w1 by "
          f"{sw:.3f} rad/s (lag-1 autocorrelation of v1 {rho:.2f})")
    b = _hidden(baseline)
    res.figure("occlusion_window0_over_steady", b["separation_over_steady"], "occlusion, first seed, "
               "velocity_window_s 0 (the filter's own prediction across the gap): separation RMS while hidden over "
               "the steady value", unit="x", fmt="{:.2f}")
    print(f"occlusion, velocity_window_s 0: separation RMS hidden {1000 * b['separation_rms_m']:.2f} mm, "
          f"{b['separation_over_steady']:.2f}x the steady value")
    res.figure("occlusion_stopped", sum(int(_hidden(s)["stopped"]) for s in runs.values()),
               "occlusion: runs in which the follower stopped instead of bridging the gap", fmt="{:d}", target=0,
               op="==")


def _hidden(s: dict) -> dict:
    return next(h for f in _vision(s)["followers"].values() for ls in f["leaders_seen"].values()
                for h in ls["hidden_events"])


#: recorded for a follower never measured again after its leader was hidden (no re-lock at all)
NEVER = 10**6


def _relock(s: dict) -> int:
    r = _hidden(s)["relock_frames"]
    return NEVER if r is None else int(r)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="keep the runs' outputs here (and resume from them)")
    ap.add_argument("--only", nargs="+", choices=FORMATIONS, default=list(FORMATIONS))
    ap.add_argument("--workers", type=int, default=2, help="the modes side by side (the engine's workers)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="the occlusion run's seeds")
    a = ap.parse_args()
    from record import Results  # bench/ is on sys.path when this script runs

    res = Results(__file__)
    for name in a.only:
        res.measures(str(ROOT / "assets" / "formations" / f"{name}.yaml"))
    # the modes run in Dask worker processes, whose imports record.py does not see: one short run of every
    # rendered mode here imports (and so records) every module a formation run uses
    from fidtrack.vision.app.formation_run import run_mode
    from fidtrack.vision.formation.model import load_formation

    short = load_formation(ROOT / "assets" / "formations" / "wedge5.yaml").with_(duration=2 / 30, skip_s=0.0)
    for mode in ("vision", "raw", "truth"):
        run_mode(short, mode)
    out = a.out or Path(tempfile.mkdtemp(prefix="fidtrack-formations-"))
    try:
        for name in a.only:
            seeds = a.seeds if name == "occlusion" else [None]
            runs = {seed: run_or_resume(name, out, a.workers, seed) for seed in seeds}
            base = run_or_resume(name, out, a.workers, seeds[0], window=0.0) if name == "occlusion" else None
            wall = sum(r["timings"]["total_wall_s"] for r in [*runs.values(), *([base] if base else [])])
            res.figure(f"{name}_wall_s", wall, f"{name}: the runs' wall clock (their summary.json timings)", unit="s",
                       fmt="{:.0f}", kind="timing")
            if name == "wedge5":
                wedge(res, runs[None], run_dir(name, out))
            elif name == "column8":
                column(res, runs[None])
            else:
                occlusion(res, runs, base, run_dir(name, out, seeds[0], window=0.0))
            sys.stdout.flush()
    finally:
        if a.out is None:
            shutil.rmtree(out, ignore_errors=True)
    res.write()


if __name__ == "__main__":
    main()
