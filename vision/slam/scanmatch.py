"""The scan matcher of the front end and of loop closing: a correlative search over a window, then
point-to-line ICP from its best cell.

1. **Likelihood field** (:func:`build_grid`): the reference points (a submap: several scans placed with
   their current poses, metres, in the submap's frame) are rasterised at ``res`` (m); each cell holds
   ``L(c) = exp(-d(c)^2 / (2 sigma^2))`` with ``d(c)`` the distance from the cell to the nearest occupied
   cell (``cv2.distanceTransform``), Olson's "real-time correlative scan matching" (ICRA 2009) lookup table.
2. **Correlative search** (:func:`correlative_search`): the score of a pose ``z = (x, y, phi)`` is the mean of
   ``L`` at the scan's points moved by ``z`` (nearest cell). Every rotation of the window
   ``phi0 +- win_th`` at ``step_th`` and every cell of ``xy0 +- win_xy`` is scored, exactly, by a one-level
   branch and bound (Hess et al., ICRA 2016, Cartographer): a coarse field ``L4(c) = max`` of ``L`` over the
   ``B x B`` cells above and to the right of ``c`` bounds every fine score of its block from above, the
   blocks are expanded best bound first, and the search ends when the best bound left is below the best
   fine score found. The same search, with the neighbourhood of the best pose excluded, gives the best
   *distinct* pose: the ambiguity of the match (a corridor, a repeated room).
3. **Refinement** (:func:`match`): point-to-line ICP (:func:`fidtrack.vision.slam.icp.icp`) from the best
   cell onto the reference points, which gives the sub-cell pose, the inlier fraction (points within 5 cm of
   the reference's local lines) and the Hessian covariance ``s^2 H^-1``.

The kernels are numba-compiled (``cache=True``), warmed by :func:`fidtrack.vision.app.warmup.warm_up`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from fidtrack.vision.errors import GeometryError

from .icp import IcpResult, icp, normals

#: coarse block size (cells) of the branch and bound
BLOCK = 4


@dataclass
class Grid:
    """A likelihood field: ``field`` (H, W) float32 in [0, 1], cell (i, j) centred at
    ``origin + res * (j, i)`` (metres); ``coarse`` (H, W) the block maxima of the branch and bound; the
    reference ``points`` (K, 2) with their normals (K, 2) and normal mask (K,) for the ICP, and their
    k-d tree."""

    field: np.ndarray
    coarse: np.ndarray
    origin: np.ndarray
    res: float
    points: np.ndarray
    normals: tuple


def build_grid(points: np.ndarray, res: float = 0.05, sigma: float = 0.05, margin: float = 3.0,
               point_normals: tuple | None = None) -> Grid:
    """The likelihood field of reference ``points`` (K, 2) m: cells of ``res`` m over the points' bounding box
    plus ``margin`` m (the search window must stay inside), ``L = exp(-d^2 / (2 sigma^2))``.
    ``point_normals`` = (normals (K, 2), mask (K,)) of the points when known (default: computed,
    :func:`fidtrack.vision.slam.icp.normals`)."""
    pts = np.asarray(points, float)
    if len(pts) < 3:
        raise GeometryError(f"{len(pts)} reference points (need 3)")
    lo = pts.min(0) - margin
    hi = pts.max(0) + margin
    W, H = (np.ceil((hi - lo) / res).astype(int) + 1)
    if W * H > 4e7:
        raise GeometryError(f"a {W} x {H} cell likelihood field (the submap spans too far)")
    occ = np.full((H, W), 255, np.uint8)
    ij = np.round((pts - lo) / res).astype(int)
    occ[ij[:, 1], ij[:, 0]] = 0
    d = cv2.distanceTransform(occ, cv2.DIST_L2, cv2.DIST_MASK_5) * res
    f = np.exp(-0.5 * (d / sigma) ** 2).astype(np.float32)
    # coarse field: the max over the BLOCK x BLOCK cells at and above/right of each cell (an upper bound)
    k = np.ones((BLOCK, BLOCK), np.uint8)
    c = cv2.dilate(f, k, anchor=(0, 0), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return Grid(f, c, lo, res, pts, normals(pts) if point_normals is None else point_normals)


@njit(cache=True)
def _scores(field, ix, iy, dx0, dy0, nx, ny, step):
    """(ny, nx) mean field value of the cells (iy + dy0 + step * a, ix + dx0 + step * b) over the points."""
    H, W = field.shape
    out = np.zeros((ny, nx), np.float32)
    K = ix.shape[0]
    for a in range(ny):
        for b in range(nx):
            s = 0.0
            for k in range(K):
                i = iy[k] + dy0 + step * a
                j = ix[k] + dx0 + step * b
                if 0 <= i < H and 0 <= j < W:
                    s += field[i, j]
            out[a, b] = s / K
    return out


@njit(cache=True)
def _coarse_scores(coarse, IX, IY, n, nb, block):
    """(R, nb, nb) upper bounds: the coarse field's mean over the points, per rotation and block."""
    R = IX.shape[0]
    out = np.zeros((R, nb, nb), np.float32)
    for r in range(R):
        out[r] = _scores(coarse, IX[r], IY[r], -n, -n, nb, nb, block)
    return out


