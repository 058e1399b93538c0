"""Optimal planar pose from point and line correspondences: Borges & Aldon's WLS (2002).

Unified features (seed section IV): a point is its coordinates; an infinite
line with normal angle ``theta`` and distance ``rho`` is its closest point to
the origin ``rho (cos theta, sin theta)``. Between a global frame (features
``f``) and a local frame (features ``f'``) related by the planar transform
``z = (t, phi)``::

    p' = R(phi) (p - t),   R(phi) = [[cos phi, sin phi], [-sin phi, cos phi]]      (eq. 10-11)
    f' = R(phi) (f - E t)                                                          (eq. 12, 16-17)

with ``E = I`` for a point and ``E = n n^T`` (``n`` the global line's unit
normal) for a line. (The seed's eq. 16-17 are garbled in the extracted text;
this form is derived from eq. 13-15 and reproduces the worked example of
section VIII exactly: see the tests.) The weighted cost
``J = sum_n w_n ||r_n||^2`` with ``r_n = f'_n - R(phi) (f_n - E_n t)`` (eq. 18-20)
is minimised in closed form:

* for a fixed rotation, t is linear in ``gamma = (cos phi, sin phi)``:
  ``t = M^-1 (q - N gamma)`` (eq. 22, 33), ``M = sum w E^2``;
* substituted back, ``J(phi) = gamma^T Q gamma - 2 p^T gamma + c``, whose
  stationary points solve ``Q12 cos 2phi + (Q22 - Q11)/2 sin 2phi + p1 sin phi
  - p2 cos phi = 0`` (the form of eq. 32), at most four roots: with
  ``z = exp(i phi)`` a quartic in z, solved by its companion matrix and
  polished by Newton steps on ``dJ/dphi``;
* minima are kept by ``d2J/dphi2 > 0``; the least cost wins. When two minima
  remain within ``tie_rtol`` of each other (symmetric configurations) the one
  nearest ``phi_pred`` wins if a prediction is given, else the least cost, and
  the result says ``ambiguous``.

Everything is a sum over correspondences: the cost is O(N). The pose
covariance follows eq. 34-38 (``E_n`` held fixed); the robust variant
reweights by ``exp(-||r_n|| / s)``, ``s = -2.6 median ||r|| / ln 0.1``, at most
five times (eq. 39). An ill-conditioned ``M`` (only parallel lines) or an
undetermined rotation (a single point) raises :class:`GeometryError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import GeometryError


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


def _dR(phi: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[-s, c], [-c, -s]])


def _E(F: Features) -> np.ndarray:
    """(N, 2, 2): I for points, n n^T for lines (n the global line's unit normal)."""
    E = np.broadcast_to(np.eye(2), (len(F), 2, 2)).copy()
    if F.is_line.any():
        n = F.f_global[F.is_line]
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
        E[F.is_line] = n[:, :, None] * n[:, None, :]
    return E


def _reduced(F: Features, w: np.ndarray, E: np.ndarray):
    """M's inverse, q, N and the rotation-only quadratic (Q, p) of ``J(phi) = g^T Q g - 2 p^T g + const``,
    ``g = (cos phi, sin phi)``; O(N)."""
    f, fl = F.f_global, F.f_local
    # R^T f' = G gamma with G = [[x', -y'], [y', x']]: ||r|| = ||G gamma - f + E t||
    G = np.empty((len(F), 2, 2))
    G[:, 0, 0], G[:, 0, 1], G[:, 1, 0], G[:, 1, 1] = fl[:, 0], -fl[:, 1], fl[:, 1], fl[:, 0]
    M = np.einsum("n,nij->ij", w, E)  # E^2 = E (projector or identity)
    d = np.linalg.svd(M, compute_uv=False)
    if d[-1] <= 1e-10 * max(d[0], 1e-300):
        raise GeometryError("WLS: the translation is undetermined (M is singular: only parallel lines, or no "
                            "point and too few lines)")
    Mi = np.linalg.inv(M)
    q = np.einsum("n,nij,nj->i", w, E, f)
    N = np.einsum("n,nij,njk->ik", w, E, G)
    Q = np.eye(2) * float(w @ (fl**2).sum(1)) - N.T @ Mi @ N
    p = np.einsum("n,nji,nj->i", w, G, f) - N.T @ Mi @ q
    return Mi, q, N, Q, p


def _dJ(phi, Q, p):
    c, s = math.cos(phi), math.sin(phi)
    return 2 * (Q[0][1] * (c * c - s * s) + (Q[1][1] - Q[0][0]) * s * c + p[0] * s - p[1] * c)


def _d2J(phi, Q, p):
    """``2 (-g^T Q g + g'^T Q g' + p^T g)``, ``g = (cos, sin)``, ``g' = (-sin, cos)``; scalar code (hot loop)."""
    c, s = math.cos(phi), math.sin(phi)
    q00, q01, q11 = Q[0][0], Q[0][1], Q[1][1]
    gQg = q00 * c * c + 2 * q01 * c * s + q11 * s * s
    pQp = q00 * s * s - 2 * q01 * s * c + q11 * c * c
    return 2 * (pQp - gQg + p[0] * c + p[1] * s)


def stationary_angles(Q: np.ndarray, p: np.ndarray) -> list[float]:
    """All solutions of ``dJ/dphi = 0`` (at most four), from the quartic in ``z = exp(i phi)``.

    ``A cos 2phi + B sin 2phi + C cos phi + D sin phi = 0`` with ``A = Q12``, ``B = (Q22 - Q11)/2``,
    ``C = -p2``, ``D = p1``; times ``2 z^2``:
    ``(A - iB) z^4 + (C - iD) z^3 + (C + iD) z + (A + iB) = 0``.
    """
    Q, p = np.asarray(Q, float).tolist(), np.asarray(p, float).tolist()  # Python floats for the scalar loop
    A, B, C, D = Q[0][1], (Q[1][1] - Q[0][0]) / 2, -p[1], p[0]
    coef = np.array([A - 1j * B, C - 1j * D, 0.0, C + 1j * D, A + 1j * B])
    scale = np.abs(coef).max()
    if scale <= 1e-300:
        return []
    coef = coef / scale
    while len(coef) > 1 and abs(coef[0]) < 1e-12:  # degenerate leading terms: a lower degree
        coef = coef[1:]
    roots = np.roots(coef) if len(coef) > 1 else np.array([])
    out = []
    for r in roots:
        if abs(r) < 1e-9:
            continue
        phi = math.atan2(r.imag, r.real)
        for _ in range(12):  # Newton polish on dJ/dphi (from a root off the unit circle it starts far)
            d2 = _d2J(phi, Q, p)
            if d2 == 0.0:
                break
            step = _dJ(phi, Q, p) / d2
            phi -= step
            if abs(step) < 1e-15:
                break
        phi = math.remainder(phi, 2 * math.pi)
        if all(abs(math.remainder(phi - o, 2 * math.pi)) > 1e-6 for o in out):  # off-circle roots polish onto
            #                                                                       a real one: keep it once
            out.append(phi)
    return out


def _solve_once(F: Features, w: np.ndarray, E: np.ndarray, phi_pred, tie_rtol):
    Mi, q, N, Q, p = _reduced(F, w, E)
    scale = max(abs(Q).max(), np.abs(p).max(), 1e-300)
    if abs(Q[0, 1]) + abs(Q[1, 1] - Q[0, 0]) / 2 + np.abs(p).sum() <= 1e-12 * max(scale, float(w.sum())):
        raise GeometryError("WLS: the rotation is undetermined (J does not depend on phi: a single point, "
                            "or features all at the origin)")
    Ql, pl = Q.tolist(), p.tolist()
    cands = [phi for phi in stationary_angles(Q, p) if _d2J(phi, Ql, pl) > 0]
    if not cands:
        raise GeometryError("WLS: no minimum of J(phi) found")

    def t_of(phi):
        return Mi @ (q - N @ np.array([math.cos(phi), math.sin(phi)]))

    minima = sorted(((phi, cost(F, t_of(phi), phi, w, E)) for phi in cands), key=lambda m: m[1])
    best, ambiguous = minima[0], False
    floor = 1e-12 * float(w @ ((F.f_global**2).sum(1) + (F.f_local**2).sum(1)))  # rounding level of J
    if len(minima) > 1 and minima[1][1] - minima[0][1] <= tie_rtol * minima[0][1] + floor:
        if phi_pred is not None:
            best = min(minima[:2], key=lambda m: abs(math.remainder(m[0] - phi_pred, 2 * math.pi)))
        else:
            ambiguous = True
    t, phi, J = _polish(F, w, E, t_of(best[0]), best[0], best[1])
    return t, phi, J, minima, ambiguous


def _polish(F: Features, w, E, t, phi, J, steps: int = 2):
    """Gauss-Newton steps on the full residuals from the closed-form answer: the reduced quadratic's
    coefficients lose digits to cancellation; the residuals do not. A step is kept unless it raises the
    cost beyond rounding (near the optimum the cost no longer resolves the step, the residuals do)."""
    sw = np.sqrt(w)[:, None, None]
    for _ in range(steps):
        R, dR = _R(phi), _dR(phi)
        d = F.f_global - np.einsum("nij,j->ni", E, t)
        r = F.f_local - d @ R.T
        Jn = np.concatenate([np.einsum("ij,njk->nik", R, E), -(d @ dR.T)[:, :, None]], axis=2)
        A = (sw * Jn).reshape(-1, 3)
        b = (sw[:, :, 0] * r).ravel()
        step = np.linalg.lstsq(A, b, rcond=None)[0]
        t2, phi2 = t - step[:2], math.remainder(phi - step[2], 2 * math.pi)
        J2 = cost(F, t2, phi2, w, E)
        if not J2 <= J * (1 + 1e-12) + 1e-300:
            break
        t, phi, J = t2, phi2, J2
        if float(np.abs(step).max()) < 1e-15:
            break
    return t, phi, J


def residuals(F: Features, t, phi: float, E: np.ndarray | None = None) -> np.ndarray:
    """``r_n = f'_n - R(phi) (f_n - E_n t)`` (eq. 20), (N, 2)."""
    E = _E(F) if E is None else E
    return F.f_local - (F.f_global - np.einsum("nij,j->ni", E, np.asarray(t, float))) @ _R(phi).T


def cost(F: Features, t, phi: float, weights=None, E: np.ndarray | None = None) -> float:
    """``J = sum_n w_n ||r_n||^2`` (eq. 18)."""
    r = residuals(F, t, phi, E)
    w = F.weights if weights is None else weights
    return float(w @ (r**2).sum(1))


def covariance(F: Features, t, phi: float, w: np.ndarray, E: np.ndarray | None = None) -> np.ndarray:
    """Pose covariance by eq. 34-38: ``H^-1 (L_r + L_f + L_f') H^-1`` with H the exact Hessian of J."""
    E = _E(F) if E is None else E
    R, dR = _R(phi), _dR(phi)
    d = F.f_global - np.einsum("nij,j->ni", E, t)        # f - E t
    r = F.f_local - d @ R.T                               # eq. 20
    Jt = np.einsum("ij,njk->nik", R, E)                   # dr/dt = R E
    Jp = -(d @ dR.T)                                      # dr/dphi = -R'(f - E t)
    Jn = np.concatenate([Jt, Jp[:, :, None]], axis=2)     # (N, 2, 3)
    H = 2 * np.einsum("n,nai,naj->ij", w, Jn, Jn)
    # second-order terms: d(R E)/dphi = R' E, d(-R' d)/dphi = R d, d(-R' d)/dt = R' E
    cross = np.einsum("n,nai,na->i", w, np.einsum("ij,njk->nik", dR, E), r)
    H[:2, 2] += 2 * cross
    H[2, :2] += 2 * cross
    H[2, 2] += 2 * float(np.einsum("n,na,na->", w, d @ R.T, r))
    wsum = float(w.sum())
    Pr = np.einsum("n,na,nb->ab", w, r, r) / wsum         # eq. 38
    dg_dr = 2 * w[:, None, None] * np.transpose(Jn, (0, 2, 1))   # (N, 3, 2)
    L = np.einsum("nia,nja->ij", dg_dr @ Pr, dg_dr)       # eq. 35
    if F.cov_local is not None:                            # eq. 37: dg/df' = 2 w J^T
        L = L + np.einsum("nia,nja->ij", dg_dr @ F.cov_local, dg_dr)
    if F.cov_global is not None:                           # eq. 36: dg/df = 2 w (-J^T R + [0; 0; -(R'^T r)^T])
        dg_df = -np.einsum("nai,ab->nib", Jn, R)
        dg_df[:, 2, :] -= r @ dR
        dg_df *= 2 * w[:, None, None]
        L = L + np.einsum("nia,nja->ij", dg_df @ F.cov_global, dg_df)
    try:
        Hi = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return np.full((3, 3), np.nan)
    C = Hi @ L @ Hi
    return (C + C.T) / 2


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
        93.9 % of 1,000 trials with eq. 39 alone and in 100 % with the refit (``tests/test_wls.py``).
        False gives the seed's estimator.
    tie_rtol : two minima whose costs differ by less than this (relative) are a tie.
    """
    fg, fl = np.asarray(F.f_global, float), np.asarray(F.f_local, float)
    if fg.shape != fl.shape or fg.ndim != 2 or fg.shape[1] != 2:
        raise GeometryError(f"WLS: features must be two (N, 2) arrays of one shape, got {fg.shape} and {fl.shape}")
    if not (np.all(np.isfinite(fg)) and np.all(np.isfinite(fl)) and np.all(np.isfinite(F.weights))):
        raise GeometryError("WLS: features or weights contain NaN or inf")
    if np.any(np.asarray(F.weights) <= 0):
        raise GeometryError("WLS: weights must be positive")
    if max(np.abs(fg).max(initial=0), np.abs(fl).max(initial=0)) > 1e9 or np.max(F.weights, initial=0) > 1e15:
        raise GeometryError("WLS: features beyond 1e9 (or weights beyond 1e15): rescale the problem")
    n_constraints = 2 * int((~F.is_line).sum()) + int(F.is_line.sum())
    if n_constraints < 3:
        raise GeometryError(f"WLS: {n_constraints} scalar constraints for 3 unknowns: give at least two points, "
                            "or a point and a line, or three lines")
    if F.is_line.any() and np.any(np.linalg.norm(fg[F.is_line], axis=1) <= 0):
        raise GeometryError("WLS: a global line through the origin has no unified vector")
    try:
        with np.errstate(over="raise", invalid="raise", divide="raise"):
            return _wls(F, phi_pred, robust, max_robust_iter, window_refit, tie_rtol)
    except (np.linalg.LinAlgError, FloatingPointError, ValueError) as e:
        raise GeometryError(f"WLS: numerically degenerate configuration ({e})") from None


def _wls(F, phi_pred, robust, max_robust_iter, window_refit, tie_rtol) -> WLSResult:
    E = _E(F)
    w = np.asarray(F.weights, float).copy()
    t, phi, J, minima, amb = _solve_once(F, w, E, phi_pred, tie_rtol)
    it = 0
    if robust:
        base = np.asarray(F.weights, float)
        while it < max_robust_iter:
            rn = np.linalg.norm(residuals(F, t, phi, E), axis=1)
            med = float(np.median(rn))
            if med <= 1e-15:  # exact fit: nothing to reweight
                break
            w_new = base * np.exp(-rn / (-2.6 * med / math.log(0.1)))  # eq. 39
            it += 1
            t, phi, J, minima, amb = _solve_once(F, w_new, E, phi_pred, tie_rtol)
            settled = np.allclose(w_new, w, rtol=1e-9, atol=0)
            w = w_new
            if settled:
                break
        if window_refit and it:
            inside = w >= 0.01 * base
            n_inside = 2 * int((~F.is_line & inside).sum()) + int((F.is_line & inside).sum())
            if n_inside >= 3:
                w_ref = np.where(inside, base, base * 1e-12)  # outside the window: out of the fit
                try:
                    t, phi, J, minima, amb = _solve_once(F, w_ref, E, phi_pred, tie_rtol)
                    w = w_ref
                except GeometryError:
                    pass  # the window alone does not determine the pose: keep the reweighted answer
    if not (np.all(np.isfinite(t)) and math.isfinite(phi) and math.isfinite(J)):
        raise GeometryError("WLS: no finite solution (numerically degenerate configuration)")
    return WLSResult(t=t, phi=phi, cost=J, covariance=covariance(F, t, phi, w, E), minima=minima, ambiguous=amb,
                     iterations=it, weights=w)
