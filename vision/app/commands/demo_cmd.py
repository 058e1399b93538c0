"""``fidtrack demo``: the main job end to end on the embedded default (:mod:`fidtrack.vision.app.demo`)."""

from __future__ import annotations

from fidtrack.vision.app.commands.common import add_force_argument


def add_arguments(p):
    p.add_argument("--out", default="fidtrack-demo", help="report folder, relative to the current folder (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="random seed of every rendered scene and run")
    p.add_argument("--duration", type=float, default=5.0, help="seconds of the rendered tracking run")
    p.add_argument("--quiet", action="store_true", help="no progress on the terminal")
    p.add_argument("--no-roi", action="store_true",
                   help="the tracking run searches every frame whole (default: regions of interest)")
    add_force_argument(p, "an existing --out folder of other files")


def run(args) -> int:
    from fidtrack.vision.app.commands.common import check_output_dir

    check_output_dir(args.out, "--out", "demo", force=args.force)
    from fidtrack.vision.errors import UsageError
    from fidtrack.vision.app.demo import run_demo

    if not args.duration > 0:
        raise UsageError("--duration must be > 0")
    md, page = run_demo(args.out, seed=args.seed, duration=args.duration, progress=not args.quiet,
                         roi=not args.no_roi)
    print(f"demo report: {page.resolve()} (and {md.name} beside it)")
    return 0
