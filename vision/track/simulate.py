"""Simulated leader-follower runs with every filter on the same measurements (what ``fidtrack track`` runs).

Per camera frame: the leader moves with the scenario's (v1, w1); the follower with (v2, w2) from the
separation-bearing controller, fed by the true state (``closed_loop=False``: a given path) or by the first
filter's estimates (``closed_loop=True``: formation from vision alone); a measurement source turns the true
poses into ``(z, R)`` (:func:`synthetic_source`, or rendered frames through :mod:`fidtrack.vision.pipeline`, the code
path of real frames: ``fidtrack.vision.app.rendered_measurements.RenderedMeasurements``); dropouts and gross outliers are
applied; every filter predicts with the follower's (v2, w2) and updates. :func:`simulate` returns one row
per frame and the summary; :mod:`fidtrack.vision.app.reports.tracking` writes them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from fidtrack.vision.geometry.transforms import wrap_angle
from fidtrack.vision.track.filters import FilterConfig, Update, make_filter
from fidtrack.vision.track.kinematics import formation_control, relative_state, unicycle_step
from fidtrack.vision.track.scenarios import Scenario

VARS = ("e", "alpha", "theta", "v1", "w1")


def synthetic_source(sc: Scenario):
    """``source(t, leader, follower, x_true, rng) -> (z, R)``: truth plus noise of the pose stage's size
    (std from the scenario at 1 m, growing like e^2 for e and like e for the angles)."""
    base = np.asarray(sc.noise, float)

    def source(t, leader, follower, x_true, rng):
        e = x_true[0]
        std = base * np.array([e**2, e, e])
        R = np.diag(std**2)
        return x_true + rng.normal(0.0, std), R

    return source


def _converge_time(ts, err, tol, t0=0.0, hold=1.0):
    """First time >= t0 after which |err| stays within tol for ``hold`` seconds (None if never)."""
    ts, err = np.asarray(ts), np.abs(np.asarray(err))
    dt = ts[1] - ts[0] if len(ts) > 1 else 1.0
    n = max(1, int(round(hold / dt)))
    ok = err <= tol
    for i in np.flatnonzero(ts >= t0):
        if i + n <= len(ok) and ok[i:i + n].all():
            return float(ts[i] - t0)
    return None


def formation_step(sc: Scenario, leader, follower, x_c, w_c, v1: float, w1: float, dt: float):
    """One camera period: the follower's (v2, w2) from the controller fed by ``(x_c, w_c)`` (true state or
    estimates), both robots moved over ``dt``. Returns ``(leader, follower, (v2, w2))``."""
    v2, w2 = formation_control(x_c, w_c, e_d=sc.separation, alpha_d=sc.bearing)
    return unicycle_step(leader, v1, w1, dt), unicycle_step(follower, v2, w2, dt), (v2, w2)


def scenario_poses(sc: Scenario) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """``(t, leader pose, follower pose)`` per camera frame, world poses (X, Y, yaw): the follower under the
    controller fed by the true state (the path of :func:`simulate` with ``closed_loop=False``)."""
    dt = 1.0 / sc.camera_rate
    leader, follower = sc.start_poses()
    out = []
    for k in range(int(round(sc.duration * sc.camera_rate)) + 1):
        if k:
            v1, w1 = sc.leader_vw(k * dt)
            leader, follower, _ = formation_step(sc, leader, follower, relative_state(leader, follower), (v1, w1),
                                                 v1, w1, dt)
        out.append((k * dt, leader.copy(), follower.copy()))
    return out


@dataclass
class TrackRun:
    """What :func:`simulate` returns: one dict per frame (truth, measurement, every filter's estimate and
    NEES; the columns of ``steps.csv``), the summary (RMSE, NEES, convergence, counts) and the filters."""

    rows: list
    summary: dict
    filters: tuple


def simulate(sc: Scenario, filters=("dukf", "ukf", "ekf"), source=None, closed_loop: bool = False,
             cfg: FilterConfig | None = None, skip: float = 2.0, on_frame=None) -> TrackRun:
    """Run the scenario; ``source(t, leader, follower, x_true, rng) -> (z, R)`` (default
    :func:`synthetic_source`); RMSE and NEES count after ``skip`` seconds; ``on_frame()`` is called after
    every frame (a progress bar)."""
    rng = np.random.default_rng(sc.seed)
    source = source or synthetic_source(sc)
    dt = 1.0 / sc.camera_rate
    n = int(round(sc.duration * sc.camera_rate))
    leader, follower = sc.start_poses()
    fs, rows, ms, steps = {}, [], {f: 0.0 for f in filters}, {f: 0 for f in filters}
    dr = sim = None
    if sc.odometry == "dead-reckoning":  # the follower's inputs from its wheels and gyro, not its commands
        from fidtrack.vision.estimation2d.dead_reckoning import A_CEMENT, DeadReckoning, WheelGyroSim

        dr, sim = DeadReckoning(), WheelGyroSim(A_CEMENT * np.array([[1.0], [0.97], [0.85]]))
    raw = []
    outliers_sent = 0
    for k in range(n + 1):
        t = k * dt
        v1, w1 = sc.leader_vw(t)
        x_true = relative_state(leader, follower)
        if k > 0:
            ctrl = fs[filters[0]] if (closed_loop and fs) else None
            x_c, w_c = (ctrl.x, ctrl.w) if ctrl is not None else (x_true, (v1, w1))
            leader, follower, (v2, w2) = formation_step(sc, leader, follower, x_c, w_c, v1, w1, dt)
            x_true = relative_state(leader, follower)
        else:
            v2, w2 = 0.0, 0.0
        z, R = source(t, leader, follower, x_true, rng)
        if z is not None and rng.random() < sc.dropout:
            z = None
        if z is not None and rng.random() < sc.outliers:  # counted only when it reaches the filters
            z = z + np.array([0.3, 0.25, 0.9]) * rng.choice([-1, 1], 3)  # a wrong face pose, say
            outliers_sent += 1
        if z is not None:
            d = z - x_true
            d[1:] = wrap_angle(d[1:])
            if t > skip:
                raw.append(d)
        u_f = (v2, w2)
        if dr is not None:
            o = dr.step(*sim.sample(v2, w2, rng))
            u_f = (o.v, o.w)
        row = {"t": t, "leader_X": leader[0], "leader_Y": leader[1], "follower_X": follower[0],
               "follower_Y": follower[1], "follower_yaw": follower[2],
               **{f"true_{v}": val for v, val in zip(VARS, [*x_true, v1, w1])}, "v2": v2, "w2": w2,
               "v2_used": u_f[0], "w2_used": u_f[1],
               **{f"meas_{v}": (float(z[i]) if z is not None else "") for i, v in enumerate(VARS[:3])}}
        for name in filters:
            if name not in fs:
                if z is None:
                    continue
                fs[name] = make_filter(name, z, cfg)
                row[f"{name}_update"] = "initialised"
            else:
                t0 = time.perf_counter()  # the step only (predict + update), not the filter's construction
                fs[name].predict(u_f, dt)
                row[f"{name}_update"] = fs[name].update(z, R).value
                ms[name] += time.perf_counter() - t0
                steps[name] += 1
            f = fs[name]
            for i, v in enumerate(VARS):
                row[f"{name}_{v}"] = float(f.x[i]) if i < 3 else float(f.w[i - 3])
            P = np.asarray(f.P)
            err = f.x - x_true
            err[1:] = wrap_angle(err[1:])
            row[f"{name}_nees"] = float(err @ np.linalg.solve(P, err))
        rows.append(row)
        if on_frame is not None:
            on_frame()
    summary = _summary(sc, rows, filters, fs, {f: ms[f] / max(steps[f], 1) for f in filters}, raw, outliers_sent,
                       skip, closed_loop)
    return TrackRun(rows, summary, tuple(filters))


#: the outcomes of an update that took the measurement (``bool(Update)``), as written in ``steps.csv``
_TAKEN = {u.value for u in Update if u}


def _summary(sc, rows, filters, fs, ms, raw, outliers_sent, skip, closed_loop):
    ts = np.array([r["t"] for r in rows])
    late = ts > skip
    raw = np.asarray(raw)
    s = {"scenario": sc.name, "duration": sc.duration, "camera_rate": sc.camera_rate, "closed_loop": closed_loop,
         "outliers_sent": outliers_sent, "skip_s": skip,
         "raw_rmse": {v: float(np.sqrt(np.mean(raw[:, i] ** 2))) for i, v in enumerate(VARS[:3])} if len(raw) else {},
         "filters": {}}
    for name in filters:
        if name not in fs:
            continue
        errs = {}
        for v in VARS:
            est = np.array([r.get(f"{name}_{v}", np.nan) for r in rows], float)
            tru = np.array([r[f"true_{v}"] for r in rows], float)
            d = est - tru
            if v in ("alpha", "theta"):
                d = wrap_angle(d)
            errs[v] = d
        rm = {v: float(np.sqrt(np.nanmean(errs[v][late] ** 2))) for v in VARS}
        nees = np.array([r.get(f"{name}_nees", np.nan) for r in rows], float)
        # the same ratio over the frames whose measurement the filter took (not gated): on a gated frame the
        # estimate is the prediction, which a step in the leader's velocity leaves far from the measurement
        taken = late & np.array([r.get(f"{name}_update") in _TAKEN for r in rows])
        taken_ratio = {}
        for i, v in enumerate(VARS[:3]):
            m = np.array([r[f"meas_{v}"] for r in rows], dtype=object)
            ok = taken & (m != "")
            if ok.any():
                dm = m[ok].astype(float) - np.array([r[f"true_{v}"] for r in rows], float)[ok]
                dm = wrap_angle(dm) if v in ("alpha", "theta") else dm
                taken_ratio[v] = float(np.sqrt(np.mean(errs[v][ok] ** 2) / np.mean(dm**2)))
        s["filters"][name] = {
            "rmse": rm,
            "rmse_over_raw": {v: rm[v] / s["raw_rmse"][v] for v in VARS[:3]} if s["raw_rmse"] else {},
            "rmse_over_raw_taken": taken_ratio,
            "frames_not_taken": int((late & ~taken).sum()),
            "nees_mean": float(np.nanmean(nees[late])),
            "converge_s": {"v1": _converge_time(ts, errs["v1"], 0.03), "w1": _converge_time(ts, errs["w1"], 0.05)},
            "recovery_s_w1": [_converge_time(ts, errs["w1"], 0.05, t0=tc) for tc in sc.change_times()],
            "gated": fs[name].gated, "relocks": fs[name].relocks, "updates": fs[name].updates,
            "ms_per_step": 1000 * ms[name],
        }
    if closed_loop:
        e = np.array([r["true_e"] for r in rows])
        a = np.array([r["true_alpha"] for r in rows])
        m = ts > 3.0
        s["formation"] = {"separation_rmse_m": float(np.sqrt(np.mean((e[m] - sc.separation) ** 2))),
                          "bearing_rmse_deg": float(np.degrees(np.sqrt(np.mean(wrap_angle(a[m] - sc.bearing) ** 2))))}
    return s
