"""Laser logs as plain data: the :class:`Scan` and :class:`LaserLog` records every laser reader returns (CARMEN
logs: :mod:`fidtrack.vision.io.carmen`; ROS bags: :func:`fidtrack.vision.io.bags.laser_log_from_bag`), and
:class:`LogError` for a laser log, trajectory or relations file that cannot be used (CLI exit 2).

The SLAM (:mod:`fidtrack.vision.slam`) only consumes these records; it reads no file.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fidtrack.vision.errors import UsageError


class LogError(UsageError):
    """A laser log, trajectory or relations file cannot be used (CLI exit 2)."""


@dataclass(frozen=True)
class Scan:
    """One laser scan with the robot's odometry pose at its time.

    Attributes
    ----------
    ranges : (N,) float array, metres; ``nan`` for no return (at or above ``max_range``, or <= 0).
    angles : (N,) float array, radians, beam bearings in the robot frame (x forward, y left, CCW).
    time : float, seconds (the log's timestamp).
    odom : (3,) float array, ``(x, y, yaw)`` of the raw odometry (metres, radians).
    max_range : float, metres.
    laser_offset : (3,) float array, ``(x, y, yaw)`` of the laser in the robot frame (metres, radians).
    source : str, the record type (``"FLASER"``, ``"RLASER"``, ``"ROBOTLASER1"``, ``"LaserScan"``).
    line_no : int, 1-based line of the log (0 when not from a text log).
    """

    ranges: np.ndarray
    angles: np.ndarray
    time: float
    odom: np.ndarray
    max_range: float
    laser_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    source: str = "FLASER"
    line_no: int = 0

    def points(self) -> np.ndarray:
        """(K, 2) Cartesian points of the valid returns in the robot frame (metres)."""
        ok = np.isfinite(self.ranges)
        r, a = self.ranges[ok], self.angles[ok] + self.laser_offset[2]
        return np.column_stack([r * np.cos(a), r * np.sin(a)]) + self.laser_offset[:2]


@dataclass
class LaserLog:
    """The result of reading a log: scans in file order, and what was skipped or ignored.

    ``skipped`` lists ``(line_no, reason)`` for every malformed line; ``counts`` counts records by type
    (``ignored`` for record types that carry no scan or odometry, e.g. PARAM, SYNC).
    """

    path: str
    scans: list
    skipped: list
    counts: dict
    odometry: np.ndarray  # (K, 4) ODOM records: time, x, y, yaw

    def __len__(self) -> int:
        return len(self.scans)


__all__ = ["LaserLog", "LogError", "Scan"]
