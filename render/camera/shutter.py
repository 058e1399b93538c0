"""The rolling shutter: each row read out at its own time, and the per-corner truth at its row's time.

Row ``r`` (0 at the top, ``H`` rows) is exposed over ``[t_r - T/2, t_r + T/2]`` with (docs/methods.md, eq. CE-2)::

    t_r = t_frame + (r - (H - 1) / 2) * line_delay

so the frame's time ``t_frame`` is its middle row's. The image of row ``r`` integrates the sub-frames
overlapping its window (:func:`row_weights`); a corner's truth is where the corner is when its own row is
read, the fixed point ``t = t_r(v(t))`` of its projected row ``v(t)`` (:func:`corner_times`).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from fidtrack.vision.camera.model import CameraModel


def row_times(rows, height: int, line_delay_s: float) -> np.ndarray:
    """Read-out time of image rows ``rows`` (float pixel rows allowed) relative to the middle row, s (CE-2)."""
    return (np.asarray(rows, float) - (height - 1) / 2.0) * line_delay_s


def row_weights(row_t: np.ndarray, t_sub: np.ndarray, h: float, T: float) -> np.ndarray:
    """Weights (R, n) of ``n`` sub-frames at ``t_sub`` (each standing for ``[t_k - h/2, t_k + h/2]``) in rows
    exposed over ``[t_r - W/2, t_r + W/2]``, ``W = max(T, h)`` (a window shorter than a sub-frame becomes a
    linear interpolation between the two nearest); each row's weights sum to 1."""
    W = max(T, h)
    a = np.maximum(row_t[:, None] - W / 2, t_sub[None, :] - h / 2)
    b = np.minimum(row_t[:, None] + W / 2, t_sub[None, :] + h / 2)
    w = np.clip(b - a, 0, None)
    s = w.sum(1, keepdims=True)
    return w / np.where(s > 0, s, 1)


def corner_times(corners_at: Callable[[float], np.ndarray], camera: CameraModel, line_delay_s: float,
                 iters: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Each point's read-out time and its pixel there: the fixed point of ``t = t_r(v(t))`` (CE-2).

    ``corners_at(t)``: the points (N, 3) in the camera frame at time ``t`` (s from the frame's time).
    Returns ``(uv (N, 2) px, t (N,) s)``. The iteration contracts by ``|dv/dt| * line_delay`` per step
    (a few 1e-3 for a robot crossing the image in a second)."""
    t = np.zeros(len(corners_at(0.0)))
    uv = camera.project(corners_at(0.0))
    for _ in range(iters):
        t = row_times(uv[:, 1], camera.height, line_delay_s)
        uv = np.array([camera.project(corners_at(float(ti))[j:j + 1])[0] for j, ti in enumerate(t)])
    return uv, row_times(uv[:, 1], camera.height, line_delay_s)
