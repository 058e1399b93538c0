"""The reprojection model shared by every pose solver: residuals, their Jacobian, the normal equations
and the pose covariance.

Residuals are in pixels, ``r_i = A (x_i - pi(R p_i + t))`` with ``x_i`` undistorted normalised image
points (N, 2), ``p_i`` model points (N, 3, metres), ``pi`` the pinhole projection and ``A`` the 2x2 pixel
part of K (focal lengths and skew). The Jacobian is taken w.r.t. the SE(3) increment of
:mod:`fidtrack.vision.geometry.se3` (rotation first). Under Gaussian pixel noise of ``sigma`` px per axis the
maximum-likelihood pose has covariance ``sigma^2 (J^T J)^-1`` (docs/methods.md, "Lowe's method"), which
is also the Cramer-Rao bound at the true pose (:mod:`fidtrack.vision.pose.crlb`).
"""

from __future__ import annotations

import math

import numpy as np

from fidtrack.vision.errors import GeometryError


def residuals_and_jacobian(T: np.ndarray, P: np.ndarray, x: np.ndarray, A: np.ndarray):
    """Pixel residuals (2N,) ``A (x - pi(q))`` and their Jacobian (2N, 6) w.r.t. (delta, t).

    With ``a = R p``, ``q = a + t``, ``(u, v) = (q_x, q_y) / q_z``::

        du/d delta = (-u a_y, a_z + u a_x, -a_y) / q_z     du/dt = (1, 0, -u) / q_z
        dv/d delta = (-a_z - v a_y, v a_x, a_x) / q_z      dv/dt = (0, 1, -v) / q_z

    and ``J = -A [du; dv]`` per point. Raises :class:`GeometryError` when a
    point is at or behind the camera. This is the readable reference; the
    solver's loop uses :class:`NormalEquations`, which is tested against it.
    """
    a = P @ T[:3, :3].T
    q = a + T[:3, 3]
    z = q[:, 2]
    if np.any(z <= 1e-12):
        raise GeometryError("a model point is at or behind the camera for this pose")
    iz = 1.0 / z
    u = q[:, 0] * iz
    v = q[:, 1] * iz
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
    n = len(P)
    du = np.empty((n, 6))
    dv = np.empty((n, 6))
    du[:, 0] = -u * ay * iz
    du[:, 1] = (az + u * ax) * iz
    du[:, 2] = -ay * iz
    du[:, 3] = iz
    du[:, 4] = 0.0
    du[:, 5] = -u * iz
    dv[:, 0] = (-az - v * ay) * iz
    dv[:, 1] = v * ax * iz
    dv[:, 2] = ax * iz
    dv[:, 3] = 0.0
    dv[:, 4] = iz
    dv[:, 5] = -v * iz
    eu, ev = x[:, 0] - u, x[:, 1] - v
    J = np.empty((n, 2, 6))
    r = np.empty((n, 2))
    if A[0, 1] == 0.0:
        J[:, 0] = du * -A[0, 0]
        r[:, 0] = A[0, 0] * eu
    else:
        J[:, 0] = -(A[0, 0] * du + A[0, 1] * dv)
        r[:, 0] = A[0, 0] * eu + A[0, 1] * ev
    J[:, 1] = dv * -A[1, 1]
    r[:, 1] = A[1, 1] * ev
    return r.reshape(-1), J.reshape(-1, 6)


def residuals(T: np.ndarray, P: np.ndarray, x: np.ndarray, A: np.ndarray) -> np.ndarray | None:
    """Pixel residuals (2N,) only (no Jacobian); ``None`` when a point is at or behind the camera."""
    q = P @ T[:3, :3].T + T[:3, 3]
    if np.any(q[:, 2] <= 1e-12):
        return None
    e = x - q[:, :2] / q[:, 2:]
    return (e @ A.T).reshape(-1)


