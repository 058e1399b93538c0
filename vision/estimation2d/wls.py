"""Optimal planar pose from point and line correspondences by weighted least squares.

G. A. Borges and M.-J. Aldon, "Optimal mobile robot pose estimation using geometrical maps", IEEE
Transactions on Robotics and Automation 18(1), 2002 (the WLS paper; equation numbers are its).

Unified features (section IV): a point is its coordinates; an infinite
line with normal angle ``theta`` and distance ``rho`` is its closest point to
the origin ``rho (cos theta, sin theta)``. Between a global frame (features
``f``) and a local frame (features ``f'``) related by the planar transform
``z = (t, phi)``::

    p' = R(phi) (p - t),   R(phi) = [[cos phi, sin phi], [-sin phi, cos phi]]      (eq. 10-11)
    f' = R(phi) (f - E t)                                                          (eq. 12, 16-17)

with ``E = I`` for a point and ``E = n n^T`` (``n`` the global line's unit
normal) for a line. (The paper's eq. 16-17 are garbled in the extracted text;
this form is derived from eq. 13-15 and reproduces the worked example of
section VIII exactly: see the tests.) The weighted cost
``J = sum_n w_n ||r_n||^2`` with ``r_n = f'_n - R(phi) (f_n - E_n t)`` (eq. 18-20)
is minimised in closed form:

* for a fixed rotation, t is linear in ``gamma = (cos phi, sin phi)``:
  ``t = M^-1 (q - N gamma)`` (eq. 22, 33), ``M = sum w E^2``;
* substituted back, ``J(phi) = gamma^T Q gamma - 2 p^T gamma + c``, whose
  stationary points solve ``Q12 cos 2phi + (Q22 - Q11)/2 sin 2phi + p1 sin phi
  - p2 cos phi = 0`` (the form of eq. 32), at most four roots: with
  ``z = exp(i phi)`` a quartic in z, solved by Aberth-Ehrlich iteration and
  polished by Newton steps on ``dJ/dphi``, then by two Gauss-Newton steps on the full
  residuals (the reduced coefficients lose digits to cancellation);
* minima are kept by ``d2J/dphi2 > 0``; the least cost wins. When two minima
  remain within ``tie_rtol`` of each other (symmetric configurations) the one
  nearest ``phi_pred`` wins if a prediction is given, else the least cost, and
  the result says ``ambiguous``.

Everything is a sum over correspondences: the cost is O(N). The arithmetic is compiled
(:mod:`fidtrack.vision.estimation2d.wls_kernel`, numba): a solve with its covariance costs a few
microseconds plus about 0.1 us per correspondence (``bench/bench_wls.py``). The pose
covariance follows eq. 34-38 (``E_n`` held fixed); the robust variant
reweights by ``exp(-||r_n|| / s)``, ``s = -2.6 median ||r|| / ln 0.1``, at most
five times (eq. 39). An ill-conditioned ``M`` (only parallel lines) or an
undetermined rotation (a single point) raises :class:`GeometryError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fidtrack.vision.errors import GeometryError
from fidtrack.vision.estimation2d import wls_kernel as kernel


@dataclass
class Features:
    """Correspondences in the unified form.

    Attributes
    ----------
    f_global, f_local : (N, 2) arrays
        Unified feature vectors in the global and the local frame (metres).
    is_line : (N,) bool
        True for a line (then ``f`` is its closest point to the origin), False for a point.
    weights : (N,) array
        Correspondence weights ``w_n > 0``.
    cov_global, cov_local : (N, 2, 2) arrays or None
        Feature covariances (eq. 36-37); None means exact features.
    """

    f_global: np.ndarray
    f_local: np.ndarray
    is_line: np.ndarray
    weights: np.ndarray
    cov_global: np.ndarray | None = None
    cov_local: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.f_global)


def line_feature(rho: float, theta: float) -> np.ndarray:
    """Unified vector of the line ``x cos theta + y sin theta = rho``: ``rho (cos theta, sin theta)``."""
    return np.array([rho * math.cos(theta), rho * math.sin(theta)])


def features(points_global=(), points_local=(), lines_global=(), lines_local=(), point_weights=None,
             line_weights=None, point_cov=None, line_cov=None) -> Features:
    """Build :class:`Features` from (K, 2) point pairs and (L, 2) line pairs given as ``(rho, theta)``.

    Lines must have ``rho > 0`` (a line through the origin has no closest point that fixes its normal; move
    the origin). Weights default to 1; ``point_cov`` / ``line_cov`` are (2, 2) covariances of the unified
    vectors applied to every feature of that kind (both frames).
    """
    Pg = np.asarray(points_global, float).reshape(-1, 2)
    Pl = np.asarray(points_local, float).reshape(-1, 2)
    Lg = np.asarray(lines_global, float).reshape(-1, 2)
    Ll = np.asarray(lines_local, float).reshape(-1, 2)
    if len(Pg) != len(Pl) or len(Lg) != len(Ll):
        raise GeometryError(f"correspondences must pair up: {len(Pg)} vs {len(Pl)} points, "
                            f"{len(Lg)} vs {len(Ll)} lines")
    if np.any(Lg[:, 0] <= 0) or np.any(Ll[:, 0] <= 0):
        raise GeometryError("a line through the origin (rho <= 0) has no unified vector; give rho > 0")
    fg = np.concatenate([Pg, Lg[:, :1] * np.column_stack([np.cos(Lg[:, 1]), np.sin(Lg[:, 1])])])
    fl = np.concatenate([Pl, Ll[:, :1] * np.column_stack([np.cos(Ll[:, 1]), np.sin(Ll[:, 1])])])
    is_line = np.r_[np.zeros(len(Pg), bool), np.ones(len(Lg), bool)]
    w = np.r_[np.ones(len(Pg)) if point_weights is None else np.broadcast_to(point_weights, len(Pg)),
              np.ones(len(Lg)) if line_weights is None else np.broadcast_to(line_weights, len(Lg))]
    cov = None
    if point_cov is not None or line_cov is not None:
        pc = np.zeros((2, 2)) if point_cov is None else np.asarray(point_cov, float)
        lc = np.zeros((2, 2)) if line_cov is None else np.asarray(line_cov, float)
        cov = np.concatenate([np.broadcast_to(pc, (len(Pg), 2, 2)), np.broadcast_to(lc, (len(Lg), 2, 2))])
    return Features(fg, fl, is_line, np.asarray(w, float), cov, cov)


@dataclass
class WLSResult:
    """A planar pose ``z = (t_x, t_y, phi)``: ``p_local = R(phi) (p_global - t)``.

    ``t`` is the local frame's origin in the global frame, ``phi`` the local frame's rotation from the
    global one (radians, counter-clockwise). ``covariance`` is (3, 3) in the order (t_x, t_y, phi).
    ``minima`` lists every local minimum found as ``(phi, cost)``; ``ambiguous`` is True when two minima
    were tied and no prediction separated them. ``iterations`` counts robust reweightings (0 when not
    robust); ``weights`` are the final weights.
    """

    t: np.ndarray
    phi: float
    cost: float
    covariance: np.ndarray
    minima: list = field(default_factory=list)
    ambiguous: bool = False
    iterations: int = 0
    weights: np.ndarray | None = None

    @property
    def z(self) -> np.ndarray:
        return np.array([self.t[0], self.t[1], self.phi])


def _R(phi: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, s], [-s, c]])


def _E(F: Features) -> np.ndarray:
    """(N, 2, 2): I for points, n n^T for lines (n the global line's unit normal)."""
    E = np.broadcast_to(np.eye(2), (len(F), 2, 2)).copy()
    if F.is_line.any():
        n = F.f_global[F.is_line]
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
        E[F.is_line] = n[:, :, None] * n[:, None, :]
    return E


def stationary_angles(Q: np.ndarray, p: np.ndarray) -> list[float]:
    """All solutions of ``dJ/dphi = 0`` (at most four), from the quartic in ``z = exp(i phi)``.

    ``A cos 2phi + B sin 2phi + C cos phi + D sin phi = 0`` with ``A = Q12``, ``B = (Q22 - Q11)/2``,
    ``C = -p2``, ``D = p1``; times ``2 z^2``:
    ``(A - iB) z^4 + (C - iD) z^3 + (C + iD) z + (A + iB) = 0``. Its roots by Aberth-Ehrlich iteration,
    each polished by Newton steps on ``dJ/dphi`` (:func:`fidtrack.vision.estimation2d.wls_kernel.stationary`).
    """
    Q, p = np.asarray(Q, float), np.asarray(p, float)
    out = np.empty(4)
    m = kernel.stationary(float(Q[0, 0]), float(Q[0, 1]), float(Q[1, 1]), float(p[0]), float(p[1]), out)
    return out[:m].tolist()


def residuals(F: Features, t, phi: float, E: np.ndarray | None = None) -> np.ndarray:
    """``r_n = f'_n - R(phi) (f_n - E_n t)`` (eq. 20), (N, 2)."""
    E = _E(F) if E is None else E
    return F.f_local - (F.f_global - np.einsum("nij,j->ni", E, np.asarray(t, float))) @ _R(phi).T


def cost(F: Features, t, phi: float, weights=None, E: np.ndarray | None = None) -> float:
    """``J = sum_n w_n ||r_n||^2`` (eq. 18)."""
    r = residuals(F, t, phi, E)
    w = F.weights if weights is None else weights
    return float(w @ (r**2).sum(1))


def wls_pose(F: Features, phi_pred: float | None = None, robust: bool = False, max_robust_iter: int = 5,
             window_refit: bool = True, tie_rtol: float = 1e-6) -> WLSResult:
    """The global minimum of the weighted cost over (t, phi); see the module text.

    Parameters
    ----------
    F : the correspondences (:func:`features`).
    phi_pred : predicted rotation, used only to break a tie between two minima.
    robust : reweight by eq. 39 (``w_n <- w_n exp(-||r_n|| / s)``), at most ``max_robust_iter`` times.
    window_refit : after the reweighting, refit the correspondences inside the window (robust weight
        >= 0.01 of their own: residual <= 5.2 median, about 6 sigma for Gaussian inliers) with their own
        weights, the others dropped. Eq. 39 alone leaves the inliers unequally weighted, which costs
        accuracy: with 30 % gross outliers the translation error is within 2x the outlier-free one in
        94.6 % of 1,000 trials with eq. 39 alone and in 99.9 % with the refit
        (``python bench/wls_robust_share.py --trials 1000``).
        False gives the WLS paper's estimator.
    tie_rtol : two minima whose costs differ by less than this (relative) are a tie.
    """
    fg, fl = np.asarray(F.f_global, float), np.asarray(F.f_local, float)
    is_line, w = np.asarray(F.is_line, bool), np.asarray(F.weights, float)
    if fg.shape != fl.shape or fg.ndim != 2 or fg.shape[1] != 2 or is_line.shape != w.shape \
            or is_line.shape != fg.shape[:1]:
        raise GeometryError(f"WLS: features must be two (N, 2) arrays of one shape with (N,) is_line and weights, "
                            f"got {fg.shape}, {fl.shape}, {is_line.shape}, {w.shape}")
    covs = []
    for name, C in (("cov_global", F.cov_global), ("cov_local", F.cov_local)):
        if C is None:
            covs.append(kernel.NO_COV)
            continue
        C = np.ascontiguousarray(C, float)
        if C.shape != (len(fg), 2, 2) or not np.isfinite(C).all():
            raise GeometryError(f"WLS: {name} must be finite, of shape ({len(fg)}, 2, 2); got {C.shape}")
        covs.append(C)
    out, w_out = np.empty(kernel.OUT_LEN), np.empty(len(fg))
    if phi_pred is not None and not math.isfinite(phi_pred):
        raise GeometryError(f"WLS: phi_pred must be finite, got {phi_pred}")
    opts = np.array([np.nan if phi_pred is None else phi_pred, robust, max_robust_iter, window_refit, tie_rtol],
                    float)
    st = kernel.solve(fg, fl, is_line, w, covs[0], covs[1], opts, out, w_out)
    if st != kernel.OK:
        n_constraints = 2 * int((~is_line).sum()) + int(is_line.sum())
        raise GeometryError(_MESSAGES[st].format(n=n_constraints))
    nmin = int(out[5])
    return WLSResult(t=out[:2].copy(), phi=float(out[2]), cost=float(out[3]), covariance=out[14:23].reshape(3, 3),
                     minima=[(float(out[6 + 2 * j]), float(out[7 + 2 * j])) for j in range(nmin)],
                     ambiguous=bool(out[4]), iterations=int(out[23]), weights=w_out)


_MESSAGES = {
    kernel.E_CONSTRAINTS: "WLS: {n} scalar constraints for 3 unknowns: give at least two points, or a point and a line, "
                      "or three lines",
    kernel.E_TRANSLATION: "WLS: the translation is undetermined (M is singular: only parallel lines, or no point and "
                      "too few lines)",
    kernel.E_ROTATION: "WLS: the rotation is undetermined (J does not depend on phi: a single point, or features all "
                   "at the origin)",
    kernel.E_NO_MINIMUM: "WLS: no minimum of J(phi) found",
    kernel.E_NONFINITE_INPUT: "WLS: features or weights contain NaN or inf",
    kernel.E_WEIGHTS: "WLS: weights must be positive",
    kernel.E_HUGE: "WLS: features beyond 1e9 (or weights beyond 1e15): rescale the problem",
    kernel.E_LINE_ORIGIN: "WLS: a global line through the origin has no unified vector",
    kernel.E_NONFINITE_RESULT: "WLS: no finite solution (numerically degenerate configuration)",
}
