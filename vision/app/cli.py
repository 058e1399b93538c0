"""``fidtrack`` command line. Each command is a thin ``run(args)`` in :mod:`fidtrack.vision.app.commands`,
imported only when it runs; every :class:`FidtrackError` becomes one line on stderr
and the error's exit code (2 for bad arguments or input files)."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from fidtrack.vision.errors import FidtrackError

#: command -> (module in fidtrack.vision.app.commands, one-line help)
COMMANDS = {
    "detect": ("detect_cmd", "decode faces in image files and folders (one JSON line per image)"),
    "render": ("render_cmd", "render synthetic scenes with ground truth (truth.jsonl)"),
    "markers": ("markers_cmd", "write a printable sheet of a structure's faces (SVG or PDF)"),
    "pra-curves": ("pra_curves_cmd", "Monte-Carlo convergence curves of PRA beside Lowe"),
    "eval": ("eval_cmd", "render-and-detect evaluation of every pose solver over the envelope"),
    "sweep": ("sweep_cmd", "a design study: every combination of a config's axes rendered, detected and scored"),
    "track": ("track_cmd", "leader-follower tracking: DUKF, joint UKF and EKF on the same measurements"),
    "live": ("live_cmd", "detect, solve and track on a camera, a video, an image folder or the renderer"),
    "demo": ("demo_cmd", "run the main job on the embedded default and write a report"),
    "calibrate": ("calibrate_cmd", "print a ChArUco board, or calibrate a camera from photos or a video of it"),
    "slam": ("slam_cmd", "line-feature laser SLAM on a CARMEN log or ROS bag"),
    "bag": ("bag_cmd", "write a folder of frames as a ROS 1 or ROS 2 bag (sensor_msgs/Image, CameraInfo)"),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.print_usage(sys.stderr)
        self.exit(2, f"fidtrack: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="fidtrack", description="Fiducial tracking of robots in formation.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, (mod, help_) in COMMANDS.items():
        sp = sub.add_parser(name, help=help_, description=help_)
        importlib.import_module(f"fidtrack.vision.app.commands.{mod}").add_arguments(sp)
        sp.set_defaults(_module=mod)
    return p


def quiet_opencv() -> None:
    """OpenCV's own log lines (``[ WARN:0@...]``) off the terminal: its failures reach the user as our errors."""
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")  # read when cv2 is first imported
    import cv2

    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)


def main(argv=None) -> int:
    quiet_opencv()
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return int(importlib.import_module(f"fidtrack.vision.app.commands.{args._module}").run(args) or 0)
    except FidtrackError as e:
        print(f"fidtrack {args.command}: error: {e}", file=sys.stderr)
        return e.exit_code
    except OSError as e:  # a path the command cannot read or write (no such folder, no permission, disk full)
        where = f": {e.filename}" if getattr(e, "filename", None) else ""
        print(f"fidtrack {args.command}: error: {e.strerror or e}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fidtrack {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
