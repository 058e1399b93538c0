"""The leader's planar pose from its faces' ground features by WLS (the third planar solver, ``"wls"``).

Every visible face gives two ground-plane features of the leader in the
follower frame B2, from its own planar (IPPE) pose: the **point** below its
centre and its **base line** (the face plane's trace on the ground). Their
counterparts in the leader frame B1 are known from the structure: the centre
``a (cos nu, sin nu)`` and the line with normal angle ``nu`` at distance ``a``
(``nu`` the face's normal angle, ``a`` the apothem). :func:`fidtrack.vision.estimation2d.wls.wls_pose`
then gives the planar transform in closed form, ``p_B2 = R(phi) (p_B1 - t)``:
the leader's origin in B2 is ``-R(phi) t`` and its heading ``theta12 = -phi``.

Feature covariances come from each face's pose covariance (4 corners,
``sigma_px``) through a numerical Jacobian, and weight the correspondences
(``w = 1 / trace``) and enter eq. 37. With one face (one point, one line: three
constraints) the fit is exact and the planar ambiguity is resolved as for the
other solvers (:func:`fidtrack.vision.pose.robot.choose_planar_candidate`); with
several faces every combination of their two IPPE candidates is solved and the
least weighted cost wins. A line's unified vector has no sign, so a turn by pi
can fit as well; the faces' own IPPE headings are the prediction that breaks
such a tie.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.pose.corner_noise import face_covariance, weigh_faces
from fidtrack.vision.detect.ippe import PoseCandidate, planar_pose_candidates
from fidtrack.vision.errors import GeometryError
from fidtrack.vision.estimation2d.wls import Features, wls_pose
from fidtrack.vision.geometry.jacobian import central_difference
from fidtrack.vision.geometry.se3 import apply_update
from fidtrack.vision.geometry.transforms import inv_T, planar_T, wrap_angle
from fidtrack.vision.pose.ambiguity import choose_planar_candidate, unseen_faces
from fidtrack.vision.pose.lowe import lowe
from fidtrack.vision.pose.reprojection import covariance, residuals, residuals_and_jacobian
from fidtrack.vision.pose.result import PoseResult, RobotPose
from fidtrack.vision.pose.solvers import normalised

_H = 1e-6


@dataclass(frozen=True)
class WLSOptions:
    """The WLS solver's two switches; both on by default (off: the earlier variants of docs/methods.md,
    "Structure-level WLS solver").

    Attributes
    ----------
    refine_faces : bool
        Each face's IPPE candidates refined by Lowe's method weighted by the face's corner covariance (True),
        or IPPE's closed-form poses as they are (False).
    linearise_at_solution : bool
        Each face's feature covariance linearised at the solved robot pose (True), or at the face's own IPPE
        pose (False).
    """

    refine_faces: bool = True
    linearise_at_solution: bool = True


def _ground_features(T_C_B1: np.ndarray, T_B2_C: np.ndarray, centre_B1: np.ndarray, normal_B1: np.ndarray):
    """(centre point (2,), base line unified vector (2,)) in B2 for one face under the pose T_C_B1."""
    T = T_B2_C @ T_C_B1
    c = T[:3, :3] @ centre_B1 + T[:3, 3]
    n = (T[:3, :3] @ normal_B1)[:2]
    n = n / max(float(np.hypot(*n)), 1e-12)
    rho = float(n @ c[:2])
    return c[:2].copy(), rho * n


def _face_features(T_C_B1, cov6, T_B2_C, centre, normal):
    """Features and their 2x2 covariances from the face's 6x6 pose covariance (numerical Jacobian)."""
    p0, l0 = _ground_features(T_C_B1, T_B2_C, centre, normal)
    J = central_difference(lambda T: np.concatenate(_ground_features(T, T_B2_C, centre, normal)), T_C_B1, _H,
                           add=apply_update, dim=6)
    C4 = J @ cov6 @ J.T
    return p0, l0, C4[:2, :2], C4[2:, 2:], (C4 + C4.T) / 2


def _planar_from_wls(t, phi, C):
    """(e12, alpha12, theta12) and covariance from the WLS transform (t, phi) and its covariance."""
    c, s = math.cos(phi), math.sin(phi)
    R = np.array([[c, s], [-s, c]])
    dR = np.array([[-s, c], [-c, -s]])
    p = -R @ t
    e = float(np.hypot(*p))
    z = np.array([e, math.atan2(p[1], p[0]), float(wrap_angle(-phi))])
    dp = np.column_stack([-R, -dR @ t])                     # d p / d (t, phi)
    J = np.vstack([p @ dp / max(e, 1e-12), np.array([-p[1], p[0]]) @ dp / max(e * e, 1e-24), [0, 0, -1.0]])
    P = J @ C @ J.T
    return z, (P + P.T) / 2


