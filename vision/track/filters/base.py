"""What every relative-state filter shares: configuration, the update outcome, covariance hygiene, gating.

State ``x = (e, alpha, theta)`` of the leader in the follower frame (metres, radians), leader velocities
``w = (v1, w1)`` (m/s, rad/s), follower inputs ``u = (v2, w2)``; measurement ``z = (e, alpha, theta)`` with
covariance ``R`` (3, 3) sized per update. The models are passed in as callables, as filterpy's ``fx``/``hx``:
``fx(x, u, w, dt) -> x'`` (default :func:`fidtrack.vision.track.kinematics.propagate`, the unicycle pair of
docs/methods.md, "Leader-follower kinematics") and ``hx(x) -> z`` (default: the state itself).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from fidtrack.vision.errors import FidtrackError
from fidtrack.vision.geometry.transforms import wrap_angle
from fidtrack.vision.track.kinematics import propagate


class FilterError(FidtrackError):
    """A filter's covariance stopped being usable (not finite, not positive definite)."""


class Update(str, enum.Enum):
    """What :meth:`RelativeFilter.update` did with a measurement. True for the two that were taken."""

    ACCEPTED = "accepted"
    RELOCKED = "relocked"  # the gate had rejected a run of measurements: taken as a manoeuvre, accepted
    GATED = "gated"  # rejected by the chi-square gate (an outlier), the filter unchanged
    NO_MEASUREMENT = "no measurement"  # update(None): a frame without a measurement

    def __bool__(self) -> bool:
        return self in (Update.ACCEPTED, Update.RELOCKED)


@dataclass
class FilterConfig:
    """Noise settings. ``q_x``: state random-walk densities (m, rad, rad per sqrt(s));
    ``q_w``: leader-velocity random-walk densities (m/s, rad/s per sqrt(s)); ``gate_p``:
    chi-square gate probability (3 dof); on the ``max_rejected_in_row``-th rejection in a row (the 2nd)
    the leader manoeuvred (isolated outliers do not come in runs): ``w_relock_std``^2 is added to the
    leader-velocity covariance (and, with ``relock_x``, the innovation's square to the state's) and the
    measurement is accepted (docs/methods.md, "Gating and re-lock"). ``alpha, beta, kappa``: Van der
    Merwe's sigma-point parameters. Tuned on the rendered ``standard`` and ``steps`` runs with R the pose
    stage's planar covariance; what these settings give now is in ``bench/results/bench_tracking.json``
    (``python bench/bench_tracking.py``; docs/benchmarks.md, "Tracking")."""

    q_x: tuple = (0.001, 0.00025, 0.002)
    q_w: tuple = (0.1, 0.1)
    x0_std: tuple = (0.05, 0.05, 0.1)
    w0: tuple = (0.0, 0.0)
    w0_std: tuple = (0.5, 0.5)
    gate_p: float = 0.999
    max_rejected_in_row: int = 2
    w_relock_std: tuple = (0.2, 0.3)
    relock_x: bool = True
    alpha: float = 0.5
    beta: float = 2.0
    kappa: float = 0.0


#: the angle components (alpha, theta) of the relative state and of the measurement: one slice everywhere
ANGLES = slice(1, 3)


def chi2_gate(p: float, dof: int = 3) -> float:
    """The squared Mahalanobis distance below which a measurement is accepted with probability ``p``."""
    from scipy.stats import chi2

    return float(chi2.ppf(p, dof))


def sane_covariance(P: np.ndarray, floor: float = 1e-12) -> np.ndarray:
    """Symmetrised P; eigenvalues floored at ``floor``; FilterError when not finite or clearly indefinite."""
    if not math.isfinite(float(P.sum())):
        raise FilterError("filter covariance became NaN or inf")
    P = (P + P.T) * 0.5
    d = P.diagonal()
    if d.min() > 1e3 * floor and d.max() < 1e12:  # the common case, checked by one Cholesky factorisation
        try:
            np.linalg.cholesky(P - floor * np.eye(len(P)))
            return P
        except np.linalg.LinAlgError:
            pass
    w, V = np.linalg.eigh(P)
    if w.max() > 1e12:
        raise FilterError(f"filter covariance diverged (largest eigenvalue {w.max():.3g})")
    if w.min() < -max(1e-6 * w.max(), floor):  # negative beyond rounding (rounding at the floor's scale is floored)
        raise FilterError(f"filter covariance lost positive definiteness (eigenvalue {w.min():.3g})")
    if w.min() < floor:
        P = (V * np.maximum(w, floor)) @ V.T
    return P


