"""``fidtrack eval``: render-and-detect test scenes, every solver, joined with the ground truth."""

from __future__ import annotations

from fidtrack.vision.app.commands.common import add_force_argument

import sys
from pathlib import Path

from fidtrack.vision.app.cluster import add_cluster_arguments


def add_arguments(p):
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder: table.md, table.csv, frames.csv, corners.csv, summary.json, plots")
    p.add_argument("--count", type=int, default=144, help="envelope frames (default 144)")
    p.add_argument("--side-count", type=int, default=None, metavar="N",
                   help="frames of the 'side' sweep, where one face is seen (default: --count; 0 skips it)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the rendered scenes")
    p.add_argument("--noise", type=float, default=2.0, metavar="SIGMA", help="Gaussian image noise, grey levels")
    p.add_argument("--blur", type=float, default=0.5, metavar="PX", help="Gaussian blur sigma, pixels")
    from fidtrack.vision.app.commands.common import add_effects_argument

    add_effects_argument(p)
    add_cluster_arguments(p)
    add_force_argument(p, "an existing --out folder of other files")


def run(args) -> int:
    from fidtrack.vision.app.commands.common import check_output_dir

    check_output_dir(args.out, "--out", "eval", force=args.force)
    from fidtrack.vision.errors import UsageError
    from fidtrack.vision.app.evaluate import evaluate
    from fidtrack.vision.app.reports.evaluation import empty_bins_text

    if args.count < 1:
        raise UsageError("--count must be >= 1")
    if args.side_count is not None and args.side_count < 0:
        raise UsageError("--side-count must be >= 0")
    from fidtrack.vision.app.commands.common import load_effects_arg

    profile = load_effects_arg(args.effects)
    if profile is not None:
        print(f"eval: frames rendered through the camera profile {profile.name} (--noise and --blur not used)")
    s = evaluate(args.out, count=args.count, seed=args.seed, noise=args.noise, blur=args.blur,
                 side_count=args.side_count, progress=sys.stderr.isatty(),
                 workers=args.workers, scheduler=args.scheduler, profile=profile)
    for name, v in s["solvers"].items():
        print(f"{name:10s} e12 {100 * v['e12_rel_err_median']:.3f} % | alpha12 {v['alpha12_err_deg_median']:.4f} deg "
              f"| theta12 {v['theta12_err_deg_median']:.3f} deg (medians) | {v['ms_per_solve_median']:.2f} ms")
        nz = v["nees_planar"]["all"]
        print(f"{'':10s} NEES (planar, 3 dof) mean {nz['mean']:.2f} over {nz['n']} frames, 95 % band "
              f"{nz['band95'][0]:.2f}-{nz['band95'][1]:.2f} ({'inside' if nz['inside'] else 'outside'}); "
              f"e12 p95 {100 * v['e12_rel_err_p95']:.3f} %, theta12 p95 {v['theta12_err_deg_p95']:.3f} deg; "
              f"{v['failed_solves']} failed solves, {v['fallbacks']} fallbacks")
        sf = v["single_face"]["all"]
        if sf["frames"]:
            print(f"{'':10s} single-face frames {sf['frames']}: theta12 error <= 10 deg in "
                  f"{100 * sf['theta_within_10deg']:.1f} %")
    st = s.get("stages_ms") or {}
    if st:
        poses = ", ".join(f"{k[len('pose_'):]} {v:.3g}" for k, v in st.items() if k.startswith("pose_"))
        print(f"eval: per frame (median ms): detect {st['detect']:.3g}, refine {st['refine']:.3g}, group "
              f"{st['group']:.3g}; pose, per solver: {poses}")
    if s.get("empty_bins"):
        print(f"eval: warning: {empty_bins_text(s)}", file=sys.stderr)
    print(f"eval: wrote {Path(args.out) / 'table.md'}, table.csv, frames.csv, summary.json, errors_vs_distance.png")
    return 0
