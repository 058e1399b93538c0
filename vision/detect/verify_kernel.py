"""The compiled core of the verification at the prediction (numba): one loop per quad, no temporary arrays.

:func:`fidtrack.vision.detect.verify.verify_quads` is the documented entry point; the numpy functions there
(:func:`~fidtrack.vision.detect.verify.square_to_quads`, :func:`~fidtrack.vision.detect.verify.read_cells`,
:func:`~fidtrack.vision.detect.verify.verify_cells`) are the reference this is tested against
(``tests/test_tracking.py``). The sampling is the refinement's exact bilinear interpolation.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fidtrack.vision.detect.refine_kernel import _JIT, _bilinear


@njit(**_JIT)
def verify_kernel(img, quads, expected, sub, val, bad, contrast):
    """Per quad of (M, 4, 2) ``quads`` with its (M, c, c) bool ``expected`` code: the closed-form
    square-to-quad map (``square_to_quads``), each cell's mean of its ``sub`` samples read bilinearly into
    ``val`` (``read_cells``), then the test (``verify_cells``): disagreeing cells into ``bad[m]``, the contrast
    into ``contrast[m]`` (NaN, all cells bad: a degenerate quad)."""
    c = expected.shape[1]
    S = sub.shape[0]
    for m in range(quads.shape[0]):
        x0, y0 = quads[m, 0, 0], quads[m, 0, 1]
        x1, y1 = quads[m, 1, 0], quads[m, 1, 1]
        x2, y2 = quads[m, 2, 0], quads[m, 2, 1]
        x3, y3 = quads[m, 3, 0], quads[m, 3, 1]
        dx1, dx2, dx3 = x1 - x2, x3 - x2, x0 - x1 + x2 - x3
        dy1, dy2, dy3 = y1 - y2, y3 - y2, y0 - y1 + y2 - y3
        den = dx1 * dy2 - dx2 * dy1
        if not abs(den) > 1e-12:
            bad[m] = c * c
            contrast[m] = np.nan
            continue
        g = (dx3 * dy2 - dx2 * dy3) / den
        h = (dx1 * dy3 - dx3 * dy1) / den
        a, b = x1 - x0 + g * x1, x3 - x0 + h * x3
        d, e = y1 - y0 + g * y1, y3 - y0 + h * y3
        light = 0.0
        dark = 0.0
        n_light = 0
        finite = True
        for i in range(c):
            for j in range(c):
                s = 0.0
                for k in range(S):
                    u = (j + 0.5 + sub[k, 0]) / c
                    v = (i + 0.5 + sub[k, 1]) / c
                    w = g * u + h * v + 1.0
                    px = (a * u + b * v + x0) / w
                    py = (d * u + e * v + y0) / w
                    if not (math.isfinite(px) and math.isfinite(py) and abs(px) < 1e7 and abs(py) < 1e7):
                        finite = False  # a twisted quad (w near 0): no sample; the quad is refused below
                        px, py = 0.0, 0.0
                    s += _bilinear(img, px, py)
                val[i, j] = s / S
                if expected[m, i, j]:
                    light += val[i, j]
                    n_light += 1
                else:
                    dark += val[i, j]
        light /= max(n_light, 1)
        dark /= max(c * c - n_light, 1)
        mid = 0.5 * (light + dark)
        n = 0
        for i in range(c):
            for j in range(c):
                if (val[i, j] > mid) != expected[m, i, j]:
                    n += 1
        bad[m] = n if finite else c * c
        contrast[m] = light - dark if finite else np.nan
