"""The global line map (seed sections 5 and 7): line transforms, visibility, information-form merging.

A map line is ``x cos theta + y sin theta = rho`` in the world frame W with the side it was seen from kept:
the observer stands on the negative side (``n . p - rho < 0`` for ``n = (cos theta, sin theta)``), so
``rho`` may be negative and two faces of a thin wall stay two lines. In the robot frame of any pose that
sees the line, ``rho_L = rho - x cos theta - y sin theta > 0``.

Transforms between the robot frame at pose ``x = (x, y, phi)`` and W (seed eq. 14)::

    theta_G = phi + theta_L,    rho_G = rho_L + x cos theta_G + y sin theta_G            (to W)
    theta_L = theta_G - phi,    rho_L = rho_G - x cos theta_G - y sin theta_G            (to the robot)

Merging two estimates of one line, information form (seed eq. 15)::

    C+^-1 = C_n^-1 + C_k^-1,     w+ = C+ (C_n^-1 w_n + C_k^-1 w_k)

with the angle difference wrapped. The end points of the merged segment are the extreme projections of
both segments' end points on the merged line.
"""

from __future__ import annotations

import math

import numpy as np

from fidtrack.vision.geometry.transforms import wrap_angle


def to_local(rho_g, th_g, pose):
    """World lines (M,) seen from ``pose``: ``(rho_L, theta_L, Jx (M, 2, 3), Jm (M, 2, 2))``; the Jacobians
    of (rho_L, theta_L) with respect to the pose and to (rho_G, theta_G)."""
    rho_g, th_g = np.asarray(rho_g, float), np.asarray(th_g, float)
    x, y, phi = pose
    c, s = np.cos(th_g), np.sin(th_g)
    rho_l = rho_g - x * c - y * s
    th_l = wrap_angle(th_g - phi)
    M = len(rho_g)
    Jx = np.zeros((M, 2, 3))
    Jx[:, 0, 0], Jx[:, 0, 1], Jx[:, 1, 2] = -c, -s, -1.0
    Jm = np.zeros((M, 2, 2))
    Jm[:, 0, 0], Jm[:, 0, 1], Jm[:, 1, 1] = 1.0, x * s - y * c, 1.0
    return rho_l, np.atleast_1d(th_l), Jx, Jm


def to_global(rho_l, th_l, pose):
    """Robot-frame lines (M,) at ``pose`` in W (seed eq. 14): ``(rho_G, theta_G, Jx (M, 2, 3), Jl (M, 2, 2))``."""
    rho_l, th_l = np.asarray(rho_l, float), np.asarray(th_l, float)
    x, y, phi = pose
    th_g = np.atleast_1d(wrap_angle(th_l + phi))
    c, s = np.cos(th_g), np.sin(th_g)
    rho_g = rho_l + x * c + y * s
    d = -x * s + y * c
    M = len(rho_l)
    Jx = np.zeros((M, 2, 3))
    Jx[:, 0, 0], Jx[:, 0, 1], Jx[:, 0, 2], Jx[:, 1, 2] = c, s, d, 1.0
    Jl = np.zeros((M, 2, 2))
    Jl[:, 0, 0], Jl[:, 0, 1], Jl[:, 1, 1] = 1.0, d, 1.0
    return rho_g, th_g, Jx, Jl


