"""The EKF baseline on the augmented state ``(e, alpha, theta, v1, w1)``, linearised by central differences."""

from __future__ import annotations

import numpy as np

from fidtrack.vision.geometry.jacobian import central_difference
from fidtrack.vision.geometry.transforms import planar_residual, wrap_angle
from fidtrack.vision.track.filters.base import ANGLES, RelativeFilter, sane_covariance
from fidtrack.vision.track.filters.joint_ukf import augmented_fx
from fidtrack.vision.track.filters.unscented import angle_residual


class EKF(RelativeFilter):
    """Extended Kalman filter on (e, alpha, theta, v1, w1); Jacobians by central differences (h = 1e-6)."""

    name = "ekf"

    def _init(self, x0):
        c = self.cfg
        self._f = augmented_fx(self.fx)
        self.s = np.concatenate([x0, c.w0])
        self.S = np.diag(np.square(np.concatenate([c.x0_std, c.w0_std])))

    def _predict(self, u, dt):
        c = self.cfg
        F = central_difference(lambda s: self._f(s, dt, u), self.s, 1e-6, subtract=planar_residual)
        self.s = self._f(self.s, dt, u)
        self.S = sane_covariance(F @ self.S @ F.T + np.diag(np.square(np.concatenate([c.q_x, c.q_w]))) * dt)

    def _H(self) -> np.ndarray:
        H = np.zeros((3, 5))
        if self.hx is None:
            H[:, :3] = np.eye(3)
        else:
            H[:, :3] = central_difference(self.hx, self.s[:3], 1e-6, subtract=planar_residual)
        return H

    def _update(self, z, R):
        H = self._H()
        y = angle_residual(z, self._h(self.s[:3]), ANGLES)
        S = H @ self.S @ H.T + R
        Si = np.linalg.inv(S)
        if float(y @ Si @ y) > self._gate:
            return False
        K = self.S @ H.T @ Si
        self.s = self.s + K @ y
        self.s[1:3] = wrap_angle(self.s[1:3])
        IKH = np.eye(5) - K @ H
        self.S = sane_covariance(IKH @ self.S @ IKH.T + K @ R @ K.T)
        return True

    def _inflate_w(self, add):
        self.S[3:, 3:] += np.diag(add)

    def _inflate_x(self, add):
        self.S[:3, :3] += np.diag(add)

    x = property(lambda self: self.s[:3])
    P = property(lambda self: self.S[:3, :3])
    w = property(lambda self: self.s[3:])
    Pw = property(lambda self: self.S[3:, 3:])
