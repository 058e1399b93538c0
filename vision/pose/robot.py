"""A robot's pose from all its visible faces, and its planar measurement (:func:`solve_robot`).

All faces kept by the grouping (flagged ones left out) are solved at once: the model points are the code
corners of those faces in the robot frame B1, so two or more non-coplanar faces leave no planar
ambiguity. With one face, both IPPE candidates are kept and one is chosen by
:func:`fidtrack.vision.pose.ambiguity.choose_planar_candidate`; the chosen candidate starts the solver (PRA warm,
Lowe) and the other is kept in ``pose.candidates``.
"""

from __future__ import annotations

import numpy as np

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.pose.corner_noise import face_covariance, weigh_faces
from fidtrack.vision.detect.grouping import RobotObservation
from fidtrack.vision.detect.ippe import planar_pose_candidates
from fidtrack.vision.errors import GeometryError
from fidtrack.vision.estimation2d.covariance_intersection import covariance_intersection
from fidtrack.vision.pose.ambiguity import choose_planar_candidate, start_from_faces, unseen_faces
from fidtrack.vision.pose.measurement import planar_measurement
from fidtrack.vision.pose.reprojection import residuals
from fidtrack.vision.pose.result import RobotPose
from fidtrack.vision.pose.solvers import DEFAULT_SOLVER, SOLVERS, _solve_normalised, normalised
from fidtrack.vision.pose.structure_wls import WLSOptions, _solve_robot_wls

#: every solver a robot can be solved with: the pose solvers and the WLS planar solver
STRUCTURE_SOLVERS = SOLVERS + ("wls", "ci")


#: with three faces or more, a face whose corners disagree with the robot's joint pose beyond this chi-square
#: (whitened residual, 8 dof) is flagged and the robot re-solved without it: a corner refinement that failed.
#: On 288 rendered envelope frames (``fidtrack eval``, seeds 0 and 2) the good faces reach at most 105 (the
#: model's tails: the 0.999 quantile, 26, flagged 6 good faces) and the three failed ones (1.4-4.3 px off) 175,
#: 218 and 11244
FACE_GATE_CHI2 = 150.0


def gate_faces(obs: RobotObservation, camera: CameraModel, sigma_px: float | None = None,
               correlated: bool = True) -> RobotObservation:
    """``obs`` with the one face (if any) whose corners disagree with the others moved to ``flagged``
    (:func:`_gate`; ``sigma_px`` and ``correlated`` as in :func:`solve_robot`)."""
    return _gate(obs, camera, sigma_px, correlated=correlated)[0]


def _gate(obs: RobotObservation, camera: CameraModel, sigma_px=None, T_prev=None, correlated: bool = True, **kw):
    """(observation, Lowe's RobotPose of it or None): the face (if any) whose corners disagree with the others
    moved to ``flagged``; the pose is returned when no face was flagged (it is then the robot's Lowe solve).

    Lowe's joint pose of all faces, then each face's chi-square ``r_k^T S_k^-1 r_k`` (its 8 pixel residuals,
    S_k its corner covariance: the model's, correlated or not, or ``sigma_px^2 I``); the worst face beyond the
    :data:`FACE_GATE_CHI2` is flagged with its value. Needs three faces (with two, a
    gross face cannot be told from the other).
    """
    if len(obs.faces) < 3:
        return obs, None
    obs_w, face_sig = weigh_faces(obs, sigma_px)
    if len(obs_w.faces) < 3:
        return obs, None
    corr = sigma_px is None and correlated
    S = [face_covariance(f.corners, model_sigma=s) if corr else np.eye(8) * s**2
         for f, s in zip(obs_w.faces, face_sig)]
    if corr:
        kw = {**kw, "corner_cov": np.array(S)}
    rp = _solve_robot(obs_w, camera, "lowe", T_prev=T_prev, sigma_px=sigma_px, correlated=correlated, **kw)
    spec, A = obs.spec, camera.K[:2, :2]
    r = residuals(rp.pose.T_cam_obj, np.concatenate([spec.code_corners(f.face_index) for f in obs_w.faces]),
                  normalised(camera, np.concatenate([f.corners for f in obs_w.faces])), A)
    if r is None:
        return obs, None
    q = [float(rk @ np.linalg.solve(Sk, rk)) for rk, Sk in zip(r.reshape(-1, 8), S)]
    k, lim = int(np.argmax(q)), FACE_GATE_CHI2
    if q[k] <= lim:
        return obs_w, rp
    bad = obs_w.faces[k]
    why = f"corners disagree with the other faces' pose (chi-square {q[k]:.0f} > {lim:g}, 8 dof)"
    return RobotObservation(obs.robot_id, spec, [f for f in obs_w.faces if f is not bad],
                            list(obs_w.flagged) + [(bad, why)]), None


