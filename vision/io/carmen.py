"""CARMEN laser logs: FLASER, RLASER (old format, 180-degree scans), ROBOTLASER1 scans and ODOM poses.

:func:`read_carmen` returns a :class:`~fidtrack.vision.io.scans.LaserLog` of plain numpy data; a malformed line
is reported with its line number and skipped (counted in :attr:`LaserLog.skipped`), never silently dropped. A log
with no laser line is an error (:class:`~fidtrack.vision.io.scans.LogError`, CLI exit 2) that names what was
expected.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fidtrack.vision.io.scans import LaserLog, LogError, Scan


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


__all__ = ["read_carmen"]
