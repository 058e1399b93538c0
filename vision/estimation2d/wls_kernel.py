"""The compiled core of the WLS planar pose (numba): every sum in one loop, 2x2 and 3x3 algebra in scalars.

:func:`fidtrack.vision.estimation2d.wls.wls_pose` is the documented entry point; this module holds
the arithmetic of the module text there, compiled so that a solve costs a few
microseconds plus about 0.1 us per correspondence (numpy calls cost 1-2 us
each here, which made the fixed part of a solve ~0.45 ms: see
``bench/bench_wls.py``). Equation numbers are the WLS paper's (Borges & Aldon,
IEEE Trans. Robotics and Automation 18(1), 2002). Conventions, written once:

* ``E`` per correspondence is stored as ``(e00, e01, e11)``: the identity for a
  point, ``n n^T`` for a line (``n`` the global line's unit normal);
* ``R(phi) = [[c, s], [-s, c]]``, ``r_n = f'_n - R (f_n - E_n t)`` (eq. 20);
* the accumulator array of one pass at a pose (``_pass``) holds, in order:
  ``J`` (eq. 18), the Gauss-Newton normal matrix ``A = sum w Jn^T Jn`` (6,
  upper triangle row-major), ``b = sum w Jn^T r`` (3), the Hessian's
  second-order terms (3), ``sum w r r^T`` (3), ``sum w^2 Jn[a]^T Jn[b]`` for
  ``ab = 00, 11`` (6 each) and ``01`` (9), the feature-covariance terms of
  eq. 36-37 (6), ``sum w`` (1).

Status codes (``OK`` ... ) are mapped to messages by :mod:`fidtrack.vision.estimation2d.wls`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

OK, E_CONSTRAINTS, E_TRANSLATION, E_ROTATION, E_NO_MINIMUM, E_NONFINITE_INPUT, E_WEIGHTS, E_HUGE, \
    E_LINE_ORIGIN, E_NONFINITE_RESULT = range(10)

TWO_PI = 2.0 * math.pi
N_ACC = 44
# acc layout (offsets)
_J, _A, _B, _X, _RR, _T00, _T11, _T01, _LF, _W = 0, 1, 7, 10, 13, 16, 22, 28, 37, 43
# out layout: t (2), phi, J, ambiguous, number of minima, 4 x (phi, cost), covariance (9), iterations
OUT_LEN = 24
NO_COV = np.empty((0, 2, 2))

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@njit(**_JIT)
def _wrap(phi):
    """phi to (-pi, pi], the package's convention."""
    return phi - TWO_PI * math.ceil(phi / TWO_PI - 0.5)


@njit(**_JIT)
def check(fg, fl, is_line, w, E):
    """One pass over the input: finite, positive weights, bounded, enough constraints; fills E (N, 3)."""
    n = fg.shape[0]
    n_pts, n_lines = 0, 0
    for k in range(n):
        x, y, xl, yl, wk = fg[k, 0], fg[k, 1], fl[k, 0], fl[k, 1], w[k]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(xl) and math.isfinite(yl)
                and math.isfinite(wk)):
            return E_NONFINITE_INPUT
        if wk <= 0.0:
            return E_WEIGHTS
        if max(abs(x), abs(y), abs(xl), abs(yl)) > 1e9 or wk > 1e15:
            return E_HUGE
        if is_line[k]:
            n_lines += 1
            r = math.hypot(x, y)
            if r <= 0.0:
                return E_LINE_ORIGIN
            nx, ny = x / r, y / r
            E[k, 0], E[k, 1], E[k, 2] = nx * nx, nx * ny, ny * ny
        else:
            n_pts += 1
            E[k, 0], E[k, 1], E[k, 2] = 1.0, 0.0, 1.0
    if 2 * n_pts + n_lines < 3:
        return E_CONSTRAINTS
    return OK


