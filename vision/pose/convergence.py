"""Monte-Carlo convergence curves of PRA, with Lowe beside it (what ``fidtrack pra-curves`` computes).

Synthetic correspondences (no rendering: the solvers are the subject): the
default camera and structure; the leader at a distance bin from the camera,
relative heading uniform in +-60 deg, bearing within +-0.15 rad; the faces
that face the camera (view angle <= 65 deg) and project inside the image;
Gaussian pixel noise on the corners (trial k of case c drawn from ``default_rng([seed, c, k])`` alone:
:func:`run_trials` of any subset equals the serial run's). Two starts: **cold** (PRA's documented
weak-perspective start, Lowe's default start, SQPnP; nothing from earlier
frames) and **warm** (the previous frame of a leader moving at 0.3 m/s and
0.5 rad/s, 30 Hz: that frame is solved first, to convergence, and its pose
starts the current one). Iterations to converge are each solver's own stop
(PRA: relative decrease of F below ``tol``; Lowe: step or decrease below
tolerance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fidtrack.markers.structure import StructureSpec
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.geometry.transforms import apply_T, inv_T, planar_T
from fidtrack.vision.pose.lowe import lowe
from fidtrack.vision.pose.pra import pra
from fidtrack.vision.pose.solvers import lowe_start

DIST_BINS = ((0.3, 0.7), (0.7, 1.2), (1.2, 1.6), (1.6, 2.0))
NOISE_PX = (0.0, 0.5, 1.0)


def _visible_points(T_C_B, spec: StructureSpec, cam: CameraModel):
    P, faces = [], []
    for f in range(spec.faces_per_robot):
        c = apply_T(T_C_B, spec.code_corners(f))
        n = T_C_B[:3, :3] @ spec.face_normal(f)
        ctr = c.mean(0)
        if -n @ ctr / np.linalg.norm(ctr) > math.cos(math.radians(65)) and np.all(cam.in_image(cam.project(c))):
            P.append(spec.code_corners(f))
            faces.append(f)
    return (np.concatenate(P) if P else np.zeros((0, 3))), faces


def _trial(rng, dist, sigma, cam, spec, pra_iter, tol):
    T_C_B2 = inv_T(cam.T_B_C)
    cx = cam.T_B_C[0, 3]
    for _ in range(100):
        d = rng.uniform(*dist)
        b = rng.uniform(-0.15, 0.15)
        th = rng.uniform(-math.pi / 3, math.pi / 3)
        T_now = T_C_B2 @ planar_T(cx + d * math.cos(b), d * math.sin(b), th)
        # the previous frame: the leader 1/30 s earlier at 0.3 m/s, 0.5 rad/s
        dt, v, w = 1 / 30, 0.3, 0.5
        T_prev = T_now @ planar_T(-v * dt, 0.0, -w * dt)
        P, faces = _visible_points(T_now, spec, cam)
        Pp, faces_p = _visible_points(T_prev, spec, cam)
        if len(faces) >= 2 and faces == faces_p:
            break
    A = cam.K[:2, :2]

    def observe(T, P):
        uv = cam.project(apply_T(T, P))
        return cam.pixels_to_normalised(uv + rng.normal(0, sigma, uv.shape)) if sigma > 0 else \
            cam.pixels_to_normalised(uv)

    x_prev, x_now = observe(T_prev, Pp), observe(T_now, P)
    prev_sol = pra(Pp, x_prev, A=A, max_iter=pra_iter, tol=tol)
    prev_sol = lowe(Pp, x_prev, prev_sol.T_cam_obj, A=A)
    out = {}
    for start, T0 in (("cold", None), ("warm", prev_sol.T_cam_obj)):
        out[("pra", start)] = pra(P, x_now, T_init=T0, A=A, max_iter=pra_iter, tol=tol, T_true=T_now)
        T0l = lowe_start(P, x_now, A) if T0 is None else T0
        out[("lowe", start)] = lowe(P, x_now, T0l, A=A, T_true=T_now)
    return out, d, len(faces)


@dataclass
class Curves:
    """What :func:`convergence_curves` returns.

    ``trials``: one dict per trial, solver and start (iterations, final errors); ``per_case``: the
    :class:`~fidtrack.vision.pose.result.PoseResult` lists per ``(dist_bin, noise_px, start, solver)``; ``median``:
    per case the median curve of ``objective``, ``rms_px``, ``rot_err`` (rad) and ``trans_err`` (m) over
    iterations (each trial held at its last value after it stopped); ``summary``: medians per case and overall.
    """

    trials: list
    per_case: dict
    median: dict
    summary: dict


def trial_rng(seed: int, case: int, k: int) -> np.random.Generator:
    """The random draws of trial ``k`` of case ``case``: from (seed, case, k) alone, so any subset of trials,
    in any order or process, gives the same trials."""
    return np.random.default_rng([seed, case, k])


def cases() -> list[tuple[tuple[float, float], float]]:
    """The Monte Carlo's cases, in order: (distance bin (m), pixel noise (px))."""
    return [(db, s) for db in DIST_BINS for s in NOISE_PX]


