"""What one frame gives: each robot's result, the frame's result, and the JSON line they write.

:class:`FrameResult` is what :meth:`fidtrack.vision.pipeline.Pipeline.process` returns. It carries everything
a consumer writes (``fidtrack live``'s JSON lines, ``--tum`` tracks, the overlay, the run's summary): the
detections, per robot the observation, the pose with its planar measurement, the filter's outcome and state,
the stages' timings, how the frame was searched, the camera used and the run's counters so far. Nothing
needs the pipeline's internals; :meth:`FrameResult.to_record` writes the line (docs/formats.md, "live").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.detect.detector import COUNT_KEYS as DETECT_COUNT_KEYS, Detections
from fidtrack.vision.detect.grouping import RobotObservation
from fidtrack.vision.detect.tracking import zero_summary
from fidtrack.vision.errors import FidtrackError, UsageError
from fidtrack.vision.pose.result import RobotPose
from fidtrack.vision.pose.robot import solve_robot
from fidtrack.vision.track.filters import Update
from fidtrack.vision.track.robots import COUNT_KEYS, FilterState, FilterStep


class FrameSizeError(UsageError):
    """A frame's size differs from the calibration's, and it is not the same camera at another resolution."""


@dataclass(eq=False)
class RobotResult:
    """One robot in one frame.

    ``observation``: the faces used and the faces flagged, with why (None for a robot only predicted by its
    filter). ``pose``: the solved pose with the planar measurement ``pose.planar`` (e12, alpha12, theta12)
    and its covariance, or None when the solve failed (``error`` says why) or was not asked for (no
    camera). ``R``: the filter's measurement covariance (``pose.filter_R``). ``update``: what the filter did
    (None without a filter, or for the frame that started it); ``started``: the filter started from this
    frame; ``filter``: the filter's state after this frame (None: no filter now). ``events``: resets of this
    robot's filter and refused measurements in this frame, each with its reason.
    """

    robot_id: int
    observation: RobotObservation | None
    pose: RobotPose | None = None
    error: str | None = None
    update: Update | None = None
    started: bool = False
    events: list = field(default_factory=list)
    filter: FilterState | None = None

    @classmethod
    def of(cls, obs: RobotObservation, camera: CameraModel, solver: str, T_prev=None,
           sigma_px: float | None = None) -> "RobotResult":
        """The robot of ``obs`` solved (:func:`fidtrack.vision.pose.robot.solve_robot`); a failure is a result
        with ``error`` set, never an exception."""
        try:
            return cls(obs.robot_id, obs, pose=solve_robot(obs, camera, solver, T_prev=T_prev, sigma_px=sigma_px))
        except FidtrackError as e:
            return cls(obs.robot_id, obs, error=str(e))

    @property
    def z(self) -> np.ndarray | None:
        return None if self.pose is None else self.pose.planar

    @property
    def R(self) -> np.ndarray | None:
        return None if self.pose is None else self.pose.filter_R

    def take(self, step: FilterStep) -> None:
        """Record what the filter did with this robot in this frame."""
        self.update, self.started, self.filter = step.update, step.started, step.state
        self.events += step.events

    def to_record(self) -> dict:
        """The robot's entry of a JSON line: faces, pose error, events, measurement, filter."""
        R, f = self.R, self.filter
        return {
            "robot_id": self.robot_id, "faces": self.pose.faces if self.pose else [],
            **({"pose_error": self.error} if self.error else {}),
            **({"events": self.events} if self.events else {}),
            "measurement": None if self.pose is None else {
                "z": self.z.tolist(), "R": R.tolist() if np.all(np.isfinite(R)) else None,
                "accepted": bool(self.started or self.update)},
            "filter": None if f is None else {
                "update": "started" if self.started else self.update.value if self.update is not None else None,
                "x": f.x.tolist(), "P": f.P.tolist(), "w": f.w.tolist(), "Pw": f.Pw.tolist(), "gated": f.gated}}