@njit(**_JIT)
def _poly_roots(coef):
    """All roots of a complex polynomial (highest degree first, degree <= 4) by Aberth-Ehrlich iteration."""
    deg = coef.shape[0] - 1
    a = coef / coef[0]
    # Cauchy bound on the root radius: start on a circle inside it, off every symmetry axis
    rad = 0.0
    for k in range(1, deg + 1):
        rad = max(rad, abs(a[k]) ** (1.0 / k))
    rad = max(rad, 1e-3)
    z = np.empty(deg, np.complex128)
    for k in range(deg):
        ang = TWO_PI * k / deg + 0.4
        z[k] = rad * complex(math.cos(ang), math.sin(ang))
    for _ in range(100):
        worst = 0.0
        for k in range(deg):
            p, dp = a[0], 0j
            for j in range(1, deg + 1):  # Horner: p and p'
                dp = dp * z[k] + p
                p = p * z[k] + a[j]
            if p == 0:
                continue
            ratio = p / dp if dp != 0 else complex(1e-3, 0.0)
            s = 0j
            for j in range(deg):
                if j != k:
                    diff = z[k] - z[j]
                    s += 1.0 / diff if diff != 0 else 0j
            den = 1.0 - ratio * s
            step = ratio / den if den != 0 else ratio
            z[k] -= step
            worst = max(worst, abs(step) / (1.0 + abs(z[k])))
        if worst < 1e-15:
            break
    return z


@njit(**_JIT)
def _dJ_d2J(phi, q00, q01, q11, p0, p1):
    """``dJ/dphi`` and ``d2J/dphi2`` of ``J = g^T Q g - 2 p^T g + c``, ``g = (cos phi, sin phi)``."""
    c, s = math.cos(phi), math.sin(phi)
    d1 = 2.0 * (q01 * (c * c - s * s) + (q11 - q00) * s * c + p0 * s - p1 * c)
    gQg = q00 * c * c + 2.0 * q01 * c * s + q11 * s * s
    pQp = q00 * s * s - 2.0 * q01 * s * c + q11 * c * c
    return d1, 2.0 * (pQp - gQg + p0 * c + p1 * s)


@njit(**_JIT)
def stationary(q00, q01, q11, p0, p1, out):
    """Every solution of ``dJ/dphi = 0`` into ``out`` (4,); returns how many (see :func:`fidtrack.vision.estimation2d.wls.stationary_angles`)."""
    A, B, C, D = q01, (q11 - q00) / 2.0, -p1, p0
    coef = np.array([complex(A, -B), complex(C, -D), 0j, complex(C, D), complex(A, B)])
    scale = 0.0
    for k in range(5):
        scale = max(scale, abs(coef[k]))
    if scale <= 1e-300:
        return 0
    coef = coef / scale
    first = 0
    while first < 4 and abs(coef[first]) < 1e-12:  # degenerate leading terms: a lower degree
        first += 1
    if first >= 4:
        return 0
    roots = _poly_roots(coef[first:])
    tol = 1e-10 * (abs(A) + abs(B) + abs(C) + abs(D))
    m = 0
    for r in roots:
        # real solutions are the roots on the unit circle (rounding moves a double one off by ~1e-8); roots
        # in pairs (z, 1 / conj z) well off it are no stationary points
        if abs(abs(r) - 1.0) > 1e-3:
            continue
        phi = math.atan2(r.imag, r.real)
        for _ in range(20):  # Newton on dJ/dphi
            d1, d2 = _dJ_d2J(phi, q00, q01, q11, p0, p1)
            if d2 == 0.0:
                break
            step = d1 / d2
            phi -= step
            if not abs(step) >= 1e-15:
                break
        phi = _wrap(phi)
        if not (math.isfinite(phi) and abs(_dJ_d2J(phi, q00, q01, q11, p0, p1)[0]) <= 2.0 * tol):
            continue  # Newton did not land on a stationary point
        new = True
        for j in range(m):  # off-circle roots polish onto a real one: keep it once
            if abs(_wrap(phi - out[j])) <= 1e-6:
                new = False
        if new:
            out[m] = phi
            m += 1
    return m


