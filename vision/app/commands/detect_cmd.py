"""``fidtrack detect``: decode faces in files and folders of images, one JSON line per image."""

from __future__ import annotations

import sys

from fidtrack.vision.app.commands.common import add_force_argument


def add_arguments(p):
    p.add_argument("paths", nargs="+", metavar="PATH",
                   help="image files, folders and ROS bags (png, jpg, bmp, tif, pgm, ppm, webp)")
    p.add_argument("--recursive", action="store_true", help="scan folders recursively")
    p.add_argument("--topic", default=None, help="the image topic of a ROS bag among the paths")
    p.add_argument("--family", default=None, help="marker family (default: the structure's, else tag36h11)")
    p.add_argument("--structure", default=None, metavar="SPEC",
                   help="structure spec YAML/JSON: map ids to robots and faces, group faces per robot")
    p.add_argument("--calib", default=None, metavar="CALIB", help="OpenCV or ROS calibration YAML")
    p.add_argument("--marker-size", type=float, default=None, metavar="M",
                   help="code (black square) side in metres: adds T_cam_marker per marker (needs --calib)")
    p.add_argument("--backend", default="auto", help="auto | opencv | apriltag3 | hybrid")
    p.add_argument("--solver", default="lowe", help="pose solver with --calib --structure: lowe | pra | wls | ci "
                   "(Lowe and WLS fused) | sqpnp | ippe | ippe_square | iterative (default lowe)")
    p.add_argument("--corner-sigma", type=float, default=0.25, metavar="PX",
                   help="corner noise for the pose covariance, pixels (default 0.25)")
    p.add_argument("--out", default=None, metavar="results.jsonl",
                   help="append results here, skipping images already in it (default: stdout)")
    p.add_argument("--annotate", default=None, metavar="DIR", help="write annotated images here")
    p.add_argument("--jobs", type=int, default=1, metavar="N", help="worker processes")
    add_force_argument(p, "an existing --out (a fresh file instead of resuming) or --annotate folder")


def run(args) -> int:
    from pathlib import Path

    from fidtrack.vision.errors import UsageError
    from fidtrack.markers.registry import Registry
    from fidtrack.vision.app.commands.common import load_camera_arg, load_structure_arg
    from fidtrack.vision.camera.model import mount_text
    from fidtrack.vision.app.detect_run import DetectOptions, detect_paths

    if args.jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {args.jobs}")
    if args.marker_size is not None and not args.marker_size > 0:
        raise UsageError(f"--marker-size must be a positive length in metres, got {args.marker_size}")
    if args.marker_size is not None and args.calib is None:
        raise UsageError("--marker-size needs --calib (a pose needs the camera's intrinsics)")
    from fidtrack.vision.pose.robot import STRUCTURE_SOLVERS as SOLVERS

    if args.solver not in SOLVERS:
        raise UsageError(f"unknown --solver {args.solver!r}; use one of {', '.join(SOLVERS)}")
    if not args.corner_sigma > 0:
        raise UsageError(f"--corner-sigma must be positive, got {args.corner_sigma}")
    from fidtrack.vision.app.commands.common import check_output_dir, check_output_file

    # a text or JSON-lines file of other lines is load_done's to refuse, naming the first line that is no record
    check_output_file(args.out, "--out", "detect", accept=("detect", "text", "jsonl"), force=args.force)
    check_output_dir(args.annotate, "--annotate", "detect", kind="annotate", force=args.force)
    registry = Registry(load_structure_arg(args.structure)) if args.structure else None
    camera = load_camera_arg(args.calib) if args.calib else None
    if camera is not None and registry is not None:  # planar measurements follow: say which mount they assume
        print(f"fidtrack detect: {mount_text(camera)}", file=sys.stderr)
    opts = DetectOptions(family=args.family, backend=args.backend, registry=registry, camera=camera,
                         marker_size=args.marker_size, annotate_dir=Path(args.annotate) if args.annotate else None,
                         solver=args.solver, corner_sigma_px=args.corner_sigma)
    from fidtrack.vision.detect.detector import Detector

    Detector(family=opts.family, registry=registry, backend=opts.backend)  # bad family/backend: exit 2 now
    if args.force and args.out is not None and Path(args.out).is_file():
        Path(args.out).unlink()  # --force: a fresh file, not a resumed one
    s = detect_paths(args.paths, args.out, opts, recursive=args.recursive, jobs=args.jobs,
                     progress=sys.stderr.isatty(), stream=sys.stdout, topic=args.topic)
    print(f"fidtrack detect: {s.processed} image(s) processed, {s.failed} failed, {s.already_done} already in "
          f"{args.out or 'output'}, {s.skipped_non_images} non-image file(s) skipped, "
          f"{s.robot_pose_failures} robot and {s.marker_pose_failures} marker pose failure(s); faces: "
          + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in s.faces.items()), file=sys.stderr)
    for name, err in (s.failures + s.pose_failures_list)[:20]:
        print(f"  {name}: {err}", file=sys.stderr)
    return 1 if s.failed or s.robot_pose_failures or s.marker_pose_failures else 0


def interrupted(args) -> str | None:
    """What a Ctrl-C leaves: how many images are done in ``--out`` (a rerun resumes), None without ``--out``."""
    import json
    from pathlib import Path

    if args.out is None or not Path(args.out).is_file():
        return None
    last = {}
    for raw in Path(args.out).read_bytes().splitlines():
        try:
            rec = json.loads(raw)
        except ValueError:
            continue
        if isinstance(rec, dict) and "image" in rec:
            last[rec.get("path") or rec["image"]] = rec.get("ok")
    return f"{sum(1 for ok in last.values() if ok)} image(s) done in {args.out}; rerun the same command to resume"
