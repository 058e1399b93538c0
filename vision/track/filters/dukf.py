"""The dual unscented Kalman filter (DUKF): Wan & van der Merwe's dual estimation.

E. A. Wan and R. van der Merwe, "The unscented Kalman filter", ch. 7 of *Kalman Filtering and Neural
Networks* (S. Haykin, ed.), Wiley, 2001, section 7.4 (dual estimation). Two filterpy UKFs run side by
side each step (docs/methods.md, "Dual UKF"):

* the **state filter** on ``x = (e, alpha, theta)`` predicts with ``fx(x, u, w_hat, dt)``, the current
  leader-velocity estimate taken as known, and updates with the vision measurement;
* the **parameter filter** on ``w = (v1, w1)`` has a random-walk time update and the measurement model
  ``z = hx(fx(x_hat_{k-1}, u, w, dt))``, the previous state taken as known.
"""

from __future__ import annotations

import numpy as np

from fidtrack.vision.geometry.jacobian import central_difference
from fidtrack.vision.track.filters.base import ANGLES, RelativeFilter, sane_covariance
from fidtrack.vision.track.filters.unscented import angle_ukf, gated_update
from fidtrack.vision.track.kinematics import propagate


class DUKF(RelativeFilter):
    """Dual unscented Kalman filter: state UKF ``ukf_x`` on (e, alpha, theta), parameter UKF ``ukf_w`` on (v1, w1)."""

    name = "dukf"
    _ukfs = ("ukf_x", "ukf_w")

    def _init(self, x0):
        c = self.cfg
        self._u, self._dt = np.zeros(2), 1 / 30
        self.ukf_x = angle_ukf(3, 3, lambda x, dt, u, w: self.fx(x, u, w, dt), self._h, ANGLES, ANGLES, c)
        self.ukf_x.x = x0.copy()
        self.ukf_x.P = np.diag(np.square(c.x0_std))
        self.ukf_w = angle_ukf(2, 3, lambda w, dt: w, self._h_w, None, ANGLES, c)
        self.ukf_w.x = np.asarray(c.w0, float).copy()
        self.ukf_w.P = np.diag(np.square(c.w0_std))
        self._x_prev = x0.copy()

    def _h_w(self, w):
        """The parameter filter's measurement model: the state predicted from x_hat_{k-1} with ``w``."""
        return self._h(self.fx(self._x_prev, self._u, w, self._dt))

    def _dfdw(self, x, u, dt) -> np.ndarray:
        """d fx / d w (3, 2) at the current estimate: exact for the unicycle model, numerical otherwise."""
        if self.fx is propagate:
            e, a, th = x
            return dt * np.array([[np.cos(th - a), 0.0], [np.sin(th - a) / max(e, 1e-3), 0.0], [0.0, 1.0]])
        return central_difference(lambda w: self.fx(x, u, w, dt), np.asarray(self.ukf_w.x, float))

    def _predict(self, u, dt):
        c = self.cfg
        self._u, self._dt = u, dt
        self._x_prev = self.ukf_x.x.copy()
        # the state filter takes w as known; its uncertainty still moves the state: J_w P_w J_w^T joins Q,
        # or innovations look inconsistent and the gate locks the filter out after a manoeuvre
        Jw = self._dfdw(self.ukf_x.x, u, dt)
        self.ukf_x.Q = np.diag(np.square(c.q_x)) * dt + Jw @ self.ukf_w.P @ Jw.T
        self.ukf_x.predict(dt=dt, u=u, w=self.ukf_w.x.copy())
        self.ukf_x.P = sane_covariance(self.ukf_x.P)
        # the parameter filter's f is the identity (random walk): its unscented transform is exact, x stays
        # and P gains Q, so the prediction is written in closed form. filterpy has no hook for a closed-form
        # predict: its prior attributes (sigmas_f, x_prior, P_prior) are set as its own predict would.
        ukf_w = self.ukf_w
        ukf_w.Q = np.diag(np.square(c.q_w)) * dt
        ukf_w.P = ukf_w.P + ukf_w.Q
        ukf_w.sigmas_f = ukf_w.points_fn.sigma_points(ukf_w.x, ukf_w.P)
        ukf_w.x_prior, ukf_w.P_prior, ukf_w.stale = ukf_w.x.copy(), ukf_w.P.copy(), False

    def _update(self, z, R):
        P = self.ukf_x.P.copy()  # predicted covariance, before the update
        if not gated_update(self.ukf_x, z, R, self._gate, sane_covariance):
            return False
        # the state is taken as known in h(w), but x_hat_{k-1} is uncertain: its predicted covariance
        # joins R, or the parameter filter trusts each frame far too much
        self.ukf_w.update(z, R=R + P)
        self.ukf_w.P = sane_covariance(self.ukf_w.P)
        return True

    def _inflate_w(self, add):
        self.ukf_w.P = self.ukf_w.P + np.diag(add)

    def _inflate_x(self, add):
        self.ukf_x.P = self.ukf_x.P + np.diag(add)

    x = property(lambda self: self.ukf_x.x)
    P = property(lambda self: self.ukf_x.P)
    w = property(lambda self: self.ukf_w.x)
    Pw = property(lambda self: self.ukf_w.P)
