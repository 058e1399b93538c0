"""WLS planar pose cost against N, beside EKF updates on the same data; covariance intersection consistency.

1. Time of one WLS solve (``fidtrack.vision.estimation2d.wls.wls_pose``, with its covariance) for
   N = 10 ... 10,000 correspondences (half points, half lines, noisy): per
   Python call, and per solve inside one compiled loop (the method's own
   cost, without the interpreter's ~6 us per call); beside a batch EKF update
   on the same measurements (all 2N rows at once: an O(N^3) innovation
   covariance; run up to N = 2,000) and a sequential EKF (one row at a time,
   O(N)). Prints time / N and the linear fit t(N) = a + b N.
2. Covariance intersection against independent fusion: Monte Carlo NEES of
   two 2-D estimates whose errors correlate (0 ... 0.9).

    python bench/bench_wls.py [--reps 5]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from record import Results


def _problem(rng, n):
    from fidtrack.vision.estimation2d.wls import features

    t, phi = np.array([1.5, -0.7]), 0.4
    R = np.array([[math.cos(phi), math.sin(phi)], [-math.sin(phi), math.cos(phi)]])
    k = n // 2
    pts = rng.uniform(-10, 10, (k, 2))
    pl = (pts - t) @ R.T + rng.normal(0, 0.02, (k, 2))
    rho = rng.uniform(3, 10, n - k)
    th = rng.uniform(-math.pi, math.pi, n - k)
    rho_l = rho - (np.cos(th) * t[0] + np.sin(th) * t[1])
    th_l = th - phi
    neg = rho_l < 0
    rho_l[neg], th_l[neg] = -rho_l[neg], th_l[neg] + math.pi
    lines_l = np.column_stack([np.abs(rho_l) + rng.normal(0, 0.02, n - k), th_l + rng.normal(0, 0.002, n - k)])
    return features(pts, pl, np.column_stack([rho, th]), lines_l), t, phi


def _ekf_rows(F, z0):
    """Measurement rows of the EKF: h(z) = R(phi) (f - E t), its Jacobian (2N, 3) at z0."""
    from fidtrack.vision.estimation2d.wls import _E

    E = _E(F)
    t, phi = z0[:2], z0[2]
    c, s = math.cos(phi), math.sin(phi)
    R, dR = np.array([[c, s], [-s, c]]), np.array([[-s, c], [-c, -s]])
    d = F.f_global - np.einsum("nij,j->ni", E, t)
    h = d @ R.T
    H = np.concatenate([-np.einsum("ij,njk->nik", R, E), (d @ dR.T)[:, :, None]], axis=2)
    return (F.f_local - h).reshape(-1), H.reshape(-1, 3)


def batch_ekf(F, z0, P0, sigma):
    y, H = _ekf_rows(F, z0)
    S = H @ P0 @ H.T + np.eye(len(y)) * sigma**2
    K = P0 @ H.T @ np.linalg.inv(S)
    return z0 + K @ y, (np.eye(3) - K @ H) @ P0


def sequential_ekf(F, z0, P0, sigma):
    y, H = _ekf_rows(F, z0)
    z, P = z0.copy(), P0.copy()
    for i in range(len(y)):  # rows as independent scalar measurements (linearised once)
        h = H[i]
        Ph = P @ h
        k = Ph / (h @ Ph + sigma**2)
        z = z + k * (y[i] - h @ (z - z0))
        P = P - np.outer(k, Ph)
    return z, P


def _compiled_loop():
    """K solves in one compiled loop: the method's own cost, without the interpreter's per-call overhead."""
    from numba import njit

    from fidtrack.vision.estimation2d import wls_kernel as k

    @njit
    def loop(K, fg, fl, is_line, w, opts, out, w_out):
        st = 0
        for _ in range(K):
            st += k.solve(fg, fl, is_line, w, k.NO_COV, k.NO_COV, opts, out, w_out)
        return st

    def run(F, K):
        out, w_out = np.empty(k.OUT_LEN), np.empty(len(F))
        opts = np.array([np.nan, 0.0, 5.0, 1.0, 1e-6])
        t0 = time.perf_counter()
        st = loop(K, F.f_global, F.f_local, F.is_line, F.weights, opts, out, w_out)
        dt = time.perf_counter() - t0
        assert st == 0
        return dt / K

    return run


def _flat_from(per_n):
    """The least N from which time / N stays within 2x of its minimum."""
    lo = min(per_n.values())
    ok = [n for n in per_n if all(per_n[m] <= 2 * lo for m in per_n if m >= n)]
    return min(ok)


def main():
    from fidtrack.vision.estimation2d.covariance_intersection import covariance_intersection, independent_fusion
    from fidtrack.vision.estimation2d.wls import wls_pose

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    a = ap.parse_args()
    res = Results(__file__)
    rng = np.random.default_rng(0)
    compiled = _compiled_loop()
    print("N       WLS call ms  call us/N  compiled us/N   seq. EKF us/N   batch EKF us/N")
    per_n, abs_t, comp_n = {}, {}, {}
    Ns = (10, 30, 100, 300, 1000, 3000, 10000)
    for n in Ns:
        F, t, phi = _problem(rng, n)
        z0, P0 = np.array([t[0] + 0.05, t[1] - 0.05, phi + 0.01]), np.diag([0.1, 0.1, 0.02]) ** 2

        def best(fn, reps=a.reps, inner=1):
            out = np.inf
            for _ in range(reps):
                t0 = time.perf_counter()
                for _ in range(inner):
                    fn()
                out = min(out, (time.perf_counter() - t0) / inner)
            return out

        inner = max(1, 20000 // n)
        wls_pose(F)
        tw = best(lambda: wls_pose(F), inner=inner)
        compiled(F, 1)
        tc = min(compiled(F, inner) for _ in range(a.reps))
        ts = best(lambda: sequential_ekf(F, z0, P0, 0.02), reps=1 if n > 1000 else a.reps)
        tb = best(lambda: batch_ekf(F, z0, P0, 0.02), reps=1) if n <= 2000 else float("nan")
        per_n[n], abs_t[n], comp_n[n] = tw / n, tw, tc / n
        print(f"{n:6d} {1e3 * tw:11.4f} {1e6 * tw / n:10.3f} {1e6 * tc / n:14.3f} {1e6 * ts / n:15.2f} "
              f"{1e6 * tb / n:16.2f}")
    # t(N) = a + b N, least squares relative to t (every N counts alike)
    Nv, tv = np.array(Ns, float), np.array([abs_t[n] for n in Ns])
    fa, fb = np.linalg.lstsq(np.column_stack([1 / tv, Nv / tv]), np.ones(len(Nv)), rcond=None)[0]
    dev = np.abs((fa + fb * Nv) / tv - 1).max()
    print(f"WLS call: t(N) = {1e6 * fa:.1f} us + {1e9 * fb:.0f} ns x N (largest deviation of the fit "
          f"{100 * dev:.0f} %): linear; the fixed part is {fa / fb:.0f} correspondences' worth")
    print(f"time / N max / min over N = 10 ... 10,000: call {max(per_n.values()) / min(per_n.values()):.2f}, "
          f"compiled {max(comp_n.values()) / min(comp_n.values()):.2f} (target: flat within 2x); within 2x from "
          f"N = {_flat_from(per_n)} (call) and N = {_flat_from(comp_n)} (compiled)")
    res.figure("fixed_us", 1e6 * fa, "WLS call, fixed part", unit="us", fmt="{:.0f}", kind="timing")
    res.figure("per_n_ns", 1e9 * fb, "WLS call, per correspondence", unit="ns", fmt="{:.0f}", kind="timing")
    res.figure("fixed_worth", fa / fb, "the fixed part in correspondences", fmt="{:.0f}", kind="ratio", noise=0.5)
    res.figure("t10_us", 1e6 * abs_t[10], "WLS call at N = 10", unit="us", fmt="{:.0f}", kind="timing")
    res.figure("t10000_ms", 1e3 * abs_t[10000], "WLS call at N = 10,000", unit="ms", fmt="{:.1f}", kind="timing")
    res.figure("flat_from", _flat_from(per_n), "time / N within 2x of its minimum from N =", fmt="{:d}",
               target=10, op="<=", kind="timing")
    res.figure("flat_from_compiled", _flat_from(comp_n), "the same, in one compiled loop, from N =", fmt="{:d}",
               kind="timing")
    print("batch EKF time / N grows with N (its 2N x 2N innovation covariance); the sequential EKF is "
          "O(N) at 15-30 us per row in numpy")

    print("\ncovariance intersection vs independent fusion: mean NEES of the fused 2-D estimate, 4000 trials "
          "(consistent: <= the 95 % chi-square bound)")
    from scipy.stats import chi2

    trials = 4000
    bound = chi2.ppf(0.975, 2 * trials) / trials
    Pa = np.array([[1.0, 0.3], [0.3, 0.5]])
    Pb = np.array([[0.4, -0.1], [-0.1, 1.2]])
    La, Lb = np.linalg.cholesky(Pa), np.linalg.cholesky(Pb)
    print(f"bound {bound:.3f}")
    res.figure("ci_trials", trials, "covariance intersection: Monte Carlo trials", fmt="{:,}")
    res.figure("ci_bound", bound, "95 % bound of the mean NEES", fmt="{:.2f}")
    print("correlation   CI NEES   independent NEES")
    for rho in (0.0, 0.3, 0.6, 0.9):
        ci, nv = [], []
        for _ in range(trials):
            u = rng.normal(size=2)
            v = rho * u + math.sqrt(1 - rho**2) * rng.normal(size=2)
            xs, Ps = [La @ u, Lb @ v], [Pa, Pb]
            for fuse, acc in ((covariance_intersection, ci), (independent_fusion, nv)):
                x, P = fuse(xs, Ps)
                acc.append(x @ np.linalg.solve(P, x))
        m_ci, m_nv = np.mean(ci), np.mean(nv)
        print(f"{rho:11.1f} {m_ci:9.3f} {'ok' if m_ci <= bound else 'NOT consistent':>3s}   {m_nv:9.3f} "
              f"{'ok' if m_nv <= bound else 'NOT consistent'}")
        res.figure(f"ci_nees_{int(10 * rho)}", m_ci, f"CI mean NEES at correlation {rho:.1f}", fmt="{:.2f}",
                   target=bound)
        res.figure(f"indep_nees_{int(10 * rho)}", m_nv, f"independent fusion mean NEES at correlation {rho:.1f}",
                   fmt="{:.2f}", target=bound)
    res.write()


if __name__ == "__main__":
    main()
