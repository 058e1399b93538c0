"""Sub-pixel corner refinement of dark squares on a light ground, by edge-line fitting.

For each side of an approximate quad, intensity profiles are sampled across
the edge (bilinear) at points along its middle part; each profile gives
an edge point by its first moment: with the dark and light levels read at
the profile's two ends, the normalised profile ``p`` (0 on the dark
plateau, 1 on the light one) integrates to the distance from the edge to
the light end, ``e = r - integral(p, -r, r)``. A total-least-squares line is
fitted to each side's points (one round of outlier rejection) and adjacent
lines are intersected. Several passes, each from the previous corners, pull
in a corner that the quad detector put several pixels off; a quad whose
corners moved under 0.02 px in a pass is settled and gets no further pass.
Pixel convention: OpenCV's (centre of the top-left pixel at (0, 0)).

Why the first moment: a camera pixel integrates the light over its area
and blur spreads it, and both keep the area under the profile; the
half-level crossing of the interpolated profile (the fit before) does not:
for a step edge at sub-pixel phase ``f`` the pixel on the edge holds ``f``,
and the straight line between pixel centres crosses one half up to
0.08 px from the edge, the same along a near-axis-aligned side. On the
rendered envelope (``bench/bench_roi.py``) the median corner error fell
from 0.073 px to about half. Corner-window methods (``cornerSubPix``) pull
convex corners inwards by 0.1-0.3 px.

Profile half-length ``r``: half a code cell of the two sides that meet this
side (their mean length / ``cells``), so a profile reaches the middle of the
black border cell on one side and of the white quiet zone (one cell, the
structure's ``min_margin_cells``) on the other; on a foreshortened face the
long sides get long profiles and the short ones short, never under 0.75 px.

The arithmetic runs compiled (:mod:`fidtrack.vision.detect.refine_kernel`, numba):
~0.02 ms per quad and pass against ~0.2 ms of numpy call overhead per pass
in the vectorised version, which is kept here (:func:`refine_quads_numpy`)
as the second implementation the compiled one is tested against and
benchmarked beside (``bench/bench_roi.py``).
"""

from __future__ import annotations

import numpy as np

from fidtrack.vision.errors import GeometryError

_SAMPLES = 24  # profiles per side
_POINTS = 25  # samples per profile
_U = np.linspace(-1.0, 1.0, _POINTS)
_FRAC = np.linspace(0.12, 0.88, _SAMPLES)
_SETTLED_PX = 0.02  # a quad whose corners moved less than this in a pass is settled
_R_CELLS = 0.5  # profile half-length in code cells of the neighbouring sides
_END = 3  # samples averaged at each end of a profile for its dark and light levels
_FLAT = 0.2  # an end is a plateau when its first and last averaged samples differ by at most this share of the contrast


