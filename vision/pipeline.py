"""One per-frame pipeline: image -> detect -> group -> pose -> planar measurement -> filter, per robot.

Every command that turns frames into poses runs this: ``fidtrack live``, the tracker's rendered
measurements, ``eval``, the demo and ``detect --structure --calib``. Follow one frame::

    Pipeline.process(image, t, u)
      detect, group   fidtrack.vision.detect.detector.Detector.detect, then grouping.group_faces
                      (the whole frame), or fidtrack.vision.detect.tracking.TrackingDetector.detect
                      (tracked robots where they are predicted; roi=True)
      pose            fidtrack.vision.pose.robot.solve_robot     T_cam_robot, covariance, planar z and R
      filter          fidtrack.vision.track.robots.RobotFilters.step   per robot, when a filter is named
      -> fidtrack.vision.results.FrameResult                     what the frame gives; to_record() writes it

State kept between frames: per robot the previous pose (it breaks single-face ambiguities and starts Lowe;
``warm_start=False`` for independent frames), the filters (:class:`~fidtrack.vision.track.robots.RobotFilters`:
resets, losses and their counts) and, in ROI mode, the tracked robots
(:class:`~fidtrack.vision.detect.tracking.TrackingDetector`). Nothing is dropped in silence: a failed solve is
a :class:`~fidtrack.vision.results.RobotResult` with ``error`` set; a gated measurement is ``update ==
Update.GATED``; a filter reset is an event of its robot's result with its reason; every frame's result carries
the run's counters.
"""

from __future__ import annotations

import time

import numpy as np

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.detect.detector import Detections, Detector
from fidtrack.vision.detect.grouping import RobotObservation, group_faces
from fidtrack.vision.detect.tracking import RoiConfig, TrackingDetector
from fidtrack.vision.errors import FidtrackError, UsageError
from fidtrack.vision.pose.robot import STRUCTURE_SOLVERS
from fidtrack.vision.detect.detector import COUNT_KEYS as DETECT_COUNT_KEYS
from fidtrack.vision.results import FrameResult, FrameSizeError, RobotResult, zero_counts
from fidtrack.vision.track.filters import FilterConfig
from fidtrack.vision.track.robots import RobotFilters


