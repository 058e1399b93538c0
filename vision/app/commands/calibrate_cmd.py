"""``fidtrack calibrate``: print a ChArUco board, or calibrate a camera from photos or a video of it.

* ``fidtrack calibrate board --out board.pdf``: the board (true scale, 100 mm
  scale bar, parameters on the page) and its description ``board.yaml``.
* ``fidtrack calibrate mount --image PHOTO --calib camera.yaml --board board.yaml --board-x X --board-y Y
  --board-yaw DEG``: the camera mount ``T_B_C`` from one photo of the board lying on the ground at a
  measured place in front of the robot, written into the calibration (or ``--out``).
* ``fidtrack calibrate --source DIR|VIDEO --board board.yaml --out camera.yaml``:
  detect the board in every frame, keep the views that add coverage, refuse
  (exit 2) when they are too few or leave parts of the image uncovered,
  calibrate, and write OpenCV YAML (``--ros``: also ROS camera_info) and,
  with ``--report DIR``, the report figures.
"""

from __future__ import annotations

import sys


def add_arguments(p):
    p.add_argument("action", nargs="?", choices=["board", "mount"],
                   help="`board`: write the printable board instead; `mount`: the camera mount from one photo")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="board: the PDF (board.pdf, plus board.yaml beside it); mount: the calibration with the "
                        "mount set (default: --calib itself); else the calibration YAML")
    p.add_argument("--force", action="store_true",
                   help="replace an existing --out, --ros or --report that is not this command's earlier output "
                        "(default: refused, nothing written)")
    g = p.add_argument_group("board", "`fidtrack calibrate board --out board.pdf`: the printable board")
    g.add_argument("--squares", default="7x5", metavar="NxM", help="squares across x down (default 7x5)")
    g.add_argument("--square", type=float, default=0.035, metavar="M", help="square side, metres (default 0.035)")
    g.add_argument("--marker", type=float, default=None, metavar="M",
                   help="marker side, metres (default 0.8 x --square)")
    g.add_argument("--dict", default="DICT_5X5_100", metavar="NAME", help="ArUco dictionary (default DICT_5X5_100)")
    g.add_argument("--paper", default="a4", choices=["a4", "letter"], help="paper size of the board PDF")
    c = p.add_argument_group("calibration", "`fidtrack calibrate --source DIR|VIDEO --board board.yaml --out "
                                            "camera.yaml`: the camera's intrinsics")
    c.add_argument("--source", default=None, metavar="DIR|VIDEO", help="folder of images or a video file")
    c.add_argument("--board", default=None, metavar="BOARD.yaml", help="the board file from `calibrate board`")
    c.add_argument("--ros", default=None, metavar="camera_info.yaml", help="also write ROS camera_info here")
    c.add_argument("--model", default="pinhole", choices=["pinhole", "rational", "fisheye"],
                   help="pinhole: k1 k2 p1 p2 k3; rational: + k4 k5 k6; fisheye: equidistant k1..k4")
    c.add_argument("--report", default=None, metavar="DIR", help="write per-view RMS, coverage and residual plots")
    c.add_argument("--min-views", type=int, default=10, metavar="N", help="refuse fewer views (default 10)")
    c.add_argument("--allow-uncovered", default=None, metavar="REGION,...",
                   help="accept these of the 3 x 3 image regions without views, for a camera that cannot see them "
                        "(top-left, top, top-right, left, centre, right, bottom-left, bottom, bottom-right; "
                        "default: every region needs views)")
    c.add_argument("--name", default=None, help="camera_name in the output (default: the output file's stem)")
    m = p.add_argument_group("mount (the board on the ground in front of the robot)",
                             "`fidtrack calibrate mount --image PHOTO --calib camera.yaml --board board.yaml "
                             "--board-x X --board-y Y --board-yaw DEG`: the camera mount T_B_C")
    m.add_argument("--image", default=None, metavar="PHOTO", help="one photo of the board, taken by the mounted camera")
    m.add_argument("--calib", default=None, metavar="CAMERA.yaml", help="the camera's calibration (OpenCV or ROS)")
    m.add_argument("--board-x", type=float, default=None, metavar="M",
                   help="board origin (its printed top-left chessboard corner) ahead of the robot centre, m")
    m.add_argument("--board-y", type=float, default=None, metavar="M", help="... to the left of it, m")
    m.add_argument("--board-yaw", type=float, default=None, metavar="DEG",
                   help="board x axis (its top edge, left to right) from the robot's forward axis, "
                        "counter-clockwise from above, deg (-90: the board upright for the camera)")
    m.add_argument("--board-height", type=float, default=0.0, metavar="M",
                   help="height of the printed surface above the ground (board thickness), m (default 0)")