class NormalEquations:
    """Gauss-Newton normal equations of one problem, built with few numpy calls.

    ``at(R, t)`` returns the 7x7 matrix ``G = [J r]^T [J r]`` (``J^T J``,
    ``J^T r`` and ``r^T r`` in one product) for the residuals and Jacobian of
    :func:`residuals_and_jacobian`. The derivative of ``q = R p + t`` is linear
    in ``a = R p``: ``dq/d(delta, t) = a @ L + E`` with constant ``L`` (3, 18)
    and ``E`` = ``[0 | I]``; the projection's derivative is
    ``-(A / z) ([dq_x; dq_y] - (u, v) dq_z)``.
    """

    _L = np.zeros((3, 18))
    # rows of -[a]x: (0, a_z, -a_y), (-a_z, 0, a_x), (a_y, -a_x, 0)
    _L[2, 1], _L[1, 2], _L[2, 6], _L[0, 8], _L[1, 12], _L[0, 13] = 1, -1, -1, 1, 1, -1
    _E = np.zeros((3, 6))
    _E[:, 3:] = np.eye(3)
    _E = _E.ravel()

    def __init__(self, P: np.ndarray, x: np.ndarray, A: np.ndarray, w: np.ndarray | None = None,
                 W: np.ndarray | None = None):
        """``w`` (N,), optional: each point's residual weight (its reference sigma over its own). ``W``
        (B, 2k, 2k), optional: whitening blocks over consecutive groups of k = N / B points (a face's corners),
        the residuals and Jacobian of block b multiplied by ``W[b]`` (correlated corner noise: ``W^T W``
        proportional to the block's inverse covariance); not with ``w``."""
        self.P, self.x, self.A, self.n = P, x, A, len(P)
        self.w = None if w is None else np.asarray(w, float)[:, None]
        self.W = None if W is None else np.asarray(W, float)
        if self.W is not None and (self.W.ndim != 3 or self.W.shape[1] != self.W.shape[2]
                                   or self.W.shape[0] * self.W.shape[1] != 2 * self.n):
            raise GeometryError(f"whitening blocks must be (B, 2k, 2k) with B k = {self.n} points, "
                                f"got {self.W.shape}")
        self.skew = A[0, 1] != 0.0 or A[1, 0] != 0.0
        self.dA = A.diagonal().copy()
        self.mdA = -self.dA
        self.JR = np.empty((self.n, 2, 7))
        self.JR2 = self.JR.reshape(-1, 7)

    def residuals(self, R: np.ndarray, t: np.ndarray) -> np.ndarray | None:
        """Pixel residuals (N, 2), None when a point is at or behind the camera."""
        q = self.P @ R.T + t
        z = q[:, 2:]
        if z.min() <= 1e-12:
            return None
        e = self.x - q[:, :2] / z
        e = e @ self.A.T if self.skew else e * self.dA
        if self.W is not None:
            return np.einsum("bij,bj->bi", self.W, e.reshape(len(self.W), -1)).reshape(self.n, 2)
        return e if self.w is None else e * self.w

    def at(self, R: np.ndarray, t: np.ndarray) -> np.ndarray | None:
        """``G`` (7, 7) at the pose, None when a point is at or behind the camera."""
        a = self.P @ R.T
        q = a + t
        z = q[:, 2:]
        if z.min() <= 1e-12:
            return None
        uv = q[:, :2] / z
        D = (a @ self._L + self._E).reshape(self.n, 3, 6)
        X = D[:, :2] - uv[:, :, None] * D[:, 2:3]
        if self.skew:
            np.multiply(self.A @ X, (-1.0 / z)[:, :, None], out=self.JR[:, :, :6])
            self.JR[:, :, 6] = (self.x - uv) @ self.A.T
        else:
            np.multiply(X, (self.mdA / z)[:, :, None], out=self.JR[:, :, :6])
            np.multiply(self.x - uv, self.dA, out=self.JR[:, :, 6])
        if self.w is not None:
            self.JR *= self.w[:, :, None]
        if self.W is not None:
            JRw = np.matmul(self.W, self.JR2.reshape(len(self.W), -1, 7)).reshape(-1, 7)
            return JRw.T @ JRw
        return self.JR2.T @ self.JR2


def solve6(H: np.ndarray, g: np.ndarray) -> np.ndarray | None:
    """``H^-1 g`` for a 6x6 system through ``cv2.solve`` (a third of numpy's call cost); None when singular."""
    import cv2

    ok, s = cv2.solve(H, g.reshape(6, 1), flags=cv2.DECOMP_CHOLESKY)  # OpenCV 5 reads a 1-D array as a row
    if not ok:
        ok, s = cv2.solve(H, g.reshape(6, 1), flags=cv2.DECOMP_SVD)
        if not ok:
            return None
    return s.ravel()


def inverse_pd(H: np.ndarray) -> np.ndarray:
    """``H^-1`` symmetrised; NaN matrix when H is not finite positive definite."""
    import cv2

    if not math.isfinite(float(H.sum())):
        return np.full((6, 6), np.nan)
    ok, C = cv2.invert(H, flags=cv2.DECOMP_CHOLESKY)
    if not ok:
        return np.full((6, 6), np.nan)
    return (C + C.T) * 0.5


def covariance(J: np.ndarray, sigma_px) -> np.ndarray:
    """``sigma^2 (J^T J)^-1``; NaN matrix when J^T J is singular (not positive definite).

    ``sigma_px`` a (2N, 2N) matrix: the corners' covariance S (px^2, correlated noise), ``(J^T S^-1 J)^-1``.
    """
    if np.ndim(sigma_px) == 2:
        return inverse_pd(J.T @ np.linalg.solve(sigma_px, J))
    return inverse_pd(J.T @ J) * sigma_px**2


def whitening(covs) -> np.ndarray:
    """(B, m, m) blocks ``W`` with ``W^T W = S^-1`` for each (m, m) covariance ``S`` of ``covs`` (Cholesky)."""
    S = np.asarray(covs, float)
    try:
        L = np.linalg.cholesky(np.linalg.inv(S))
    except np.linalg.LinAlgError:
        raise GeometryError("a corner covariance is not positive definite") from None
    return np.transpose(L, (0, 2, 1))
