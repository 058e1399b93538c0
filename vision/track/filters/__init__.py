"""Relative-state filters with one interface: the dual UKF, a joint UKF and an EKF.

* :class:`~fidtrack.vision.track.filters.dukf.DUKF` (Wan & van der Merwe dual estimation), the package's filter;
* :class:`~fidtrack.vision.track.filters.joint_ukf.JointUKF` and :class:`~fidtrack.vision.track.filters.ekf.EKF`: the
  baselines, on the augmented state.

All: ``predict(u, dt)``, ``update(z, R) -> Update`` (``z=None``: a frame without a measurement),
chi-square gating (``gated`` counts rejected measurements; a run of rejections is taken as a leader
manoeuvre and re-locks), angle-aware means and residuals, covariances symmetrised and floored, numerical
failure raised as :class:`FilterError`. Models as callables: ``make_filter(name, x0, cfg, fx=..., hx=...)``.
"""

from fidtrack.vision.errors import FidtrackError
from fidtrack.vision.track.filters.base import ANGLES, FilterConfig, FilterError, RelativeFilter, Update
from fidtrack.vision.track.filters.dukf import DUKF
from fidtrack.vision.track.filters.ekf import EKF
from fidtrack.vision.track.filters.joint_ukf import JointUKF

FILTERS = {"dukf": DUKF, "ukf": JointUKF, "ekf": EKF}


def make_filter(name: str, x0, cfg: FilterConfig | None = None, fx=None, hx=None) -> RelativeFilter:
    """A filter by name (:data:`FILTERS`) started at ``x0`` = (e, alpha, theta)."""
    try:
        cls = FILTERS[name]
    except KeyError:
        raise FidtrackError(f"unknown filter {name!r}; use one of {', '.join(FILTERS)}") from None
    return cls(x0, cfg, fx=fx, hx=hx)


__all__ = ["ANGLES", "DUKF", "EKF", "FILTERS", "FilterConfig", "FilterError", "JointUKF", "RelativeFilter",
           "Update", "make_filter"]
