"""Argument helpers shared by commands (no heavy imports)."""

from __future__ import annotations

from fidtrack.vision.errors import UsageError


def load_camera_arg(path, width=None, height=None):
    """Camera from ``--camera/--calib`` (or the default), resized to ``--width/--height`` if given.

    Resizing scales K with the image (same field of view); a calibration's K is
    only rescaled when asked for, with both sizes proportional.
    """
    from fidtrack.vision.camera.files import load_camera
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.errors import CameraError

    cam = CameraModel.default() if path is None else load_camera(path)
    if width is None and height is None:
        return cam
    if width is None or height is None:
        raise UsageError("give both --width and --height")
    try:
        return cam.resized(width, height)
    except CameraError as e:
        raise UsageError(f"--width/--height: {e}") from None


def load_structure_arg(path):
    from fidtrack.markers.structure import load_structure

    return load_structure(path)


def add_effects_argument(p) -> None:
    """``--effects PROFILE.yaml``: render through a camera profile (:mod:`fidtrack.render.camera`)."""
    p.add_argument("--effects", default=None, metavar="PROFILE.yaml",
                   help="render through a camera profile: motion blur, rolling shutter, lighting, sensor noise, "
                        "defocus, Bayer, JPEG (a YAML file, or a shipped one: webcam, machine-vision, harsh; "
                        "docs/formats.md). Default: none, today's rendering")


def load_effects_arg(value):
    """The :class:`fidtrack.render.camera.CameraProfile` of ``--effects`` (None: none); a bad file is a
    UsageError (exit 2) naming the key."""
    if value is None:
        return None
    from fidtrack.render.camera.profile import load_profile

    return load_profile(value)


def add_force_argument(p, what: str = "the output") -> None:
    """``--force``: replace ``what`` even when it exists and is not this command's earlier output."""
    p.add_argument("--force", action="store_true",
                   help=f"replace {what} even when it exists and is not this command's earlier output "
                        "(default: such a file or folder is refused, nothing written)")


def check_output_file(path, option: str, command: str, accept=(), force: bool = False, marker: bytes | None = None):
    """Refuse to overwrite a file that is not this command's earlier output.

    Parameters
    ----------
    path : str or Path or None, the output file (None: nothing to check).
    option : str, the option that named it (``--out``), for the message.
    command : str, the command (``live``), for the message.
    accept : kinds of :func:`fidtrack.vision.io.kinds.sniff` this command may replace (its own output's kind).
    force : bool, replace whatever is there.
    marker : bytes, optional, for ``pdf`` and ``svg`` outputs: a byte string the command's own files contain.

    Returns
    -------
    FileKind or None : the existing file's kind (``missing`` when there is none), None when ``path`` is None.

    Raises
    ------
    UsageError : ``path`` is a folder, or an existing file of another kind (named as what it looks like), and
        ``force`` is false.
    """
    from pathlib import Path

    from fidtrack.vision.io.kinds import sniff

    if path is None:
        return None
    k = sniff(path)
    if k.kind == "folder":
        raise UsageError(f"{option} {path} is a folder; give a file name")
    if k.kind in ("missing", "empty", "special") or force:  # writing to /dev/stdout or a pipe loses nothing
        return k
    if k.kind in accept and (marker is None or marker in Path(path).read_bytes()):
        return k
    raise UsageError(f"{option} {path} exists and is {k.words}, not an output of `fidtrack {command}`: refusing "
                     "to overwrite it; give another file name, or --force to replace it")


#: per command with an output folder: (files only it writes, name patterns of everything it writes)
OUTPUT_FOLDERS = {
    "render": (("truth.jsonl", "render.json"), ("*.png", "truth.jsonl", "render.json", "*.tmp")),
    "sweep": (("sweep.json", "frames.jsonl"), ()),
    "eval": (("corners.csv",), ()),
    "track": (("steps.csv",), ()),
    "pra-curves": (("curves.csv", "trials.csv"), ()),
    "slam": (("scans.jsonl", "map.json"), ()),
    "demo": (("report.md", "report.html"), ()),
    "formation": (("formation.json",), ()),
    "report": (("calibration.json", "coverage.png"), ("*.png", "calibration.json")),
    "annotate": ((), ("*.png",)),
    "tum": ((), ("*.tum",)),
    "frames": ((), ("*.png",)),
}


def check_output_dir(path, option: str, command: str, kind: str | None = None, force: bool = False) -> None:
    """Refuse to write into a folder that holds files this command did not write.

    A folder is accepted when it does not exist, is empty, holds one of the files only this command writes
    (its earlier output: rerun into it), or holds only files with the names this command writes
    (:data:`OUTPUT_FOLDERS`).

    Parameters
    ----------
    path : str or Path or None, the output folder (None: nothing to check).
    option, command : str, the option and the command, for the message.
    kind : str, optional, the key of :data:`OUTPUT_FOLDERS` (default: ``command``).
    force : bool, write into it whatever it holds.

    Raises
    ------
    UsageError : ``path`` is a file, or a folder of other files, and ``force`` is false.
    """
    from fnmatch import fnmatch
    from pathlib import Path

    from fidtrack.vision.io.kinds import sniff

    if path is None:
        return
    p = Path(path)
    if p.exists() and not p.is_dir():
        if force:
            raise UsageError(f"{option} {path} is {sniff(p).words}, not a folder; --force does not replace a "
                             "file by a folder: remove it or give another name")
        raise UsageError(f"{option} {path} is {sniff(p).words}, not a folder; give a folder (new or empty)")
    if not p.is_dir() or force:
        return
    own, patterns = OUTPUT_FOLDERS[kind or command]
    entries = sorted(q.name for q in p.iterdir())
    if not entries or any(n in entries for n in own):
        return
    other = [n for n in entries if not any(fnmatch(n, pat) for pat in patterns)]
    if not other:
        return
    shown = ", ".join(other[:3]) + (", ..." if len(other) > 3 else "")
    raise UsageError(f"{option} {path} is a folder of {len(entries)} entries that are not `fidtrack {command}` "
                     f"output ({shown}): refusing to write into it; give a new or empty folder, or --force to "
                     "write into it anyway")


def count_records(path, key: str) -> int:
    """How many JSON lines of ``path`` are records with ``key`` (0 when there is no such file); reads only."""
    import json
    from pathlib import Path

    n = 0
    p = Path(path)
    if not p.is_file():
        return 0
    for raw in p.read_bytes().splitlines():
        try:
            rec = json.loads(raw)
        except ValueError:
            continue
        n += isinstance(rec, dict) and key in rec
    return n
