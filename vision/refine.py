"""Sub-pixel corner refinement of a dark square on a light ground, by edge-line fitting.

For each side of an approximate quad, intensity profiles are sampled across
the edge (bilinear, ``cv2.remap``) at points along its middle part; the
sub-pixel position where each profile crosses the half level between its
dark and light plateaus is an edge point; a line is fitted to each side's
points (``cv2.fitLine``) and adjacent lines are intersected. Antialiased or
blurred edges are symmetric about the true edge, so the half-level crossing
is unbiased, unlike corner-window methods (``cornerSubPix``), which pull
convex corners inwards by ~0.1-0.3 px. Pixel convention: OpenCV's (centre of
the top-left pixel at (0, 0)).
"""

from __future__ import annotations

import numpy as np

from .errors import GeometryError


def _crossings(profiles: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Sub-pixel half-level crossing nearest s = 0 for each row; NaN where none."""
    lo = profiles.min(1, keepdims=True)
    hi = profiles.max(1, keepdims=True)
    thr = (lo + hi) / 2
    a = profiles[:, :-1] - thr
    b = profiles[:, 1:] - thr
    sign_change = (a * b <= 0) & (a != b)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = a / (a - b)
    pos = s[:-1] + frac * (s[1] - s[0])
    pos = np.where(sign_change, pos, np.inf)
    idx = np.argmin(np.abs(pos), axis=1)
    out = pos[np.arange(len(pos)), idx]
    contrast = (hi - lo).ravel()
    out[~np.isfinite(out) | (contrast < 10)] = np.nan
    return out


def refine_quad_edges(gray: np.ndarray, quad, cells: int | None = None, radius: float | None = None,
                      samples: int = 24, passes: int = 4) -> np.ndarray:
    """Refine the 4 corners of a dark quad on a light surround.

    Parameters
    ----------
    gray : (H, W) array
        Grey image (any numeric dtype).
    quad : (4, 2) array
        Approximate corners, consecutive around the quad, pixels.
    cells : int, optional
        Code cells across the quad; bounds the profile half-length to 0.45 of a
        cell so the profile stays on the black border.
    radius : float, optional
        Profile half-length in pixels (default 0.45 cell, at least 0.75 px).
    samples : int
        Profiles per side.
    passes : int
        Refinement passes (each starts from the previous corners; a corner the
        quad detector put several pixels off is pulled in over 2-3 passes).

    Returns
    -------
    (4, 2) float64 refined corners (the input corners where a side has too few
    edge points, or where the result moved further than a quarter of a side).
    """
    q = np.asarray(quad, np.float64).reshape(4, 2)
    if not np.all(np.isfinite(q)):
        raise GeometryError("quad corners must be finite")
    img = np.asarray(gray, np.float32)
    out = q
    for _ in range(max(1, passes)):
        new = _refine_once(img, out, cells, radius, samples)
        step = np.max(np.linalg.norm(new - out, axis=1))
        out = new
        if step < 0.01:
            break
    sides = np.linalg.norm(q - np.roll(q, -1, axis=0), axis=1)
    if np.max(np.linalg.norm(out - q, axis=1)) > 0.25 * sides.min():  # ran away: keep the input
        return q.copy()
    return out


def _refine_once(img: np.ndarray, q: np.ndarray, cells, radius, samples) -> np.ndarray:
    import cv2

    lines = []
    for k in range(4):
        p0, p1 = q[k], q[(k + 1) % 4]
        L = float(np.linalg.norm(p1 - p0))
        if L < 4:
            return q.copy()
        d = (p1 - p0) / L
        n = np.array([-d[1], d[0]])
        r = radius if radius is not None else max(0.45 * L / (cells or 8), 0.75)
        s = np.linspace(-r, r, max(int(np.ceil(2 * r * 10)), 8) + 1)
        ts = np.linspace(0.12, 0.88, samples) * L
        base = p0 + ts[:, None] * d
        pts = base[:, None, :] + s[None, :, None] * n
        prof = cv2.remap(img, pts[..., 0].astype(np.float32), pts[..., 1].astype(np.float32), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)
        cr = _crossings(prof.astype(np.float64), s)
        ok = np.isfinite(cr)
        if ok.sum() < 4:
            return q.copy()
        edge = base[ok] + cr[ok, None] * n
        vx, vy, x0, y0 = cv2.fitLine(edge.astype(np.float32), cv2.DIST_HUBER, 0, 0.01, 0.01).ravel()
        # refit in float64 with the Huber inliers for precision
        dirv = np.array([vx, vy], float)
        nrm = np.array([-vy, vx], float)
        resid = (edge - [x0, y0]) @ nrm
        keep = np.abs(resid) < max(0.5, 3 * np.median(np.abs(resid)) + 1e-9)
        e = edge[keep] if keep.sum() >= 4 else edge
        c = e.mean(0)
        _, _, vt = np.linalg.svd(e - c)
        lines.append((c, vt[0]))
    out = np.empty((4, 2))
    for k in range(4):
        (c1, d1), (c2, d2) = lines[(k - 1) % 4], lines[k]
        A = np.column_stack([d1, -d2])
        if abs(np.linalg.det(A)) < 1e-9:
            return q.copy()
        a, _ = np.linalg.solve(A, c2 - c1)
        out[k] = c1 + a * d1
    return out