@njit(cache=True)
def _branch_and_bound(field, IX, IY, n, block, order, bounds, nb, ex_r, ex_a, ex_b, ex_cells, ex_rot):
    """Best fine cell (r, a, b, score, fine cells scored) expanding blocks in ``order`` (bounds descending)
    until the bound falls below the best; cells with ``|r - ex_r| < ex_rot`` and ``|a - ex_a|, |b - ex_b| <
    ex_cells`` are skipped (``ex_r < 0``: none)."""
    H, W = field.shape
    K = IX.shape[1]
    best_s, br, ba, bb, ev = -1.0, -1, -1, -1, 0
    for q in range(order.shape[0]):
        if bounds[q] <= best_s:
            break
        idx = order[q]
        r = idx // (nb * nb)
        A = (idx // nb) % nb
        B = idx % nb
        for a0 in range(block):
            a = block * A + a0
            if a > 2 * n:
                break
            for b0 in range(block):
                b = block * B + b0
                if b > 2 * n:
                    break
                if ex_r >= 0 and abs(r - ex_r) < ex_rot and abs(a - ex_a) < ex_cells and abs(b - ex_b) < ex_cells:
                    continue
                s = 0.0
                for k in range(K):
                    i = IY[r, k] - n + a
                    j = IX[r, k] - n + b
                    if 0 <= i < H and 0 <= j < W:
                        s += field[i, j]
                s /= K
                ev += 1
                if s > best_s:
                    best_s, br, ba, bb = s, r, a, b
    return br, ba, bb, best_s, ev


def _cells(grid: Grid, pts, phis, x0, y0):
    """(R, K) cell columns and rows of the points rotated by each of ``phis`` and moved to (x0, y0)."""
    c, s = np.cos(phis)[:, None], np.sin(phis)[:, None]
    qx = c * pts[None, :, 0] - s * pts[None, :, 1] + x0
    qy = s * pts[None, :, 0] + c * pts[None, :, 1] + y0
    IX = np.round((qx - grid.origin[0]) / grid.res).astype(np.int64)
    IY = np.round((qy - grid.origin[1]) / grid.res).astype(np.int64)
    return IX, IY


@dataclass
class SearchResult:
    """The best pose of the window (3,), its score (mean likelihood), the best pose outside the
    exclusion zone around it and its score (``second``, ``second_score``; ``None`` / 0 when not searched),
    and the number of fine cells scored."""

    pose: np.ndarray
    score: float
    second: np.ndarray | None
    second_score: float
    evaluated: int
    surface: np.ndarray | None = None


def correlative_search(grid: Grid, pts: np.ndarray, guess, win_xy: float, win_th: float, step_th: float,
                       exclude: tuple | None = None, beta: float = 0.0) -> SearchResult:
    """The exact maximum of the correlative score over ``guess (3,) +- (win_xy, win_xy, win_th)`` (m, rad),
    rotations every ``step_th`` rad, translations every cell (branch and bound, see the module). With
    ``exclude = (dxy m, dth rad)`` the best pose outside that box around the best one is searched as well.
    With ``beta > 0`` the spread of the score surface around the best pose is returned as ``surface``
    (3, 3): over the translations of the window at the best rotation, weighted ``(s / s_best)^beta`` (Olson's
    covariance of the correlative match, translation only; the rotation terms 0)."""
    pts = np.asarray(pts, float)
    if len(pts) == 0:
        raise GeometryError("no scan points")
    guess = np.asarray(guess, float)
    res = grid.res
    n = int(math.ceil(win_xy / res))
    nb = int(math.ceil((2 * n + 1) / BLOCK))
    m = int(math.ceil(win_th / step_th))
    phis = guess[2] + step_th * np.arange(-m, m + 1)
    IX, IY = _cells(grid, pts, phis, guess[0], guess[1])
    coarse = _coarse_scores(grid.coarse, IX, IY, n, nb, BLOCK)
    order = np.argsort(coarse.ravel())[::-1].astype(np.int64)
    bounds = coarse.ravel()[order].astype(np.float64)
    r, a, b, best_s, ev = _branch_and_bound(grid.field, IX, IY, n, BLOCK, order, bounds, nb, -1, 0, 0, 0, 0)
    if r < 0:
        raise GeometryError("the correlative search found no pose")

    def pose_of(r, a, b):
        return np.array([guess[0] + (b - n) * res, guess[1] + (a - n) * res, phis[r]])

    best = pose_of(r, a, b)
    surface = None
    if beta > 0 and best_s > 0:
        # the score surface around the best pose: all translations at its rotation, all rotations at its cell
        ft = _scores(grid.field, IX[r], IY[r], -n, -n, 2 * n + 1, 2 * n + 1, 1).astype(float)
        wt = np.clip(ft / best_s, 1e-12, None) ** beta
        gy, gx = np.mgrid[0:2 * n + 1, 0:2 * n + 1]
        dx, dy = (gx - b) * res, (gy - a) * res
        sw = wt.sum()
        C = np.zeros((3, 3))
        C[0, 0], C[1, 1] = (wt * dx**2).sum() / sw, (wt * dy**2).sum() / sw
        C[0, 1] = C[1, 0] = (wt * dx * dy).sum() / sw
        surface = C
    second, second_s = None, 0.0
    if exclude is not None:
        r2, a2, b2, second_s, ev2 = _branch_and_bound(grid.field, IX, IY, n, BLOCK, order, bounds, nb, r, a, b,
                                                      int(math.ceil(exclude[0] / res)),
                                                      int(math.ceil(exclude[1] / step_th)))
        ev += ev2
        second = pose_of(r2, a2, b2) if r2 >= 0 else None
        second_s = max(second_s, 0.0)
    return SearchResult(best, float(best_s), second, float(second_s), int(ev), surface)


@dataclass
class MatchResult:
    """A scan matched to a grid: ``pose`` (3,) in the grid's frame, ``cov`` (3, 3) (the ICP Hessian covariance,
    widened to the score surface's spread where that is larger, ``beta > 0``),
    ``inliers`` the fraction of points within 5 cm of the reference's lines, ``score`` / ``second_score`` the
    correlative scores of the best and of the best distinct pose, ``search`` the correlative pose."""

    pose: np.ndarray
    cov: np.ndarray
    inliers: float
    score: float
    second_score: float
    search: np.ndarray
    icp: IcpResult
    surface: np.ndarray | None = None
    second: np.ndarray | None = None


def match(grid: Grid, pts: np.ndarray, guess, win_xy: float, win_th: float, step_th: float | None = None,
          exclude: tuple | None = None, search_points: int = 0, beta: float = 0.0) -> MatchResult:
    """Correlative search then ICP (see the module): ``pts`` (K, 2) the scan's points (robot frame, m), thinned
    evenly to ``search_points`` for the search (0: all); ``step_th`` defaults to the angle that moves the
    90th-percentile point by one cell. Raises GeometryError when the ICP fails."""
    pts = np.asarray(pts, float)
    icp_points = pts
    if search_points and len(pts) > search_points:
        pts = pts[np.linspace(0, len(pts) - 1, search_points).round().astype(int)]
    if step_th is None:
        r90 = float(np.percentile(np.hypot(pts[:, 0], pts[:, 1]), 90)) if len(pts) else 1.0
        step_th = min(math.radians(1.0), max(grid.res / max(r90, 1e-3), math.radians(0.1)))
    s = correlative_search(grid, pts, np.asarray(guess, float), win_xy, win_th, step_th, exclude, beta)
    r = icp(grid.points, icp_points, s.pose, gate=3 * grid.res + 0.1, final_gate=0.1, ref_normals=grid.normals,
            tol=1e-5)
    cov = r.cov if s.surface is None else _upper(r.cov, s.surface)
    return MatchResult(r.pose, cov, r.inliers, s.score, s.second_score, s.pose, r, s.surface, s.second)


def _upper(A, B, ratio: float = 4.0) -> np.ndarray:
    """The ICP covariance A (3, 3) widened along the score surface's flat direction: when the surface's
    translation spread B[:2, :2] is anisotropic (largest over smallest eigenvalue above ``ratio``: a corridor,
    a single wall), the variance along its major axis v becomes at least ``v^T B v`` (the Hessian of ICP is
    overconfident exactly there, Censi 2007); otherwise A."""
    w, V = np.linalg.eigh(B[:2, :2])
    if not np.all(np.isfinite(w)) or w[1] <= ratio * max(w[0], 1e-12):
        return A
    v = np.r_[V[:, 1], 0.0]
    extra = w[1] - v @ A @ v
    C = A + max(extra, 0.0) * np.outer(v, v)
    return (C + C.T) / 2


__all__ = ["Grid", "MatchResult", "SearchResult", "build_grid", "correlative_search", "match", "cKDTree"]
