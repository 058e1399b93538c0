"""Time of one filter step (predict + update) for each fidtrack filter, beside plain filterpy.

The ``standard`` scenario's truth with synthetic measurements (one process, the
same measurements for every filter). The peer is filterpy's own
``UnscentedKalmanFilter`` on the same augmented model with its default sigma
points, unscented transform and per-point loops, and no angle handling (so it
does less than fidtrack's filters do).

    python bench/bench_filter.py [--runs 5]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from record import Results


def _measurements(sc, rng):
    from fidtrack.vision.track.kinematics import relative_state, unicycle_step
    from fidtrack.vision.track.simulate import synthetic_source

    src = synthetic_source(sc)
    dt = 1.0 / sc.camera_rate
    leader = np.array([sc.separation * math.cos(sc.bearing), sc.separation * math.sin(sc.bearing), 0.0])
    follower = np.zeros(3)
    out = []
    for k in range(int(round(sc.duration * sc.camera_rate))):
        v1, w1 = sc.leader_vw(k * dt)
        leader = unicycle_step(leader, v1, w1, dt)
        follower = unicycle_step(follower, v1, w1, dt)  # follower on the leader's speeds: a given path
        x = relative_state(leader, follower)
        z, R = src(k * dt, leader, follower, x, rng)
        out.append(((v1, w1), z, R))
    return out, dt


def _plain_filterpy(x0, dt):
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    from fidtrack.vision.track.filters import FilterConfig
    from fidtrack.vision.track.filters.joint_ukf import augmented_fx
    from fidtrack.vision.track.kinematics import propagate

    c = FilterConfig()
    f = UnscentedKalmanFilter(5, 3, dt, hx=lambda s: s[:3], fx=augmented_fx(propagate),
                              points=MerweScaledSigmaPoints(5, alpha=c.alpha, beta=c.beta, kappa=c.kappa))
    f.x = np.concatenate([x0, c.w0])
    f.P = np.diag(np.square(np.concatenate([c.x0_std, c.w0_std])))
    f.Q = np.diag(np.square(np.concatenate([c.q_x, c.q_w]))) * dt
    return f


def main():
    from fidtrack.vision.track.filters import FILTERS, make_filter
    from fidtrack.vision.track.scenarios import load_scenario

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    res = Results(__file__)
    sc = load_scenario("standard")
    meas, dt = _measurements(sc, np.random.default_rng(0))
    x0 = meas[0][1]
    best = {}
    for _ in range(a.runs):
        for name in (*FILTERS, "filterpy"):
            f = make_filter(name, x0) if name != "filterpy" else _plain_filterpy(x0, dt)
            ts = np.empty(len(meas))
            for k, (u, z, R) in enumerate(meas):
                t0 = time.perf_counter()
                if name == "filterpy":
                    f.predict(u=np.asarray(u))
                    f.update(z, R=R)
                else:
                    f.predict(u, dt)  # the follower's own (v2, w2); here equal to the leader's
                    f.update(z, R)
                ts[k] = time.perf_counter() - t0
            best[name] = min(best.get(name, np.inf), float(np.median(ts)))
    print(f"standard scenario, {len(meas)} steps; ms per step (predict + update), median over steps, best of "
          f"{a.runs} runs")
    for name, v in best.items():
        extra = f"   (target <= 1 ms: {'met' if v <= 1e-3 else 'NOT met'})" if name == "dukf" else ""
        print(f"{name:9s}: {1000 * v:6.3f} ms   ratio to plain filterpy UKF {v / best['filterpy']:5.2f}{extra}")
        res.figure(f"{name}_ms", 1000 * v, f"{name}: one step (predict + update)", unit="ms", fmt="{:.2f}",
                   kind="timing", **({"target": 1.0, "op": "<="} if name == "dukf" else {}))
        if name != "filterpy":
            res.figure(f"{name}_ratio", v / best["filterpy"], f"{name} / plain filterpy UKF", fmt="{:.2f}",
                       kind="ratio", noise=0.3)
    res.figure("steps", len(meas), "steps of the standard scenario", fmt="{:d}")
    res.write()


if __name__ == "__main__":
    main()