def _board(args) -> int:
    from pathlib import Path

    from fidtrack.vision.errors import UsageError
    from fidtrack.vision.app.board_pdf import write_board_pdf
    from fidtrack.vision.camera.calibration import BoardSpec, parse_squares

    if args.out is None:
        raise UsageError("`calibrate board` needs --out board.pdf")
    if args.source is not None or args.board is not None:
        raise UsageError("`calibrate board` writes a board; --source/--board belong to `calibrate` without `board`")
    out = Path(args.out)
    if out.suffix.lower() != ".pdf":
        raise UsageError(f"--out must be a .pdf file, got {out.name!r}")
    sx, sy = parse_squares(args.squares)
    marker = args.marker if args.marker is not None else round(0.8 * args.square, 6)
    board = BoardSpec(squares_x=sx, squares_y=sy, square_length=args.square, marker_length=marker,
                      dictionary=args.dict)
    yaml_path = out.with_suffix(".yaml")
    from fidtrack.vision.app.board_pdf import CREATOR
    from fidtrack.vision.app.commands.common import check_output_file

    check_output_file(out, "--out", "calibrate board", accept=("pdf",), force=args.force, marker=CREATOR.encode())
    check_output_file(yaml_path, "the board file", "calibrate board", accept=("board",), force=args.force)
    write_board_pdf(board, out, args.paper, yaml_name=yaml_path.name)
    yaml_path.write_text(board.to_yaml())
    W, H = (v * 1000 for v in board.size_m)
    print(f"wrote {out} ({W:.0f} x {H:.0f} mm board on {args.paper}) and {yaml_path}; print at 100 % and check "
          "the 100 mm scale bar")
    return 0


def _frames(source):
    """(name, image) pairs of a folder of images or a video file, and the frame count if known."""
    from pathlib import Path

    from fidtrack.vision.errors import UsageError
    from fidtrack.vision.app.sources import (
        CaptureSource,
        FolderSource,
        SourceEnded,
        SourceReadError,
    )

    p = Path(source)
    if p.is_dir():
        src = FolderSource(p)
        n = len(src.files)
    elif p.is_file():
        src = CaptureSource(str(p))
        n = src.n if src.n > 0 else None
    elif not p.exists():
        raise UsageError(f"--source {source}: no such file or folder")
    else:
        raise UsageError(f"--source {source!r} is neither a folder of images nor a video file")

    def gen():
        try:
            while True:
                try:
                    f = src.read()
                except SourceEnded:
                    return
                except SourceReadError as e:
                    print(f"fidtrack calibrate: skipping a frame: {e}", file=sys.stderr)
                    continue
                yield f.name, f.image
        finally:
            src.close()

    return gen(), n


def _mount(args) -> int:
    import math

    from fidtrack.vision.errors import UsageError
    from fidtrack.vision.app.calibrate_mount import mount_from_photo

    missing = [o for o, v in (("--image", args.image), ("--calib", args.calib), ("--board", args.board),
                              ("--board-x", args.board_x), ("--board-y", args.board_y),
                              ("--board-yaw", args.board_yaw)) if v is None]
    if missing:
        raise UsageError(f"`calibrate mount` needs {', '.join(missing)} (docs/calibration.md, step 5)")
    from fidtrack.vision.app.commands.common import check_output_file

    check_output_file(args.out, "--out", "calibrate mount", accept=("calibration",), force=args.force)
    res, out = mount_from_photo(args.image, args.calib, args.board, args.board_x, args.board_y,
                                math.radians(args.board_yaw), args.board_height, out=args.out)
    T = res.T_B_C
    a = res.angles_deg()
    print(f"camera mount T_B_C from {res.corners} board corners (reprojection RMS {res.rms_px:.2f} px): "
          f"{T[0, 3]:.3f} m forward, {T[1, 3]:.3f} m left, {T[2, 3]:.3f} m up; pitch {a['pitch']:+.2f} deg "
          f"(down +), yaw {a['yaw']:+.2f} deg (left +), roll {a['roll']:+.2f} deg")
    print("T_B_C = " + " ".join(f"[{' '.join(f'{v:+.5f}' for v in row)}]" for row in T))
    print(f"wrote the mount into {out}")
    return 0