#: the per-stage timings of a JSON line (ms), each the sum of the finer stages' own timings (s)
LINE_STAGES = {"detect": ("convert", "roi", "decode", "verify", "reconcile"), "refine": ("refine",), "group": ("group",),
          "pose": ("pose",), "filter": ("filter",)}


def stage_timings_ms(timings: dict, image_decode_s: float = 0.0) -> dict:
    """``{"image_decode", "detect", "refine", "group", "pose", "filter"}`` in ms (a stage not run: 0)."""
    out = {"image_decode": 1000 * image_decode_s}
    for name, keys in LINE_STAGES.items():
        out[name] = 1000 * sum(timings.get(k, 0.0) for k in keys)
    return {k: round(v, 4) for k, v in out.items()}


def zero_counts(roi: bool = False) -> dict:
    """The run's counters before its first frame: failed solves, pose fall-backs (``pose_fallbacks``: a solve
    that answered by its fall-back, the pose's ``fallback`` says which), the detector's face counters
    (:data:`fidtrack.vision.detect.detector.COUNT_KEYS`: refinements failed or run away, faces cut by the border,
    rescued faces, dropped decodes), the filters' counters (:data:`fidtrack.vision.track.robots.COUNT_KEYS`)
    and, in ROI mode, the search's (``roi``: :meth:`fidtrack.vision.detect.tracking.TrackingDetector.summary`;
    None without ROIs)."""
    return {"failed_solves": 0, "pose_fallbacks": 0, **dict.fromkeys(DETECT_COUNT_KEYS, 0),
            **dict.fromkeys(COUNT_KEYS, 0), "roi": zero_summary() if roi else None}


@dataclass(eq=False)
class FrameResult:
    """What :meth:`fidtrack.vision.pipeline.Pipeline.process` returns for one frame taken at ``t`` (s).

    ``detections``: every decoded face. ``robots``: each robot's result, the robots seen, then those only
    predicted by their filters (``observation=None``), by id. ``timings``: each stage's time (s).
    ``roi``: in ROI mode, how the frame was searched (:meth:`fidtrack.vision.detect.tracking.TrackingDetector.detect`);
    None otherwise. ``camera``: the camera model used (rescaled, with ``rescaled`` true, for the first frame
    of another size than the calibration's). ``counts``: the run's counters up to and with this frame
    (:func:`zero_counts`).
    """

    t: float
    detections: Detections
    robots: list[RobotResult]
    timings: dict = field(default_factory=dict)
    roi: dict | None = None
    camera: CameraModel | None = None
    counts: dict = field(default_factory=zero_counts)
    rescaled: bool = False

    def robot(self, robot_id: int) -> RobotResult | None:
        return next((r for r in self.robots if r.robot_id == robot_id), None)

    def to_record(self, frame: int, name: str | None = None, image_decode_s: float = 0.0) -> dict:
        """The frame's JSON line (docs/formats.md): ``frame`` (the source's index), ``t``, ``name``, ``ok``,
        ``timings_ms`` (``image_decode_s``: the time the source took to read the frame), ``robots`` and, in
        ROI mode, ``roi``."""
        rec = {"frame": frame, "t": self.t, "name": name, "ok": True,
               "timings_ms": stage_timings_ms(self.timings, image_decode_s),
               "robots": [r.to_record() for r in self.robots]}
        if self.roi is not None:
            rec["roi"] = {k: self.roi[k] for k in ("mode", "scan", "fallback", "verified")}
            rec["roi"]["box_decode"] = {str(k): v for k, v in self.roi["box_decode"].items()}
        return rec


def unreadable_record(frame: int, t: float, name: str | None, error: str, image_decode_s: float = 0.0) -> dict:
    """The JSON line of a frame whose image could not be read: ``ok: false`` and the reason."""
    return {"frame": frame, "t": t, "name": name, "ok": False, "error": error,
            "timings_ms": {"image_decode": 1000 * image_decode_s}}