def solve_robot(obs: RobotObservation, camera: CameraModel, solver: str = DEFAULT_SOLVER,
                T_prev: np.ndarray | None = None, sigma_px: float | None = None, *, correlated: bool = True,
                wls_options: WLSOptions = WLSOptions(), **kw) -> RobotPose:
    """Pose and planar measurement of one grouped robot (raises GeometryError with no usable face).

    With three faces or more, ``lowe``, ``wls`` and ``ci`` first leave out a face whose corners disagree with
    the others (:func:`gate_faces`, flagged with its reason).

    Parameters
    ----------
    obs : RobotObservation
        The robot's faces from the grouping (flagged ones are not solved with).
    camera : CameraModel
        Intrinsics, distortion and the mount ``T_B_C``.
    solver : str
        Any of :data:`STRUCTURE_SOLVERS`: a pose solver of :mod:`fidtrack.vision.pose.solvers`, ``"wls"``
        (:mod:`fidtrack.vision.pose.structure_wls`: the planar pose from the faces' ground features in closed
        form), or ``"ci"``: Lowe's and the WLS planar results fused by covariance intersection
        (:mod:`fidtrack.vision.estimation2d.covariance_intersection`; the two come from the same corners, so
        their correlation is unknown); its pose is Lowe's.
    T_prev : (4, 4) array or None
        The ``T_cam_robot`` expected in this frame (the previous frame's, or its prediction): Lowe's start, and
        the prediction that resolves a single face's planar ambiguity.
    sigma_px : float or None
        Corner noise (px, per axis) of every face, independent corners; None: each face's own from the
        corner-noise model (:mod:`fidtrack.vision.pose.corner_noise`).
    correlated : bool
        With the model (``sigma_px`` None): the solvers that weigh corners one by one (Lowe, the gate, the WLS
        solver's face poses) take each face's correlated 8x8 corner covariance (True), or independent corners
        of its sigma (False).
    wls_options : WLSOptions
        The ``"wls"`` solver's switches (also the WLS half of ``"ci"``).
    **kw
        Passed to the pose solver (e.g. ``max_iter``, ``corner_cov``).

    Returns
    -------
    RobotPose
        ``T_cam_robot`` (4, 4), ``T_B2_B1`` (4, 4), the planar measurement (e12 m, alpha12 rad, theta12 rad)
        with its (3, 3) covariance, the faces used and those left out with their reasons.
    """
    before = {id(f) for f, _ in obs.flagged}
    lw = None
    if solver in ("lowe", "wls", "ci") and FACE_GATE_CHI2 is not None:
        obs, lw = _gate(obs, camera, sigma_px, T_prev, correlated=correlated, **kw)
    rp = lw if lw is not None and solver == "lowe" else _solve_robot(obs, camera, solver, T_prev, sigma_px,
                                                                   correlated=correlated,
                                                                   wls_options=wls_options, **kw)
    rp.left_out = [{"face_index": f.face_index, "marker_id": f.marker_id, "reason": why}
                   for f, why in weigh_faces(obs, sigma_px)[0].flagged if id(f) not in before]
    return rp


