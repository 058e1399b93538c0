"""``fidtrack eval`` over the rendered envelope and the ``side`` sweep, its solver table and computed targets
recorded for the pages (``bench/results/bench_eval.json``).

    python bench/bench_eval.py [--count 144] [--seed 0]    # fidtrack eval --count 144 --side-count 144

The run is ``fidtrack eval`` itself (in this process, into a temporary folder); this script only reads its
``summary.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from record import Results

SOLVERS = ("lowe", "pra", "wls", "ci", "sqpnp", "iterative")


def main(argv=None) -> int:
    from fidtrack.vision.app.cli import main as cli

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=144, help="envelope frames (the side sweep gets as many)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    res = Results(__file__, "bench_eval" + (f"_seed{a.seed}" if a.seed else ""))
    with tempfile.TemporaryDirectory(prefix="bench_eval_") as tmp:
        code = cli(["eval", "--out", tmp, "--count", str(a.count), "--side-count", str(a.count), "--seed",
                    str(a.seed)])
        if code:
            print(f"fidtrack eval failed, exit {code}", file=sys.stderr)
            return code
        s = json.loads((Path(tmp) / "summary.json").read_text())
    res.figure("count", a.count, "envelope frames (and as many side frames)", fmt="{:d}")
    res.figure("seed", a.seed, "seed", fmt="{:d}")
    rows, side = [], []
    for name in SOLVERS:
        v = s["solvers"].get(name)
        if v is None:
            continue
        n = v["nees_planar"]["all"]
        f = {k: res.figure(f"{name}_{k}", val, f"{name}: {what}", unit=u, fmt=fmt, kind=kind)["text"]
             for k, val, what, u, fmt, kind in (
                 ("e12_median", 100 * v["e12_rel_err_median"], "e12 error median", "% of e12", "{:.3f}", "exact"),
                 ("e12_p95", 100 * v["e12_rel_err_p95"], "e12 error p95", "% of e12", "{:.3f}", "exact"),
                 ("alpha_median", v["alpha12_err_deg_median"], "alpha12 error median", "deg", "{:.4f}", "exact"),
                 ("alpha_p95", v["alpha12_err_deg_p95"], "alpha12 error p95", "deg", "{:.4f}", "exact"),
                 ("theta_median", v["theta12_err_deg_median"], "theta12 error median", "deg", "{:.3f}", "exact"),
                 ("theta_p95", v["theta12_err_deg_p95"], "theta12 error p95", "deg", "{:.3f}", "exact"),
                 ("theta_p95_crlb", v["theta12_err_deg_crlb"][1], "theta12 p95 expected at the CRLB", "deg",
                  "{:.3f}", "exact"),
                 ("nees", n["mean"], "mean planar NEES, envelope", "", "{:.2f}", "exact"),
                 ("ms", v["ms_per_solve_median"], "ms per solve, median", "ms", "{:.2f}", "timing"))}
        nees = f["nees"] if n["inside"] else f"**{f['nees']}**"
        rows.append([name, f["e12_median"], f["e12_p95"], f["alpha_median"], f["alpha_p95"], f["theta_median"],
                     f["theta_p95"], nees, f["ms"]])
        sd = v["nees_planar"]["side_sweep"]
        sf = v["single_face"].get("side", {})
        if sd["n"]:
            res.figure(f"{name}_side_nees", sd["mean"], f"{name}: mean planar NEES, side sweep", fmt="{:.2f}")
            side.append([name, str(sd["n"]), f"{sd['mean']:.2f}", f"{sd['median']:.2f}",
                         f"{sd['band95'][0]:.2f}-{sd['band95'][1]:.2f}",
                         str(sf.get("frames", 0)), f"{sf.get('theta_within_10deg', float('nan')):.4f}",
                         f"{sf.get('theta12_err_deg_median', float('nan')):.3f}",
                         f"{sf.get('theta12_err_deg_p95', float('nan')):.3f}"])
    band = s["solvers"]["lowe"]["nees_planar"]["all"]["band95"]
    res.figure("band_lo", band[0], "the envelope's NEES band (95 %), low", fmt="{:.2f}")
    res.figure("band_hi", band[1], "the envelope's NEES band (95 %), high", fmt="{:.2f}")
    res.table("solvers", ["solver", "e12 error median (% of e12)", "p95", "alpha12 median (deg)", "p95",
                          "theta12 median (deg)", "p95", f"mean NEES (band {band[0]:.2f}-{band[1]:.2f})",
                          "ms / solve"], rows)
    res.table("side", ["solver", "side frames solved", "mean NEES", "median", "band", "single-face frames",
                       "heading within 10 deg", "theta12 median (deg)", "p95 (deg)"], side, exact=True)
    tab = []
    for k, t in enumerate(s["targets"]):
        pct = "%" in t["target"]
        scale = 100 if pct else 1
        key = f"target_{t['solver']}_{k}"
        if isinstance(t["limit"], list):  # a NEES band
            inside = t["limit"][0] <= t["measured"] <= t["limit"][1]
            f = res.figure(key, int(inside), f"{t['solver']}: {t['target']}", fmt="{:d}", target=1, op="==")
            measured = f"{t['measured']:.2f}"
        else:
            f = res.figure(key, scale * t["measured"], f"{t['solver']}: {t['target']}", fmt="{:.3f}",
                           target=scale * t["limit"], unit="%" if pct else "")
            measured = f["text"] + (" %" if pct else "")
        assert (f["verdict"] == "met") == t["met"], key
        crlb = "-" if t["crlb"] is None else f"{scale * t['crlb']:.3f}" + (" %" if pct else "")
        tab.append([t["solver"], t["target"], measured, crlb, f["verdict"]])
    res.table("targets", ["solver", "target", "measured", "at the CRLB", "verdict"], tab, exact=True)
    cs = s.get("corners", {})
    if cs:
        res.figure("faces", cs["faces"], "decoded faces", fmt="{:d}")
        res.figure("grazing_faces", cs["grazing_faces"], "faces beyond 65 deg or partly occluded", fmt="{:d}")
        res.figure("corner_rms", cs["rms_axis_px"], "corner error per axis, every face", unit="px", fmt="{:.3f}")
        res.figure("corner_rms_visible", cs["rms_axis_px_visible"], "the same, visible faces", unit="px",
                   fmt="{:.3f}")
        res.figure("corner_rms_grazing", cs["rms_axis_px_grazing"], "the same, the others", unit="px", fmt="{:.3f}")
    for row in rows:
        print(" | ".join(row))
    for row in tab:
        print(" | ".join(row))
    res.write()
    return 0


if __name__ == "__main__":
    sys.exit(main())