@njit(**_JIT)
def _pass(fg, fl, E, w, t0, t1, phi, covg, covl, acc):
    """Residuals at (t, phi) and every sum the polish and the covariance need (layout: module text)."""
    acc[:] = 0.0
    c, s = math.cos(phi), math.sin(phi)
    use_g, use_l = covg.shape[0] > 0, covl.shape[0] > 0
    for k in range(fg.shape[0]):
        wk = w[k]
        e00, e01, e11 = E[k, 0], E[k, 1], E[k, 2]
        d0 = fg[k, 0] - (e00 * t0 + e01 * t1)                 # d = f - E t
        d1 = fg[k, 1] - (e01 * t0 + e11 * t1)
        rd0, rd1 = c * d0 + s * d1, -s * d0 + c * d1          # R d
        r0, r1 = fl[k, 0] - rd0, fl[k, 1] - rd1               # eq. 20
        # Jn = dr/d(t, phi) = [R E, -R' d]   (2 x 3)
        j00, j01, j02 = c * e00 + s * e01, c * e01 + s * e11, s * d0 - c * d1
        j10, j11, j12 = -s * e00 + c * e01, -s * e01 + c * e11, c * d0 + s * d1
        rr = r0 * r0 + r1 * r1
        acc[_J] += wk * rr
        acc[_A + 0] += wk * (j00 * j00 + j10 * j10)
        acc[_A + 1] += wk * (j00 * j01 + j10 * j11)
        acc[_A + 2] += wk * (j00 * j02 + j10 * j12)
        acc[_A + 3] += wk * (j01 * j01 + j11 * j11)
        acc[_A + 4] += wk * (j01 * j02 + j11 * j12)
        acc[_A + 5] += wk * (j02 * j02 + j12 * j12)
        acc[_B + 0] += wk * (j00 * r0 + j10 * r1)
        acc[_B + 1] += wk * (j01 * r0 + j11 * r1)
        acc[_B + 2] += wk * (j02 * r0 + j12 * r1)
        # second-order terms of the Hessian: d(R E)/dphi = R' E, d(-R' d)/dphi = R d
        acc[_X + 0] += wk * ((-s * e00 + c * e01) * r0 + (-c * e00 - s * e01) * r1)
        acc[_X + 1] += wk * ((-s * e01 + c * e11) * r0 + (-c * e01 - s * e11) * r1)
        acc[_X + 2] += wk * (rd0 * r0 + rd1 * r1)
        acc[_RR + 0] += wk * r0 * r0
        acc[_RR + 1] += wk * r0 * r1
        acc[_RR + 2] += wk * r1 * r1
        w2 = wk * wk
        acc[_T00 + 0] += w2 * j00 * j00
        acc[_T00 + 1] += w2 * j00 * j01
        acc[_T00 + 2] += w2 * j00 * j02
        acc[_T00 + 3] += w2 * j01 * j01
        acc[_T00 + 4] += w2 * j01 * j02
        acc[_T00 + 5] += w2 * j02 * j02
        acc[_T11 + 0] += w2 * j10 * j10
        acc[_T11 + 1] += w2 * j10 * j11
        acc[_T11 + 2] += w2 * j10 * j12
        acc[_T11 + 3] += w2 * j11 * j11
        acc[_T11 + 4] += w2 * j11 * j12
        acc[_T11 + 5] += w2 * j12 * j12
        acc[_T01 + 0] += w2 * j00 * j10
        acc[_T01 + 1] += w2 * j00 * j11
        acc[_T01 + 2] += w2 * j00 * j12
        acc[_T01 + 3] += w2 * j01 * j10
        acc[_T01 + 4] += w2 * j01 * j11
        acc[_T01 + 5] += w2 * j01 * j12
        acc[_T01 + 6] += w2 * j02 * j10
        acc[_T01 + 7] += w2 * j02 * j11
        acc[_T01 + 8] += w2 * j02 * j12
        acc[_W] += wk
        if use_l:  # eq. 37: dg/df' = 2 w Jn^T, L += 4 w^2 Jn^T C' Jn
            a, b, d = covl[k, 0, 0], 0.5 * (covl[k, 0, 1] + covl[k, 1, 0]), covl[k, 1, 1]
            _add_sandwich(acc, 4.0 * w2, j00, j01, j02, j10, j11, j12, a, b, d)
        if use_g:  # eq. 36: dg/df = 2 w (-Jn^T R + [0; 0; -(R'^T r)^T]),  R' = [[-s, c], [-c, -s]]
            g00, g01 = -(j00 * c - j10 * s), -(j00 * s + j10 * c)
            g10, g11 = -(j01 * c - j11 * s), -(j01 * s + j11 * c)
            g20 = -(j02 * c - j12 * s) - (-s * r0 - c * r1)
            g21 = -(j02 * s + j12 * c) - (c * r0 - s * r1)
            a, b, d = covg[k, 0, 0], 0.5 * (covg[k, 0, 1] + covg[k, 1, 0]), covg[k, 1, 1]
            # D (3x2) C D^T with D rows (g00, g01), (g10, g11), (g20, g21): the sandwich of D^T
            _add_sandwich(acc, 4.0 * w2, g00, g10, g20, g01, g11, g21, a, b, d)


