"""filterpy's unscented Kalman filter, made angle-aware and vectorised through its own hooks.

filterpy's ``UnscentedKalmanFilter`` takes the hooks this needs: ``x_mean_fn`` / ``z_mean_fn`` (means),
``residual_x`` / ``residual_z`` (differences), ``state_add`` and an ``UT`` argument to ``predict`` and
``update``. Angles (alpha, theta) are wrapped in every residual, mean and state addition: a mean is the
weighted mean of wrapped offsets about sigma point 0, not atan2 of sums (filterpy#197). Where no hook
exists the subclass overrides a method, each with its reason:

* ``cross_variance``: filterpy's loops over sigma points in Python; overridden with the same formula in
  one product (a method of the class, not a documented hook).
* ``update`` after an update without a predict: filterpy reuses the prior's sigma points (``sigmas_f``), a
  wrong answer for a second update; they are redrawn from the updated (x, P).
* sigma points of a P at the edge of positive definiteness: filterpy's Cholesky factor fails; the symmetric
  square root is used instead. An update whose ``P - K S K^T`` is no longer positive definite is redone in
  Joseph form (:func:`gated_update`).
"""

from __future__ import annotations

import numpy as np

from fidtrack.vision.track.filters.base import FilterError


def wrap_block(v: np.ndarray) -> np.ndarray:
    """Wrap a view of angles in place to (-pi, pi], the package's convention."""
    np.subtract(np.pi, v, out=v)
    np.mod(v, 2 * np.pi, out=v)
    np.subtract(np.pi, v, out=v)  # pi - ((pi - a) mod 2 pi) lies in (-pi, pi]
    return v


def angle_mean(sig, Wm, ang):
    """Weighted mean of sigma points (rows); components ``ang`` (a slice, or None) as the weighted mean of
    their wrapped offsets about sigma point 0, not of the raw angles (filterpy#197)."""
    m = Wm @ sig
    if ang is not None:
        ref = sig[0, ang]
        m[ang] = ref + Wm @ wrap_block(sig[:, ang] - ref)
        wrap_block(m[ang])
    return m


def angle_residual(a, b, ang):
    """``a - b`` with the components ``ang`` (a slice, or None) wrapped."""
    y = np.subtract(a, b, dtype=float)
    if ang is not None:
        wrap_block(y[..., ang])
    return y


def angle_ukf(dim_x, dim_z, fx, hx, ang_x, ang_z, cfg):
    """A filterpy UKF whose angle components (slices ``ang_x`` of the state, ``ang_z`` of the measurement,
    or None) are wrapped in every residual, mean and state addition; ``cfg`` gives alpha, beta, kappa."""
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    class _AngleUKF(UnscentedKalmanFilter):
        stale = False

        def _ut(self, sigmas, Wm, Wc, noise_cov, mean_fn, ang):
            m = mean_fn(sigmas, Wm)
            y = angle_residual(sigmas, m, ang)
            return m, (y.T * Wc) @ y + noise_cov

        def predict(self, dt=None, UT=None, fx=None, **fx_args):
            super().predict(dt, UT or (lambda s, Wm, Wc, Q, mf, rf: self._ut(s, Wm, Wc, Q, mf, ang_x)), fx,
                            **fx_args)
            self.stale = False

        def update(self, z, R=None, UT=None, hx=None, **hx_args):
            if self.stale:  # a second update without a predict: redraw (filterpy would reuse the prior's)
                self.sigmas_f = self.points_fn.sigma_points(self.x, self.P)
            self.stale = z is not None
            super().update(z, R, UT or (lambda s, Wm, Wc, Rn, mf, rf: self._ut(s, Wm, Wc, Rn, mf, ang_z)), hx,
                           **hx_args)

        def cross_variance(self, x, z, sigmas_f, sigmas_h):
            return (angle_residual(sigmas_f, x, ang_x).T * self.Wc) @ angle_residual(sigmas_h, z, ang_z)

    class _Points(MerweScaledSigmaPoints):
        """Van der Merwe's scaled sigma points in one vectorised step (same order as filterpy's loop).
        They may carry unwrapped angles: f, h, the means and the residuals are all periodic in them."""

        def sigma_points(self, x, P):
            S = (self.alpha**2 * (self.n + self.kappa)) * P
            try:
                U = np.linalg.cholesky(S).T  # sqrt((lambda + n) P)
            except np.linalg.LinAlgError:
                # P at the edge of positive definiteness (rounding after a strong update): the symmetric
                # square root of its positive part spans the same sigma points; any clearly indefinite P was
                # refused earlier by sane_covariance
                w, V = np.linalg.eigh((S + S.T) * 0.5)
                U = (V * np.sqrt(np.maximum(w, 0.0))).T
            x = np.asarray(x, float)
            return np.concatenate([x[None], x + U, x - U])

    def add(x, dx):
        out = np.add(x, dx)
        if ang_x is not None:
            wrap_block(out[ang_x])
        return out

    pts = _Points(dim_x, alpha=cfg.alpha, beta=cfg.beta, kappa=cfg.kappa)
    return _AngleUKF(dim_x=dim_x, dim_z=dim_z, dt=1.0, hx=hx, fx=fx, points=pts,
                     x_mean_fn=lambda s, w: angle_mean(s, w, ang_x),
                     z_mean_fn=lambda s, w: angle_mean(s, w, ang_z),
                     residual_x=lambda a, b: angle_residual(a, b, ang_x),
                     residual_z=lambda a, b: angle_residual(a, b, ang_z), state_add=add)


def gated_update(ukf, z, R, gate: float, sane) -> bool:
    """filterpy UKF update, undone when the squared Mahalanobis distance of the innovation exceeds ``gate``;
    ``sane(P)`` conditions the updated covariance."""
    x, P = ukf.x.copy(), ukf.P.copy()
    ukf.update(z, R=R)
    if float(ukf.mahalanobis) ** 2 > gate:
        ukf.x, ukf.P = x, P
        return False
    try:
        ukf.P = sane(ukf.P)
    except FilterError:
        # filterpy's P - K S K^T lost positive definiteness (a strong update of a spread-out prior, angles
        # wrapping across the sigma points): the Joseph form with this update's statistical linearisation
        # H = (K S)^T P^-1 is positive semi-definite by construction
        K = ukf.K
        H = np.linalg.solve(P, K @ ukf.S).T
        IKH = np.eye(len(P)) - K @ H
        ukf.P = sane(IKH @ P @ IKH.T + K @ np.asarray(R, float) @ K.T)
        ukf.joseph_fallbacks = getattr(ukf, "joseph_fallbacks", 0) + 1
    return True
