"""``fidtrack pra-curves``: Monte-Carlo convergence curves of PRA beside Lowe."""

from __future__ import annotations

from fidtrack.vision.app.commands.common import add_force_argument

import sys
from pathlib import Path

from fidtrack.vision.app.cluster import add_cluster_arguments


def add_arguments(p):
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (CSV, PNG, summary.json)")
    p.add_argument("--trials", type=int, default=30, help="Monte-Carlo trials per case (default 30)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the Monte-Carlo trials")
    p.add_argument("--max-iter", type=int, default=5000, help="PRA iteration cap (default 5000)")
    p.add_argument("--tol", type=float, default=1e-12, help="PRA: stop at this relative decrease of F")
    add_cluster_arguments(p)
    add_force_argument(p, "an existing --out folder of other files")


def run(args) -> int:
    from fidtrack.vision.app.commands.common import check_output_dir

    check_output_dir(args.out, "--out", "pra-curves", force=args.force)
    from fidtrack.vision.errors import UsageError
    from fidtrack.vision.app.pra_curves import run_curves

    if args.trials < 1 or args.max_iter < 1 or not args.tol >= 0:
        raise UsageError("--trials and --max-iter must be >= 1 and --tol >= 0")
    s = run_curves(args.out, trials=args.trials, seed=args.seed, pra_iter=args.max_iter, tol=args.tol,
                   progress=sys.stderr.isatty(), workers=args.workers, scheduler=args.scheduler)
    print("median iterations to converge (median over cases): " +
          ", ".join(f"{k} {v:g}" for k, v in s["overall_median_iterations"].items()))
    print(f"pra-curves: wrote {Path(args.out) / 'curves.csv'}, trials.csv, summary.json and PNG plots")
    return 0