def run_trials(which, seed: int = 0, pra_iter: int = 5000, tol: float = 1e-12, camera: CameraModel | None = None,
               spec: StructureSpec | None = None, on_trial=None) -> list[tuple[int, int, dict, float, int]]:
    """Trials ``which`` (a list of ``(case, k)``): per trial ``(case, k, results, distance (m), faces)`` with
    ``results[(solver, start)]`` a :class:`~fidtrack.vision.pose.result.PoseResult`; ``on_trial()`` after each."""
    from fidtrack.markers.structure import load_structure

    cam = camera or CameraModel.default()
    spec = spec or load_structure()
    cs = cases()
    out = []
    for case, k in which:
        db, sigma = cs[case]
        res, d, nf = _trial(trial_rng(seed, case, k), db, sigma, cam, spec, pra_iter, tol)
        out.append((case, k, res, d, nf))
        if on_trial is not None:
            on_trial()
    return out


def convergence_curves(trials: int = 30, seed: int = 0, pra_iter: int = 5000, tol: float = 1e-12,
                       camera: CameraModel | None = None, spec: StructureSpec | None = None,
                       on_trial=None) -> Curves:
    """Run the Monte Carlo: ``trials`` per distance bin and noise level; ``on_trial()`` after each."""
    which = [(c, k) for c in range(len(cases())) for k in range(trials)]
    return assemble(run_trials(which, seed, pra_iter, tol, camera, spec, on_trial), trials, seed, pra_iter, tol)


def assemble(results, trials: int, seed: int, pra_iter: int, tol: float) -> Curves:
    """The :class:`Curves` of the trials of :func:`run_trials` (any order: they are sorted by case and trial)."""
    cs = cases()
    per_case: dict = {}
    trial_rows = []
    for case, k, res, d, nf in sorted(results, key=lambda r: (r[0], r[1])):
        db, sigma = cs[case]
        for (solver, start), r in res.items():
            key = (f"{db[0]:g}-{db[1]:g}", sigma, start, solver)
            per_case.setdefault(key, []).append(r)
            trial_rows.append({"dist_bin": key[0], "noise_px": sigma, "start": start, "solver": solver, "trial": k,
                               "distance": round(d, 4), "faces": nf, "iterations": r.iterations,
                               "converged": r.converged, "reason": r.reason,
                               "rot_err_deg": math.degrees(r.history["rot_err"][-1]),
                               "trans_err_m": r.history["trans_err"][-1], "rms_px": r.rms_px})
    median = {}
    for key, rs in per_case.items():
        n = max(len(r.history["objective"]) for r in rs)
        med = {}
        for name in ("objective", "rms_px", "rot_err", "trans_err"):
            arr = np.array([np.pad(np.asarray(r.history[name], float), (0, n - len(r.history[name])), mode="edge")
                            for r in rs])
            med[name] = np.median(arr, axis=0)
        median[key] = med
    summary = {"trials_per_case": trials, "seed": seed, "pra_max_iter": pra_iter, "pra_tol": tol, "cases": []}
    for key, rs in sorted(per_case.items()):
        its = np.array([r.iterations for r in rs])
        summary["cases"].append({
            "dist_bin": key[0], "noise_px": key[1], "start": key[2], "solver": key[3],
            "iterations_median": float(np.median(its)), "iterations_p95": float(np.percentile(its, 95)),
            "converged_fraction": float(np.mean([r.converged for r in rs])),
            "rot_err_deg_median": float(np.degrees(np.median([r.history["rot_err"][-1] for r in rs]))),
            "trans_err_m_median": float(np.median([r.history["trans_err"][-1] for r in rs]))})
    by = {}
    for c in summary["cases"]:
        by.setdefault((c["solver"], c["start"]), []).append(c["iterations_median"])
    summary["overall_median_iterations"] = {f"{s}/{st}": float(np.median(v)) for (s, st), v in sorted(by.items())}
    return Curves(trial_rows, per_case, median, summary)
