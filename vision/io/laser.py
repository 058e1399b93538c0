"""A laser log by its path: a CARMEN text log (:func:`fidtrack.vision.io.carmen.read_carmen`) or a ROS bag
(:func:`fidtrack.vision.io.bags.laser_log_from_bag`), what ``fidtrack slam LOG`` reads."""

from __future__ import annotations

from pathlib import Path

from fidtrack.vision.io.bags import laser_log_from_bag
from fidtrack.vision.io.carmen import read_carmen
from fidtrack.vision.io.scans import LaserLog, LogError


def read_log(path, scan_topic: str | None = None, odom_topic: str | None = None, **kw) -> LaserLog:
    """A CARMEN text log (``kw``: :func:`~fidtrack.vision.io.carmen.read_carmen`'s options), or a ROS bag
    (``.bag`` file or a ROS 2 bag folder) with its laser and odometry topics (each the bag's only one when not
    given).

    Raises
    ------
    LogError : the log cannot be used, or topics are given for a text log.
    """
    p = Path(path)
    if p.suffix in (".bag", ".db3", ".mcap") or p.is_dir():
        return laser_log_from_bag(p, scan_topic, odom_topic)
    if scan_topic or odom_topic:
        raise LogError(f"{p}: --scan-topic and --odom-topic are for ROS bags")
    return read_carmen(p, **kw)


__all__ = ["read_log"]
