"""What a file looks like, from its first bytes: for refusing to overwrite or to read a file of the wrong kind.

:func:`sniff` names the fidtrack file kinds (a ``live`` or ``detect`` JSON-lines result, a render truth, a camera
calibration, a board file, a structure spec, a TUM trajectory, ...) and a few common others (an image, a PDF, a
video, a ROS bag), so a message can say "``pose.jsonl`` is a JSON-lines result of ``fidtrack live``, not a camera
calibration" instead of a parser's complaint about its first key.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

#: bytes read from the head of a file to tell its kind
HEAD_BYTES = 65536


@dataclass(frozen=True)
class FileKind:
    """A file's kind.

    Attributes
    ----------
    kind : str, a short name: ``missing``, ``folder``, ``empty``, ``live``, ``detect``, ``truth``, ``jsonl``,
        ``calibration``, ``board``, ``structure``, ``tum``, ``yaml``, ``json``, ``image``, ``pdf``, ``svg``, ``video``,
        ``bag``, ``text``, ``binary``, ``special`` (a device or a pipe, never read).
    words : str, the kind as a phrase for a message ("a JSON-lines result of `fidtrack live`").
    """

    kind: str
    words: str


def _yaml_kind(text: str) -> FileKind | None:
    import yaml

    body = text
    if body.startswith("%YAML"):  # OpenCV FileStorage: its !!opencv-matrix tags are not safe_load's
        return (FileKind("calibration", "an OpenCV camera calibration (FileStorage YAML)")
                if "camera_matrix" in body else FileKind("yaml", "an OpenCV FileStorage YAML file"))
    try:
        d = yaml.safe_load(body)
    except yaml.YAMLError:
        return None
    if not isinstance(d, dict):
        return None
    keys = set(d)
    if "camera_matrix" in keys and "image_width" in keys:
        return FileKind("calibration", "a ROS camera_info calibration (YAML)")
    if d.get("type") in ("charuco", "chessboard") and "squares_x" in keys:
        return FileKind("board", "a calibration board file (from `fidtrack calibrate board`)")
    if {"sides", "faces"} <= keys:
        return FileKind("structure", "a structure spec (YAML)")
    if "axes" in keys:
        return FileKind("yaml", "a sweep config (YAML)")
    names = ", ".join(sorted(map(str, keys))[:6])
    return FileKind("yaml", f"a YAML mapping (keys {names}{', ...' if len(keys) > 6 else ''})")


def _record_kind(rec: dict) -> FileKind:
    if "frame" in rec and "timings_ms" in rec:
        return FileKind("live", "a JSON-lines result of `fidtrack live`")
    if "image" in rec and "K" in rec and "T_B_C" in rec:
        return FileKind("truth", "a render truth file (truth.jsonl of `fidtrack render`)")
    if "image" in rec and "ok" in rec:
        return FileKind("detect", "a JSON-lines result of `fidtrack detect`")
    if "cell" in rec and "frames" in rec:
        return FileKind("jsonl", "a sweep's frames.jsonl (`fidtrack sweep`)")
    return FileKind("jsonl", "a JSON-lines file")


def _is_tum(lines: list[str]) -> bool:
    rows = [ln.split() for ln in lines if ln.strip() and not ln.startswith("#")]
    if not rows:
        return False
    try:
        return all(len(r) == 8 and [float(x) for x in r] for r in rows[:20])
    except ValueError:
        return False


def sniff(path: str | Path) -> FileKind:
    """The kind of the file (or folder) at ``path``, from its first :data:`HEAD_BYTES` bytes.

    Parameters
    ----------
    path : str or Path, the file.

    Returns
    -------
    FileKind : its short name and a phrase for messages; never raises for a file that cannot be read (its kind
        is then ``binary``).
    """
    p = Path(path)
    if p.is_dir():
        return FileKind("bag", "a ROS 2 bag (folder)") if (p / "metadata.yaml").is_file() else \
            FileKind("folder", "a folder")
    if not p.exists():
        return FileKind("missing", "no such file or folder")
    if not p.is_file():  # /dev/stdout, a named pipe: never read (reading a terminal would wait for input)
        return FileKind("special", "a device or a pipe")
    try:
        with p.open("rb") as fh:
            head = fh.read(HEAD_BYTES)
    except OSError:
        return FileKind("binary", "a file that cannot be read")
    if not head.strip():
        return FileKind("empty", "an empty file")
    if (head[:8] == b"\x89PNG\r\n\x1a\n" or head[:3] == b"\xff\xd8\xff" or head[:2] == b"BM"
            or head[:4] in (b"II*\x00", b"MM\x00*") or head[:4] == b"RIFF" and head[8:12] == b"WEBP"):
        return FileKind("image", "an image")
    if head[:5] == b"%PDF-":
        return FileKind("pdf", "a PDF document")
    if head[:13] == b"#ROSBAG V2.0\n":
        return FileKind("bag", "a ROS 1 bag")
    if head[:16] == b"SQLite format 3\x00":
        return FileKind("binary", "an SQLite database (a ROS 2 bag's .db3?)")
    if head[4:8] == b"ftyp" or head[:4] == b"\x1a\x45\xdf\xa3" or head[:4] == b"RIFF" and head[8:12] == b"AVI ":
        return FileKind("video", "a video file")
    if b"\x00" in head[:4096]:
        return FileKind("binary", "a binary file")
    text = head.decode("utf-8", errors="replace")
    if "<svg" in text[:2048]:
        return FileKind("svg", "an SVG image")
    lines = text.splitlines()
    first = next((ln for ln in lines if ln.strip()), "")
    if first.lstrip().startswith("{"):
        try:
            rec = json.loads(first)
        except ValueError:
            rec = None
        if isinstance(rec, dict):
            return _record_kind(rec)
        try:
            json.loads(text)
            return FileKind("json", "a JSON file")
        except ValueError:
            pass
    if _is_tum(lines[:-1] if len(head) == HEAD_BYTES else lines):
        return FileKind("tum", "a TUM trajectory")
    k = _yaml_kind(text) if len(head) < HEAD_BYTES or text.startswith("%YAML") else None
    if k is not None:
        return k
    return FileKind("text", f"a text file (first line: {first.strip()[:60]!r})")
