"""A per-face corner-noise model: the predicted per-axis corner error of a decoded face from what the image
shows of it, its size in pixels and its foreshortening (docs/methods.md, "Corner noise per face").

A face's code square seen at view angle ``v`` (between its normal and the ray) spans ``side`` pixels along its
unforeshortened axis and ``side cos v`` along the other; ``face_geometry`` reads both from the four corners
(the mean lengths of opposite edges; its cos v matches the truth's to a median 0.016 on rendered frames). The
corner error grows as the face shrinks and as it turns away, and saturates at grazing angles::

    g = (k / (side cos^p v))^2,   sigma^2 = s0^2 + g c^2 / (g + c^2)        (pixels, per axis)

``s0``, ``k``, ``c``, ``p`` are the maximum-likelihood fit (each face's 8 per-axis errors Gaussian with variance
sigma^2) on rendered envelope frames, noise 2, blur 0.5 (``bench/corner_noise_fit.py --count 432``, seed 1, 432
frames, 1203 decoded faces). With the first-moment edge fit (:mod:`fidtrack.vision.detect.refine`) the error is nearly
flat (0.033 px per axis) up to 55 deg and rises steeply past 65 deg, hence the free power ``p`` (4.6; with p
fixed at 3 the 55-65 deg bin was over-predicted 1.6x). Measured / predicted RMS by view-angle bin on those
faces: 1.03 (0-30 deg), 1.00 (30-45), 1.09 (45-55), 0.98 (55-65), 1.16 (65-75), 0.91 (75-90).

**The corners of one face are not independent.** On those frames, below 40 deg, the errors along the top edge
are 1.8x those across it (std), the two corners of a side edge move together along the top edge (correlation
0.84: the side edge, near vertical in the image, is off as a whole) and across it the two ends of a diagonal
move against each other (-0.74). Treated as independent, that error pattern is invisible to a face's own pose
covariance: the WLS solver's NEES is then 4.6-5.2 on corners drawn from the model (``tests/test_corner_noise.py``).
:func:`face_covariance` gives the
face's 8x8 corner covariance ``sigma^2 ((1 - l) T_b + l tr(T_b)/8 I)``: ``T_b`` the measured correlation
template of the face's view-angle bin (errors in the face's own edge frame, in units of its predicted sigma^2,
symmetrised left-right and top-bottom), ``l`` = :data:`TEMPLATE_IID` an independent share that keeps the
covariance well conditioned (``bench/corner_noise_fit.py`` fits both on the same frames as the sigma).
The pose solvers that weigh corners one by one (Lowe, the WLS solver's face poses) take these correlated
covariances unless told ``correlated=False`` (:func:`fidtrack.vision.pose.robot.solve_robot`), which gives them
independent corners of each face's sigma.
"""

from __future__ import annotations

import math

import numpy as np

from fidtrack.vision.detect.grouping import RobotObservation

#: fitted by bench/corner_noise_fit.py (seed 1, 432 envelope frames): s0 (px), k (px^2), c (px), the power p
S0_PX, K_PX2, CAP_PX, COS_POWER = 0.0322, 0.0812, 0.451, 4.64
#: a face whose predicted sigma exceeds this many times the least of its robot's faces is left out
DROP_RATIO = 10.0
#: per-axis corner error (px) of a face whose refinement failed or ran away (the decoder's corners): RMS on the
#: rendered envelope's faces decoded without refinement (``python bench/corner_quality_fit.py``)
UNREFINED_SIGMA_PX = 0.49
#: the per-face quality term: a refined face whose edge points scatter about its fitted sides by ``e`` px RMS
#: (:func:`fidtrack.vision.detect.refine.refine_quads_status`) gets
#: ``sigma^2 = sigma_model^2 + EDGE_GAIN^2 max(e^2 - EDGE_RMS0_PX^2, 0)``; EDGE_RMS0_PX is the 95th percentile of
#: ``e`` on the clean envelope (so a clean face keeps the model's sigma) and EDGE_GAIN the maximum-likelihood fit
#: on the envelope degraded by every effect of ``bench/degrade.py`` at every severity
#: (``python bench/corner_quality_fit.py``)
EDGE_RMS0_PX, EDGE_GAIN = 0.0365, 6.27

