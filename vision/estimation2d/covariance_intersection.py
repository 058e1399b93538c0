"""Covariance intersection: fusing estimates whose cross-correlation is unknown.

For two estimates ``(a, Pa)`` and ``(b, Pb)`` (Anousaki & Kyriakopoulos 2004,
eq. 17; Julier & Uhlmann)::

    P^-1 = z Pa^-1 + (1 - z) Pb^-1,    x = P (z Pa^-1 a + (1 - z) Pb^-1 b),

with ``z`` in [0, 1] minimising ``trace(P)`` (or ``det(P)``) by a bounded 1-D
search. The result is consistent whatever the correlation between a and b,
unlike the independent (Kalman) fusion ``P^-1 = Pa^-1 + Pb^-1``, which is
overconfident when they are correlated. More than two estimates are folded in
one at a time. Angle components (``angles``) are fused as offsets from the
first estimate, wrapped to (-pi, pi].
"""

from __future__ import annotations

import numpy as np

from fidtrack.vision.errors import GeometryError
from fidtrack.vision.geometry.transforms import wrap_angle


def _check(x, P, n=None):
    x, P = np.asarray(x, float).ravel(), np.asarray(P, float)
    if P.shape != (len(x), len(x)) or (n is not None and len(x) != n):
        raise GeometryError(f"an estimate needs x (n,) and P (n, n) of one size; got {x.shape} and {P.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
        raise GeometryError("an estimate contains NaN or inf")
    if np.abs(x).max(initial=0) > 1e12 or np.abs(P).max(initial=0) > 1e12:
        raise GeometryError("an estimate is beyond 1e12: rescale the problem")
    P = (P + P.T) / 2
    w = np.linalg.eigvalsh(P) if len(x) else np.ones(1)
    if w.min() <= 1e-12 * max(w.max(), 1e-300) or w.min() <= 0:
        raise GeometryError("a covariance is not (numerically) positive definite")
    return x, P


def _offset(x, ref, angles):
    d = x - ref
    if angles:
        d[list(angles)] = wrap_angle(d[list(angles)])
    return d


def ci_pair(a, Pa, b, Pb, criterion: str = "trace", angles=()) -> tuple[np.ndarray, np.ndarray, float]:
    """``(x, P, z)``: covariance intersection of two estimates (``criterion``: ``"trace"`` or ``"det"``)."""
    from scipy.optimize import minimize_scalar

    if criterion not in ("trace", "det"):
        raise GeometryError(f"unknown CI criterion {criterion!r}; use trace or det")
    a, Pa = _check(a, Pa)
    b, Pb = _check(b, Pb, len(a))
    Ia, Ib = np.linalg.inv(Pa), np.linalg.inv(Pb)
    size = np.trace if criterion == "trace" else np.linalg.det

    def f(z):
        return float(size(np.linalg.inv(z * Ia + (1 - z) * Ib)))

    res = minimize_scalar(f, bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-6})
    z = float(res.x)
    for edge in (0.0, 1.0):  # the optimum may sit on a bound
        if f(edge) < f(z):
            z = edge
    Pi = z * Ia + (1 - z) * Ib
    P = np.linalg.inv(Pi)
    d = _offset(b, a, angles)  # b expressed as an offset from a (angles wrapped)
    x = a + P @ ((1 - z) * Ib @ d)
    if angles:
        x[list(angles)] = wrap_angle(x[list(angles)])
    return x, (P + P.T) / 2, z


def covariance_intersection(xs, Ps, criterion: str = "trace", angles=()) -> tuple[np.ndarray, np.ndarray]:
    """Fuse two or more estimates ``xs[i], Ps[i]`` by covariance intersection, folded in one at a time."""
    if len(xs) != len(Ps) or len(xs) < 1:
        raise GeometryError("covariance intersection needs matching lists of estimates and covariances")
    x, P = _check(xs[0], Ps[0])
    for xi, Pi in zip(xs[1:], Ps[1:]):
        x, P, _ = ci_pair(x, P, xi, Pi, criterion, angles)
    return _check(x, P)  # the fused estimate is itself a valid one (or the inputs were too ill-conditioned)


def independent_fusion(xs, Ps, angles=()) -> tuple[np.ndarray, np.ndarray]:
    """The information-form fusion that assumes independence (for comparison): ``P^-1 = sum Pi^-1``."""
    x0, _ = _check(xs[0], Ps[0])
    info = np.zeros((len(x0), len(x0)))
    vec = np.zeros(len(x0))
    for xi, Pi in zip(xs, Ps):
        xi, Pi = _check(xi, Pi, len(x0))
        Ii = np.linalg.inv(Pi)
        info += Ii
        vec += Ii @ _offset(xi, x0, angles)
    P = np.linalg.inv(info)
    x = x0 + P @ vec
    if angles:
        x[list(angles)] = wrap_angle(x[list(angles)])
    return x, (P + P.T) / 2
