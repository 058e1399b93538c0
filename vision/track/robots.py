"""One filter per robot, and what happens to it: starts, updates, resets, losses, all counted.

:class:`RobotFilters` is the per-robot bookkeeping of a run. Each frame, every robot that has a filter or
a measurement is stepped once with ``step(robot, t, z, R, u)``: its filter predicts over the time since the
robot's last frame with the follower's ``u = (v2, w2)`` and updates with ``(z, R)`` (``z=None``: predict
only). What the step did comes back as a :class:`FilterStep`: the update's outcome, whether the filter
started, the events (each reset with its reason) and the filter's state after it.

**Faults stay with their robot.** One robot's filter is reset, never the run ended, when

* it fails numerically (:class:`~fidtrack.vision.track.filters.FilterError`: a covariance no longer positive
  definite, say): it restarts from the robot's next measurement;
* its measurements were not accepted outright (gated, or taken only by a re-lock) ``reset_after_rejections``
  times in a row, more than a manoeuvre explains: it restarts from the current measurement;
* the time since its last frame is negative or beyond ``max_gap_s`` (a paused stream, a frame drop, a folder
  of unrelated frames): a prediction that long means nothing, so it restarts from the measurement in hand;
* it has had no measurement for longer than ``max_gap_s`` (the robot left the view): it is dropped (lost)
  and starts again when the robot is seen.

A measurement the filter cannot take (R not positive definite, values out of any physical range) is refused
and counted; the filter is kept. Each reset is an event of the step and counted in :attr:`RobotFilters.counts`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fidtrack.vision.geometry.transforms import T_from_planar, inv_T
from fidtrack.vision.track.filters import FilterConfig, FilterError, RelativeFilter, Update, make_filter
from fidtrack.vision.track.filters.base import measurement_problem
from fidtrack.vision.track.kinematics import propagate


@dataclass(frozen=True, eq=False)
class FilterState:
    """A robot's filter right after a step: state ``x = (e12, alpha12, theta12)`` (m, rad, rad) with
    covariance ``P`` (3, 3), the leader's velocities ``w = (v1, w1)`` (m/s, rad/s) with covariance ``Pw``
    (2, 2), and how many measurements its gate has rejected so far (``gated``)."""

    x: np.ndarray
    P: np.ndarray
    w: np.ndarray
    Pw: np.ndarray
    gated: int

    @classmethod
    def of(cls, f: RelativeFilter) -> "FilterState":
        return cls(np.array(f.x, float), np.array(f.P, float), np.array(f.w, float), np.array(f.Pw, float),
                   int(f.gated))


@dataclass(eq=False)
class FilterStep:
    """What :meth:`RobotFilters.step` did with one robot in one frame.

    ``update``: the update's outcome (None for the frame that started the filter, for a failed filter, and
    without a filter). ``started``: the filter was (re)started from this frame's measurement. ``events``:
    resets and refusals, each with its reason. ``state``: the filter after the step (None when the robot has
    no filter now: not started yet, failed or lost).
    """

    update: Update | None = None
    started: bool = False
    events: list = field(default_factory=list)
    state: FilterState | None = None


#: the run's counters of :class:`RobotFilters`, by kind
COUNT_KEYS = ("gated", "relocked", "refused_measurements", "joseph_fallbacks", "reset_filter_failed",
              "reset_rejections", "reset_time_gap", "reset_lost")


class RobotFilters:
    """One relative-state filter per robot id, started from the robot's first finite measurement.

    Parameters
    ----------
    filter_name : str
        ``"dukf"``, ``"ukf"`` or ``"ekf"`` (:data:`fidtrack.vision.track.filters.FILTERS`).
    cfg : FilterConfig, optional
    max_gap_s : float
        Longest time (s) a filter predicts across, with or without measurements, before it is reset.
    reset_after_rejections : int
        A filter whose measurements were not accepted outright this many times in a row is restarted.

    An unknown ``filter_name`` is refused here, when the bookkeeping (and so the pipeline) is built, not at
    the first measurement.
    """

    def __init__(self, filter_name: str, cfg: FilterConfig | None = None, max_gap_s: float = 1.0,
                 reset_after_rejections: int = 9):
        make_filter(filter_name, [1.0, 0.0, 0.0], cfg)  # an unknown name fails here, not at the first robot
        self.filter_name, self.cfg = filter_name, cfg
        self.max_gap_s, self.reset_after_rejections = float(max_gap_s), int(reset_after_rejections)
        self.filters: dict[int, RelativeFilter] = {}
        self.last_t: dict[int, float] = {}  # each robot's last step
        self.last_seen: dict[int, float] = {}  # each robot's last measurement
        self.counts = dict.fromkeys(COUNT_KEYS, 0)

    def __contains__(self, robot: int) -> bool:
        return robot in self.filters

    def __getitem__(self, robot: int) -> RelativeFilter:
        return self.filters[robot]

    def get(self, robot: int) -> RelativeFilter | None:
        """Robot ``robot``'s filter, or None when it has none now."""
        return self.filters.get(robot)

    @property
    def robots(self) -> list[int]:
        """The robots that have a filter now, by id."""
        return sorted(self.filters)

    def _reset(self, step: FilterStep, robot: int, kind: str, why: str) -> None:
        self.filters.pop(robot, None)
        self.counts[kind] += 1
        step.events.append(f"filter reset: {why}")

    def step(self, robot: int, t: float, z=None, R=None, u=(0.0, 0.0)) -> FilterStep:
        """Predict robot ``robot``'s filter to ``t`` (s) with the follower's ``u = (v2, w2)`` and update it with
        ``z`` (3,) and ``R`` (3, 3) (None, or an R with a NaN: no measurement); a fault resets this robot's
        filter only (see the module text)."""
        step = FilterStep()
        f = self.filters.get(robot)
        ok = z is not None and R is not None and bool(np.all(np.isfinite(R)))
        if ok:
            why = measurement_problem(z, R)
            if why:  # not a fault of the filter: the measurement is skipped, the filter kept
                ok = False
                self.counts["refused_measurements"] += 1
                step.events.append(f"measurement refused: {why}")
        if ok:
            self.last_seen[robot] = t
        if f is not None and not ok and t - self.last_seen.get(robot, t) > self.max_gap_s:
            self._reset(step, robot, "reset_lost", f"not measured for {t - self.last_seen[robot]:.3g} s (limit "
                        f"{self.max_gap_s:g} s): the robot is lost")
            self.last_t[robot] = t
            return step
        if f is not None:
            dt = t - self.last_t[robot]
            if not 0.0 <= dt <= self.max_gap_s:
                self._reset(step, robot, "reset_time_gap", f"{dt:.3g} s since the robot's last frame (limit "
                            f"{self.max_gap_s:g} s)")
                f = None
        if f is not None:
            joseph = f.joseph_fallbacks
            try:
                f.predict(u, dt)
                step.update = f.update(z, R) if ok else Update.NO_MEASUREMENT
                if f.joseph_fallbacks > joseph:
                    self.counts["joseph_fallbacks"] += f.joseph_fallbacks - joseph
                    step.events.append("update redone in Joseph form (P - K S K^T lost positive definiteness)")
            except FilterError as e:
                self._reset(step, robot, "reset_filter_failed", f"the filter failed ({e}); it restarts from the "
                            "next measurement")
                step.update = None
                self.last_t[robot] = t
                return step
            if step.update is Update.GATED or step.update is Update.RELOCKED:
                self.counts["gated"] += step.update is Update.GATED
                self.counts["relocked"] += step.update is Update.RELOCKED
                n = f.unaccepted_in_row
                if n >= self.reset_after_rejections:
                    self._reset(step, robot, "reset_rejections", f"{n} measurements in a row rejected by the gate")
                    f = None
        if f is None:
            self.last_t[robot] = t
            if not ok:
                return step
            f = self.filters[robot] = make_filter(self.filter_name, z, self.cfg)
            step.started = True
        self.last_t[robot] = t
        step.state = FilterState.of(f)
        return step

    def motion_prediction(self, robot: int, t: float, u, T_B_C: np.ndarray, T_C_B: np.ndarray) -> np.ndarray | None:
        """Where robot ``robot`` will be at ``t``, as ``T_C_B`` (4, 4; camera <- robot), from its pose ``T_C_B``
        at its last frame moved by its filter's motion over the time since: the relative state propagated
        with the follower's ``u`` and the filter's ``(v1, w1)``,
        ``T_B2_B1(t) = P(x(t)) P(x)^-1 T_B2_B1`` with ``P`` the planar pose of the state and
        ``T_B2_B1 = T_B_C T_C_B``. None when the robot has no filter."""
        f = self.filters.get(robot)
        if f is None or robot not in self.last_t:
            return None
        dt = max(0.0, t - self.last_t[robot])
        x = np.asarray(f.x, float)
        x_t = propagate(x, u, f.w, dt)
        T_B2_B1 = T_from_planar(*x_t) @ inv_T(T_from_planar(*x)) @ T_B_C @ T_C_B
        return inv_T(T_B_C) @ T_B2_B1
