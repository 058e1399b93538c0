"""TUM trajectories (the TUM RGB-D benchmark's format, what evo reads: ``evo_ape tum truth.tum dukf.tum``):
the one reader and the one writer, for ``live --tum``, ``track --tum`` and ``slam``'s trajectories.

One line per pose: ``timestamp tx ty tz qx qy qz qw`` (seconds, metres; the rotation as a unit quaternion,
x y z w), after one ``#`` header line. fidtrack's poses are planar: ``tz = 0`` and a rotation by ``yaw`` about
z. The leader's relative pose track of ``live`` and ``track`` is the leader's body frame B1 in the follower's
B2: ``tx = e12 cos alpha12``, ``ty = e12 sin alpha12``, ``yaw = theta12`` (:meth:`TumWriter.write`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fidtrack.vision.io.scans import LogError

#: the first line of every TUM file fidtrack writes
HEADER = "# timestamp tx ty tz qx qy qz qw\n"


def tum_line(t: float, x: float, y: float, yaw: float) -> str:
    """One TUM line of a planar pose: ``t`` s, ``x``, ``y`` m, ``yaw`` rad (about z)."""
    return (f"{t:.9f} {x:.9f} {y:.9f} 0.0 0.0 0.0 "
            f"{math.sin(yaw / 2):.12f} {math.cos(yaw / 2):.12f}\n")


class TumFile:
    """One TUM trajectory file, its header first, then one flushed line per pose as poses arrive."""

    def __init__(self, path):
        self.path = Path(path)
        self._fh = self.path.open("w", encoding="utf-8", buffering=1)
        self._fh.write(HEADER)

    def write(self, t: float, x: float, y: float, yaw: float) -> None:
        """Append the planar pose (``t`` s, ``x``, ``y`` m, ``yaw`` rad)."""
        self._fh.write(tum_line(float(t), float(x), float(y), float(yaw)))

    def close(self) -> None:
        self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def write_tum(path, times, poses) -> None:
    """A whole trajectory: ``times`` (K,) s and ``poses`` (K, 3) ``x, y, yaw`` (m, m, rad)."""
    with TumFile(path) as f:
        for t, (x, y, yaw) in zip(times, poses):
            f.write(t, x, y, yaw)


class TumWriter:
    """Per-track TUM files in a folder (``DIR/<name>.tum``), each opened at its first pose."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._files: dict = {}

    def _file(self, name: str) -> TumFile:
        f = self._files.get(name)
        if f is None:
            f = self._files[name] = TumFile(self.folder / f"{name}.tum")
        return f

    def write(self, name: str, t: float, z) -> None:
        """The planar relative state ``z`` = (e12 m, alpha12 rad, theta12 rad, ...) at ``t`` s, as the pose of
        the leader's B1 in the follower's B2."""
        e, alpha, theta = float(z[0]), float(z[1]), float(z[2])
        self._file(name).write(t, e * math.cos(alpha), e * math.sin(alpha), theta)

    def write_pose(self, name: str, t: float, x: float, y: float, yaw: float) -> None:
        """A planar pose (``x``, ``y`` m, ``yaw`` rad) at ``t`` s."""
        self._file(name).write(t, x, y, yaw)

    def close(self) -> None:
        for f in self._files.values():
            f.close()


def read_table(path, what: str, need: str) -> list[list[float]]:
    """The first 8 numbers of every data line of a whitespace table (``#`` comments and blank lines skipped):
    TUM trajectories and relation files.

    Parameters
    ----------
    path : the file.
    what : what the file is, for the messages ("trajectory", "relations").
    need : the 8 fields' names, for the messages.

    Raises
    ------
    LogError : the file is missing, holds no data line, or a line with fewer than 8 fields (its number named).
    """
    p = Path(path)
    if not p.is_file():
        raise LogError(f"{p}: no such {what} file")
    rows = []
    with open(p, encoding="utf-8") as fh:
        for line_no, line in enumerate(fh, 1):
            s = line.split()
            if not s or s[0].startswith("#"):
                continue
            if len(s) < 8:
                raise LogError(f"{p}:{line_no}: a {what} line needs 8 fields ({need}), got {len(s)}")
            rows.append([float(v) for v in s[:8]])
    if not rows:
        raise LogError(f"{p}: no {what} lines")
    return rows


def read_tum(path) -> np.ndarray:
    """(K, 4) ``time, x, y, yaw`` (s, m, m, rad) from a TUM trajectory (``t x y z qx qy qz qw``; yaw from the
    quaternion)."""
    return np.array([(t, x, y, math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz)))
                     for t, x, y, _z, qx, qy, qz, qw in read_table(path, "trajectory", "t x y z qx qy qz qw")],
                    float)


__all__ = ["HEADER", "TumFile", "TumWriter", "read_table", "read_tum", "tum_line", "write_tum"]
