"""Monte Carlo covariance check of the planar measurement: NEES per solver and Lowe's RMSE / sqrt(CRLB).

    PYTHONPATH=. python bench/mc_nees.py --trials 1000 --sigma 0.5

Random leader poses over the envelope (distance 0.5-2.5 m, bearing +-20 deg, any heading), the faces a camera
would decode (view angle <= 65 deg, all corners in the image), exact projection plus N(0, sigma^2) per pixel
axis. Every solver is given the true sigma (``sigma_px``), so this checks the covariance algebra, not the
corner-noise model. Prints, per solver, the mean NEES of (e12, alpha12, theta12) against the truth with its
chi-square 95 % band, split into multi-face and single-face trials; and Lowe's RMSE / sqrt(CRLB) per pose
parameter (rx, ry, rz, tx, ty, tz; CRLB with the per-axis sigma, averaged over the trials).
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from record import Results


def trials(n, sigma, seed, solvers=("lowe", "wls", "ci")):
    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.detect.detector import FaceDetection
    from fidtrack.vision.detect.grouping import RobotObservation
    from fidtrack.vision.geometry.transforms import apply_T, inv_T, planar_T, wrap_angle
    from fidtrack.vision.pose.crlb import crlb, pose_error
    from fidtrack.vision.pose.robot import solve_robot

    spec, cam = load_structure(), CameraModel.default()
    rng = np.random.default_rng(seed)
    out = {s: {"nees": [], "faces": [], "fail": 0, "twin": [], "ambiguous": [], "dist": [], "max_angle": []} for s in solvers}
    e6s, crs = [], []
    done = 0
    while done < n:
        d, b, yaw = rng.uniform(0.5, 2.5), rng.uniform(-0.35, 0.35), rng.uniform(-math.pi, math.pi)
        x, y = d * math.cos(b), d * math.sin(b)
        T_C_B1 = inv_T(cam.T_B_C) @ planar_T(x, y, yaw)
        dets, P, angles = [], [], []
        for f in range(spec.faces_per_robot):
            c = apply_T(T_C_B1, spec.code_corners(f))
            nrm = T_C_B1[:3, :3] @ spec.face_normal(f)
            cosang = -nrm @ c.mean(0) / np.linalg.norm(c.mean(0))
            if cosang < math.cos(math.radians(65)) or np.any(c[:, 2] <= 0):
                continue
            uv = cam.project(c)
            if not np.all(cam.in_image(uv)):
                continue
            dets.append(FaceDetection(spec.marker_id(0, f), uv + rng.normal(0, sigma, uv.shape), 1.0, "confidence",
                                      None, "mc", 0, f))
            P.append(spec.code_corners(f))
            angles.append(math.degrees(math.acos(min(1.0, cosang))))
        if not dets:
            continue
        done += 1
        obs = RobotObservation(0, spec, dets)
        zt = np.array([math.hypot(x, y), math.atan2(y, x), yaw])
        for s in solvers:
            try:
                rp = solve_robot(obs, cam, s, sigma_px=sigma)
            except Exception:  # counted, never dropped silently
                out[s]["fail"] += 1
                continue
            e = rp.planar - zt
            e[1:] = [wrap_angle(v) for v in e[1:]]
            out[s]["nees"].append(float(e @ np.linalg.solve(rp.planar_cov, e)))
            out[s]["faces"].append(len(dets))
            out[s]["twin"].append(abs(e[2]) > math.radians(10))  # the planar twin chosen (gross heading error)
            out[s]["ambiguous"].append(bool(rp.pose.ambiguous))
            out[s]["dist"].append(d)
            out[s]["max_angle"].append(max(angles))
            if s == "lowe":
                e6s.append(pose_error(rp.pose.T_cam_obj, T_C_B1))
                crs.append(np.diag(crlb(T_C_B1, np.concatenate(P), cam, sigma)))
    return out, np.array(e6s), np.array(crs)


def band(k, dof=3):
    from scipy.stats import chi2

    return chi2.ppf(0.025, dof * k) / k, chi2.ppf(0.975, dof * k) / k


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--sigma", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    res = Results(__file__)
    res.figure("trials", a.trials, "Monte Carlo trials", fmt="{:,}")
    res.figure("sigma", a.sigma, "corner noise per axis", unit="px", fmt="{:g}")
    out, e6, cr = trials(a.trials, a.sigma, a.seed)
    print(f"{a.trials} trials, sigma {a.sigma} px per axis\n")
    print("| solver | trials | failed | mean NEES (all) | 95 % band | inside | multi-face: n, mean, band | "
          "single-face: n, mean, band |\n|---|---|---|---|---|---|---|---|")
    for s, v in out.items():
        ne, nf = np.array(v["nees"]), np.array(v["faces"])
        lo, hi = band(len(ne))
        cells = []
        for m in (nf >= 2, nf == 1):
            if m.any():
                l2, h2 = band(int(m.sum()))
                cells.append(f"{int(m.sum())}, {ne[m].mean():.2f}, {l2:.2f}-{h2:.2f}")
            else:
                cells.append("0")
        print(f"| {s} | {len(ne)} | {v['fail']} | {ne.mean():.3f} | {lo:.2f}-{hi:.2f} | "
              f"{'yes' if lo <= ne.mean() <= hi else 'no'} | {cells[0]} | {cells[1]} |")
    for s, v in out.items():
        ne, tw = np.array(v["nees"]), np.array(v["twin"])
        if tw.any():
            lo, hi = band(int((~tw).sum()))
            res.figure(f"{s}_twins", int(tw.sum()), f"{s}: trials that chose the planar twin", fmt="{:d}")
            res.figure(f"{s}_nees_all", float(ne.mean()), f"{s}: mean NEES over every trial", fmt="{:.1f}")
            res.figure(f"{s}_nees", float(ne[~tw].mean()), f"{s}: mean NEES without the twin picks", fmt="{:.3f}")
            res.figure(f"{s}_band_lo", lo, f"{s}: 95 % band of that mean, low", fmt="{:.2f}")
            res.figure(f"{s}_band_hi", hi, f"{s}: 95 % band of that mean, high", fmt="{:.2f}")
            print(f"{s}: {int(tw.sum())} trials chose the planar twin (heading error > 10 deg; NEES "
                  f"{', '.join(f'{x:.0f}' for x in np.sort(ne[tw]))}); the other {int((~tw).sum())}: mean NEES "
                  f"{ne[~tw].mean():.3f}, band {lo:.2f}-{hi:.2f}")
    tw = np.array(out["lowe"]["twin"])
    for label, m in (("all trials", np.ones(len(tw), bool)), ("without the twin picks", ~tw)):
        ratio = np.sqrt(np.mean(e6[m] ** 2, axis=0) / np.mean(cr[m], axis=0))
        print(f"Lowe RMSE / sqrt(CRLB) (rx, ry, rz, tx, ty, tz), {label} ({int(m.sum())}): "
              + ", ".join(f"{r:.3f}" for r in ratio))
        if m is not tw and label != "all trials":
            res.figure("lowe_efficiency", ", ".join(f"{r:.2f}" for r in ratio),
                       "Lowe RMSE / sqrt(CRLB) per parameter (rx, ry, rz, tx, ty, tz), without the twin picks")
    res.write()


if __name__ == "__main__":
    main()