def points_to_global(p, pose) -> np.ndarray:
    """(..., 2) robot-frame points at ``pose`` in W."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    p = np.asarray(p, float)
    return np.stack([pose[0] + c * p[..., 0] - s * p[..., 1], pose[1] + s * p[..., 0] + c * p[..., 1]], axis=-1)


def extent(rho, th, pts) -> np.ndarray:
    """(..., ) coordinate of points ``pts`` (..., 2) along the line direction ``(-sin th, cos th)``."""
    return -np.sin(th) * pts[..., 0] + np.cos(th) * pts[..., 1]


def ends_from_extent(rho, th, t0, t1) -> np.ndarray:
    """(2, 2) the points at extents t0, t1 on the line."""
    c, s = math.cos(th), math.sin(th)
    f, d = np.array([rho * c, rho * s]), np.array([-s, c])
    return np.array([f + t0 * d, f + t1 * d])


def info_merge(w1, C1, w2, C2):
    """Seed eq. 15: the information-form fusion of two (rho, theta) estimates of one line."""
    I1, I2 = np.linalg.inv(C1), np.linalg.inv(C2)
    C = np.linalg.inv(I1 + I2)
    d = np.array([w2[0] - w1[0], wrap_angle(float(w2[1] - w1[1]))])
    w = np.array(w1, float) + C @ (I2 @ d)
    w[1] = wrap_angle(float(w[1]))
    return w, (C + C.T) / 2


class LineMap:
    """Growing arrays of map lines (W frame).

    Attributes
    ----------
    rho, theta : (M,) line parameters (m, rad).     cov : (M, 2, 2) their covariance.
    t0, t1 : (M,) extents of the segment along ``(-sin theta, cos theta)`` (m), ``t0 <= t1``.
    count : (M,) times the line was observed.       first, last : (M,) scan index first and last seen.
    ids : (M,) stable identifiers.
    """

    def __init__(self, cov_floor=(0.0, 0.0)):
        self.rho = np.zeros(0)
        self.theta = np.zeros(0)
        self.cov = np.zeros((0, 2, 2))
        self.t0 = np.zeros(0)
        self.t1 = np.zeros(0)
        self.count = np.zeros(0, int)
        self.first = np.zeros(0, int)
        self.last = np.zeros(0, int)
        self.ids = np.zeros(0, int)
        self._next = 0
        self.cov_floor = np.asarray(cov_floor, float)

    def __len__(self) -> int:
        return len(self.rho)

    def ends(self) -> np.ndarray:
        """(M, 2, 2) segment end points in W."""
        c, s = np.cos(self.theta), np.sin(self.theta)
        f = np.column_stack([self.rho * c, self.rho * s])
        d = np.column_stack([-s, c])
        return np.stack([f + self.t0[:, None] * d, f + self.t1[:, None] * d], axis=1)

    def total_length(self) -> float:
        return float((self.t1 - self.t0).sum())

    def _floor(self, C):
        """Keep a covariance at least as large as the floor (sd of rho, theta) along its own axes."""
        f = self.cov_floor
        if not f.any():
            return C
        return C + np.diag(np.maximum(f**2 - np.diag(C), 0.0))

    def add(self, rho, th, cov, t0, t1, k: int) -> int:
        self.rho = np.r_[self.rho, rho]
        self.theta = np.r_[self.theta, th]
        self.cov = np.concatenate([self.cov, self._floor(np.asarray(cov, float))[None]])
        self.t0 = np.r_[self.t0, min(t0, t1)]
        self.t1 = np.r_[self.t1, max(t0, t1)]
        self.count = np.r_[self.count, 1]
        self.first = np.r_[self.first, k]
        self.last = np.r_[self.last, k]
        self.ids = np.r_[self.ids, self._next]
        self._next += 1
        return len(self.rho) - 1

    def merge(self, i: int, rho, th, cov, ends, k: int) -> None:
        """Fuse an observation (W frame, with end points ``ends`` (2, 2)) into line i (seed eq. 15)."""
        old_ends = ends_from_extent(self.rho[i], self.theta[i], self.t0[i], self.t1[i])
        w, C = info_merge((self.rho[i], self.theta[i]), self.cov[i], (rho, th), cov)
        self.rho[i], self.theta[i], self.cov[i] = w[0], w[1], self._floor(C)
        t = extent(w[0], w[1], np.concatenate([old_ends, ends]))
        self.t0[i], self.t1[i] = t.min(), t.max()
        self.count[i] += 1
        self.last[i] = k

    def remove(self, keep: np.ndarray) -> None:
        for name in ("rho", "theta", "cov", "t0", "t1", "count", "first", "last", "ids"):
            setattr(self, name, getattr(self, name)[keep])

    def merge_collinear(self, k: int, gate: float, max_gap: float, recent: int) -> int:
        """Merge pairs of map lines that are one line: parameters compatible (chi-square ``gate`` on the
        difference with the summed covariance), same side, and segments overlapping or apart by at most
        ``max_gap`` metres. Only lines seen in the last ``recent`` scans are tested (against all).
        Returns the number of merges."""
        merged = 0
        cand = np.flatnonzero(self.last >= k - recent)
        alive = np.ones(len(self), bool)
        for i in cand:
            if not alive[i]:
                continue
            dth = wrap_angle(self.theta - self.theta[i])
            drho = self.rho - self.rho[i]
            near = alive & (np.abs(dth) < 0.1) & (np.abs(drho) < 0.3)
            near[i] = False
            for j in np.flatnonzero(near):
                S = self.cov[i] + self.cov[j]
                v = np.array([drho[j], dth[j]])
                if v @ np.linalg.solve(S, v) > gate:
                    continue
                # extents of j on i's line
                ej = ends_from_extent(self.rho[j], self.theta[j], self.t0[j], self.t1[j])
                tj = extent(self.rho[i], self.theta[i], ej)
                gap = max(tj.min() - self.t1[i], self.t0[i] - tj.max())
                if gap > max_gap:
                    continue
                self.merge(i, self.rho[j], self.theta[j], self.cov[j], ej, max(self.last[i], self.last[j]))
                self.count[i] += self.count[j] - 1
                self.first[i] = min(self.first[i], self.first[j])
                alive[j] = False
                merged += 1
        if merged:
            self.remove(alive)
        return merged
