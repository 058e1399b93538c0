"""``fidtrack slam``: laser SLAM (scan matching, a pose graph, the line map) on a CARMEN log or a ROS bag."""

from __future__ import annotations

from fidtrack.vision.app.commands.common import add_force_argument

import argparse
import sys


def add_arguments(p):
    p.add_argument("log", help="CARMEN log (FLASER / RLASER / ROBOTLASER1 lines) or a ROS bag")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder: trajectory.tum, map.json, scans.jsonl, summary.json, plots")
    p.add_argument("--reference", default=None, metavar="REF.tum", help="reference trajectory: absolute error")
    p.add_argument("--relations", default=None, metavar="FILE", help="relations (t1 t2 x y z roll pitch yaw)")
    p.add_argument("--frontend", default="scan", choices=("scan", "lines"),
                   help="scan: correlative scan-to-map matching with loop closures and a pose graph; lines: the seed's "
                        "line-feature loop (--fusion, --refine, --joint-compatibility) (default: %(default)s)")
    p.add_argument("--optimizer", default="gtsam", choices=("gtsam", "gauss-newton"),
                   help="the scan front end's pose graph: GTSAM (pip install 'fidtrack[slam]') or the package's own "
                        "Gauss-Newton (default: %(default)s)")
    p.add_argument("--fusion", default=None, choices=("ci", "ekf"),
                   help="--frontend lines: fuse the map pose with dead reckoning by an EKF update (ekf) or by "
                        "covariance intersection (ci, the seed's eq. 17) (default: ekf)")
    p.add_argument("--backend", default="graph", choices=("none", "graph"),
                   help="graph: loop closures and a pose-graph optimisation after the incremental loop; "
                        "none: the incremental loop only (default: %(default)s)")
    p.add_argument("--refine", action=argparse.BooleanOptionalAction, default=None,
                   help="--frontend lines: refine the map pose by the scan's points against the map lines (default off: on the Intel "
                        "log it keeps the relation targets but triples the absolute error; docs/slam.md)")
    p.add_argument("--joint-compatibility", action="store_true",
                   help="--frontend lines: drop matches until the matched set is jointly compatible (measured worse; docs/slam.md)")
    p.add_argument("--max-range", type=float, default=None, metavar="M",
                   help="a CARMEN log's ranges at or above it are no return, m (default 80); not for a ROS bag, whose "
                        "LaserScan messages carry their own range_max")
    p.add_argument("--scan-topic", default=None, help="a ROS bag's sensor_msgs/LaserScan topic (default: its only one)")
    p.add_argument("--odom-topic", default=None, help="a ROS bag's nav_msgs/Odometry topic (default: its only one)")
    from fidtrack.vision.app.view.server import add_serve_arguments

    add_serve_arguments(p, "the map growing from the scans, the trajectory, the loop closures, the counters")
    add_force_argument(p, "an existing --out folder of other files")


def line_loop_options(args) -> tuple[str, bool, bool]:
    """``(fusion, refine, joint_compatibility)`` of the line-feature loop, their defaults where not given
    (ekf, off, off: ``SlamParams()``'s); refused (UsageError) when given with the scan front end, where they
    would do nothing."""
    from fidtrack.vision.errors import UsageError

    given = [o for o, v in (("--fusion", args.fusion), ("--refine", args.refine),
                            ("--joint-compatibility", args.joint_compatibility or None)) if v is not None]
    if args.frontend == "scan" and given:
        raise UsageError(f"{', '.join(given)}: options of the line-feature loop; give --frontend lines with them "
                         "(the default scan front end has no fusion, refinement or joint compatibility)")
    return args.fusion or "ekf", bool(args.refine), bool(args.joint_compatibility)


def run(args) -> int:
    from fidtrack.vision.app.commands.common import check_output_dir

    from fidtrack.vision.errors import UsageError

    args.fusion, args.refine, args.joint_compatibility = line_loop_options(args)
    from fidtrack.vision.app.view.server import check_pace, parse_address

    serve = parse_address(args.serve) if args.serve is not None else None
    check_pace(args.pace, serve, "slam")
    if args.frontend == "scan" and args.optimizer == "gtsam":
        from fidtrack.vision.slam.backend import require_gtsam

        require_gtsam()
    check_output_dir(args.out, "--out", "slam", force=args.force)
    from fidtrack.vision.app.slam_run import format_summary, run_log
    from fidtrack.vision.io.laser import read_log
    from fidtrack.vision.slam.mapper import MapperParams
    from fidtrack.vision.slam.slam import SlamParams

    from pathlib import Path

    log_path = Path(args.log)
    if args.max_range is not None and (log_path.suffix in (".bag", ".db3", ".mcap") or log_path.is_dir()):
        raise UsageError(f"--max-range is for CARMEN logs; {args.log} is a ROS bag, whose LaserScan messages carry "
                         "their own range_max (ranges at or above it are no return): drop --max-range")
    if args.max_range is not None and not args.max_range > 0:
        raise UsageError(f"--max-range must be a positive range in metres, got {args.max_range}")
    kw = {} if args.max_range is None else {"max_range": args.max_range}
    log = read_log(args.log, args.scan_topic, args.odom_topic, **kw)
    for n, why in log.skipped[:20]:
        print(f"fidtrack slam: {args.log}:{n}: {why} (skipped)", file=sys.stderr)
    if len(log.skipped) > 20:
        print(f"fidtrack slam: ... {len(log.skipped) - 20} more malformed lines skipped", file=sys.stderr)
    view = None
    if serve is not None:
        from fidtrack.vision.app.view.server import SlamView, announce

        view = SlamView(serve[0], serve[1], {"log": str(args.log), "scans": len(log.scans), "frontend": args.frontend,
                                             "optimizer": args.optimizer, "backend": args.backend}, pace=args.pace)
        announce(view, "slam", lambda m: print(m, file=sys.stderr, flush=True))
    s = None
    try:
        s = run_log(log, args.out, args.reference, args.relations, args.fusion,
                    SlamParams(refine=args.refine, joint_compatibility=args.joint_compatibility),
                    progress=sys.stderr.isatty(), backend=args.backend, frontend=args.frontend,
                    mapper=MapperParams(optimizer=args.optimizer), observer=None if view is None else view.publish)
    finally:
        if view is not None:
            view.finish(s)  # the page gets the summary, then the server stops with the run
    print(format_summary(s))
    return 0
