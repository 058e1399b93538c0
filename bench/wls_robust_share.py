"""The robust WLS against 30 % gross outliers: the share of trials whose translation error is within 2x the
outlier-free estimate's (the README's "WLS" figures).

    PYTHONPATH=. python bench/wls_robust_share.py --trials 1000

Each trial: 14 good point correspondences (noise 0.02 m) under a random planar transform, then 6 gross
outliers (2-6 m off) added: 30 % of 20. Printed for the window refit (the default) and for eq. 39 alone.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from record import Results


def trial(rng):
    from fidtrack.vision.estimation2d.wls import Features, features

    t, phi = rng.uniform(-5, 5, 2), rng.uniform(-math.pi, math.pi)
    pts = rng.uniform(-10, 10, (20, 2))
    R = np.array([[math.cos(phi), math.sin(phi)], [-math.sin(phi), math.cos(phi)]])
    pl = (pts - t) @ R.T + rng.normal(0, 0.02, (20, 2))
    F = features(pts, pl, point_weights=rng.uniform(0.5, 2, 20))
    inl = Features(F.f_global[:14], F.f_local[:14], F.is_line[:14], F.weights[:14])
    F.f_local[14:] += rng.uniform(2, 6, (6, 2)) * rng.choice([-1, 1], (6, 2))
    return F, inl, t


def main():
    from fidtrack.vision.estimation2d.wls import wls_pose

    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    res = Results(__file__)
    res.figure("trials", a.trials, "trials", fmt="{:,}")
    for refit in (True, False):
        rng = np.random.default_rng(a.seed)
        good = 0
        for _ in range(a.trials):
            F, inl, t = trial(rng)
            e_clean = np.linalg.norm(wls_pose(inl).t - t)
            e = np.linalg.norm(wls_pose(F, robust=True, window_refit=refit).t - t)
            good += e <= 2 * e_clean
        print(f"window_refit={refit}: translation error within 2x the outlier-free one in "
              f"{100 * good / a.trials:.1f} % of {a.trials} trials")
        res.figure("refit" if refit else "eq39", 100 * good / a.trials, "translation error within 2x the "
                   f"outlier-free one, {'with the window refit' if refit else 'eq. 39 alone'}", unit="%", fmt="{:.1f}")
    res.write()


if __name__ == "__main__":
    main()
