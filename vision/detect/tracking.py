"""The tracking-region search: detection that looks for tracked robots where they are predicted.

:class:`TrackingDetector` is the detect and group stages of a frame for a run in which robots are tracked
from frame to frame (``fidtrack live``, the tracker's rendered source, the demo): one call,
:meth:`TrackingDetector.detect`, takes the frame, its time and the predicted poses of the robots the caller
can predict (from their filters' motion), and returns the detections, their grouping per robot and how the
frame was searched. Its stages are named and timed in one
:class:`~fidtrack.vision.detect.detector.StageTimes` of the frame, like the full-frame path
(:class:`~fidtrack.vision.detect.detector.Detector`, whose own searches of the boxes, of the whole frame or
at reduced resolution add their stages to the same record): ``roi`` (predictions and boxes), ``convert``,
``refine`` and ``verify`` (the verification at the prediction), ``decode``, ``reconcile``, ``group``. After
the pose stage, :meth:`TrackingDetector.update` keeps each robot found (its corners and solved pose) for the
next frame's prediction.

**Regions of interest** (:class:`RoiConfig`; on in ``fidtrack live``, the tracker's rendered source and the
demo, off with ``--no-roi``; ``eval`` and ``detect`` search every frame whole). A robot found in the previous
frame is *tracked*: its faces are predicted at the new
frame's time, from its filter's motion where the caller gives it (``predicted``: the relative state propagated
over dt with the follower's ``u`` and the filter's (v1, w1), applied to the last ``T_cam_robot``:
:meth:`fidtrack.vision.track.robots.RobotFilters.motion_prediction`); without a
filter, from its pose's constant velocity in the camera frame over its last two frames (rotation vector and
origin displacement scaled by the time ratio; one frame seen: the last pose); without a camera, from the
faces' image velocity. Every face turned towards the camera is projected, so a face coming into view is
predicted too. The *box* of a robot is the box around its last and predicted corners, grown by ``margin``
of its size (at least ``min_margin_px``), overlapping boxes merged.

*Verification at the prediction* (``RoiConfig.verify``, the default). Each predicted face is, by its
shortest side in pixels per code cell (``cells`` = bits + 2 across):

* under ``min_decode_px_per_cell`` (0.75): too small for any decoder; not looked for;
* under ``min_verify_px_per_cell`` (2): too small to read reliably; decoded in a box of its own (the
  face's box grown by ``face_margin`` of its larger side), which is not a failure of the prediction;
* otherwise its predicted corners are refined directly on the full image (the edge-line fit,
  :func:`fidtrack.vision.detect.refine.refine_quads`, every face of every robot in one call) and its id *verified*:
  the code cells read through the homography of the refined quad and compared with the code the marker
  carries, border included (:mod:`fidtrack.vision.detect.verify`: contrast between the expected white and black
  cells >= 30 grey levels and at most 1 of the 64 cells on the wrong side of their midpoint for tag36h11,
  whose other codes differ in >= 11 cells; fewer for families whose codes are closer, and a family whose
  codes differ in under 4 cells is not verified: its robots' boxes are decoded, reason "the family's codes
  are too close to verify"). A verified face is a :class:`FaceDetection` like the
  decoder's (``backend = "verify"``, ``quality`` the fraction of agreeing cells as a confidence in [0, 1],
  ``hamming`` the disagreeing cells, robot and face from the registry); no decoder runs for it.

*Policy, per tracked robot*: if every face it showed in the previous frame is verified (and every face newly
predicted into view large enough is verified too), the decoder is not run in its box, and its verified
faces are its observation as they are: grouping's single-face pose check is not run for them (each sits
where the robot's one predicted pose puts it, refined from there by less than a quarter of its shortest
side, and carries its code: a stronger agreement than the check's 25 degrees). Its box is decoded as
without verification (and from there the whole-frame fall-back below applies) when

* a face it showed in the previous frame is predicted turned away: ``a face seen in the last frame is
  predicted turned away``;
* a face large enough to be decoded is predicted within a pixel of the frame's edge: ``a face predicted at
  the frame's edge``;
* no face of it is predicted large enough to verify: ``no face predicted large enough to verify``;
* the refinement fails on a predicted face (too few edge points: nothing there): ``the refinement failed
  on a predicted face``;
* a face it showed fails verification: ``a face seen in the last frame failed verification``; a new face
  predicted into view large enough to verify fails: ``a new face failed verification``.

Each is counted (:attr:`TrackingDetector.counts` ``["box_decodes"]``) with its reason
(:attr:`TrackingDetector.box_decode_reasons`) and written on the frame (``info["box_decode"]``, robot id ->
reason; ``info["verified"]``: the robots verified); ``counts["verified_frames"]`` counts the
frames in which every tracked robot was verified, ``counts["face_decodes"]`` the faces decoded in
their own box. With ``verify=False`` every tracked robot's box is decoded at full resolution and the
corners refined on the full image, so a face found in a box has the corners the whole-frame search gives
it (``tests/test_tracking.py`` on 2 s of the rendered ``standard`` run: the same ids, corners within 0.03 px,
measured 0.012 px; verified faces: the same ids, corners within 0.3 px, measured at most 0.133 px, median
8e-4 px).

Every ``scan_every`` frames, and on the frame after a tracked robot was lost, the whole frame is also
decoded at ``1 / scan_scale`` resolution (refined at full resolution) for robots not tracked yet. With no
robot tracked (the first frame, an empty view) the whole frame is searched at full resolution.

*Fall-back*: the whole frame is searched at full resolution, the same frame, when the prediction fails:

* a tracked robot whose box was decoded has no face in it (it jumped, or the prediction was wrong):
  reason ``not found in its region of interest``;
* the boxes cover more than ``max_area`` of the frame, a prediction is not finite or falls outside the
  frame: reason as written.

Each fall-back is counted (:attr:`TrackingDetector.counts` ``["fallbacks"]``) with its reason
(:attr:`TrackingDetector.fallback_reasons`), and written on the frame (``info["fallback"]``). A tracked robot
not found even then is dropped from the tracking (lost).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fidtrack.vision.io.images import to_gray8
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.detect.backends import RawMarker, merge_boxes
from fidtrack.vision.detect.detector import Detections, Detector, StageTimes
from fidtrack.vision.detect.grouping import RobotObservation, group_faces
from fidtrack.vision.detect.refine import refine_quads_status
from fidtrack.vision.detect.verify import allowed_disagreements, verify_quads
from fidtrack.vision.errors import UsageError
from fidtrack.vision.geometry.so3 import exp_so3, log_so3


@dataclass(frozen=True)
class RoiConfig:
    """Tracking regions of interest (see the module text).

    Attributes
    ----------
    scan_every : int
        A reduced-resolution pass over the whole frame every this many frames, for robots not yet tracked.
    scan_scale : int
        That pass's downsampling factor (``INTER_AREA``).
    margin : float
        Each predicted box grows by this fraction of its larger side on every side ...
    min_margin_px : float
        ... and by at least this many pixels.
    max_area : float
        Boxes covering more than this fraction of the frame: the full frame is searched instead.
    verify : bool
        Verify each tracked face at its prediction (refine the predicted corners, read the code cells) and
        run the decoder only where that fails; False: every tracked robot's box is decoded.
    min_verify_px_per_cell : float
        A predicted face whose shortest side has fewer pixels per code cell than this is not verified but
        decoded (in its robot's box) ...
    min_decode_px_per_cell : float
        ... unless it has fewer than this, too few for any decoder: then it is not looked for.
    face_margin : float
        A face too small to verify is decoded in a box of its own, grown by this fraction of its larger side
        on every side (at least ``min_margin_px``).
    """

    scan_every: int = 15
    scan_scale: int = 2
    margin: float = 0.25
    min_margin_px: float = 12.0
    max_area: float = 0.5
    verify: bool = True
    min_verify_px_per_cell: float = 2.0
    min_decode_px_per_cell: float = 0.75
    face_margin: float = 0.5

    def __post_init__(self):
        if self.scan_every < 1 or self.scan_scale < 1 or not self.margin >= 0 or not self.min_margin_px >= 0 \
                or not self.face_margin >= 0 or not 0 < self.max_area <= 1 \
                or not 0 <= self.min_decode_px_per_cell <= self.min_verify_px_per_cell:
            raise UsageError(f"bad ROI settings {self}: scan_every and scan_scale >= 1, margins >= 0, "
                             "0 < max_area <= 1, 0 <= min_decode_px_per_cell <= min_verify_px_per_cell")


_FACES: dict = {}


def _faces_of(spec) -> tuple[np.ndarray, np.ndarray]:
    """(F, 4, 3) code corners and (F, 3) outward normals of every face of ``spec``, in the robot frame."""
    if spec not in _FACES:
        _FACES[spec] = (spec.all_code_corners(), np.stack([spec.face_normal(f) for f in range(spec.faces_per_robot)]))
    return _FACES[spec]


def _gray_inside(image: np.ndarray, boxes) -> np.ndarray | None:
    """The grey image converted only inside ``boxes`` (zero elsewhere), for a BGR uint8 frame; None for any
    other kind of image (converted whole). The ROI search and the refinement read only inside the boxes."""
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        return None
    gray = np.zeros(image.shape[:2], np.uint8)
    _convert_more(gray, image, boxes)
    return gray


def _convert_more(gray: np.ndarray, image: np.ndarray, boxes) -> None:
    """Convert ``image`` into ``gray`` (from :func:`_gray_inside`) inside more ``boxes`` too, in place."""
    import cv2

    for x0, y0, x1, y1 in boxes:
        gray[y0:y1, x0:x1] = cv2.cvtColor(image[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY)


@dataclass
class _Track:
    """What the ROI search keeps of one robot: its faces' corners (by marker id) and its solved pose
    ``T_cam_robot`` (None where not solved) in its last two frames."""

    t: float
    corners: dict
    t_prev: float | None = None
    corners_prev: dict | None = None
    T: np.ndarray | None = None
    T_prev: np.ndarray | None = None



#: the counters of :class:`TrackingDetector` (its ``counts``)
COUNT_KEYS = ("roi_frames", "full_frames", "scan_frames", "fallbacks", "verified_frames", "box_decodes", "face_decodes")


def zero_summary() -> dict:
    """:meth:`TrackingDetector.summary` of a run with no frame yet."""
    return {**dict.fromkeys(COUNT_KEYS, 0), "fallback_reasons": {}, "box_decode_reasons": {}}


class TrackingDetector:
    """The detect and group stages of a tracked run (see the module text).

    Parameters
    ----------
    detector : Detector
        Decodes the boxes, the scans and the fall-backs; its family decides the verification.
    registry : fidtrack.markers.registry.Registry
        The robots (structures) to look for.
    camera : CameraModel, optional
        Projects the predicted poses and checks the grouping; without one, predictions come from the faces'
        image velocity and faces are grouped by adjacency.
    cfg : RoiConfig, optional
    robots : set of int, optional
        Track only these robot ids (the others are still detected and grouped, every frame whole).

    Attributes
    ----------
    counts : dict
        Frames searched in ROIs (``roi_frames``), whole (``full_frames``), with a reduced-resolution scan
        (``scan_frames``); fall-backs to the whole frame (``fallbacks``); frames in which every tracked robot
        was verified (``verified_frames``); robots whose box was decoded (``box_decodes``); small faces
        decoded in their own box (``face_decodes``).
    fallback_reasons, box_decode_reasons : dict
        The fall-backs and the box decodes by reason.
    """

    def __init__(self, detector: Detector, registry, camera: CameraModel | None = None,
                 cfg: RoiConfig | None = None, robots=None):
        self.detector, self.registry, self.camera = detector, registry, camera
        self.roi = cfg or RoiConfig()
        self.robots = None if robots is None else set(robots)
        self._tracks: dict[int, _Track] = {}
        self._frames = 0
        self._scan_next = False
        self.counts = dict.fromkeys(COUNT_KEYS, 0)
        self.fallback_reasons: dict[str, int] = {}
        self.box_decode_reasons: dict[str, int] = {}

    @property
    def tracked(self) -> list[int]:
        """The robots tracked into the next frame, by id."""
        return sorted(self._tracks)

    def summary(self) -> dict:
        """:attr:`counts` with ``fallback_reasons`` and ``box_decode_reasons`` (:func:`zero_summary` before the
        first frame)."""
        return {**self.counts, "fallback_reasons": dict(self.fallback_reasons),
                "box_decode_reasons": dict(self.box_decode_reasons)}

    def _tracked(self, rid: int) -> bool:
        return self.robots is None or rid in self.robots

    def _project_faces(self, rid: int, T_C_B: np.ndarray) -> dict[int, np.ndarray]:
        """The (4, 2) pixel quads, by marker id, of robot ``rid``'s faces turned towards the camera at the
        pose ``T_C_B`` (camera <- robot)."""
        spec = self.registry.spec_of(rid)
        corners, normals = _faces_of(spec)
        P = corners @ T_C_B[:3, :3].T + T_C_B[:3, 3]  # (F, 4, 3) in the camera frame
        n = normals @ T_C_B[:3, :3].T
        seen = np.all(P[:, :, 2] > 0, axis=1) & (np.einsum("fk,fk->f", n, P.mean(1)) < 0)  # facing the camera
        if not seen.any():
            return {}
        quads = self.camera.project(P[seen].reshape(-1, 3)).reshape(-1, 4, 2)
        return {spec.marker_id(rid, int(k)): q for k, q in zip(np.flatnonzero(seen), quads)}

    def _predicted_corners(self, rid: int, tr: _Track, t: float, T_motion) -> dict[int, np.ndarray]:
        """Where robot ``rid``'s faces will be at ``t``: (4, 2) pixel quads by marker id (see the module text);
        ``T_motion``: the caller's prediction of its ``T_C_B`` at ``t`` (from its filter), or None."""
        if T_motion is not None and self.camera is not None:
            return self._project_faces(rid, T_motion)
        if tr.t_prev is None or not tr.t > tr.t_prev:  # one frame seen: where it was
            return self._project_faces(rid, tr.T) if self.camera is not None and tr.T is not None else dict(tr.corners)
        k = (t - tr.t) / (tr.t - tr.t_prev)
        if self.camera is not None and tr.T is not None and tr.T_prev is not None:
            # no filter: the pose's constant velocity in the camera frame over the last two frames (the
            # rotation's axis-angle and the origin's displacement scaled by k)
            T = np.eye(4)
            T[:3, :3] = exp_so3(k * log_so3(tr.T[:3, :3] @ tr.T_prev[:3, :3].T)) @ tr.T[:3, :3]
            T[:3, 3] = tr.T[:3, 3] + k * (tr.T[:3, 3] - tr.T_prev[:3, 3])
            return self._project_faces(rid, T)
        if tr.corners_prev:  # constant image velocity from the last two frames
            return {m: c + k * (c - tr.corners_prev[m]) for m, c in tr.corners.items() if m in tr.corners_prev}
        return {}

    def _roi_boxes(self, preds: dict, W: int, H: int) -> tuple[dict | None, str | None]:
        """The search box of every tracked robot (by robot id) around its last and predicted faces
        (``preds``: :meth:`_predicted_corners` by robot id), or (None, reason)."""
        boxes = {}
        cfg = self.roi
        for rid, tr in self._tracks.items():
            pts = np.concatenate([*tr.corners.values(), *preds[rid].values()])
            if not np.all(np.isfinite(pts)):
                return None, f"robot {rid}: its predicted corners are not finite"
            x0, y0, x1, y1 = self._box_around(pts, W, H)
            if x1 - x0 < 8 or y1 - y0 < 8:
                return None, f"robot {rid}: predicted outside the frame"
            boxes[rid] = (x0, y0, x1, y1)
        merged = merge_boxes(boxes.values())
        area = sum((b[2] - b[0]) * (b[3] - b[1]) for b in merged)
        if area > cfg.max_area * W * H:
            return None, f"the regions cover {area / (W * H):.0%} of the frame (limit {cfg.max_area:.0%})"
        return boxes, None

    def _fallback(self, why: str) -> None:
        self.counts["fallbacks"] += 1
        key = why.split(": ", 1)[-1] if why.startswith("robot ") else why
        self.fallback_reasons[key] = self.fallback_reasons.get(key, 0) + 1

    def _verify_tracked(self, gray: np.ndarray, preds: dict, W: int, H: int,
                        times: StageTimes) -> tuple[dict, dict, list]:
        """The ``refine`` and ``verify`` stages, verification at the prediction (see the module text):
        ``(verified, decode, small)``: ``verified`` the robots whose faces all passed, as {robot id:
        [FaceDetection]}; ``decode`` the others, {robot id: why its box must be decoded}; ``small`` the boxes
        (x0, y0, x1, y1) of the verified robots' faces too small to verify, to decode."""
        cfg, fam = self.roi, self.detector.family
        cells = fam.cells
        decode, tries, small = {}, [], []
        for rid, tr in self._tracks.items():
            p = preds[rid]
            if any(m not in p for m in tr.corners):
                decode[rid] = "a face seen in the last frame is predicted turned away"
                continue
            Q = np.stack(list(p.values())) if p else np.zeros((0, 4, 2))
            shortest = np.linalg.norm(Q - Q[:, [1, 2, 3, 0]], axis=2).min(1, initial=np.inf).tolist()
            inside = np.all((Q >= 1.0) & (Q <= (W - 2.0, H - 2.0)), axis=(1, 2)).tolist()
            for m, q, short, ins in zip(p, Q, shortest, inside):
                if not short >= cfg.min_decode_px_per_cell * cells:
                    continue  # too small for any decoder (or not finite): not looked for
                if not ins:
                    decode[rid] = "a face predicted at the frame's edge"
                    break
                if short < cfg.min_verify_px_per_cell * cells:
                    small.append((rid, q))  # decoded in a box of its own
                    continue
                tries.append((rid, m, q, m in tr.corners))
            else:
                if not any(x[0] == rid for x in tries):
                    decode[rid] = "no face predicted large enough to verify"
        tries = [x for x in tries if x[0] not in decode]  # a robot decoded anyway: its faces are not verified
        with times.stage("refine"):
            Q = np.stack([x[2] for x in tries]) if tries else np.zeros((0, 4, 2))
            refined, status, scatter = refine_quads_status(gray, Q, cells=cells)
        with times.stage("verify"):
            passed, disagree, _ = verify_quads(gray, refined, [x[1] for x in tries], fam.name)
            faces: dict[int, list] = {}
            for (rid, m, q, seen), c, ok, bad, st, e in zip(tries, refined, passed, disagree, status, scatter):
                if rid in decode:
                    continue
                if st != "refined":  # the input corners kept (failed, or ran away): the robot is decoded
                    decode[rid] = f"the refinement {'failed' if st == 'failed' else 'ran away'} on a predicted face"
                    continue
                if not ok:
                    decode[rid] = ("a face seen in the last frame failed verification" if seen
                                   else "a new face failed verification")
                    continue
                # quality: the fraction of the code's cells that agree, as a confidence in [0, 1]
                faces.setdefault(rid, []).append(self.detector.face(
                    RawMarker(m, c, 1.0 - int(bad) / cells ** 2, "confidence", int(bad), "verify", refine=st,
                              edge_rms_px=float(e))))
            verified = {rid: fs for rid, fs in faces.items() if rid not in decode}
            small_boxes = [self._box_around(q, W, H, cfg.face_margin) for rid, q in small if rid in verified]
        return verified, decode, small_boxes

    def _box_around(self, pts: np.ndarray, W: int, H: int, margin: float | None = None) -> tuple[int, int, int, int]:
        """The box around ``pts`` (N, 2) grown by ``margin`` (default: the config's) of its larger side (at
        least ``min_margin_px``), clipped to the frame."""
        lo, hi = pts.min(0), pts.max(0)
        m = max((self.roi.margin if margin is None else margin) * float((hi - lo).max()), self.roi.min_margin_px)
        return (max(0, int(lo[0] - m)), max(0, int(lo[1] - m)), min(W, int(hi[0] + m) + 2),
                min(H, int(hi[1] + m) + 2))

    def detect(self, image: np.ndarray, t: float,
               predicted: dict | None = None) -> tuple[Detections, list[RobotObservation], dict]:
        """Detect and group the faces of one frame taken at ``t`` (s), searching tracked robots where they are
        predicted (see the module text). ``predicted``: robot id -> its ``T_C_B`` (4, 4) at ``t`` from its
        filter's motion, for the robots the caller can predict so.

        Returns
        -------
        detections : Detections
            The faces, with the stages' timings (s): ``convert``, ``roi``, ``decode``, ``refine``, ``verify``,
            ``reconcile``, ``group``.
        groups : list of RobotObservation
            The faces per robot.
        info : dict
            How the frame was searched: ``{"mode": "roi" | "full", "scan": bool, "boxes": [...],
            "fallback": reason or None, "verified": [robot ids], "box_decode": {robot id: reason}}``.
        """
        H, W = image.shape[:2]
        self._frames += 1
        times = StageTimes("convert", "roi", "decode", "refine", "verify", "reconcile", "group")
        info = {"mode": "full", "scan": False, "boxes": [], "fallback": None, "verified": [], "box_decode": {}}
        with times.stage("roi"):
            predicted = predicted or {}
            preds = {rid: self._predicted_corners(rid, tr, t, predicted.get(rid)) for rid, tr in self._tracks.items()}
            robot_boxes, why = self._roi_boxes(preds, W, H) if self._tracks else (None, None)
            boxes = None if robot_boxes is None else merge_boxes(robot_boxes.values())
        scan = boxes is not None and (self._scan_next or (self._frames - 1) % self.roi.scan_every == 0)
        with times.stage("convert"):
            part = _gray_inside(image, boxes) if boxes is not None and not scan else None
            gray = part if part is not None else to_gray8(image)
        if why:
            self._fallback(why)
            info["fallback"] = why
        verified, dropped = {}, []
        if boxes is None:  # nothing tracked, or the prediction failed: the whole frame
            whole = self.detector.detect(gray, times=times)
            faces, dropped = whole.faces, whole.dropped
        else:
            info.update(mode="roi", boxes=[list(b) for b in boxes])
            faces, verified = self._search_regions(image, gray, part, preds, robot_boxes, scan, info, times)
            self._scan_next = False
        self.counts["roi_frames" if info["mode"] == "roi" else "full_frames"] += 1
        with times.stage("group"):
            groups = self._group_verified(faces, verified if info["mode"] == "roi" else {})
        return Detections(faces, W, H, times, dropped), groups, info

    def _count_box_decodes(self, decode: dict) -> None:
        for reason in decode.values():
            self.counts["box_decodes"] += 1
            self.box_decode_reasons[reason] = self.box_decode_reasons.get(reason, 0) + 1

    def _search_regions(self, image, gray, part, preds, robot_boxes, scan, info, times) -> tuple[list, dict]:
        """A frame with tracked robots (see the module text): verification at the prediction, the decoder in
        the boxes where it could not stand and for faces too small to verify, then the whole-frame fall-back
        when a robot was not found, or the reduced-resolution scan for robots not tracked yet. Returns the
        frame's faces and the verified robots' faces (robot id -> faces)."""
        cfg = self.roi
        H, W = gray.shape[:2]
        verified, decode, small = {}, {rid: None for rid in self._tracks}, []
        if cfg.verify and allowed_disagreements(self.detector.family.name) < 0:
            # the family's codes are too close to tell apart by a few cells (vision/detect/verify.py)
            decode = {rid: "the family's codes are too close to verify" for rid in self._tracks}
            self._count_box_decodes(decode)
        elif cfg.verify:
            verified, decode, small = self._verify_tracked(gray, preds, W, H, times)
            info.update(verified=sorted(verified), box_decode=dict(decode))
            self._count_box_decodes(decode)
            self.counts["verified_frames"] += not decode
            self.counts["face_decodes"] += len(small)
        mine = [f for fs in verified.values() for f in fs]
        if small and part is not None:  # a face's box may reach past its robot's
            with times.stage("convert"):
                _convert_more(gray, image, small)
        faces = mine
        if decode or small:  # the decoder in the boxes of the robots not verified, and of the small faces
            found = self.detector.detect(gray, regions=merge_boxes([robot_boxes[rid] for rid in decode] + small),
                                         times=times).faces
            have = {f.marker_id for f in mine}
            faces = [f for f in found if f.marker_id not in have] + mine
        faces.sort(key=lambda f: (f.marker_id, float(f.corners[0, 0])))
        missing = [rid for rid in decode if not any(f.robot_id == rid for f in faces)]
        if missing:  # the prediction failed: the whole frame, at full resolution, this frame
            why = f"robot {missing[0]}: not found in its region of interest"
            self._fallback(why)
            info.update(mode="full", fallback=why)
            if part is not None:
                with times.stage("convert"):
                    gray = to_gray8(image)
            faces = self.detector.detect(gray, times=times).faces
        elif scan:
            # the cheap pass for robots not tracked yet: the whole frame at reduced resolution
            info["scan"] = True
            self.counts["scan_frames"] += 1
            found = self.detector.detect(gray, scale=cfg.scan_scale, times=times).faces
            have = {f.marker_id for f in faces}
            faces = sorted(faces + [f for f in found if f.marker_id not in have],
                           key=lambda f: (f.marker_id, float(f.corners[0, 0])))
        return faces, verified

    def _group_verified(self, faces: list, verified: dict) -> list[RobotObservation]:
        """:func:`~fidtrack.vision.detect.grouping.group_faces`, except for a robot whose faces in the frame are all
        verified ones: its observation is its faces as they are (see the module text)."""
        pure = {}
        for rid in verified:
            mine = [f for f in faces if f.robot_id == rid]
            spec = self.registry.spec_of(rid)
            if all(f.backend == "verify" for f in mine) and len(mine) <= math.ceil(spec.sides / 2):
                pure[rid] = RobotObservation(rid, spec, sorted(mine, key=lambda f: f.face_index))
        groups = group_faces([f for f in faces if f.robot_id not in pure], self.registry, self.camera)
        return sorted(groups + list(pure.values()), key=lambda o: o.robot_id)

    def update(self, t: float, groups: list[RobotObservation], poses: dict) -> None:
        """After the frame at ``t``: keep each found robot's face corners (from ``groups``) and solved pose
        (``poses``: robot id -> ``T_cam_robot``, the robots solved) for the next frame's prediction; a tracked
        robot not found is dropped from the ROI search (lost), and the next frame gets the reduced-resolution
        scan."""
        found = {}
        for obs in groups:
            if obs.faces and self._tracked(obs.robot_id):
                found[obs.robot_id] = {f.marker_id: f.corners for f in obs.faces}
        for rid in list(self._tracks):
            if rid not in found:
                del self._tracks[rid]
                self._scan_next = True
        for rid, corners in found.items():
            old = self._tracks.get(rid)
            self._tracks[rid] = _Track(t, corners, old.t if old else None, old.corners if old else None,
                                       poses.get(rid), old.T if old else None)

