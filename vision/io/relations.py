"""Relation files (Kuemmerle et al. 2009, "On measuring the accuracy of SLAM algorithms"): one relative pose
per line, ``t1 t2 x y z roll pitch yaw`` (seconds, metres, radians), the pose at t2 in the frame of the pose
at t1; ``#`` comments and blank lines skipped (the table format of :func:`fidtrack.vision.io.tum.read_table`)."""

from __future__ import annotations

import numpy as np

from fidtrack.vision.io.tum import read_table


def read_relations(path) -> np.ndarray:
    """(K, 5) ``t1, t2, x, y, yaw``: the pose at t2 in the frame of the pose at t1 (s, s, m, m, rad).

    Raises
    ------
    LogError : the file is missing, holds no relation, or a line with fewer than 8 fields (its number named).
    """
    return np.array([(t1, t2, x, y, yaw) for t1, t2, x, y, _z, _r, _p, yaw in
                     read_table(path, "relations", "t1 t2 x y z roll pitch yaw")], float)


__all__ = ["read_relations"]