def _edge_offsets(profiles: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Edge position along each row of ``profiles`` (offsets ``s`` from -r to r, same shape), by the
    first moment of the normalised profile: ``e = r - integral(p)`` (trapezoids), ``p = (v - v(-r)) /
    (v(r) - v(-r))`` with each end level the mean of its ``_END`` samples.

    A row whose ends are not plateaus (first and last of an end's samples more than ``_FLAT`` of the contrast
    apart: a face a few pixels wide, where half a cell holds no plateau) takes the half-level crossing instead.
    NaN where a row has under 10 grey levels of contrast or the edge falls outside the profile.
    """
    lo = profiles[:, :_END].mean(1)
    c = profiles[:, -_END:].mean(1) - lo
    with np.errstate(invalid="ignore", divide="ignore"):
        p = (profiles - lo[:, None]) / c[:, None]
    integral = (0.5 * (p[:, 1:] + p[:, :-1]) * np.diff(s, axis=1)).sum(1)
    r = s[:, -1]
    out = r - integral
    flat = (np.abs(profiles[:, 0] - profiles[:, _END - 1]) <= _FLAT * np.abs(c)) & \
        (np.abs(profiles[:, -1] - profiles[:, -_END]) <= _FLAT * np.abs(c))
    out = np.where(flat, out, _crossings(profiles, s))  # no plateau at an end: the half-level crossing
    out[~(np.abs(c) >= 10) | ~(np.abs(out) < r)] = np.nan
    return out


def _crossings(profiles: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Half-level ((min + max) / 2) crossing nearest 0 of each row (linear interpolation), NaN without one."""
    thr = (profiles.min(1, keepdims=True) + profiles.max(1, keepdims=True)) / 2
    a = profiles[:, :-1] - thr
    b = profiles[:, 1:] - thr
    change = (a * b <= 0) & (a != b)
    with np.errstate(invalid="ignore", divide="ignore"):
        pos = s[:, :-1] + a / (a - b) * (s[:, 1:] - s[:, :-1])
    pos = np.where(change, pos, np.inf)
    out = pos[np.arange(len(pos)), np.argmin(np.abs(pos), axis=1)]
    out[~np.isfinite(out)] = np.nan
    return out


def _fit_lines(pts: np.ndarray, w: np.ndarray):
    """Weighted TLS lines: pts (..., S, 2), w (..., S) 0/1 -> centre (..., 2), direction (..., 2)."""
    sw = w.sum(-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = (pts * w[..., None]).sum(-2) / sw
    x = np.where(w[..., None] > 0, pts - c[..., None, :], 0.0)
    cxx = (x[..., 0] ** 2).sum(-1)
    cyy = (x[..., 1] ** 2).sum(-1)
    cxy = (x[..., 0] * x[..., 1]).sum(-1)
    ang = 0.5 * np.arctan2(2 * cxy, cxx - cyy)
    return c, np.stack([np.cos(ang), np.sin(ang)], -1)


def _refine_once(img: np.ndarray, q: np.ndarray, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """One pass over (M, 4, 2) quads; returns new corners and a per-quad success mask."""
    import cv2

    M = len(q)
    p1 = np.roll(q, -1, axis=1)
    L = np.linalg.norm(p1 - q, axis=2)  # (M, 4)
    ok = L.min(1) >= 4
    Ls = np.maximum(L, 1e-9)
    d = (p1 - q) / Ls[..., None]
    n = np.stack([-d[..., 1], d[..., 0]], -1)
    adjacent = 0.5 * (np.roll(L, 1, axis=1) + np.roll(L, -1, axis=1))  # (M, 4) the sides meeting side k
    r = np.maximum(_R_CELLS * adjacent / cells, 0.75)  # (M, 4) profile half-length: half a cell
    base = q[:, :, None, :] + (_FRAC[None, None, :, None] * L[:, :, None, None]) * d[:, :, None, :]  # (M,4,S,2)
    s = r[:, :, None, None] * _U  # (M,4,1,P)
    pts = base[..., None, :] + s[..., None] * n[:, :, None, None, :]  # (M,4,S,P,2)
    flat = pts.reshape(-1, _POINTS, 2).astype(np.float32)
    prof = cv2.remap(img, np.ascontiguousarray(flat[..., 0]), np.ascontiguousarray(flat[..., 1]), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)
    s_rows = np.broadcast_to(s, (M, 4, _SAMPLES, _POINTS)).reshape(-1, _POINTS)
    cr = _edge_offsets(prof.astype(np.float64), s_rows).reshape(M, 4, _SAMPLES)
    w = np.isfinite(cr).astype(np.float64)
    edge = base + np.nan_to_num(cr)[..., None] * n[:, :, None, :]
    c, dirv = _fit_lines(edge, w)
    nrm = np.stack([-dirv[..., 1], dirv[..., 0]], -1)
    resid = np.abs(((edge - c[..., None, :]) * nrm[..., None, :]).sum(-1))
    srt = np.sort(np.where(w > 0, resid, np.inf), axis=-1)  # median of the valid residuals per side
    cnt = w.sum(-1).astype(int)
    med = np.take_along_axis(srt, np.maximum((cnt - 1) // 2, 0)[..., None], axis=-1)[..., 0]
    med = np.where(cnt > 0, med, 0.0)
    w2 = w * (resid < np.maximum(0.5, 3 * med[..., None] + 1e-9))
    w = np.where((w2.sum(-1) >= 4)[..., None], w2, w)
    c, dirv = _fit_lines(edge, w)
    ok &= np.all(w.sum(-1) >= 4, axis=1)
    # corner k = intersection of side k-1 (ending at k) and side k (starting at k)
    c1, d1 = np.roll(c, 1, axis=1), np.roll(dirv, 1, axis=1)
    det = d1[..., 0] * (-dirv[..., 1]) - (-dirv[..., 0]) * d1[..., 1]
    rhs = c - c1
    with np.errstate(invalid="ignore", divide="ignore"):
        a = (rhs[..., 0] * (-dirv[..., 1]) - (-dirv[..., 0]) * rhs[..., 1]) / det
    out = c1 + a[..., None] * d1
    ok &= np.all(np.abs(det) > 1e-6, axis=1) & np.all(np.isfinite(out), axis=(1, 2))
    return np.where(ok[:, None, None], out, q), ok


def refine_quads_numpy(gray: np.ndarray, quads, cells: int = 8, passes: int = 3) -> np.ndarray:
    """The vectorised numpy version of :func:`refine_quads` (same parameters and result; ``cv2.remap``
    sampling; all quads refined until the largest step of all is settled): the reference the compiled
    version is tested against."""
    q0 = np.asarray(quads, np.float64).reshape(-1, 4, 2)
    if q0.size == 0:
        return q0.copy()
    if not np.all(np.isfinite(q0)):
        raise GeometryError("quad corners must be finite")
    img = np.ascontiguousarray(gray, dtype=np.float32)
    q = q0.copy()
    for _ in range(max(1, int(passes))):
        new, _ = _refine_once(img, q, int(cells))
        step = np.max(np.linalg.norm(new - q, axis=2))
        q = new
        if step < 0.02:
            break
    sides = np.linalg.norm(q0 - np.roll(q0, -1, axis=1), axis=2).min(1)
    ran_away = np.max(np.linalg.norm(q - q0, axis=2), axis=1) > 0.25 * sides
    q[ran_away] = q0[ran_away]
    return q


def refine_quad_edges(gray: np.ndarray, quad, cells: int | None = None, passes: int = 3) -> np.ndarray:
    """Refine one quad: (4, 2) corners in, (4, 2) refined corners out (see :func:`refine_quads`)."""
    q = np.asarray(quad, np.float64)
    if q.shape != (4, 2):
        raise GeometryError(f"a quad is 4 corners of (u, v), got shape {q.shape}")
    return refine_quads(gray, q[None], cells or 8, passes)[0]


#: what :func:`refine_quads_status` says of each quad, by the kernel's status code
REFINE_STATUS = ("refined", "failed", "ran away")


def refine_quads(gray: np.ndarray, quads, cells: int = 8, passes: int = 3) -> np.ndarray:
    """Refine the corners of several dark quads on a light surround at once (compiled).

    Parameters
    ----------
    gray : (H, W) array
        Grey image (any numeric dtype).
    quads : (M, 4, 2) array
        Approximate corners, consecutive around each quad, pixels.
    cells : int
        Code cells across a quad (black border included); the profiles reach
        half a cell either side of the edge (see the module text).
    passes : int
        Refinement passes at most; a quad stops when its corners moved under
        0.02 px in a pass.

    Returns
    -------
    (M, 4, 2) float64. A quad keeps its input corners where a side has too
    few edge points or the result moved more than a quarter of its shortest side
    (:func:`refine_quads_status` says which).
    """
    return refine_quads_status(gray, quads, cells, passes)[0]


def refine_quads_status(gray: np.ndarray, quads, cells: int = 8, passes: int = 3):
    """:func:`refine_quads` with what happened to each quad.

    Returns
    -------
    corners : (M, 4, 2) float64
        As :func:`refine_quads`.
    status : list of M str
        ``"refined"``; ``"failed"`` (no pass succeeded: a side under 4 px, under 4 edge points on a side,
        parallel sides; the input corners kept); ``"ran away"`` (the refined corners moved more than a quarter of
        the shortest side from the input: the input corners kept). :data:`REFINE_STATUS`.
    scatter : (M,) float64
        RMS distance (px) of the edge points from their fitted side lines in the last pass, over the four
        sides; NaN for a quad not refined. Noise and blur raise it: it is the per-face quality the corner-noise
        model reads (:func:`fidtrack.vision.pose.corner_noise.face_sigma`).
    """
    from fidtrack.vision.detect.refine_kernel import refine_kernel_status

    q0 = np.ascontiguousarray(np.asarray(quads, np.float64).reshape(-1, 4, 2))
    if q0.size == 0:
        return q0.copy(), [], np.empty(0)
    if not np.all(np.isfinite(q0)):
        raise GeometryError("quad corners must be finite")
    img = np.asarray(gray)
    if img.ndim != 2 or img.size == 0:
        raise GeometryError(f"refinement needs a grey (H, W) image, got shape {img.shape}")
    if img.dtype not in (np.uint8, np.uint16, np.float32, np.float64) or not img.flags.c_contiguous:
        img = np.ascontiguousarray(img, np.float32)  # the kernel reads uint8 / uint16 / float directly
    out = np.empty_like(q0)
    status, scatter = np.empty(len(q0), np.int64), np.empty(len(q0))
    refine_kernel_status(img, q0, int(cells), int(passes), _SETTLED_PX, _FRAC, _U, _R_CELLS, _END, _FLAT, out,
                         np.empty(len(q0), np.int64), status, scatter)
    return out, [REFINE_STATUS[k] for k in status], scatter
