"""One central-difference Jacobian for every place that linearises numerically.

Used by the planar measurement's covariance (:mod:`fidtrack.vision.pose.measurement`), the structure WLS
solver's feature covariances (:mod:`fidtrack.vision.pose.structure_wls`) and the EKF (:mod:`fidtrack.vision.track.filters.ekf`).
"""

from __future__ import annotations

import numpy as np


def central_difference(f, x0, h: float = 1e-6, add=None, subtract=None, dim: int | None = None) -> np.ndarray:
    """Jacobian ``df/dx`` at ``x0`` by central differences, ``(f(x0 + h e_k) - f(x0 - h e_k)) / 2h``.

    Parameters
    ----------
    f : callable
        ``f(x) -> (M,)`` array.
    x0 : (N,) array
        The point of linearisation (for a manifold, the zero of ``add``'s increment).
    h : float
        The step, in the units of ``x``.
    add : callable, optional
        ``add(x0, dx) -> x``, the state addition (as filterpy's ``state_add``); default ``x0 + dx``.
        For a pose: ``add=apply_update``, ``x0 = T`` (4, 4) and ``dim=6``.
    subtract : callable, optional
        ``subtract(a, b) -> (M,)``, the residual of two outputs (as filterpy's ``residual_z``), e.g. one that
        wraps angles; default ``a - b``.
    dim : int, optional
        The number of increments; default ``len(x0)``.

    Returns
    -------
    (M, N) array
    """
    n = len(x0) if dim is None else int(dim)
    cols = []
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        if add is None:
            fp, fm = f(x0 + e), f(x0 - e)
        else:
            fp, fm = f(add(x0, e)), f(add(x0, -e))
        d = np.subtract(fp, fm) if subtract is None else subtract(fp, fm)
        cols.append(np.asarray(d, float) / (2 * h))
    return np.column_stack(cols)
