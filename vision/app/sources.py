"""Frame sources behind one interface, for ``fidtrack live``.

A source's ``read()`` returns the next :class:`Frame` (image BGR or gray
uint8, ``t`` in seconds, ``index``, ``name``), raises :class:`SourceEnded`
at the end of the stream, and :class:`SourceReadError` when a frame could not
be had this time (a camera that hiccups, a stream that stalls).
:class:`Retrying` wraps any source: a failed read is retried with exponential
back-off, and after ``max_retries`` failures in a row it gives up with a
:class:`SourceError` that says what happened.

* :class:`FolderSource`: image files of a folder, sorted by name; the
  timestamp is the file name when it is a number (seconds; milliseconds from
  13 digits, nanoseconds from 16), else the modification time. A file that
  is not a readable image is a frame with ``image=None`` and ``error`` set
  (the loop writes it and goes on: retrying a corrupt file cannot help).
* :class:`CaptureSource`: OpenCV ``VideoCapture`` over a video file, a camera
  index or a URL; files are timed by their frame position, live sources by the
  clock.
* :class:`BagSource`: the image topic of a ROS bag (:mod:`fidtrack.vision.io.bags`), timed by the message stamps.
* :class:`RenderSource`: the renderer's view of a leader-follower scenario
  (:func:`fidtrack.render.world.render_leader`), timed by the camera rate.

:func:`open_source` picks one from a ``--source`` string.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fidtrack.vision.errors import FidtrackError
from fidtrack.vision.io import bags
from fidtrack.vision.io.images import IMAGE_EXTENSIONS, ImageError, load_image


class SourceError(FidtrackError):
    """A frame source cannot be opened, or stopped delivering for good."""

    exit_code = 1


class SourceOpenError(SourceError):
    """The source cannot be opened at all (a bad ``--source``)."""

    exit_code = 2


class SourceReadError(SourceError):
    """One read failed; the source may recover (retried by :class:`Retrying`)."""


class SourceEnded(Exception):
    """The stream ended normally (not an error)."""


@dataclass
class Frame:
    """One frame: ``image`` BGR or grey (None when it could not be read, ``error`` then says why), ``t`` in
    seconds, its ``index`` in the stream and a ``name``."""

    image: np.ndarray | None
    t: float
    index: int
    name: str = ""
    error: str | None = None


_NUM = re.compile(r"^\d+(\.\d+)?$")


def timestamp_from_name(stem: str) -> float | None:
    """Seconds from a numeric file stem (13+ digits: milliseconds, 16+: nanoseconds); None otherwise."""
    if not _NUM.match(stem):
        return None
    v = float(stem)
    digits = len(stem.split(".")[0])
    return v / 1e9 if digits >= 16 else v / 1e3 if digits >= 13 else v


class FolderSource:
    """The images of a folder in name order."""

    def __init__(self, folder):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise SourceOpenError(f"{folder}: not a folder")
        self.files = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS)
        if not self.files:
            nested = sum(1 for p in self.folder.rglob("*") if p.suffix.lower() in IMAGE_EXTENSIONS)
            hint = (f"; its {nested} image(s) are in subfolders: give the subfolder as --source" if nested
                    else f" ({', '.join(IMAGE_EXTENSIONS)})")
            raise SourceOpenError(f"{folder}: no image files{hint}")
        stamps = [timestamp_from_name(p.stem) for p in self.files]
        self.times = stamps if all(s is not None for s in stamps) else [p.stat().st_mtime for p in self.files]
        self.i = 0

    def read(self) -> Frame:
        if self.i >= len(self.files):
            raise SourceEnded
        p, t = self.files[self.i], self.times[self.i]
        self.i += 1
        try:
            return Frame(load_image(p), float(t), self.i - 1, p.name)
        except ImageError as e:
            return Frame(None, float(t), self.i - 1, p.name, error=str(e))

    def close(self) -> None:
        pass


class CaptureSource:
    """OpenCV ``VideoCapture`` over a video file, a device index or a URL."""

    def __init__(self, spec, api: int | None = None):
        import cv2

        self.spec = spec
        self.is_file = isinstance(spec, (str, Path)) and Path(str(spec)).is_file()
        self.cap = cv2.VideoCapture(spec, cv2.CAP_ANY if api is None else api)
        if not self.cap.isOpened():
            self.cap.release()
            raise SourceOpenError(f"cannot open {spec!r} with OpenCV's VideoCapture")
        self.n = int(self.cap.get(cv2.CAP_PROP_FRAME_COUNT)) if self.is_file else -1
        self.fps = float(self.cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.i = 0
        self.t0 = time.monotonic()

    def read(self) -> Frame:
        ok, img = self.cap.read()
        if not ok or img is None:
            if self.is_file and (self.n <= 0 or self.i >= self.n):
                raise SourceEnded
            raise SourceReadError(f"{self.spec!r}: no frame delivered (frame {self.i})")
        t = self.i / self.fps if self.is_file and self.fps > 0 else time.monotonic() - self.t0
        self.i += 1
        return Frame(img, float(t), self.i - 1, f"{self.i - 1:06d}")

    def close(self) -> None:
        self.cap.release()


class RenderSource:
    """Rendered frames of a leader-follower scenario (the follower on its given path)."""

    def __init__(self, scenario: str = "standard", camera=None, spec=None, seed: int | None = None):
        from fidtrack.markers.structure import load_structure
        from fidtrack.render.renderer import SceneRenderer
        from fidtrack.vision.camera.model import CameraModel
        from fidtrack.vision.track.scenarios import load_scenario
        from fidtrack.vision.track.simulate import scenario_poses

        self.sc = load_scenario(scenario)
        self.cam = camera or CameraModel.default()
        self.spec = spec or load_structure()
        self.r = SceneRenderer(self.cam)
        self.rng = np.random.default_rng(self.sc.seed if seed is None else seed)
        self.poses = scenario_poses(self.sc)
        self.i = 0

    def read(self) -> Frame:
        from fidtrack.render.effects import CAMERA_LIKE
        from fidtrack.render.world import render_leader

        if self.i >= len(self.poses):
            raise SourceEnded
        t, leader, follower = self.poses[self.i]
        img = render_leader(self.r, self.spec, self.spec.robot_ids[0], leader, follower, CAMERA_LIKE, self.rng)
        self.i += 1
        return Frame(img, t, self.i - 1, f"render_{self.i - 1:06d}")

    def close(self) -> None:
        self.r.close()


class BagSource:
    """Image frames of one topic of a ROS bag (:mod:`fidtrack.vision.io.bags`), in bag order, timed by their header stamps."""

    def __init__(self, path, topic: str | None = None):
        self.path = Path(path)
        self.reader = bags.open_bag(path)
        try:
            self.conns = bags.connections(self.reader, path, bags.IMAGE_TYPES, topic, "image")
        except bags.BagError:
            self.reader.close()
            raise
        self.topic = self.conns[0].topic
        self._it = self.reader.messages(connections=self.conns)
        self.i = 0

    def read(self) -> Frame:
        try:
            conn, t_ns, raw = next(self._it)
        except StopIteration:
            raise SourceEnded from None
        self.i += 1
        name = f"{self.topic}#{self.i - 1}"
        try:
            msg = self.reader.deserialize(raw, conn.msgtype)
            t = bags.stamp(msg, t_ns)
            return Frame(bags.image_of(msg, conn.msgtype), t, self.i - 1, name)
        except ImageError as e:
            return Frame(None, t_ns * 1e-9, self.i - 1, name, error=str(e))

    def close(self) -> None:
        self.reader.close()


class Retrying:
    """Retry failed reads with exponential back-off; give up after ``max_retries`` failures in a row."""

    def __init__(self, source, max_retries: int = 5, backoff_s: float = 0.05, max_backoff_s: float = 2.0,
                 sleep=time.sleep):
        self.source, self.max_retries = source, int(max_retries)
        self.backoff_s, self.max_backoff_s, self.sleep = float(backoff_s), float(max_backoff_s), sleep
        self.retries = 0  # total, for the report

    def read(self) -> Frame:
        fails = 0
        while True:
            try:
                return self.source.read()
            except SourceReadError as e:
                fails += 1
                self.retries += 1
                if fails > self.max_retries:
                    raise SourceError(f"the source stopped delivering: {e} ({self.max_retries} retries, "
                                      "giving up)") from None
                self.sleep(min(self.backoff_s * 2 ** (fails - 1), self.max_backoff_s))

    def close(self) -> None:
        self.source.close()


def open_source(spec: str, topic: str | None = None):
    """A source from a ``--source`` string: ``render[:SCENARIO]``, a camera index (``0``), a ROS bag (a ``.bag``
    file or a ROS 2 bag folder; ``topic``: its image topic), a folder, a video file, or a URL (``rtsp://``,
    ``http://`` ...)."""
    s = str(spec)
    if s == "render" or s.startswith("render:"):
        return RenderSource(s.split(":", 1)[1] if ":" in s else "standard")
    if s.isdigit():
        return CaptureSource(int(s))
    p = Path(s)
    if bags.is_bag(p):
        return BagSource(p, topic)
    if topic is not None:
        raise SourceOpenError(f"--topic is for ROS bags; {s!r} is not a bag (.bag file or ROS 2 bag folder)")
    if p.is_dir():
        return FolderSource(p)
    if p.is_file() or "://" in s:
        return CaptureSource(s)
    if not p.exists() and (p.suffix or p.parent != Path(".")):  # it names a path: say that it is not there
        raise SourceOpenError(f"--source {s!r}: no such file or folder")
    raise SourceOpenError(f"--source {s!r}: not a folder, a video file, a ROS bag, a camera index, a URL or "
                          "render[:SCENARIO]")