class Pipeline:
    """The per-frame pipeline for one camera and one set of registered robots.

    Parameters
    ----------
    registry : fidtrack.markers.registry.Registry
        The robots (structures) to look for.
    camera : CameraModel, optional
        Without one, faces are grouped by adjacency and no pose is solved.
    solver : str
        Any of :data:`fidtrack.vision.pose.robot.STRUCTURE_SOLVERS`.
    sigma_px : float, optional
        Corner noise (px per axis) behind the pose covariance; None: the corner-noise model's.
    robots : set of int, optional
        Solve only these robot ids (the others are still detected and grouped).
    filter_name : str, optional
        ``"dukf"``, ``"ukf"`` or ``"ekf"``: one filter per robot, started from its first finite measurement.
    filter_cfg : FilterConfig, optional
    warm_start : bool
        Carry each robot's previous pose to the next frame (False for independent frames).
    detector : Detector, optional
        Default: the registry's family on the default backend.
    max_gap_s : float
        A robot's filter restarts when more time than this passed since its last frame (s).
    reset_after_rejections : int
        A robot's filter restarts after this many measurements in a row not accepted outright.
    roi : RoiConfig or bool, optional
        Search tracked robots in regions of interest (``True``: the default :class:`RoiConfig`); None or
        False: every frame is searched whole, at full resolution.
    rescale_camera : bool
        A frame of another size than the camera's is taken as the same camera at another resolution (K
        rescaled; the frame's result says ``rescaled``), or refused with :class:`FrameSizeError` when the
        aspect ratio differs. False: frames are not checked.
    shutter : fidtrack.vision.pose.shutter.RollingShutter, optional
        A rolling-shutter camera: ``t`` of :meth:`process` is the frame's middle row's read-out time, and each
        robot with a filter is solved shutter-aware (each corner at its row's time, the filter's predicted
        motion over the frame; counted in ``counts()["shutter"]``, with why a frame-time pose was kept).
    """

    def __init__(self, registry, camera: CameraModel | None = None, solver: str = "lowe",
                 sigma_px: float | None = None, robots=None, filter_name: str | None = None,
                 filter_cfg: FilterConfig | None = None, warm_start: bool = True, detector: Detector | None = None,
                 max_gap_s: float = 1.0, reset_after_rejections: int = 9, roi: RoiConfig | bool | None = None,
                 rescale_camera: bool = False, shutter=None):
        if solver not in STRUCTURE_SOLVERS:
            raise UsageError(f"unknown solver {solver!r}; use one of {', '.join(STRUCTURE_SOLVERS)}")
        self.registry, self.camera, self.solver, self.sigma_px = registry, camera, solver, sigma_px
        self.robots = None if robots is None else set(robots)
        self.warm_start, self.rescale_camera, self._camera0 = warm_start, rescale_camera, camera
        self.detector = detector or Detector(registry=registry)
        self.filters = None if filter_name is None else RobotFilters(filter_name, filter_cfg, max_gap_s,
                                                                     reset_after_rejections)
        roi = RoiConfig() if roi is True else (roi or None)
        self.tracking = None if roi is None else TrackingDetector(self.detector, registry, camera, roi, robots)
        self.T_prev: dict[int, np.ndarray] = {}
        self.failed_solves = 0
        self.pose_fallbacks = 0
        self.face_counts = dict.fromkeys(DETECT_COUNT_KEYS, 0)  # the detector's face counters, over the run
        self.shutter = shutter
        self.shutter_counts: dict[str, int] = {}

    def detect(self, image: np.ndarray) -> tuple[Detections, list[RobotObservation]]:
        """Decoded faces and their grouping per registered robot (a robot whose faces were all flagged has
        ``faces == []``). The whole frame, at full resolution."""
        det = self.detector.detect(image)
        t0 = time.perf_counter()
        groups = group_faces(det.faces, self.registry, self.camera)
        det.timings["group"] = time.perf_counter() - t0
        return det, groups

    def _fit_camera(self, image: np.ndarray) -> bool:
        """With ``rescale_camera``: the camera rescaled to the frame's size when it differs; True when it was
        rescaled for this frame."""
        h, w = image.shape[:2]
        if not self.rescale_camera or self.camera is None or (w, h) == (self.camera.width, self.camera.height):
            return False
        cam0 = self._camera0
        try:
            self.camera = cam0.resized(w, h)
        except FidtrackError:
            raise FrameSizeError(f"the frame is {w}x{h} but the calibration is for {cam0.width}x{cam0.height}") \
                from None
        if self.tracking is not None:
            self.tracking.camera = self.camera
        return True

    def _motion_predictions(self, t: float, u) -> dict:
        """Robot id -> ``T_C_B`` at ``t`` from its filter's motion, for the tracked robots with a filter and a
        previous pose."""
        if self.filters is None or self.camera is None:
            return {}
        out = {}
        for rid in self.tracking.tracked:
            if rid in self.T_prev:
                T = self.filters.motion_prediction(rid, t, u, self.camera.T_B_C, self.T_prev[rid])
                if T is not None:
                    out[rid] = T
        return out

    def counts(self) -> dict:
        """The run's counters so far (:func:`fidtrack.vision.results.zero_counts`)."""
        out = zero_counts()
        out["failed_solves"] = self.failed_solves
        out["pose_fallbacks"] = self.pose_fallbacks
        out.update(self.face_counts)
        out["roi"] = None if self.tracking is None else self.tracking.summary()
        if self.filters is not None:
            out.update(self.filters.counts)
        if self.shutter is not None:
            out["shutter"] = dict(self.shutter_counts)
        return out

    def _shutter_aware(self, obs: RobotObservation, res: RobotResult, u) -> None:
        """With ``shutter``: the robot's pose solved again with each corner at its row's time and the motion
        of its filter's prediction (:func:`fidtrack.vision.pose.shutter.solve_shutter_aware`); the frame-time
        pose is kept, and counted with its reason, when the robot has no filter yet or the solve fails."""
        from fidtrack.vision.pose.shutter import FrameMotion, solve_shutter_aware

        c = self.shutter_counts
        f = None if self.filters is None else self.filters.get(obs.robot_id)
        if f is None:
            why = "frame-time pose: no filter" if self.filters is None else "frame-time pose: no filter yet"
            c[why] = c.get(why, 0) + 1
            return
        m = FrameMotion(float(f.w[0]), float(f.w[1]), float(u[0]), float(u[1]))
        try:
            res.pose = solve_shutter_aware(res.pose, obs, self.camera, self.shutter, m, self.sigma_px)
        except FidtrackError as e:
            why = f"frame-time pose: {e}"
            c[why] = c.get(why, 0) + 1
            return
        c["shutter-aware"] = c.get("shutter-aware", 0) + 1

    def process(self, image: np.ndarray, t: float = 0.0, u=(0.0, 0.0)) -> FrameResult:
        """Run every stage on one frame taken at ``t`` (s); ``u``: the follower's (v2, w2) since the last one."""
        rescaled = self._fit_camera(image)
        roi = None
        if self.tracking is None:
            det, groups = self.detect(image)
        else:
            det, groups, roi = self.tracking.detect(image, t, self._motion_predictions(t, u))
        timings = dict(det.timings)
        for k, v in det.counts.items():
            self.face_counts[k] += v
        robots = []
        t0 = time.perf_counter()
        for obs in groups:
            if self.robots is not None and obs.robot_id not in self.robots:
                continue
            if self.camera is None:
                robots.append(RobotResult(obs.robot_id, obs))
                continue
            res = RobotResult.of(obs, self.camera, self.solver, sigma_px=self.sigma_px,
                                 T_prev=self.T_prev.get(obs.robot_id) if self.warm_start else None)
            self.failed_solves += res.error is not None
            self.pose_fallbacks += bool(res.pose is not None and res.pose.pose.fallback)
            if self.shutter is not None and res.pose is not None:
                self._shutter_aware(obs, res, u)
            if res.pose is not None and self.warm_start:
                self.T_prev[obs.robot_id] = res.pose.pose.T_cam_obj
            robots.append(res)
        timings["pose"] = time.perf_counter() - t0
        if self.filters is not None:
            t0 = time.perf_counter()
            seen = {r.robot_id for r in robots}
            robots += [RobotResult(rid, None) for rid in self.filters.robots if rid not in seen]
            robots.sort(key=lambda r: r.robot_id)
            for res in robots:
                res.take(self.filters.step(res.robot_id, t, res.z, res.R, u))
            timings["filter"] = time.perf_counter() - t0
        if self.tracking is not None:
            self.tracking.update(t, groups, {r.robot_id: r.pose.pose.T_cam_obj for r in robots if r.pose is not None})
        return FrameResult(t, det, robots, timings, roi, self.camera, self.counts(), rescaled)


__all__ = ["FrameResult", "FrameSizeError", "Pipeline", "RobotResult", "RoiConfig"]
