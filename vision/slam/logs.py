"""Laser log readers: CARMEN logs (FLASER, RLASER, ROBOTLASER1, ODOM), TUM trajectories, relation files.

Every reader returns plain numpy data; a malformed line is reported with its line number and skipped
(counted in :attr:`LaserLog.skipped`), never silently dropped. A log with no laser line is an error
(:class:`LogError`, CLI exit 2) that names what was expected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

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


def _flaser(tok: list[str], line_no: int, max_range: float, kind: str) -> Scan:
    n = int(tok[1])
    if n <= 0:
        raise ValueError(f"num_readings {n} <= 0")
    need = 2 + n + 6 + 1
    if len(tok) < need:
        raise ValueError(f"{kind} with {n} readings needs at least {need} fields, got {len(tok)}")
    r = np.array(tok[2:2 + n], float)
    x, y, th, ox, oy, oth = (float(v) for v in tok[2 + n:8 + n])
    t = float(tok[8 + n])
    vals = np.r_[r, x, y, th, ox, oy, oth, t]
    if not np.isfinite(vals).all():
        raise ValueError("non-finite number")
    r = np.where((r >= max_range) | (r <= 0), np.nan, r)
    # beams spread evenly over 180 degrees, first and last at the ends, counter-clockwise
    fov = math.pi
    a = np.linspace(-fov / 2, fov / 2, n) if n > 1 else np.zeros(1)
    offset = np.zeros(3) if kind == "FLASER" else np.array([0.0, 0.0, math.pi])  # RLASER looks backwards
    return Scan(r, a, t, np.array([ox, oy, oth]), max_range, offset, kind, line_no)


def _robotlaser1(tok: list[str], line_no: int) -> Scan:
    # ROBOTLASER1 laser_type start_angle fov angular_res max_range accuracy remission_mode n r_1..r_n
    #   n_rem rem_1..rem_k laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv fsd ssd turn ts host lts
    start, fov, _res, max_range = (float(v) for v in tok[2:6])
    n = int(tok[8])
    if n <= 0:
        raise ValueError(f"num_readings {n} <= 0")
    r = np.array(tok[9:9 + n], float)
    k = int(tok[9 + n])
    base = 10 + n + k
    need = base + 12
    if len(tok) < need:
        raise ValueError(f"ROBOTLASER1 with {n} readings and {k} remissions needs {need} fields, got {len(tok)}")
    lx, ly, lth, rx, ry, rth = (float(v) for v in tok[base:base + 6])
    t = float(tok[base + 11])
    if not (np.isfinite(r).all() and all(math.isfinite(v) for v in (start, fov, max_range, lx, ly, lth, rx, ry,
                                                                        rth, t))):
        raise ValueError("non-finite number")
    r = np.where((r >= max_range) | (r <= 0), np.nan, r)
    a = start + np.arange(n) * (fov / (n - 1) if n > 1 else 0.0)
    # the laser pose in the robot frame, from the two world poses
    c, s = math.cos(rth), math.sin(rth)
    dx, dy = lx - rx, ly - ry
    off = np.array([c * dx + s * dy, -s * dx + c * dy, math.remainder(lth - rth, 2 * math.pi)])
    return Scan(r, a, t, np.array([rx, ry, rth]), max_range, off, "ROBOTLASER1", line_no)


def read_carmen(path, max_range: float = 80.0) -> LaserLog:
    """Read a CARMEN log: FLASER / RLASER (old format, 180-degree scans) and ROBOTLASER1 scans, ODOM poses.

    Parameters
    ----------
    path : str or Path, the log file.
    max_range : FLASER/RLASER ranges at or above it are no return (metres; ROBOTLASER1 carries its own).

    Returns
    -------
    LaserLog

    Raises
    ------
    LogError : the file is missing or empty, or holds no laser line (FLASER, RLASER or ROBOTLASER1).
    """
    p = Path(path)
    if not p.is_file():
        raise LogError(f"{p}: no such log file")
    scans, skipped, odo = [], [], []
    counts = {"FLASER": 0, "RLASER": 0, "ROBOTLASER1": 0, "ODOM": 0, "ignored": 0, "skipped": 0}
    n_lines = 0
    with open(p, encoding="utf-8", errors="replace") as fh:
        for line_no, line in enumerate(fh, 1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            n_lines += 1
            tok = s.split()
            kind = tok[0]
            try:
                if kind in ("FLASER", "RLASER"):
                    scans.append(_flaser(tok, line_no, max_range, kind))
                elif kind == "ROBOTLASER1":
                    scans.append(_robotlaser1(tok, line_no))
                elif kind == "ODOM":
                    vals = [float(v) for v in tok[1:4]] + [float(tok[7])]
                    if not all(math.isfinite(v) for v in vals):
                        raise ValueError("non-finite number")
                    odo.append((vals[3], vals[0], vals[1], vals[2]))
                else:
                    counts["ignored"] += 1
                    continue
                counts[kind] += 1
            except (ValueError, IndexError) as e:
                skipped.append((line_no, f"malformed {kind} line: {e}"))
                counts["skipped"] += 1
    if n_lines == 0:
        raise LogError(f"{p}: empty log (expected CARMEN FLASER, RLASER or ROBOTLASER1 laser lines)")
    if not scans:
        raise LogError(f"{p}: no laser line among {n_lines} records (expected CARMEN FLASER, RLASER or "
                       f"ROBOTLASER1 lines; {counts['skipped']} malformed)")
    return LaserLog(str(p), scans, skipped, counts, np.array(odo, float).reshape(-1, 4))


def read_rosbag(path, scan_topic: str | None = None, odom_topic: str | None = None) -> LaserLog:
    """Read sensor_msgs/LaserScan and nav_msgs/Odometry from a ROS 1 or ROS 2 bag (needs ``rosbags``; opened
    and its topics chosen by :mod:`fidtrack.vision.bagio`, the package's one bag reader helper).

    Each topic is the one given, else the bag's only one (several: an error naming them; the odometry may be
    absent). Each scan takes the odometry pose interpolated at its time (the nearest one outside the
    odometry span); stamps are the header stamps (the bag's receive time where a stamp is zero).
    """
    from fidtrack.vision.bagio import connections, open_bag, stamp

    p = Path(path)
    raw, odo = [], []
    reader = open_bag(p)
    try:
        cs = connections(reader, p, ("sensor_msgs/msg/LaserScan",), scan_topic, "sensor_msgs/LaserScan",
                         "--scan-topic", required=False)
        co = connections(reader, p, ("nav_msgs/msg/Odometry",), odom_topic, "nav_msgs/Odometry", "--odom-topic",
                         required=False)
        if not cs:
            raise LogError(f"{p}: no sensor_msgs/LaserScan topic")
        for conn, t_ns, data in reader.messages(connections=cs + co):
            msg = reader.deserialize(data, conn.msgtype)
            t = stamp(msg, t_ns)
            if conn.msgtype.endswith("LaserScan"):
                r = np.asarray(msg.ranges, float)
                a = msg.angle_min + np.arange(len(r)) * msg.angle_increment
                r = np.where(~np.isfinite(r) | (r >= msg.range_max) | (r < max(msg.range_min, 1e-6)), np.nan, r)
                raw.append((t, r, a, float(msg.range_max)))
            else:
                q = msg.pose.pose.orientation
                yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
                odo.append((t, msg.pose.pose.position.x, msg.pose.pose.position.y, yaw))
    finally:
        reader.close()
    if not raw:
        raise LogError(f"{p}: no sensor_msgs/LaserScan messages")
    odo = np.array(sorted(odo), float).reshape(-1, 4)
    scans = []
    for t, r, a, mr in raw:
        if len(odo):
            th = np.unwrap(odo[:, 3])
            pose = np.array([np.interp(t, odo[:, 0], odo[:, 1]), np.interp(t, odo[:, 0], odo[:, 2]),
                             math.remainder(float(np.interp(t, odo[:, 0], th)), 2 * math.pi)])
        else:
            pose = np.zeros(3)
        scans.append(Scan(r, a, t, pose, mr, np.zeros(3), "LaserScan", 0))
    return LaserLog(str(p), scans, [], {"LaserScan": len(raw), "Odometry": len(odo), "skipped": 0}, odo)


def read_log(path, scan_topic: str | None = None, odom_topic: str | None = None, **kw) -> LaserLog:
    """A CARMEN text log (``kw``: :func:`read_carmen`'s options), or a ROS bag (``.bag`` file or a ROS 2 bag
    folder) with its laser and odometry topics (each the bag's only one when not given)."""
    p = Path(path)
    if p.suffix in (".bag", ".db3", ".mcap") or p.is_dir():
        return read_rosbag(p, scan_topic, odom_topic)
    if scan_topic or odom_topic:
        raise LogError(f"{p}: --scan-topic and --odom-topic are for ROS bags")
    return read_carmen(p, **kw)


def _table(path, what: str, need: str):
    """``(line number, 8 floats)`` of every data line of a whitespace table (``#`` comments, blank lines skipped)."""
    p = Path(path)
    if not p.is_file():
        raise LogError(f"{p}: no such {what} file")
    rows = []
    for line_no, line in enumerate(open(p, encoding="utf-8"), 1):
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
    """(K, 4) ``time, x, y, yaw`` from a TUM trajectory (``t x y z qx qy qz qw``; yaw from the quaternion)."""
    return np.array([(t, x, y, math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz)))
                     for t, x, y, _z, qx, qy, qz, qw in _table(path, "trajectory", "t x y z qx qy qz qw")], float)


def read_relations(path) -> np.ndarray:
    """(K, 5) ``t1, t2, x, y, yaw``: the pose at t2 in the frame of the pose at t1 (Kuemmerle et al. 2009)."""
    return np.array([(t1, t2, x, y, yaw) for t1, t2, x, y, _z, _r, _p, yaw in
                     _table(path, "relations", "t1 t2 x y z roll pitch yaw")], float)
