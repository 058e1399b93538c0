"""Skid-steer dead reckoning: heading drift of the model alone and fused with the gyro; fitting A.

60 s runs at 50 Hz of a follower turning left on the whole (v = 0.3 m/s,
w = 0.15 + 0.25 sin(2 pi t / 10) rad/s) on a terrain that slips more than the
cement fit (yaw row 15 % lower, forward 3 %), side speeds with 5 % slip noise,
a gyro with 0.002 rad/s bias and 0.01 rad/s noise. The model is the seed's
cement A (eq. 3). Then A is fitted from 400 logged samples of a simulated
terrain and compared with it.

    python bench/bench_dead_reckoning.py [--runs 20]
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from record import Results


def drift(rng, seconds=60.0, rate=50.0):
    from fidtrack.vision.estimation2d.dead_reckoning import A_CEMENT, DeadReckoning, WheelGyroSim, body_velocity

    sim = WheelGyroSim(A_CEMENT * np.array([[1.0], [0.97], [0.85]]))
    dr = DeadReckoning()
    dt = 1.0 / rate
    h_true = h_model = h_fused = 0.0
    for k in range(int(seconds * rate)):
        w = 0.15 + 0.25 * math.sin(2 * math.pi * k * dt / 10)
        ur, ul, g = sim.sample(0.3, w, rng)
        h_model += body_velocity(dr.A, ur, ul)[2] * dt
        h_fused += dr.step(ur, ul, g).w * dt
        h_true += w * dt
    return h_model - h_true, h_fused - h_true, dr.counts


def main():
    from fidtrack.vision.estimation2d.dead_reckoning import A_CEMENT, fit_terrain_matrix

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    a = ap.parse_args()
    res = Results(__file__)
    rng = np.random.default_rng(0)
    runs = [drift(rng) for _ in range(a.runs)]
    m = math.sqrt(np.mean([r[0] ** 2 for r in runs]))
    f = math.sqrt(np.mean([r[1] ** 2 for r in runs]))
    counts = {k: sum(r[2][k] for r in runs) for k in runs[0][2]}
    print(f"heading drift after 60 s, RMS over {a.runs} runs: model only {math.degrees(m):.2f} deg, fused "
          f"{math.degrees(f):.2f} deg: ratio {f / m:.3f} (target <= 0.5); yaw source per sample {counts}")
    A = A_CEMENT * np.array([[1.1], [0.95], [0.8]])
    W = rng.uniform(-0.6, 0.6, (400, 2))
    B = W @ A.T + rng.normal(0, [0.005, 0.005, 0.01], (400, 3))
    A_fit = fit_terrain_matrix(W, B)
    print(f"fitted A from 400 noisy samples: relative error (Frobenius) "
          f"{100 * np.linalg.norm(A_fit - A) / np.linalg.norm(A):.2f} % (target <= 2 %); forward and yaw rows "
          f"entry by entry within {100 * np.max(np.abs(A_fit[1:] - A[1:]) / np.abs(A[1:])):.2f} %")
    res.figure("runs", a.runs, "runs of 60 s", fmt="{:d}")
    res.figure("model_deg", math.degrees(m), "heading drift, model only (RMS)", unit="deg", fmt="{:.0f}")
    res.figure("fused_deg", math.degrees(f), "heading drift, fused (RMS)", unit="deg", fmt="{:.0f}")
    res.figure("ratio", f / m, "fused / model-only drift", fmt="{:.2f}", target=0.5, op="<=")
    res.figure("A_fit_pct", 100 * np.linalg.norm(A_fit - A) / np.linalg.norm(A), "fitted A, relative error",
               unit="%", fmt="{:.2f}", target=2.0, op="<=")
    res.write()


if __name__ == "__main__":
    main()