@njit(**_JIT)
def _residual_norms(fg, fl, E, t0, t1, phi, rn):
    """``rn[k] = ||r_k||`` at (t, phi) (eq. 20)."""
    c, s = math.cos(phi), math.sin(phi)
    for k in range(fg.shape[0]):
        d0 = fg[k, 0] - (E[k, 0] * t0 + E[k, 1] * t1)
        d1 = fg[k, 1] - (E[k, 1] * t0 + E[k, 2] * t1)
        rn[k] = math.hypot(fl[k, 0] - (c * d0 + s * d1), fl[k, 1] - (-s * d0 + c * d1))


@njit(**_JIT)
def _add_sandwich(acc, f, u0, u1, u2, v0, v1, v2, a, b, d):
    """``acc[_LF:] += f * K^T C K`` for ``K = [[u0, u1, u2], [v0, v1, v2]]``, ``C = [[a, b], [b, d]]``
    (upper triangle of the 3x3)."""
    ku = (u0, u1, u2)
    kv = (v0, v1, v2)
    idx = 0
    for i in range(3):
        ci0 = a * ku[i] + b * kv[i]
        ci1 = b * ku[i] + d * kv[i]
        for j in range(i, 3):
            acc[_LF + idx] += f * (ci0 * ku[j] + ci1 * kv[j])
            idx += 1


@njit(**_JIT)
def _sym3(v, off, out):
    """The symmetric 3x3 whose upper triangle (row-major) starts at ``v[off]``."""
    out[0, 0], out[0, 1], out[0, 2] = v[off], v[off + 1], v[off + 2]
    out[1, 1], out[1, 2], out[2, 2] = v[off + 3], v[off + 4], v[off + 5]
    out[1, 0], out[2, 0], out[2, 1] = v[off + 1], v[off + 2], v[off + 4]


