"""``fidtrack`` command line. Each command is a thin ``run(args)`` in :mod:`fidtrack.vision.app.commands`,
imported only when it runs; every :class:`FidtrackError` becomes one line on stderr
and the error's exit code (2 for bad arguments or input files, 3 for a missing package, 130 on Ctrl-C)."""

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
    "formation": ("formation_cmd", "a formation of N robots from vision alone: every follower renders, detects, "
                  "filters and steers"),
    "live": ("live_cmd", "detect, solve and track on a camera, a video, an image folder or the renderer"),
    "demo": ("demo_cmd", "run the main job on the embedded default and write a report"),
    "calibrate": ("calibrate_cmd", "print a ChArUco board, or calibrate a camera from photos or a video of it"),
    "slam": ("slam_cmd", "laser SLAM (scan matching, pose graph, line map) on a CARMEN log or ROS bag"),
    "bag": ("bag_cmd", "write a folder of frames as a ROS 1 or ROS 2 bag (sensor_msgs/Image, CameraInfo)"),
}


def version() -> str:
    """fidtrack's version from the installed package's metadata (``importlib.metadata``)."""
    from importlib.metadata import PackageNotFoundError, version as _version

    try:
        return _version("fidtrack")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


def closest(word: str, choices) -> str:
    """`` (did you mean X?)`` for the choice closest to ``word`` (difflib), or the empty string."""
    import difflib

    m = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1, cutoff=0.5)
    return f" (did you mean {m[0]!r}?)" if m else ""


class _HelpFormatter(argparse.HelpFormatter):
    """Help with every option's default: ``(default: X)`` appended unless the help already says ``default``
    (an option whose default is None or False, i.e. "not given", gets none)."""

    def _get_help_string(self, action):
        h = action.help or ""
        d = action.default
        if (d is None or d is False or d is argparse.SUPPRESS or "default" in h or not action.option_strings
                or isinstance(d, bool) and not h):
            return h
        return f"{h} (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors say which command, what was given and the closest valid word."""

    def __init__(self, *a, **kw):
        kw.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*a, **kw)

    def _check_value(self, action, value):
        if action.choices is not None and value not in action.choices:
            known = ", ".join(map(str, action.choices))
            if isinstance(action, argparse._SubParsersAction):
                what = "unknown command"
            elif action.option_strings:
                what = f"invalid {action.option_strings[-1]}"
            else:
                what = f"invalid {action.metavar or action.dest}"
            raise argparse.ArgumentError(None, f"{what} {value!r}{closest(value, action.choices)}; "
                                               f"choose from {known}")
        return super()._check_value(action, value)

    def error(self, message):
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")

    def option_strings(self) -> list[str]:
        """Every option string this parser accepts (``--family``, ``-h``, ...)."""
        return [o for a in self._actions for o in a.option_strings]


def unknown_options_message(parser, extras) -> str:
    """The line for options no parser took: the first unknown one and the closest option of that command."""
    bad = next((x for x in extras if x.startswith("-")), extras[0])
    opt = bad.split("=", 1)[0]
    sug = closest(opt, parser.option_strings()) if opt.startswith("-") else ""
    what = "unknown option" if opt.startswith("-") else "unexpected argument"
    more = f" (and {len(extras) - 1} more unrecognised argument(s): {' '.join(extras[1:])})" if len(extras) > 1 else ""
    return f"{what} {opt!r}{sug}{more}; see {parser.prog} --help"


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="fidtrack", description="Fiducial tracking of robots in formation.")
    p.add_argument("--version", action="version", version=f"fidtrack {version()}",
                   help="print fidtrack's version and exit")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, (mod, help_) in COMMANDS.items():
        sp = sub.add_parser(name, help=help_, description=help_)
        importlib.import_module(f"fidtrack.vision.app.commands.{mod}").add_arguments(sp)
        sp.set_defaults(_module=mod)
    return p


def subparsers(parser) -> dict:
    """``{command: its parser}`` of the top-level parser."""
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    return {}


def quiet_opencv() -> None:
    """OpenCV's own log lines (``[ WARN:0@...]``) off the terminal: its failures reach the user as our errors."""
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")  # read when cv2 is first imported
    cv2 = sys.modules.get("cv2")  # already imported (main called in a process that uses it): set it there;
    if cv2 is not None:  # otherwise the variable does it, and a command that needs no OpenCV never loads it
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)


def main(argv=None) -> int:
    quiet_opencv()
    parser = build_parser()
    args, extras = parser.parse_known_args(argv)
    if extras:  # name the command and the closest option it has, not the top-level usage
        sp = subparsers(parser).get(getattr(args, "command", None), parser)
        sp.print_usage(sys.stderr)
        print(f"{sp.prog}: error: {unknown_options_message(sp, extras)}", file=sys.stderr)
        return 2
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
    except KeyboardInterrupt:  # a resumable command says how far it got (its module's ``interrupted(args)``)
        how = getattr(importlib.import_module(f"fidtrack.vision.app.commands.{args._module}"), "interrupted", None)
        try:
            done = how(args) if how is not None else None
        except Exception:  # the count is a courtesy: never a traceback on the way out
            done = None
        print(f"fidtrack {args.command}: interrupted" + (f"; {done}" if done else ""), file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
