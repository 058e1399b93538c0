"""The joint UKF baseline: one filterpy UKF on the augmented state ``(e, alpha, theta, v1, w1)``."""

from __future__ import annotations

import numpy as np

from fidtrack.vision.track.filters.base import ANGLES, RelativeFilter, sane_covariance
from fidtrack.vision.track.filters.unscented import angle_ukf, gated_update


def augmented_fx(fx):
    """``f(s, dt, u)`` on ``s = (x, w)`` from ``fx(x, u, w, dt)``: the leader's velocities as a random walk."""

    def f(s, dt, u):
        out = s.copy()
        out[:3] = fx(s[:3], u, s[3:], dt)
        return out

    return f


class JointUKF(RelativeFilter):
    """One UKF on the augmented state (e, alpha, theta, v1, w1)."""

    name = "ukf"
    _ukfs = ("f",)

    def _init(self, x0):
        c = self.cfg
        self.f = angle_ukf(5, 3, augmented_fx(self.fx), lambda s: self._h(s[:3]), ANGLES, ANGLES, c)
        self.f.x = np.concatenate([x0, c.w0])
        self.f.P = np.diag(np.square(np.concatenate([c.x0_std, c.w0_std])))

    def _predict(self, u, dt):
        c = self.cfg
        self.f.Q = np.diag(np.square(np.concatenate([c.q_x, c.q_w]))) * dt
        self.f.predict(dt=dt, u=u)
        self.f.P = sane_covariance(self.f.P)

    def _update(self, z, R):
        return gated_update(self.f, z, R, self._gate, sane_covariance)

    def _inflate_w(self, add):
        self.f.P[3:, 3:] += np.diag(add)

    def _inflate_x(self, add):
        self.f.P[:3, :3] += np.diag(add)

    x = property(lambda self: self.f.x[:3])
    P = property(lambda self: self.f.P[:3, :3])
    w = property(lambda self: self.f.x[3:])
    Pw = property(lambda self: self.f.P[3:, 3:])