def _wls_covariance(F, t, phi, face_covs) -> np.ndarray:
    """The (t, phi) covariance of the WLS fit with each face's point and line correlated.

    The fit's gradient ``g = 2 sum w_n Jn^T r_n`` moves with the local features as ``dg/df'_n = 2 w_n Jn^T``;
    a face's point and base line come from one face pose, so their noise is one 4x4 block
    (``face_covs``, point then line), not two independent 2x2s (which the compiled eq. 37 assumes: with 3
    faces that put the NEES at 3.58 for 3 dof). ``H^-1 (sum_faces B C4 B^T) H^-1``, H the exact Hessian of J.
    """
    c, s = math.cos(phi), math.sin(phi)
    R, dR = np.array([[c, s], [-s, c]]), np.array([[-s, c], [-c, -s]])
    E = np.broadcast_to(np.eye(2), (len(F), 2, 2)).copy()
    n = F.f_global[F.is_line] / np.linalg.norm(F.f_global[F.is_line], axis=1, keepdims=True)
    E[F.is_line] = n[:, :, None] * n[:, None, :]
    w = F.weights
    d = F.f_global - np.einsum("nij,j->ni", E, t)
    r = F.f_local - d @ R.T
    Jn = np.concatenate([np.einsum("ij,njk->nik", R, E), -(d @ dR.T)[:, :, None]], axis=2)   # (N, 2, 3)
    H = 2 * np.einsum("n,nai,naj->ij", w, Jn, Jn)
    cross = np.einsum("n,nai,na->i", w, np.einsum("ij,njk->nik", dR, E), r)
    H[:2, 2] += 2 * cross
    H[2, :2] += 2 * cross
    H[2, 2] += 2 * float(np.einsum("n,na,na->", w, d @ R.T, r))
    B = 2 * w[:, None, None] * np.transpose(Jn, (0, 2, 1))                                    # (N, 3, 2)
    L = np.zeros((3, 3))
    for k, C4 in enumerate(face_covs):
        Bk = np.concatenate([B[2 * k], B[2 * k + 1]], axis=1)                                 # (3, 4)
        L += Bk @ C4 @ Bk.T
    try:
        Hi = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return np.full((3, 3), np.nan)
    C = Hi @ L @ Hi
    return (C + C.T) / 2


def _face_candidates(P, corners, xy, camera, A, S, refine: bool = True):
    """The face's planar (IPPE) pose candidates, each refined by Lowe's method weighted by the face's corner
    covariance ``S`` (8, 8): the estimate whose covariance ``(J^T S^-1 J)^-1`` the features then carry (an
    unweighted refinement under correlated corners has a larger one: WLS NEES 3.50 -> see docs/methods.md).
    ``refine=False``: IPPE's candidates unrefined. Returns (candidates, reasons): ``reasons`` one line per
    candidate kept unrefined because Lowe's refinement of it failed (the fall-back is counted by the caller)."""
    cands = planar_pose_candidates(P, corners, camera)
    if not refine:
        return cands, []
    out, failed = [], []
    for c in cands:
        try:
            r = lowe(P, xy, c.T_cam_obj, A=A, check=False, corner_cov=S[None])
        except GeometryError as e:
            out.append(c)
            failed.append(str(e))
            continue
        out.append(PoseCandidate(r.T_cam_obj, r.rms_px))
    return out, failed