def run(args) -> int:
    if args.action == "board":
        return _board(args)
    if args.action == "mount":
        return _mount(args)
    from pathlib import Path

    from tqdm import tqdm

    from fidtrack.vision.errors import UsageError
    from fidtrack.vision.camera.calibration import (
        calibrate,
        check_coverage,
        detect_board,
        load_board,
        make_detector,
        select_views,
    )
    from fidtrack.vision.camera.files import save_camera_info, save_opencv_yaml
    from fidtrack.vision.io.calibration import write_camera_info, write_opencv_calibration
    from fidtrack.vision.io.images import to_gray8
    from fidtrack.vision.errors import CalibrationViewsError

    if args.source is None or args.board is None or args.out is None:
        raise UsageError("calibrate needs --source DIR|VIDEO and --board board.yaml and --out camera.yaml "
                         "(or `fidtrack calibrate board --out board.pdf` to print a board)")
    if args.min_views < 3:
        raise UsageError(f"--min-views must be >= 3, got {args.min_views}")
    from fidtrack.vision.app.commands.common import check_output_dir, check_output_file

    check_output_file(args.out, "--out", "calibrate", accept=("calibration",), force=args.force)
    check_output_file(args.ros, "--ros", "calibrate", accept=("calibration",), force=args.force)
    check_output_dir(args.report, "--report", "calibrate", kind="report", force=args.force)
    from fidtrack.vision.camera.calibration import parse_regions

    allow = parse_regions(args.allow_uncovered) if args.allow_uncovered else ()
    board = load_board(args.board)
    det = make_detector(board)
    frames, n = _frames(args.source)
    size, views, total = None, [], 0
    for name, img in tqdm(frames, total=n, unit="frame", desc="detect board", disable=not sys.stderr.isatty()):
        total += 1
        gray = to_gray8(img)
        hw = (gray.shape[1], gray.shape[0])
        if size is None:
            size = hw
        elif hw != size:
            raise UsageError(f"{name} is {hw[0]}x{hw[1]}, the frames before it {size[0]}x{size[1]}: "
                             "calibrate one camera at one resolution")
        v = detect_board(gray, board, name=name, detector=det)
        if v is not None:
            views.append(v)
    if size is None:
        raise UsageError(f"--source {args.source}: no frames")
    try:
        # on every view found: names the bare regions
        check_coverage(views, size, min_views=args.min_views, allow_uncovered=allow)
    except CalibrationViewsError:
        if args.report:  # the map of what was covered shows where the missing photos go
            from fidtrack.vision.app.calibrate_report import write_coverage

            Path(args.report).mkdir(parents=True, exist_ok=True)
            write_coverage(views, size, Path(args.report) / "coverage.png")
        raise
    keep = select_views(views, size)
    used = [views[i] for i in keep]
    res = calibrate(used, size, model=args.model, min_views=args.min_views, allow_uncovered=allow)
    out = Path(args.out)
    name = args.name or out.stem
    if args.model == "fisheye":
        write_opencv_calibration(out, res.K, res.dist, res.width, res.height, name=name, rms=res.rms,
                                 distortion_model="fisheye")
        if args.ros:
            write_camera_info(args.ros, res.K, res.dist, res.width, res.height, name=name,
                              distortion_model="equidistant", rms=res.rms)
    else:
        cam = res.camera(name=name)
        model = "rational_polynomial" if args.model == "rational" else "plumb_bob"
        save_opencv_yaml(cam, out, rms=res.rms, std=res.std, distortion_model=model, mount_placeholder=True)
        if args.ros:
            save_camera_info(cam, args.ros, rms=res.rms, std=res.std)
    files = [str(out)] + ([args.ros] if args.ros else [])
    if args.report:
        from fidtrack.vision.app.calibrate_report import write_report

        files += [str(f) for f in write_report(res, args.report, {"frames": total, "views_detected": len(views),
                                                                  "board": board.to_dict()})]
    s = res.summary()
    sd = res.std

    def pm(k):
        return f"{s[k]:.2f}" + (f" +- {sd[k]:.2f}" if k in sd else "")

    dist = " ".join(f"{k}={v:+.4f}" for k, v in s["dist"].items())
    print(f"calibrated ({args.model}) from {len(used)} views ({len(views)} of {total} frames show the board): "
          f"RMS {res.rms:.3f} px; fx {pm('fx')}, fy {pm('fy')}, cx {pm('cx')}, cy {pm('cy')} px; {dist}")
    print(f"wrote {', '.join(files)}" + ("" if args.model == "fisheye" else
                                        "; next, the camera mount: `fidtrack calibrate mount` or a tape "
                                        "(docs/calibration.md, step 5)"))
    return 0
