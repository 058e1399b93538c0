"""``fidtrack live``: detect -> pose -> filter on frames from a camera, a video, a folder or the renderer."""

from __future__ import annotations

import signal
import sys
import threading

from fidtrack.vision.app.commands.common import add_force_argument


def add_arguments(p):
    p.add_argument("--source", required=True, metavar="SRC",
                   help="camera index (0), video file, image folder, ROS bag (.bag or ROS 2 bag folder; --topic), URL "
                        "(rtsp://...), or render[:SCENARIO]")
    p.add_argument("--calib", default=None, metavar="FILE",
                   help="camera calibration (OpenCV YAML or ROS camera_info); default: the embedded camera")
    p.add_argument("--structure", default=None, metavar="SPEC", help="structure spec (default: embedded)")
    p.add_argument("--filter", default="dukf", help="dukf | ukf | ekf (default dukf)")
    p.add_argument("--odometry", default=None, metavar="FILE",
                   help="CSV of the follower's t, v2, w2 (sample and hold); default: zero inputs")
    p.add_argument("--out", default=None, metavar="results.jsonl", help="one JSON line per frame")
    p.add_argument("--record", default=None, metavar="VIDEO", help="annotated video (.avi: MJPG, else mp4v)")
    p.add_argument("--tum", default=None, metavar="DIR",
                   help="the leader's relative pose track per robot in TUM format (measured, filtered), for evo")
    p.add_argument("--max-frames", type=int, default=None, metavar="N",
                   help="stop after N frames (default: when the source ends, or on Ctrl-C)")
    p.add_argument("--retries", type=int, default=5, help="failed reads in a row before giving up (default 5)")
    p.add_argument("--topic", default=None, help="a ROS bag's image topic (sensor_msgs/Image or CompressedImage)")
    p.add_argument("--info-topic", default=None,
                   help="a ROS bag's camera_info topic (default: the bag's only one); used when --calib is not given")
    p.add_argument("--no-roi", action="store_true",
                   help="search every frame whole at full resolution (default: tracked robots in regions of "
                        "interest, with a reduced-resolution scan every 15 frames; see fidtrack.vision.pipeline)")
    p.add_argument("--serve", default=None, metavar="[HOST:]PORT",
                   help="serve a read-only live view of the run (the annotated frame, plots, counters) at "
                        "http://HOST:PORT/ (HOST default 127.0.0.1; PORT 0: a free one, printed); it stops with "
                        "the run")
    p.add_argument("--pace", type=float, nargs="?", const=1.0, default=None, metavar="SPEED",
                   help="play a folder, video or bag at SPEED times the rate of its timestamps (default 1 when "
                        "given; without --pace: as fast as the loop goes), to watch a replay with --serve")
    p.add_argument("--odometry-topic", default=None, metavar="TOPIC",
                   help="a ROS bag's nav_msgs/Odometry topic for the follower's (v2, w2), instead of --odometry")
    add_force_argument(p, "an existing --out, --record or --tum")


def camera_mismatch(a, b, rel: float = 1e-3) -> list[str]:
    """How two camera models differ (size, K, distortion), one line per difference; empty when they agree."""
    import numpy as np

    out = []
    if (a.width, a.height) != (b.width, b.height):
        out.append(f"image size {a.width}x{a.height} vs {b.width}x{b.height}")
    for name, (i, j) in (("fx", (0, 0)), ("fy", (1, 1)), ("cx", (0, 2)), ("cy", (1, 2)), ("skew", (0, 1))):
        if abs(a.K[i, j] - b.K[i, j]) > rel * max(abs(a.K[0, 0]), 1.0):
            out.append(f"{name} {a.K[i, j]:.6g} vs {b.K[i, j]:.6g}")
    n = max(a.dist.size, b.dist.size)
    da, db = np.pad(a.dist, (0, n - a.dist.size)), np.pad(b.dist, (0, n - b.dist.size))
    if not np.allclose(da, db, atol=1e-6, rtol=1e-3):
        out.append(f"distortion {np.round(da, 6).tolist()} vs {np.round(db, 6).tolist()}")
    return out


def roi_text(r: dict) -> str:
    """One line of the ROI counts: frames in ROIs, whole, scanned, fall-backs by reason."""
    why = ", ".join(f"{n} x {k}" for k, n in sorted(r["fallback_reasons"].items()))
    return (f"regions of interest: {r['roi_frames']} frames searched in ROIs, {r['full_frames']} whole, "
            f"{r['scan_frames']} reduced-resolution scans, {r['fallbacks']} fall-backs to the whole frame"
            + (f" ({why})" if why else ""))