def _solve_robot_wls(obs, camera: CameraModel, T_prev=None, sigma_px: float | None = None, correlated: bool = True,
                     options: WLSOptions = WLSOptions()):
    """:class:`~fidtrack.vision.pose.result.RobotPose` of one grouped robot by the WLS planar solver.

    ``sigma_px`` (px, per axis) and ``correlated`` choose each face's corner covariance as in
    :func:`fidtrack.vision.pose.robot.solve_robot`; ``options`` the solver's switches (:class:`WLSOptions`).
    """

    if not obs.faces:
        raise GeometryError(f"robot {obs.robot_id}: no consistent face to solve with")
    spec = obs.spec
    T_B2_C = camera.T_B_C
    A = camera.K[:2, :2]
    correlated = sigma_px is None and correlated
    obs, face_sig = weigh_faces(obs, sigma_px)
    # each face's corner covariance (8, 8): the model's correlated one, or independent corners of its sigma
    face_S = [face_covariance(f.corners, model_sigma=s) if correlated else np.eye(8) * s**2
              for f, s in zip(obs.faces, face_sig)]
    per_face, unrefined = [], []
    for f, sig in zip(obs.faces, face_S):
        P = spec.code_corners(f.face_index)
        xy = normalised(camera, f.corners)
        centre, normal = P.mean(0), spec.face_normal(f.face_index)
        opts = []
        cands, failed = _face_candidates(P, f.corners, xy, camera, A, sig, options.refine_faces)
        unrefined += [f"face {f.face_index}: {why}" for why in failed]
        for cand in cands:
            _, J = residuals_and_jacobian(cand.T_cam_obj, P, xy, A)
            opts.append((cand, _face_features(cand.T_cam_obj, covariance(J, sig), T_B2_C, centre, normal)))
        if not opts:
            raise GeometryError(f"robot {obs.robot_id}: face {f.face_index} has no planar pose")
        per_face.append(opts)
    ambiguous = False
    if len(per_face) == 1:
        seen = {f.face_index for f in obs.faces} | {f.face_index for f, _ in obs.flagged}
        best, _, ambiguous = choose_planar_candidate(
            [c for c, _ in per_face[0]], T_B2_C, T_prev, unseen=lambda T: unseen_faces(T, spec, camera, seen))
        per_face = [[o for o in per_face[0] if o[0] is best]]
    a = spec.apothem
    P_all = np.concatenate([spec.code_corners(f.face_index) for f in obs.faces])
    xy_all = normalised(camera, np.concatenate([f.corners for f in obs.faces]))
    best_res, best_cost = None, np.inf
    for combo in itertools.product(*per_face):
        fg, fl, covs, is_line, c4s = [], [], [], [], []
        for f, (_, (p, line, Cp, Cl, C4)) in zip(obs.faces, combo):
            c4s.append(C4)
            nu = spec.face_angle(f.face_index)
            g = a * np.array([math.cos(nu), math.sin(nu)])
            fg += [g, g]
            fl += [p, line]
            covs += [Cp, Cl]
            is_line += [False, True]
        covs = np.array(covs) + np.eye(2) * 1e-12
        F = Features(np.array(fg), np.array(fl), np.array(is_line), 1.0 / np.trace(covs, axis1=1, axis2=2),
                     cov_global=None, cov_local=covs)
        # a line's unified vector carries no sign: a turn by pi can fit as well; the faces' own headings
        # (theta12 = -phi) break that tie
        yaw = (T_B2_C @ combo[0][0].T_cam_obj)[:3, :3]
        try:
            res = wls_pose(F, phi_pred=-math.atan2(yaw[1, 0], yaw[0, 0]))
        except GeometryError:
            continue
        # the combinations are compared by the weighted reprojection error of their answer over every corner
        # (their WLS costs are not comparable: each combination weighs its features by its own covariances)
        zc, _ = _planar_from_wls(res.t, res.phi, np.zeros((3, 3)))
        r = residuals(inv_T(T_B2_C) @ planar_T(zc[0] * math.cos(zc[1]), zc[0] * math.sin(zc[1]), zc[2]),
                      P_all, xy_all, A)
        c = float(sum(rk @ np.linalg.solve(Sk, rk) for rk, Sk in zip(r.reshape(-1, 8), face_S))) \
            if r is not None else np.inf
        if c < best_cost:
            best_res, best_cost, best_F, best_c4 = res, c, F, c4s
    if best_res is None:
        raise GeometryError(f"robot {obs.robot_id}: the WLS planar solve failed for every candidate")
    if options.linearise_at_solution:
        # each face's feature covariance re-linearised at the solved robot pose (the face's own IPPE pose
        # can be far off in tilt, near-frontal faces above all)
        z0, _ = _planar_from_wls(best_res.t, best_res.phi, np.zeros((3, 3)))
        T_sol = inv_T(T_B2_C) @ planar_T(z0[0] * math.cos(z0[1]), z0[0] * math.sin(z0[1]), z0[2])
        best_c4 = []
        for f, sig in zip(obs.faces, face_S):
            P = spec.code_corners(f.face_index)
            _, J = residuals_and_jacobian(T_sol, P, normalised(camera, f.corners), A)
            best_c4.append(_face_features(T_sol, covariance(J, sig), T_B2_C, P.mean(0),
                                          spec.face_normal(f.face_index))[4])
    C_wls = _wls_covariance(best_F, best_res.t, best_res.phi, best_c4)
    z, Pz = _planar_from_wls(best_res.t, best_res.phi, C_wls)
    T_B2_B1 = planar_T(z[0] * math.cos(z[1]), z[0] * math.sin(z[1]), z[2])  # the leader's origin -R(phi) t
    T_C_B1 = inv_T(T_B2_C) @ T_B2_B1
    Pall = np.concatenate([spec.code_corners(f.face_index) for f in obs.faces])
    xy = normalised(camera, np.concatenate([f.corners for f in obs.faces]))
    r = residuals(T_C_B1, Pall, xy, A)
    rms = float(np.sqrt(r @ r / len(Pall))) if r is not None else float("nan")
    pose = PoseResult(T_cam_obj=T_C_B1, solver="wls", iterations=best_res.iterations, converged=True,
                      reason="closed form", rms_px=rms, ambiguous=ambiguous or best_res.ambiguous,
                      fallback="" if not unrefined else
                      f"wls: {len(unrefined)} face candidate(s) unrefined, Lowe failed ({'; '.join(unrefined)})")
    return RobotPose(obs.robot_id, [f.face_index for f in obs.faces], pose, T_B2_B1, z, Pz)