def _solve_robot(obs: RobotObservation, camera: CameraModel, solver: str = DEFAULT_SOLVER,
                 T_prev: np.ndarray | None = None, sigma_px: float | None = None, correlated: bool = True,
                 wls_options: WLSOptions = WLSOptions(), **kw) -> RobotPose:
    """:func:`solve_robot` without the gate: the faces of ``obs`` as they are."""
    if solver == "ci":
        lw = _solve_robot(obs, camera, "lowe", T_prev=T_prev, sigma_px=sigma_px, correlated=correlated, **kw)
        lw.pose.solver = "ci"
        try:
            wl = _solve_robot(obs, camera, "wls", T_prev=T_prev, sigma_px=sigma_px, correlated=correlated,
                              wls_options=wls_options)
        except GeometryError as e:
            lw.pose.fallback = f"lowe: the WLS solve failed ({e})"
            return lw
        bad = [n for n, r in (("lowe", lw), ("wls", wl)) if not np.all(np.isfinite(r.planar_cov))]
        if bad:
            lw.pose.fallback = f"lowe: {' and '.join(bad)} planar covariance not finite"
            return lw
        z, Pz = covariance_intersection([lw.planar, wl.planar], [lw.planar_cov + np.eye(3) * 1e-15,
                                                                 wl.planar_cov + np.eye(3) * 1e-15], angles=(1, 2))
        lw.planar, lw.planar_cov = z, Pz
        return lw
    if solver == "wls":
        return _solve_robot_wls(obs, camera, T_prev=T_prev, sigma_px=sigma_px, correlated=correlated,
                               options=wls_options)
    if not obs.faces:
        raise GeometryError(f"robot {obs.robot_id}: no consistent face to solve with")
    model = sigma_px is None
    obs, face_sig = weigh_faces(obs, sigma_px)
    sig_pts = np.repeat(face_sig, 4)
    # Lowe weighs each corner by its own sigma, and with the corner-noise model each face's corners by their
    # correlated 8x8 covariance (vision/pose/corner_noise.py); the other solvers take one sigma (the RMS)
    if solver == "lowe" and model and correlated and "corner_cov" not in kw:
        kw["corner_cov"] = np.array([face_covariance(f.corners, model_sigma=s) for f, s in zip(obs.faces, face_sig)])
    sigma_px = sig_pts if solver == "lowe" else float(np.sqrt(np.mean(sig_pts**2)))
    spec = obs.spec
    P = np.concatenate([spec.code_corners(f.face_index) for f in obs.faces])
    uv = np.concatenate([f.corners for f in obs.faces])
    xy = normalised(camera, uv)
    A = camera.K[:2, :2]
    T_B2_C = camera.T_B_C
    T_init, ambiguous, other = T_prev, False, None
    if len(obs.faces) == 1 and solver in ("pra", "lowe"):
        cands = planar_pose_candidates(P, uv, camera)
        seen = {f.face_index for f in obs.faces} | {f.face_index for f, _ in obs.flagged}
        best, other, ambiguous = choose_planar_candidate(
            cands, T_B2_C, T_prev, unseen=lambda T: unseen_faces(T, spec, camera, seen))
        T_init = best.T_cam_obj
    elif T_init is None and solver == "lowe":
        T_init = start_from_faces(obs, camera, T_B2_C)
    if solver in ("pra", "lowe"):
        pose = _solve_normalised(P, xy, A, solver, T_init=T_init if solver == "lowe" or len(obs.faces) == 1
                                else T_prev, sigma_px=sigma_px, **kw)
    elif len(obs.faces) == 1:
        # an OpenCV baseline on one face makes its own choice among its own solutions (lowest reprojection
        # RMS, OpenCV's order), with its own RMS and covariance; ITERATIVE gets no start from fidtrack's
        # choice. Only pra and lowe (and wls, ci) use fidtrack's candidate choice.
        pose = _solve_normalised(P, xy, A, solver, T_init=None, sigma_px=sigma_px)
        ambiguous = bool(pose.candidates) and pose.candidates[0][1] <= 3 * max(pose.rms_px, 1e-3)
    else:
        pose = _solve_normalised(P, xy, A, solver, T_init=T_init, sigma_px=sigma_px)
    if len(obs.faces) == 1:
        pose.ambiguous = ambiguous
        if other is not None and solver in ("pra", "lowe"):
            pose.candidates = [(other.T_cam_obj, other.rms_px)]
    z, Pz = planar_measurement(pose.T_cam_obj, T_B2_C, pose.covariance)
    return RobotPose(obs.robot_id, [f.face_index for f in obs.faces], pose, T_B2_C @ pose.T_cam_obj, z, Pz)
