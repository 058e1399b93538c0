"""One solve of Lowe (ours) against OpenCV's solvePnP ITERATIVE and SQPNP, and PRA's time per iteration.

Same 12-point structure problems (3 faces of the default structure across the
envelope, sigma 0.5 px), one process. Lowe is timed whole, with its default
start (``fidtrack.vision.pose.solvers.lowe_start``: SQPnP), with the planar IPPE start of
one face, and warm (``live``'s case: from the tracked pose one 30 Hz frame earlier, no start solve; its
iterations and its optimum against the cold solve's); ITERATIVE is timed as OpenCV runs it by default (no
extra refinement).

    python bench/bench_pose.py [--problems 300]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from record import Results


def main():
    import cv2

    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.geometry.transforms import apply_T, inv_T, planar_T
    from fidtrack.vision.pose.lowe import lowe
    from fidtrack.vision.pose.pra import pra
    from fidtrack.vision.pose.solvers import lowe_start

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=300)
    ap.add_argument("--reps", type=int, default=5)
    a = ap.parse_args()
    res = Results(__file__)
    cam, spec = CameraModel.default(), load_structure()
    rng = np.random.default_rng(0)
    A = cam.K[:2, :2]
    K = cam.K
    probs = []
    for _ in range(a.problems):
        d = rng.uniform(0.5, 2.0)
        T = inv_T(cam.T_B_C) @ planar_T(0.1 + d, rng.uniform(-0.1, 0.1), rng.uniform(-0.4, 0.4))
        P = np.concatenate([spec.code_corners(f) for f in (1, 2, 3)])
        uv = cam.project(apply_T(T, P)) + rng.normal(0, 0.5, (12, 2))
        probs.append((P, uv, cam.pixels_to_normalised(uv)))
    # the tracked prediction as a live run has it: the pose one 30 Hz frame earlier of a leader at 0.3 m/s and
    # 0.5 rad/s (1 cm along its heading, 17 mrad of yaw), from which the warm start begins (no SQPnP)
    warm = []
    for P, uv, xy in probs:
        T0 = lowe(P, xy, lowe_start(P, xy, A), A=A, check=False).T_cam_obj
        warm.append(T0 @ planar_T(-0.01, 0.0, -0.5 / 30))

    solvers = {
        "lowe": lambda P, uv, xy: lowe(P, xy, lowe_start(P, xy, A), A=A, check=False),
        "start": lambda P, uv, xy: lowe_start(P, xy, A),
        "lowe_ippe": lambda P, uv, xy: lowe(P, xy, lowe_start(P, xy, A, "ippe"), A=A, check=False),
        "lowe_warm": lambda P, uv, xy, i=None: lowe(P, xy, warm[i], A=A, check=False),
        "iterative": lambda P, uv, xy: cv2.solvePnP(P, uv, K, None, flags=cv2.SOLVEPNP_ITERATIVE),
        "sqpnp": lambda P, uv, xy: cv2.solvePnP(P, uv, K, None, flags=cv2.SOLVEPNP_SQPNP),
    }
    # interleaved: every problem is solved by each solver in turn, `reps` times; per problem and solver the
    # fastest repeat counts, and the report is the median over problems (robust to this VM's timing bursts)
    times = {k: np.full((len(probs), a.reps), np.inf) for k in solvers}
    for rep in range(a.reps):
        for i, p in enumerate(probs):
            for k, fn in solvers.items():
                t0 = time.perf_counter()
                fn(*p, i=i) if k == "lowe_warm" else fn(*p)
                times[k][i, rep] = time.perf_counter() - t0
    med = {k: 1e6 * float(np.median(v.min(axis=1))) for k, v in times.items()}
    t_lowe, t_it, t_sq = med["lowe"], med["iterative"], med["sqpnp"]
    t_lowe_only = t_lowe - med["start"]
    n_it, t0 = 0, time.perf_counter()
    for P, uv, xy in probs[:50]:
        r = pra(P, xy, max_iter=500, tol=0.0, A=A, check=False)
        n_it += r.iterations
    t_pra = 1e6 * (time.perf_counter() - t0) / n_it
    print(f"{a.problems} problems, 12 points (3 faces), sigma 0.5 px; microseconds per solve "
          f"(median over problems of the best of {a.reps} interleaved repeats)")
    print(f"Lowe (ours, SQPnP start + GN)  : {t_lowe:8.1f} us   ratio to ITERATIVE {t_lowe / t_it:5.2f} "
          f"(target <= 1.5: {'met' if t_lowe / t_it <= 1.5 else 'NOT met'})")
    print(f"  of which the GN iterations   : {t_lowe_only:8.1f} us")
    print(f"Lowe (ours, IPPE face start)   : {med['lowe_ippe']:8.1f} us   ratio to ITERATIVE "
          f"{med['lowe_ippe'] / t_it:5.2f}")
    cold = [lowe(P, xy, lowe_start(P, xy, A), A=A, check=False) for P, uv, xy in probs]
    hot = [lowe(P, xy, warm[i], A=A, check=False) for i, (P, uv, xy) in enumerate(probs)]
    d = max(max(float(np.abs(c.T_cam_obj - h.T_cam_obj).max()) for c, h in zip(cold, hot)), 0.0)
    it_c, it_h = np.mean([c.iterations for c in cold]), np.mean([h.iterations for h in hot])
    print(f"Lowe warm (the tracked pose)   : {med['lowe_warm']:8.1f} us   ratio to ITERATIVE "
          f"{med['lowe_warm'] / t_it:5.2f}, to the cold solve {med['lowe_warm'] / t_lowe:5.2f}; iterations "
          f"{it_h:.2f} against {it_c:.2f} cold; the same optimum: largest difference {d:.1e} "
          f"({'met' if d <= 1e-6 else 'NOT met'} at 1e-6)")
    print(f"solvePnP ITERATIVE             : {t_it:8.1f} us")
    print(f"solvePnP SQPNP                 : {t_sq:8.1f} us   ratio Lowe / SQPNP {t_lowe / t_sq:5.2f}")
    print(f"PRA, per iteration             : {t_pra:8.1f} us")
    res.figure("problems", a.problems, "problems of 12 points", fmt="{:d}")
    res.figure("lowe_us", t_lowe, "Lowe (SQPnP start + GN), one solve", unit="us", fmt="{:.0f}", kind="timing")
    res.figure("lowe_gn_us", t_lowe_only, "of which the GN iterations", unit="us", fmt="{:.0f}", kind="timing")
    res.figure("lowe_ippe_us", med["lowe_ippe"], "Lowe from the IPPE start", unit="us", fmt="{:.0f}", kind="timing")
    res.figure("iterative_us", t_it, "solvePnP ITERATIVE", unit="us", fmt="{:.0f}", kind="timing")
    res.figure("sqpnp_us", t_sq, "solvePnP SQPNP", unit="us", fmt="{:.0f}", kind="timing")
    res.figure("pra_iter_us", t_pra, "PRA per iteration", unit="us", fmt="{:.0f}", kind="timing")
    res.figure("lowe_ratio", t_lowe / t_it, "Lowe / ITERATIVE", fmt="{:.2f}", target=1.5, op="<=", kind="ratio",
               noise=0.3)
    res.figure("lowe_ippe_ratio", med["lowe_ippe"] / t_it, "Lowe from IPPE / ITERATIVE", fmt="{:.2f}",
               kind="ratio", noise=0.3)
    res.write()


if __name__ == "__main__":
    main()