@njit(**_JIT)
def _inv3(A, out):
    """Inverse of a 3x3 by cofactors; False when singular or not finite."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    if not (det != 0.0 and math.isfinite(det)):
        return False
    out[0, 0], out[1, 0], out[2, 0] = c00 / det, c01 / det, c02 / det
    out[0, 1] = (A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]) / det
    out[0, 2] = (A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]) / det
    out[1, 1] = (A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]) / det
    out[1, 2] = (A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]) / det
    out[2, 1] = (A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]) / det
    out[2, 2] = (A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]) / det
    return True


@njit(**_JIT)
def covariance_from(acc, out, resid_scale):
    """Eq. 34-38 from one pass's sums: ``H^-1 (s L_r + L_f + L_f') H^-1`` into ``out`` (3, 3), H the exact
    Hessian of J; NaN when H is singular.

    ``L_r`` (eq. 35, from the residuals' spread, eq. 38) and the feature terms ``L_f``, ``L_f'`` (eq. 36-37)
    are two estimates of the same noise: the residuals are the feature noise seen through the fit. The
    paper adds them, which counts the noise twice (the covariance came out 1.9x the Monte Carlo spread).
    So ``s = 0`` when feature covariances are given, and ``s = 2N / (2N - 3)`` (the residuals' degrees of
    freedom: 2N components, 3 parameters fitted) when they are not."""
    H = np.empty((3, 3))
    _sym3(acc, _A, H)
    H *= 2.0
    H[0, 2] += 2.0 * acc[_X]
    H[2, 0] += 2.0 * acc[_X]
    H[1, 2] += 2.0 * acc[_X + 1]
    H[2, 1] += 2.0 * acc[_X + 1]
    H[2, 2] += 2.0 * acc[_X + 2]
    Hi = np.empty((3, 3))
    if not _inv3(H, Hi):
        out[:, :] = np.nan
        return
    ws = acc[_W]
    pr00, pr01, pr11 = acc[_RR] / ws, acc[_RR + 1] / ws, acc[_RR + 2] / ws   # eq. 38
    T00, T11, Lf = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    _sym3(acc, _T00, T00)
    _sym3(acc, _T11, T11)
    _sym3(acc, _LF, Lf)
    L = np.empty((3, 3))
    for i in range(3):
        for j in range(3):  # eq. 35: 4 sum w^2 Jn^T Pr Jn
            t01 = acc[_T01 + 3 * i + j] + acc[_T01 + 3 * j + i]
            L[i, j] = 4.0 * resid_scale * (pr00 * T00[i, j] + pr11 * T11[i, j] + pr01 * t01) + Lf[i, j]
    C = np.zeros((3, 3))
    for i in range(3):  # Hi L Hi in scalars (a BLAS call on 3x3 costs more than the arithmetic)
        for j in range(3):
            v = 0.0
            for a in range(3):
                for b in range(3):
                    v += Hi[i, a] * L[a, b] * Hi[b, j]
            C[i, j] = v
    for i in range(3):
        for j in range(3):
            out[i, j] = 0.5 * (C[i, j] + C[j, i])


@njit(**_JIT)
def solve_once(fg, fl, E, w, phi_pred, use_pred, tie_rtol, covg, covl, res, acc):
    """The closed-form global minimum for weights ``w``, polished; ``res`` gets t, phi, J, ambiguous, the
    minima; ``acc`` the sums at the answer (for the covariance). Returns a status code."""
    n = fg.shape[0]
    m00 = m01 = m11 = q0 = q1 = n00 = n01 = n10 = n11 = S = gf0 = gf1 = F2 = ws = 0.0
    for k in range(n):
        wk = w[k]
        e00, e01, e11 = E[k, 0], E[k, 1], E[k, 2]
        fx, fy, xl, yl = fg[k, 0], fg[k, 1], fl[k, 0], fl[k, 1]
        m00 += wk * e00                                        # M = sum w E (E^2 = E)
        m01 += wk * e01
        m11 += wk * e11
        q0 += wk * (e00 * fx + e01 * fy)                       # q = sum w E f
        q1 += wk * (e01 * fx + e11 * fy)
        # R^T f' = G gamma, G = [[x', -y'], [y', x']]; N = sum w E G
        n00 += wk * (e00 * xl + e01 * yl)
        n01 += wk * (-e00 * yl + e01 * xl)
        n10 += wk * (e01 * xl + e11 * yl)
        n11 += wk * (-e01 * yl + e11 * xl)
        S += wk * (xl * xl + yl * yl)
        gf0 += wk * (xl * fx + yl * fy)                        # sum w G^T f
        gf1 += wk * (-yl * fx + xl * fy)
        F2 += wk * (fx * fx + fy * fy)
        ws += wk
    # M's conditioning (2x2 symmetric, positive semi-definite): eigenvalues
    half_tr, half_diff = 0.5 * (m00 + m11), 0.5 * (m00 - m11)
    lam_max = half_tr + math.hypot(half_diff, m01)
    det = m00 * m11 - m01 * m01
    lam_min = det / lam_max if lam_max > 0 else 0.0
    if not lam_min > 1e-10 * max(lam_max, 1e-300):
        return E_TRANSLATION
    i00, i01, i11 = m11 / det, -m01 / det, m00 / det
    # K = M^-1 N; Q = S I - N^T K; p = sum w G^T f - K^T q                  (eq. 22-33)
    k00, k01 = i00 * n00 + i01 * n10, i00 * n01 + i01 * n11
    k10, k11 = i01 * n00 + i11 * n10, i01 * n01 + i11 * n11
    Q00 = S - (n00 * k00 + n10 * k10)
    Q01 = -(n00 * k01 + n10 * k11)
    Q11 = S - (n01 * k01 + n11 * k11)
    p0 = gf0 - (k00 * q0 + k10 * q1)
    p1 = gf1 - (k01 * q0 + k11 * q1)
    scale = max(abs(Q00), abs(Q01), abs(Q11), abs(p0), abs(p1), 1e-300)
    if abs(Q01) + abs(Q11 - Q00) / 2.0 + abs(p0) + abs(p1) <= 1e-12 * max(scale, ws):
        return E_ROTATION
    phis = np.empty(4)
    m = stationary(Q00, Q01, Q11, p0, p1, phis)
    cand = np.empty(4)
    costs = np.empty(4)
    nc = 0
    for j in range(m):
        if _dJ_d2J(phis[j], Q00, Q01, Q11, p0, p1)[1] > 0.0:  # minima only
            cand[nc] = phis[j]
            nc += 1
    if nc == 0:
        return E_NO_MINIMUM
    for j in range(nc):
        g0, g1 = math.cos(cand[j]), math.sin(cand[j])
        t0 = i00 * (q0 - (n00 * g0 + n01 * g1)) + i01 * (q1 - (n10 * g0 + n11 * g1))   # t = M^-1 (q - N g)
        t1 = i01 * (q0 - (n00 * g0 + n01 * g1)) + i11 * (q1 - (n10 * g0 + n11 * g1))
        if nc > 1:  # the minima compete: their costs from the residuals (the reduced form cancels digits)
            _pass(fg, fl, E, w, t0, t1, cand[j], NO_COV, NO_COV, acc)
            costs[j] = acc[_J]
        else:
            costs[j] = 0.0
    for j in range(1, nc):  # sort by cost (insertion: at most four)
        cj, pj = costs[j], cand[j]
        i = j - 1
        while i >= 0 and costs[i] > cj:
            costs[i + 1], cand[i + 1] = costs[i], cand[i]
            i -= 1
        costs[i + 1], cand[i + 1] = cj, pj
    best = 0
    ambiguous = False
    floor = 1e-12 * (F2 + S)  # rounding level of J
    if nc > 1 and costs[1] - costs[0] <= tie_rtol * costs[0] + floor:
        if use_pred:
            if abs(_wrap(cand[1] - phi_pred)) < abs(_wrap(cand[0] - phi_pred)):
                best = 1
        else:
            ambiguous = True
    phi = cand[best]
    g0, g1 = math.cos(phi), math.sin(phi)
    t0 = i00 * (q0 - (n00 * g0 + n01 * g1)) + i01 * (q1 - (n10 * g0 + n11 * g1))
    t1 = i01 * (q0 - (n00 * g0 + n01 * g1)) + i11 * (q1 - (n10 * g0 + n11 * g1))
    # Gauss-Newton on the full residuals: the reduced quadratic's coefficients lose digits to
    # cancellation; the residuals do not. A step is kept unless it raises the cost beyond rounding.
    _pass(fg, fl, E, w, t0, t1, phi, covg, covl, acc)
    trial = np.empty(N_ACC)
    A, Ai = np.empty((3, 3)), np.empty((3, 3))
    for _ in range(2):
        _sym3(acc, _A, A)
        if not _inv3(A, Ai):
            break
        s0 = Ai[0, 0] * acc[_B] + Ai[0, 1] * acc[_B + 1] + Ai[0, 2] * acc[_B + 2]
        s1 = Ai[1, 0] * acc[_B] + Ai[1, 1] * acc[_B + 1] + Ai[1, 2] * acc[_B + 2]
        s2 = Ai[2, 0] * acc[_B] + Ai[2, 1] * acc[_B + 1] + Ai[2, 2] * acc[_B + 2]
        a0, a1, a2 = t0 - s0, t1 - s1, _wrap(phi - s2)
        _pass(fg, fl, E, w, a0, a1, a2, covg, covl, trial)
        if not trial[_J] <= acc[_J] * (1.0 + 1e-12) + 1e-300:
            break
        t0, t1, phi = a0, a1, a2
        acc[:] = trial
        if max(abs(s0), abs(s1), abs(s2)) < 1e-15:
            break
    res[0], res[1], res[2], res[3] = t0, t1, phi, acc[_J]
    res[4] = 1.0 if ambiguous else 0.0
    res[5] = nc
    for j in range(4):
        res[6 + 2 * j] = cand[j] if j < nc else np.nan
        res[7 + 2 * j] = costs[j] if j < nc else np.nan
    if nc == 1:
        res[7] = acc[_J]  # the one minimum's cost is the polished one
    return OK


@njit(**_JIT)
def solve(fg, fl, is_line, w0, covg, covl, opts, out, w_out):
    """Everything :func:`fidtrack.vision.estimation2d.wls.wls_pose` computes: ``out`` (OUT_LEN) and the final weights ``w_out``;
    returns a status code. ``opts`` = (phi_pred or NaN, robust, max_iter, window_refit, tie_rtol)."""
    phi_pred, use_pred = opts[0], math.isfinite(opts[0])
    robust, max_iter, window_refit, tie_rtol = opts[1] != 0.0, int(opts[2]), opts[3] != 0.0, opts[4]
    n = fg.shape[0]
    E = np.empty((n, 3))
    st = check(fg, fl, is_line, w0, E)
    if st != OK:
        return st
    acc = np.empty(N_ACC)
    res = np.empty(14)
    w = np.empty(n)
    w[:] = w0
    st = solve_once(fg, fl, E, w, phi_pred, use_pred, tie_rtol, covg, covl, res, acc)
    if st != OK:
        return st
    it = 0
    if robust:
        w_new, rn = np.empty(n), np.empty(n)
        while it < max_iter:
            _residual_norms(fg, fl, E, res[0], res[1], res[2], rn)
            med = np.median(rn)
            if med <= 1e-15:  # exact fit: nothing to reweight
                break
            s = -2.6 * med / math.log(0.1)
            settled = True
            for k in range(n):                               # eq. 39
                w_new[k] = w0[k] * math.exp(-rn[k] / s)
                if abs(w_new[k] - w[k]) > 1e-9 * abs(w[k]):
                    settled = False
            it += 1
            st = solve_once(fg, fl, E, w_new, phi_pred, use_pred, tie_rtol, covg, covl, res, acc)
            if st != OK:
                return st
            w[:] = w_new
            if settled:
                break
        if window_refit and it > 0:
            n_inside = 0
            w_ref = np.empty(n)
            for k in range(n):  # inside the window: own weight; outside: out of the fit
                inside = w[k] >= 0.01 * w0[k]
                w_ref[k] = w0[k] if inside else w0[k] * 1e-12
                if inside:
                    n_inside += 1 if is_line[k] else 2
            if n_inside >= 3:
                res2, acc2 = np.empty(14), np.empty(N_ACC)
                if solve_once(fg, fl, E, w_ref, phi_pred, use_pred, tie_rtol, covg, covl, res2, acc2) == OK:
                    res[:], acc[:] = res2, acc2
                    w[:] = w_ref
                # else: the window alone does not determine the pose: keep the reweighted answer
    out[:14] = res
    C = np.empty((3, 3))
    if covg.shape[0] > 0 or covl.shape[0] > 0:
        resid_scale = 0.0  # the feature covariances carry the noise; the residuals are the same noise
    else:
        resid_scale = 2.0 * n / max(2.0 * n - 3.0, 1.0)
    covariance_from(acc, C, resid_scale)
    for i in range(3):
        for j in range(3):
            out[14 + 3 * i + j] = C[i, j]
    out[23] = it
    w_out[:] = w
    if not (math.isfinite(res[0]) and math.isfinite(res[1]) and math.isfinite(res[2]) and math.isfinite(res[3])):
        return E_NONFINITE_RESULT
    return OK
