"""Scan-to-scan point-to-line ICP (Chen & Medioni 1992; Censi 2008 for the 2-D point-to-line form).

The reference scan's points ``p_i`` (2-D, its own frame) carry unit normals ``n_i`` from a principal-component
fit of their neighbours within ``radius``; a point ``q`` of the other scan at pose ``z = (x, y, phi)`` of its
frame in the reference frame, ``p = R(phi) q + t``, is paired with its nearest reference point within the
gate and has the residual ``e = n_i . (p - p_i)``. Gauss-Newton on ``sum w e^2`` with Huber weights
(``huber`` m), the gate shrinking from ``gate`` to ``final_gate`` over the rounds. The covariance is
``s^2 H^-1`` with ``s`` the Huber-weighted residual sd (at least ``sigma``) and ``H = J^T W J`` (first order,
independent residuals).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from fidtrack.vision.errors import GeometryError


@dataclass
class IcpResult:
    """``pose`` (3,) of the scan in the reference frame (m, rad), ``cov`` (3, 3), ``inliers`` the fraction of
    the scan's points within ``inlier_tol`` of the reference's local lines, ``n`` the points paired."""

    pose: np.ndarray
    cov: np.ndarray
    inliers: float
    n: int


def normals(pts: np.ndarray, radius: float = 0.25, k: int = 7, min_neighbours: int = 4):
    """Unit normals (K, 2) of points (K, 2) from the smallest-eigenvalue direction of the scatter of their
    ``k`` nearest neighbours within ``radius`` (m), and a (K,) mask of the points with at least
    ``min_neighbours`` such neighbours lying on a line (the second eigenvalue below a tenth of the first)."""
    K = len(pts)
    if K < min_neighbours:
        return np.zeros_like(pts), np.zeros(K, bool)
    d, j = cKDTree(pts).query(pts, k=min(k, K))
    m = (d <= radius).astype(float)                            # (K, k) neighbours within the radius
    cnt = m.sum(1)
    q = pts[j]                                                 # (K, k, 2)
    mu = (q * m[..., None]).sum(1) / np.maximum(cnt, 1)[:, None]
    r = (q - mu[:, None]) * m[..., None]
    sxx, syy, sxy = (r[..., 0] ** 2).sum(1), (r[..., 1] ** 2).sum(1), (r[..., 0] * r[..., 1]).sum(1)
    tr, det = sxx + syy, sxx * syy - sxy**2
    disc = np.sqrt(np.maximum(tr**2 / 4 - det, 0))
    l0, l1 = tr / 2 - disc, tr / 2 + disc                      # eigenvalues, l0 <= l1
    # eigenvector of l0: (sxy, l0 - sxx) or (l0 - syy, sxy), whichever is longer
    v1 = np.column_stack([sxy, l0 - sxx])
    v2 = np.column_stack([l0 - syy, sxy])
    v = np.where((np.hypot(*v1.T) >= np.hypot(*v2.T))[:, None], v1, v2)
    nv = np.hypot(v[:, 0], v[:, 1])
    ok = (cnt >= min_neighbours) & (l0 < 0.1 * l1) & (nv > 0)
    n = np.where(ok[:, None], v / np.maximum(nv, 1e-300)[:, None], 0.0)
    return n, ok


def icp(ref_pts: np.ndarray, pts: np.ndarray, guess, gate: float = 0.5, final_gate: float = 0.1,
        iterations: int = 20, huber: float = 0.03, sigma: float = 0.01, inlier_tol: float = 0.05,
        ref_normals=None, tol: float = 1e-6) -> IcpResult:
    """Point-to-line ICP of ``pts`` (K, 2) onto ``ref_pts`` (M, 2) from ``guess`` (3,); see the module. The
    iteration stops when a step is below ``tol`` (m, rad) with the gate at ``final_gate``.

    Raises GeometryError when fewer than 20 points pair or the pairs leave a direction exactly unconstrained.
    Along a single straight wall the normals' noise leaves a small, spurious information: the covariance
    then has the weak direction (its sd along a noisy wall ~30 times the sd across it) but not its full
    size; the graph accepts a match only when every direction's sd is below 5 cm.
    """
    if ref_normals is None:
        nr, okr = normals(ref_pts)
    else:
        nr, okr = ref_normals
    rp, nr = ref_pts[okr], nr[okr]
    if len(rp) < 20 or len(pts) < 20:
        raise GeometryError(f"{len(rp)} reference / {len(pts)} scan points with normals (need 20)")
    tree = cKDTree(rp)
    z = np.array(guess, float)
    g = gate
    H = None
    for it in range(iterations):
        c, s = math.cos(z[2]), math.sin(z[2])
        p = pts @ np.array([[c, s], [-s, c]]) + z[:2]
        d, j = tree.query(p, distance_upper_bound=g)
        ok = np.isfinite(d)
        if ok.sum() < 20:
            raise GeometryError(f"{int(ok.sum())} scan points paired (need 20)")
        q, n, pj, pk = pts[ok], nr[j[ok]], rp[j[ok]], p[ok]
        e = np.einsum("ij,ij->i", n, pk - pj)
        J = np.column_stack([n[:, 0], n[:, 1], n[:, 0] * (-s * q[:, 0] - c * q[:, 1]) + n[:, 1] *
                             (c * q[:, 0] - s * q[:, 1])])
        a = np.abs(e)
        w = np.where(a <= huber, 1.0, huber / np.maximum(a, 1e-12))
        H = (J * w[:, None]).T @ J
        ev = np.linalg.eigvalsh(H)
        if ev.min() <= 1e-9 * ev.max():
            raise GeometryError("the paired points leave the pose unconstrained")
        step = -np.linalg.solve(H, (J * w[:, None]).T @ e)
        z = z + step
        z[2] = math.atan2(math.sin(z[2]), math.cos(z[2]))
        g = max(final_gate, 0.7 * g)
        if np.abs(step).max() < tol and g <= final_gate:
            break
    s2 = max(float((w * e**2).sum() / max(w.sum() - 3, 1)), sigma**2)
    c, s = math.cos(z[2]), math.sin(z[2])
    p = pts @ np.array([[c, s], [-s, c]]) + z[:2]
    d, j = tree.query(p, distance_upper_bound=inlier_tol * 4)
    ok = np.isfinite(d)
    perp = np.full(len(p), np.inf)
    perp[ok] = np.abs(np.einsum("ij,ij->i", nr[j[ok]], p[ok] - rp[j[ok]]))
    frac = float(((perp < inlier_tol) & (d < inlier_tol * 4)).mean())
    C = s2 * np.linalg.inv(H)
    return IcpResult(z, (C + C.T) / 2, frac, int(ok.sum()))