#: view-angle bin edges (deg, from the corners' cos v) of the correlation templates
TEMPLATE_BINS_DEG = (40.0, 65.0)
#: the independent share mixed into each template
TEMPLATE_IID = 0.1
#: per bin, the (8, 8) covariance of a face's corner errors TL TR BR BL, each (along, across) its top edge's
#: direction, in units of the face's predicted per-axis sigma^2 (bench/corner_noise_fit.py, seed 1, 432 frames)
TEMPLATES = np.array([  # faces per bin: 661, 371, 171
    [[1.571, 0.081, -0.060, 0.057, -0.032, -0.054, 1.322, -0.068],
     [0.081, 0.469, -0.057, -0.219, -0.054, 0.155, 0.068, -0.349],
     [-0.060, -0.057, 1.571, -0.081, 1.322, 0.068, -0.032, 0.054],
     [0.057, -0.219, -0.081, 0.469, -0.068, -0.349, 0.054, 0.155],
     [-0.032, -0.054, 1.322, -0.068, 1.571, 0.081, -0.060, 0.057],
     [-0.054, 0.155, 0.068, -0.349, 0.081, 0.469, -0.057, -0.219],
     [1.322, 0.068, -0.032, 0.054, -0.060, -0.057, 1.571, -0.081],
     [-0.068, -0.349, 0.054, 0.155, 0.057, -0.219, -0.081, 0.469]],
    [[1.709, 0.050, -0.227, 0.030, -0.157, -0.032, 1.200, -0.046],
     [0.050, 0.250, -0.030, -0.104, -0.032, 0.015, 0.046, -0.080],
     [-0.227, -0.030, 1.709, -0.050, 1.200, 0.046, -0.157, 0.032],
     [0.030, -0.104, -0.050, 0.250, -0.046, -0.080, 0.032, 0.015],
     [-0.157, -0.032, 1.200, -0.046, 1.709, 0.050, -0.227, 0.030],
     [-0.032, 0.015, 0.046, -0.080, 0.050, 0.250, -0.030, -0.104],
     [1.200, 0.046, -0.157, 0.032, -0.227, -0.030, 1.709, -0.050],
     [-0.046, -0.080, 0.032, 0.015, 0.030, -0.104, -0.050, 0.250]],
    [[1.459, 0.491, -0.104, -0.048, 0.060, -0.045, -0.663, 0.181],
     [0.491, 0.451, 0.048, -0.139, -0.045, -0.003, -0.181, 0.007],
     [-0.104, 0.048, 1.459, -0.491, -0.663, -0.181, 0.060, 0.045],
     [-0.048, -0.139, -0.491, 0.451, 0.181, 0.007, 0.045, -0.003],
     [0.060, -0.045, -0.663, 0.181, 1.459, 0.491, -0.104, -0.048],
     [-0.045, -0.003, -0.181, 0.007, 0.491, 0.451, 0.048, -0.139],
     [-0.663, -0.181, 0.060, 0.045, -0.104, 0.048, 1.459, -0.491],
     [0.181, 0.007, 0.045, -0.003, -0.048, -0.139, -0.491, 0.451]],
])


