"""``fidtrack render``: synthetic frames and their ground truth."""

from __future__ import annotations

from fidtrack.vision.app.commands.common import add_effects_argument, add_force_argument

import sys

from fidtrack.vision.app.cluster import add_cluster_arguments


#: the board's place of ``--scenes floor`` (x m, y m, yaw deg, height m): a 5x3 board of 50 mm squares
#: (250 x 150 mm) lies centred and upright, seen whole by the default camera at its default mount (0.20 m up,
#: 0.10 m forward, looking level: the README's step 4)
FLOOR_DEFAULT = (0.70, 0.125, -90.0, 0.003)


def add_arguments(p):
    p.add_argument("--out", required=True, help="output folder (images + truth.jsonl)")
    p.add_argument("--count", type=int, default=None, help="frames to render (default per scene set)")
    p.add_argument("--seed", type=int, default=0, help="random seed: the same seed gives the same frames")
    p.add_argument("--width", type=int, default=None, help="image width (K scales with the image)")
    p.add_argument("--height", type=int, default=None, help="image height (give with --width)")
    p.add_argument("--camera", default=None, metavar="CALIB.yaml",
                   help="OpenCV FileStorage or ROS camera_info YAML (default: assets' 640x480 camera)")
    p.add_argument("--structure", default=None, metavar="SPEC", help="structure spec YAML/JSON")
    p.add_argument("--scenes", default="envelope", metavar="NAME",
                   help="scene set: envelope | side | far | random | clutter | calibration | floor (the board on "
                        "the ground, the photo of `fidtrack calibrate mount`)")
    p.add_argument("--board", default=None, metavar="BOARD.yaml",
                   help="ChArUco board for --scenes calibration and floor (from `fidtrack calibrate board`)")
    p.add_argument("--board-x", type=float, default=FLOOR_DEFAULT[0], metavar="M",
                   help="--scenes floor: board origin (its printed top-left chessboard corner) ahead of the robot "
                        "centre, m, as `calibrate mount --board-x`")
    p.add_argument("--board-y", type=float, default=FLOOR_DEFAULT[1], metavar="M",
                   help="--scenes floor: ... to the left of it, m")
    p.add_argument("--board-yaw", type=float, default=FLOOR_DEFAULT[2], metavar="DEG",
                   help="--scenes floor: board x axis from the robot's forward axis, counter-clockwise from above, "
                        "deg (-90: upright for the camera)")
    p.add_argument("--board-height", type=float, default=FLOOR_DEFAULT[3], metavar="M",
                   help="--scenes floor: height of the printed surface above the ground, m")
    p.add_argument("--noise", type=float, default=0.0, metavar="SIGMA", help="Gaussian noise, grey levels")
    p.add_argument("--blur", type=float, default=0.0, metavar="PX", help="Gaussian blur sigma, pixels")
    p.add_argument("--exposure", type=float, default=1.0, metavar="GAIN",
                   help="gain on the rendered intensity (1: none; < 1 darker, > 1 brighter, clipped at white)")
    p.add_argument("--gamma", type=float, default=1.0, metavar="G",
                   help="output = input ** (1 / G) on [0, 1], after the gain (1: none)")
    p.add_argument("--supersample", type=int, default=2, help="antialiasing factor (1 = off)")
    add_effects_argument(p)
    add_cluster_arguments(p)
    add_force_argument(p, "an existing --out folder of other files")


def run(args) -> int:
    from fidtrack.vision.app.commands.common import check_output_dir

    check_output_dir(args.out, "--out", "render", force=args.force)
    from fidtrack.vision.errors import UsageError
    from fidtrack.render.effects import Effects
    from fidtrack.render.scenes import SCENE_SETS
    from fidtrack.vision.app.commands.common import load_camera_arg, load_structure_arg
    from fidtrack.vision.app.render_run import render_to_dir

    if args.scenes not in SCENE_SETS:
        raise UsageError(f"unknown scene set {args.scenes!r}; known: {', '.join(SCENE_SETS)}")
    cam = load_camera_arg(args.camera, args.width, args.height)
    spec = load_structure_arg(args.structure)
    board = None
    if args.scenes in ("calibration", "floor"):
        from fidtrack.vision.camera.calibration import load_board

        if args.board is None:
            raise UsageError(f"--scenes {args.scenes} needs --board board.yaml "
                             "(write one with `fidtrack calibrate board --out board.pdf`)")
        board = load_board(args.board)
    elif args.board is not None:
        raise UsageError("--board is only used with --scenes calibration or floor")
    place = (args.board_x, args.board_y, args.board_yaw, args.board_height)
    if args.scenes != "floor" and place != FLOOR_DEFAULT:
        raise UsageError("--board-x/--board-y/--board-yaw/--board-height are only used with --scenes floor")
    import math

    floor = (place[0], place[1], math.radians(place[2]), place[3]) if args.scenes == "floor" else None
    from fidtrack.vision.app.commands.common import load_effects_arg

    profile = load_effects_arg(args.effects)
    if profile is not None and (args.noise, args.blur, args.exposure, args.gamma) != (0.0, 0.0, 1.0, 1.0):
        raise UsageError("--effects models the camera itself: give it without --noise, --blur, --exposure, --gamma")
    try:
        fx = Effects(noise_sigma=args.noise, blur_sigma=args.blur, exposure=args.exposure, gamma=args.gamma)
    except Exception as e:
        raise UsageError(str(e)) from None
    res = render_to_dir(args.out, args.scenes, args.count, args.seed, cam, spec, fx,
                        supersample=args.supersample, progress=sys.stderr.isatty(), board=board,
                        workers=args.workers, scheduler=args.scheduler, floor=floor, profile=profile)
    print(f"rendered {res['rendered']} frame(s) ({res['skipped']} already there) -> {res['truth']}")
    return 0


def interrupted(args) -> str:
    """What a Ctrl-C leaves: the frames done in ``--out`` (a rerun renders only the others)."""
    from pathlib import Path

    from fidtrack.vision.app.commands.common import count_records

    n = count_records(Path(args.out) / "truth.jsonl", "image")
    return f"{n} frame(s) done in {args.out}; rerun the same command to resume"
