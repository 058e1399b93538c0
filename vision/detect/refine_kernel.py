"""The compiled core of the edge-line corner fit (numba): one loop per quad, no temporary arrays.

:func:`fidtrack.vision.detect.refine.refine_quads` is the documented entry point; this module holds the
arithmetic of the module text there, compiled, so that a quad costs ~10-20 us per pass instead of the
~0.2 ms of fixed cost that ~60 small numpy calls per pass had (``bench/bench_roi.py`` prints both). The
sampling is exact bilinear interpolation with the border replicated (``cv2.remap``'s ``INTER_LINEAR``
quantises the sample position to 1/32 px; this one does not). A quad whose corners moved less than
``settle`` px in a pass is settled: no further pass is spent on it (the numpy version kept refining every
quad of the image until the largest step of all was under the limit).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@njit(**_JIT)
def _bilinear(img, x, y):
    """img (H, W) at (x, y), OpenCV pixel centres; neighbours outside the image are replicated."""
    H, W = img.shape
    x0 = math.floor(x)
    y0 = math.floor(y)
    fx = x - x0
    fy = y - y0
    xa = min(max(x0, 0), W - 1)
    xb = min(max(x0 + 1, 0), W - 1)
    ya = min(max(y0, 0), H - 1)
    yb = min(max(y0 + 1, 0), H - 1)
    top = img[ya, xa] * (1.0 - fx) + img[ya, xb] * fx
    bot = img[yb, xa] * (1.0 - fx) + img[yb, xb] * fx
    return top * (1.0 - fy) + bot * fy


@njit(**_JIT)
def _fit_line(ex, ey, w, n):
    """Weighted TLS line through the first n points: (cx, cy, dx, dy); cx = NaN with no weight."""
    sw = 0.0
    cx = 0.0
    cy = 0.0
    for j in range(n):
        sw += w[j]
        cx += w[j] * ex[j]
        cy += w[j] * ey[j]
    if sw <= 0.0:
        return math.nan, math.nan, 1.0, 0.0
    cx /= sw
    cy /= sw
    cxx = 0.0
    cyy = 0.0
    cxy = 0.0
    for j in range(n):
        if w[j] > 0.0:
            ux = ex[j] - cx
            uy = ey[j] - cy
            cxx += ux * ux
            cyy += uy * uy
            cxy += ux * uy
    ang = 0.5 * math.atan2(2.0 * cxy, cxx - cyy)  # the principal axis of the scatter
    return cx, cy, math.cos(ang), math.sin(ang)


@njit(**_JIT)
def _side(img, x0, y0, x1, y1, r, frac, u, nend, flat_share, ex, ey, w, res, prof):
    """Edge points of one side (p0 -> p1) and its line fitted with one round of outlier rejection.

    Each profile's edge point is its first moment (``e = r - integral(p)``, see
    :mod:`fidtrack.vision.detect.refine`). Returns (cx, cy, dx, dy, number of points used)."""
    S = frac.shape[0]
    P = u.shape[0]
    L = math.hypot(x1 - x0, y1 - y0)
    dx = (x1 - x0) / L
    dy = (y1 - y0) / L
    nx = -dy
    ny = dx
    for j in range(S):
        bx = x0 + frac[j] * L * dx
        by = y0 + frac[j] * L * dy
        for k in range(P):
            prof[k] = _bilinear(img, bx + r * u[k] * nx, by + r * u[k] * ny)
        lo = 0.0
        hi = 0.0
        for k in range(nend):
            lo += prof[k]
            hi += prof[P - 1 - k]
        lo /= nend
        c = hi / nend - lo
        e = math.nan
        flat = abs(prof[0] - prof[nend - 1]) <= flat_share * abs(c) and \
            abs(prof[P - 1] - prof[P - nend]) <= flat_share * abs(c)
        if abs(c) >= 10.0 and flat:  # the first moment, both plateaus reached
            integral = 0.0
            for k in range(P - 1):  # trapezoids over the normalised profile
                integral += 0.5 * (prof[k] + prof[k + 1] - 2.0 * lo) / c * (r * u[k + 1] - r * u[k])
            e = r - integral
        elif abs(c) >= 10.0:  # no plateau at an end (a face a few pixels wide): the half-level crossing
            mn = math.inf
            mx = -math.inf
            for k in range(P):
                mn = min(mn, prof[k])
                mx = max(mx, prof[k])
            thr = 0.5 * (mn + mx)
            for k in range(P - 1):  # the crossing nearest the sampled position
                a = prof[k] - thr
                b = prof[k + 1] - thr
                if a * b <= 0.0 and a != b:
                    pos = r * u[k] + a / (a - b) * (r * u[k + 1] - r * u[k])
                    if not abs(pos) >= abs(e):  # True while e is NaN
                        e = pos
        if abs(e) < r:  # False for NaN
            w[j] = 1.0
            ex[j] = bx + e * nx
            ey[j] = by + e * ny
        else:
            w[j] = 0.0
            ex[j] = bx
            ey[j] = by
    cx, cy, ux, uy = _fit_line(ex, ey, w, S)
    cnt = 0
    for j in range(S):
        if w[j] > 0.0:
            res[cnt] = abs((ex[j] - cx) * (-uy) + (ey[j] - cy) * ux)
            cnt += 1
    if cnt == 0:
        return cx, cy, ux, uy, 0
    med = np.sort(res[:cnt])[(cnt - 1) // 2]  # the lower median of the residuals
    lim = max(0.5, 3.0 * med + 1e-9)
    kept = 0
    for j in range(S):
        if w[j] > 0.0 and abs((ex[j] - cx) * (-uy) + (ey[j] - cy) * ux) < lim:
            kept += 1
    if kept >= 4:  # refit on the inliers, else keep every point
        for j in range(S):
            if w[j] > 0.0 and not abs((ex[j] - cx) * (-uy) + (ey[j] - cy) * ux) < lim:
                w[j] = 0.0
        cnt = kept
    cx, cy, ux, uy = _fit_line(ex, ey, w, S)
    return cx, cy, ux, uy, cnt


@njit(**_JIT)
def _rms_about(ex, ey, w, n, cx, cy, ux, uy):
    """Root mean square distance (px) of the weighted points from the line (cx, cy) + t (ux, uy); NaN with none."""
    ss = 0.0
    cnt = 0
    for j in range(n):
        if w[j] > 0.0:
            d = (ex[j] - cx) * (-uy) + (ey[j] - cy) * ux
            ss += d * d
            cnt += 1
    return math.sqrt(ss / cnt) if cnt > 0 else math.nan


#: refinement status codes of :func:`refine_kernel_status` (``status[m]``)
REFINED, FAILED, RAN_AWAY = 0, 1, 2


@njit(**_JIT)
def refine_kernel(img, q0, cells, passes, settle, frac, u, r_cells, nend, flat_share, out, used):
    """:func:`refine_kernel_status` without its status and scatter outputs."""
    M = q0.shape[0]
    refine_kernel_status(img, q0, cells, passes, settle, frac, u, r_cells, nend, flat_share, out, used,
                         np.empty(M, np.int64), np.empty(M))


@njit(**_JIT)
def refine_kernel_status(img, q0, cells, passes, settle, frac, u, r_cells, nend, flat_share, out, used, status,
                         scatter):
    """Refine (M, 4, 2) quads ``q0`` on float image ``img`` into ``out``; ``used[m]``: passes spent on quad m;
    ``status[m]``: :data:`REFINED`, :data:`FAILED` (no pass succeeded: the input kept) or :data:`RAN_AWAY` (moved
    more than a quarter of the shortest side: the input kept); ``scatter[m]``: the RMS distance (px) of the edge
    points used from their fitted lines in the last successful pass, all four sides together (NaN unrefined).

    Per pass and side: ``frac.size`` profiles across the side at fractions ``frac`` of its length, each of
    ``u.size`` samples at offsets ``u * r`` along the normal, ``r = max(r_cells * (mean length of the two
    sides meeting it) / cells, 0.75)``, the end levels each the mean of ``nend`` samples (plateaus when their
    first and last samples differ by at most ``flat_share`` of the contrast, else the half-level crossing); corner
    k is the intersection of the lines of sides k-1 and k. A pass that fails (a side under 4 px or with
    under 4 edge points, parallel lines, a non-finite corner) leaves the quad as it was; a quad stops once
    its largest corner step is under ``settle`` px. A quad whose result moved more than a quarter of its
    shortest side from ``q0`` is returned as ``q0``.
    """
    M = q0.shape[0]
    S = frac.shape[0]
    ex = np.empty(S)
    ey = np.empty(S)
    w = np.empty(S)
    res = np.empty(S)
    prof = np.empty(u.shape[0])
    lines = np.empty((4, 4))
    q = np.empty((4, 2))
    for m in range(M):
        for k in range(4):
            q[k, 0] = q0[m, k, 0]
            q[k, 1] = q0[m, k, 1]
        side0 = math.inf
        for k in range(4):
            side0 = min(side0, math.hypot(q0[m, (k + 1) % 4, 0] - q0[m, k, 0], q0[m, (k + 1) % 4, 1] - q0[m, k, 1]))
        used[m] = 0
        done = 0
        ss = 0.0
        for _ in range(max(1, passes)):
            used[m] += 1
            Lmin = math.inf
            for k in range(4):
                Lmin = min(Lmin, math.hypot(q[(k + 1) % 4, 0] - q[k, 0], q[(k + 1) % 4, 1] - q[k, 1]))
            if not Lmin >= 4.0:
                break
            ok = True
            ss_pass = 0.0
            for k in range(4):
                la = math.hypot(q[k, 0] - q[(k + 3) % 4, 0], q[k, 1] - q[(k + 3) % 4, 1])
                lb = math.hypot(q[(k + 2) % 4, 0] - q[(k + 1) % 4, 0], q[(k + 2) % 4, 1] - q[(k + 1) % 4, 1])
                r = max(r_cells * 0.5 * (la + lb) / cells, 0.75)  # half a cell of the sides meeting side k
                cx, cy, dx, dy, cnt = _side(img, q[k, 0], q[k, 1], q[(k + 1) % 4, 0], q[(k + 1) % 4, 1], r, frac,
                                            u, nend, flat_share, ex, ey, w, res, prof)
                lines[k, 0] = cx
                lines[k, 1] = cy
                lines[k, 2] = dx
                lines[k, 3] = dy
                ok = ok and cnt >= 4
                if cnt >= 4:
                    ss_pass += _rms_about(ex, ey, w, frac.shape[0], cx, cy, dx, dy) ** 2
            if not ok:
                break
            step = 0.0
            new = np.empty((4, 2))
            for k in range(4):  # corner k: sides k-1 (ending at k) and k (starting at k)
                c1x, c1y, d1x, d1y = lines[(k + 3) % 4, 0], lines[(k + 3) % 4, 1], lines[(k + 3) % 4, 2], \
                    lines[(k + 3) % 4, 3]
                cx, cy, dx, dy = lines[k, 0], lines[k, 1], lines[k, 2], lines[k, 3]
                det = d1x * (-dy) - (-dx) * d1y
                if not abs(det) > 1e-6:
                    ok = False
                    break
                a = ((cx - c1x) * (-dy) - (-dx) * (cy - c1y)) / det
                new[k, 0] = c1x + a * d1x
                new[k, 1] = c1y + a * d1y
                if not (math.isfinite(new[k, 0]) and math.isfinite(new[k, 1])):
                    ok = False
                    break
                step = max(step, math.hypot(new[k, 0] - q[k, 0], new[k, 1] - q[k, 1]))
            if not ok:
                break
            for k in range(4):
                q[k, 0] = new[k, 0]
                q[k, 1] = new[k, 1]
            done += 1
            ss = ss_pass
            if step < settle:
                break
        moved = 0.0
        for k in range(4):
            moved = max(moved, math.hypot(q[k, 0] - q0[m, k, 0], q[k, 1] - q0[m, k, 1]))
        ran_away = moved > 0.25 * side0
        status[m] = FAILED if done == 0 else (RAN_AWAY if ran_away else REFINED)
        scatter[m] = math.sqrt(ss / 4.0) if status[m] == REFINED else math.nan
        for k in range(4):
            out[m, k, 0] = q0[m, k, 0] if ran_away else q[k, 0]
            out[m, k, 1] = q0[m, k, 1] if ran_away else q[k, 1]