def face_geometry(corners) -> tuple:
    """(side px, cos of the view angle) of one face from its (4, 2) corners TL TR BR BL; arrays for (N, 4, 2).

    One face is computed in scalars (the per-frame pose path asks for it several times per face: the numpy
    version's fancy indexing cost ~10x more), with the same operations in the same order as the arrays' (equal to them within 1 ulp)."""
    c = np.asarray(corners, float)
    if c.shape == (4, 2):
        (x0, y0), (x1, y1), (x2, y2), (x3, y3) = c.tolist()
        e0, e1 = math.sqrt((x1 - x0) ** 2 + (y1 - y0) ** 2), math.sqrt((x2 - x1) ** 2 + (y2 - y1) ** 2)
        e2, e3 = math.sqrt((x3 - x2) ** 2 + (y3 - y2) ** 2), math.sqrt((x0 - x3) ** 2 + (y0 - y3) ** 2)
        a, b = (e0 + e2) / 2, (e1 + e3) / 2
        long, short = max(a, b), min(a, b)
        return np.float64(long), np.float64(min(max(short / max(long, 1e-9), 1e-3), 1.0))
    d = c[..., [1, 2, 3, 0], :] - c
    e = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)                       # edges TL-TR, TR-BR, BR-BL, BL-TL
    a, b = (e[..., 0] + e[..., 2]) / 2, (e[..., 1] + e[..., 3]) / 2
    long, short = np.maximum(a, b), np.minimum(a, b)
    return long, np.clip(short / np.maximum(long, 1e-9), 1e-3, 1.0)


def predicted_sigma(side_px, cos_v, s0: float = S0_PX, k: float = K_PX2, cap: float = CAP_PX,
                    p: float = COS_POWER):
    """Predicted per-axis corner error (px) of a face ``side_px`` wide seen at ``acos(cos_v)``."""
    side_px, cos_v = np.asarray(side_px, float), np.asarray(cos_v, float)
    g = (k / (side_px * cos_v**p)) ** 2
    return np.sqrt(s0**2 + g * cap**2 / (g + cap**2))


def face_sigma(corners, refine: str = "refined", edge_rms_px: float = float("nan")) -> float:
    """Predicted per-axis corner error (px) of one decoded face with (4, 2) ``corners``.

    ``refine``, ``edge_rms_px``: what the detector says of the face (``FaceDetection.refine``,
    ``.edge_rms_px``). ``"failed"`` or ``"ran away"``: the decoder's corners, :data:`UNREFINED_SIGMA_PX`; refined:
    the geometric model (module text) with the edge-scatter term (:data:`EDGE_GAIN`) added in quadrature."""
    if refine in ("failed", "ran away"):
        return UNREFINED_SIGMA_PX
    side, cos_v = face_geometry(corners)
    s = float(predicted_sigma(side, cos_v))
    e = float(edge_rms_px)
    if np.isfinite(e) and e > EDGE_RMS0_PX:
        s = float(np.sqrt(s * s + EDGE_GAIN**2 * (e * e - EDGE_RMS0_PX**2)))
    return s


def detection_sigma(face) -> float:
    """:func:`face_sigma` of a decoded face (anything with ``corners``; ``refine``, ``edge_rms_px`` and ``cut``
    read when present: a face built by hand is taken as refined). A face cut by the image border
    (``cut``) has a side whose edge is not all seen: :data:`UNREFINED_SIGMA_PX` (its corners away from the cut
    are within 0.55 px of the truth and more, tests/test_detect_robust.py)."""
    if getattr(face, "cut", False):
        return UNREFINED_SIGMA_PX
    return face_sigma(face.corners, getattr(face, "refine", "refined"), getattr(face, "edge_rms_px", float("nan")))


def _edge_frame(corners) -> np.ndarray:
    """(2, 2) rotation whose columns are the face's top-edge direction (TL to TR) and its normal (image y down)."""
    c = np.asarray(corners, float)
    u = c[1] - c[0]
    u = u / max(float(np.hypot(*u)), 1e-12)
    return np.array([[u[0], -u[1]], [u[1], u[0]]])


def local_errors(corners, errors) -> np.ndarray:
    """(8,) corner errors (4, 2 px, image axes) in the face's edge frame (:func:`_edge_frame`), TL TR BR BL."""
    return (np.asarray(errors, float) @ _edge_frame(corners)).reshape(-1)


def template_bin(cos_v) -> int:
    """Index of the correlation template for a face seen at ``acos(cos_v)``."""
    ang = np.degrees(np.arccos(np.clip(float(cos_v), -1.0, 1.0)))
    return int(np.searchsorted(TEMPLATE_BINS_DEG, ang, side="right"))