def measurement_problem(z, R) -> str | None:
    """Why a filter refuses the measurement ``z`` (3,) with covariance ``R`` (3, 3); None when it takes it."""
    z, R = np.asarray(z, float), np.asarray(R, float)
    if z.shape != (3,) or R.shape != (3, 3) or not (np.all(np.isfinite(z)) and np.all(np.isfinite(R))):
        return "a measurement needs finite z (3,) and R (3, 3)"
    if np.any(np.abs(z) > 1e6) or np.any(np.abs(R) > 1e12):
        return "out of any physical range (|z| > 1e6 or |R| > 1e12)"
    try:
        np.linalg.cholesky((R + R.T) / 2)
    except np.linalg.LinAlgError:
        return "its covariance R is not positive definite"
    return None


class RelativeFilter:
    """The common interface: ``predict(u, dt)``, ``update(z, R) -> Update``, and ``x, P, w, Pw``.

    Subclasses implement ``_init``, ``_predict``, ``_update`` (True when taken, False when gated),
    ``_inflate_w`` and ``_inflate_x`` (add a diagonal to the leader-velocity / the relative-state
    covariance). Counters: ``updates`` (taken), ``gated``, ``relocks``, and ``unaccepted_in_row``: the
    measurements in a row not accepted outright (gated, or taken only by a re-lock) since the last one that was.
    """

    name = "filter"

    def __init__(self, x0, cfg: FilterConfig | None = None, fx=None, hx=None):
        self.cfg = cfg or FilterConfig()
        self.fx = propagate if fx is None else fx
        self.hx = hx  # None: the measurement is the state (z = x), used exactly (H = [I 0])
        self.gated = 0
        self.updates = 0
        self.relocks = 0
        self.unaccepted_in_row = 0
        self._rejected_in_row = 0
        self._gate = chi2_gate(self.cfg.gate_p)
        self._init(np.asarray(x0, float))

    #: the filterpy UKFs behind this filter (their Joseph-form fallbacks are counted)
    _ukfs: tuple = ()

    @property
    def joseph_fallbacks(self) -> int:
        """How many updates were redone in Joseph form (:func:`fidtrack.vision.track.filters.unscented.gated_update`)."""
        return sum(getattr(getattr(self, u), "joseph_fallbacks", 0) for u in self._ukfs)

    def _h(self, x):
        return x if self.hx is None else self.hx(x)

    def predict(self, u, dt: float) -> None:
        """Propagate over ``dt`` seconds (finite, >= 0) with the follower's inputs ``u = (v2, w2)`` (finite)."""
        u = np.asarray(u, float)
        if u.shape != (2,) or not np.all(np.isfinite(u)) or np.any(np.abs(u) > 100):
            raise FilterError(f"{self.name}: the follower's input must be finite (v2, w2) within 100 m/s, "
                              f"100 rad/s, got {u!r}")
        dt = float(dt)
        if not (math.isfinite(dt) and 0 <= dt <= 3600):
            raise FilterError(f"{self.name}: the time step must be in [0, 3600] s, got {dt}")
        if dt == 0.0:
            return
        try:
            self._predict(u, dt)
        except (np.linalg.LinAlgError, ValueError, ArithmeticError) as e:
            raise FilterError(f"{self.name}: prediction failed ({e})") from None

    def update(self, z, R) -> Update:
        """Update with ``z`` (3,) and ``R`` (3, 3); ``z=None`` is a frame without a measurement."""
        if z is None:
            return Update.NO_MEASUREMENT
        z = np.asarray(z, float)
        R = np.asarray(R, float)
        why = measurement_problem(z, R)
        if why:
            raise FilterError(f"{self.name}: measurement refused: {why}")
        outcome = Update.GATED
        try:
            if self._update(z, R):
                outcome = Update.ACCEPTED
            elif self._rejected_in_row + 1 >= self.cfg.max_rejected_in_row:
                # a run of rejections means the leader manoeuvred, not that the measurements are bad:
                # open up the leader-velocity covariance and accept (re-lock)
                self._inflate_w(np.square(self.cfg.w_relock_std))
                if self.cfg.relock_x:
                    # the gated run drifted the state by the velocity change times the elapsed time, which
                    # the velocity inflation alone does not put into the state's covariance (the DUKF's state
                    # filter sees P_w only at its next prediction): the innovation's square joins P
                    d = z - np.asarray(self._h(self.x), float)
                    d[ANGLES] = wrap_angle(d[ANGLES])
                    self._inflate_x(np.square(d))
                self._gate, gate = np.inf, self._gate
                try:
                    if self._update(z, R):
                        outcome = Update.RELOCKED
                finally:
                    self._gate = gate
                self.relocks += 1
        except (np.linalg.LinAlgError, ValueError, ArithmeticError) as e:
            raise FilterError(f"{self.name}: update failed ({e})") from None
        if outcome:
            self.updates += 1
            self._rejected_in_row = 0
        else:
            self.gated += 1
            self._rejected_in_row += 1
        self.unaccepted_in_row = 0 if outcome is Update.ACCEPTED else self.unaccepted_in_row + 1
        return outcome