def check_live_outputs(args) -> None:
    """Refuse, before anything runs, an ``--out``, ``--record`` or ``--tum`` that would overwrite something else.

    An earlier ``live`` result in ``--out`` is refused too (``live`` does not resume: its filters run over the
    frames in order, from the first), unless ``--force``.
    """
    from fidtrack.vision.app.commands.common import check_output_dir, check_output_file
    from fidtrack.vision.errors import UsageError
    from fidtrack.vision.io.kinds import sniff

    if args.out is not None and not args.force and sniff(args.out).kind == "live":
        with open(args.out, "rb") as fh:
            n = sum(1 for line in fh if line.strip())
        raise UsageError(f"--out {args.out} is a `fidtrack live` result of an earlier run ({n} frames): refusing "
                         "to overwrite it, and live does not resume (its filters run over the frames in order, "
                         "from the first); give another --out, or --force to replace it")
    check_output_file(args.out, "--out", "live", force=args.force)
    check_output_file(args.record, "--record", "live", accept=("video",), force=args.force)
    check_output_dir(args.tum, "--tum", "live", kind="tum", force=args.force)


def run(args) -> int:
    from fidtrack.vision.errors import UsageError
    from fidtrack.vision.app.commands.common import load_camera_arg, load_structure_arg
    from fidtrack.vision.app.live import load_odometry, run_live
    from fidtrack.vision.app.sources import Retrying, open_source
    from fidtrack.vision.track.filters import FILTERS

    if args.filter not in FILTERS:
        raise UsageError(f"unknown --filter {args.filter!r}; use dukf, ukf or ekf")
    if args.max_frames is not None and args.max_frames < 1:
        raise UsageError("--max-frames must be >= 1")
    serve = None
    if args.serve is not None:
        from fidtrack.vision.app.view.server import parse_address

        serve = parse_address(args.serve)
    if args.pace is not None and not args.pace > 0:
        raise UsageError("--pace must be > 0")
    check_live_outputs(args)
    from fidtrack.vision.camera.files import camera_from_bag
    from fidtrack.vision.io.bags import is_bag, odometry_from_bag

    bag = is_bag(args.source)
    if not bag and (args.info_topic or args.odometry_topic):
        raise UsageError("--info-topic and --odometry-topic are for a ROS bag --source")
    if args.odometry and args.odometry_topic:
        raise UsageError("give --odometry or --odometry-topic, not both")
    cam = load_camera_arg(args.calib) if (args.calib or not bag) else None
    if bag:
        bag_cam = camera_from_bag(args.source, args.info_topic)
        if cam is None:
            if bag_cam is None:
                print("live: warning: no --calib and no camera_info in the bag: the embedded default camera is "
                      "assumed", file=sys.stderr)
            cam = bag_cam or load_camera_arg(None)
        elif bag_cam is not None:
            for line in camera_mismatch(cam, bag_cam):
                print(f"live: warning: --calib and the bag's camera_info differ: {line}", file=sys.stderr)
    spec = load_structure_arg(args.structure)
    odo = (load_odometry(args.odometry) if args.odometry else
           odometry_from_bag(args.source, args.odometry_topic) if args.odometry_topic else None)
    src = Retrying(open_source(args.source, args.topic), max_retries=args.retries)
    # Ctrl-C ends the run between frames (the frame in hand is finished and written); a second one
    # interrupts at once
    stop = threading.Event()

    def on_sigint(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        s = run_live(src, cam, spec, args.filter, out=args.out, odometry=odo, record=args.record,
                     max_frames=args.max_frames, log=sys.stderr, stop=stop.is_set, tum=args.tum,
                     roi=not args.no_roi, serve=serve, pace=args.pace,
                     serve_info={"source": args.source, "calib": args.calib or "the embedded default camera"})
    except KeyboardInterrupt:  # the second Ctrl-C: run_live has flushed and closed everything on its way out
        s = None
    finally:
        signal.signal(signal.SIGINT, previous)
    if s is None or s["stopped"]:
        print(f"live: interrupted; results so far in {args.out}" if args.out else "live: interrupted",
              file=sys.stderr)
        return 0
    from fidtrack.vision.results import stages_text

    resets = ", ".join(f"{n} after {k.replace('_', ' ')}" for k, n in s["resets"].items() if n) or "none"
    print(f"live: {s['frames']} frames ({s['frames_with_robot']} with a robot, {s['unreadable_frames']} unreadable), "
          f"{s['fps']:.1f} fps, {s['retries']} retried reads, {s['failed_solves']} failed solves, {s['gated']} gated "
          f"and {s['relocked']} re-locked measurements, {s['refused_measurements']} refused, "
          f"{s['joseph_fallbacks']} Joseph-form updates, filter resets: {resets}"
          + (f"; {roi_text(s['roi'])}" if s.get("roi") else "; regions of interest off")
          + (f"; {stages_text(s)}" if s.get("stages_ms") else "")
          + (f"; wrote {args.out}" if args.out else ""))
    return 0