def symmetrised(C: np.ndarray) -> np.ndarray:
    """An (8, 8) corner-error covariance averaged with its left-right and top-bottom mirror images."""
    # left-right: TL<->TR, BL<->BR, the along-edge axis flips; top-bottom: TL<->BL, TR<->BR, the across axis flips
    out = np.zeros((8, 8))
    for perm, sign in (((0, 1, 2, 3), (1, 1)), ((1, 0, 3, 2), (-1, 1)), ((3, 2, 1, 0), (1, -1)),
                       ((2, 3, 0, 1), (-1, -1))):
        M = np.zeros((8, 8))
        for i, j in enumerate(perm):
            M[2 * i:2 * i + 2, 2 * j:2 * j + 2] = np.diag(sign)
        out += M @ C @ M.T
    return out / 4


def face_covariance(corners, sigma: float | None = None, model_sigma: float | None = None) -> np.ndarray:
    """(8, 8) covariance (px^2) of one face's corners (4, 2) TL TR BR BL, flattened (x0, y0, x1, ...).

    ``sigma`` (px, per axis) given: independent corners, ``sigma^2 I`` (what a Monte Carlo with independent
    noise needs). None: the model, ``sigma_model^2 ((1 - l) T_b + l tr(T_b)/8 I)`` rotated from the face's
    edge frame into the image axes (module text); ``model_sigma`` (px) replaces ``sigma_model`` (the face's
    :func:`detection_sigma`, which knows its refinement and edge quality).
    """
    if sigma is not None:
        return np.eye(8) * float(sigma) ** 2
    side, cos_v = face_geometry(corners)
    T = TEMPLATES[template_bin(cos_v)]
    C = (1 - TEMPLATE_IID) * T + TEMPLATE_IID * np.trace(T) / 8 * np.eye(8)
    E = _edge_frame(corners)
    C = np.einsum("ab,ibjd,cd->iajc", E, C.reshape(4, 2, 4, 2), E).reshape(8, 8)   # each corner's 2x2 rotated
    s = float(predicted_sigma(side, cos_v)) if model_sigma is None else float(model_sigma)
    return s ** 2 * C


def fit(side_px, cos_v, mean_sq_err) -> tuple:
    """(s0, k, c, p) by maximum likelihood on the faces' mean squared per-axis errors (8 errors a face)."""
    from scipy.optimize import minimize

    side_px, cos_v, msq = (np.asarray(a, float) for a in (side_px, cos_v, mean_sq_err))

    def nll(th):
        s2 = predicted_sigma(side_px, cos_v, *np.exp(th)) ** 2
        return float(np.sum(msq / s2 + np.log(s2)))

    r = minimize(nll, np.log([0.03, 0.5, 0.6, 3.0]), method="Nelder-Mead",
                 options={"maxiter": 20000, "xatol": 1e-6, "fatol": 1e-6})
    return tuple(float(v) for v in np.exp(r.x))


def weigh_faces(obs, sigma_px: float | None = None):
    """(observation, per-face sigma list): each face's predicted corner sigma (px, per axis) from
    this model (:func:`detection_sigma`: the face's refinement and edge quality included) when ``sigma_px`` is None, else ``sigma_px`` for every face. A face
    whose predicted sigma exceeds :data:`DROP_RATIO` times the least of the
    robot's faces is moved to ``flagged`` (its error would dwarf the others')."""
    if sigma_px is not None:
        return obs, [float(sigma_px)] * len(obs.faces)
    sig = [detection_sigma(f) for f in obs.faces]
    if len(sig) < 2:
        return obs, sig
    lo = min(sig)
    keep = [(f, s) for f, s in zip(obs.faces, sig) if s <= DROP_RATIO * lo]
    if len(keep) == len(sig):
        return obs, sig
    drop = [(f, f"predicted corner sigma {s:.3f} px > {DROP_RATIO:g} x {lo:.3f} px of the sharpest face")
            for f, s in zip(obs.faces, sig) if s > DROP_RATIO * lo]
    return RobotObservation(obs.robot_id, obs.spec, [f for f, _ in keep], list(obs.flagged) + drop), [s for _, s in keep]
