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


#: the loop's stages (image decode apart), the ones ``StageStats.loop`` adds up
LOOP_STAGES = tuple(LINE_STAGES)


class StageStats:
    """Per-stage medians and percentiles of a run's frames in constant memory: log-spaced histograms.

    Each stage of :func:`stage_timings_ms` (and ``loop``, the sum of :data:`LOOP_STAGES`: the per-frame loop,
    image decode apart) counts its frames in ``BINS`` bins spaced evenly in log(ms) from 1 us to 100 s, so a
    run of any length costs the same memory (a list of 100,000 frames' timings would grow with the run);
    a percentile is the inverted-CDF one (the k-th smallest frame, ``k = ceil(q N / 100)``: for a median of an
    even count the lower middle frame, not the mean of the two) read at its bin's geometric centre, within
    ``RESOLUTION`` (relative) of the exact one.
    Stages that never ran (0 ms in every frame) are left out of :meth:`summary`.
    """

    BINS = 600
    LO_MS, HI_MS = 1e-3, 1e5
    #: the relative half-width of a bin: a percentile read here is within this of the sample's
    RESOLUTION = (HI_MS / LO_MS) ** (0.5 / BINS) - 1

    def __init__(self):
        self.counts: dict[str, np.ndarray] = {}
        self.frames = 0
        self._scale = self.BINS / np.log(self.HI_MS / self.LO_MS)

    def _bin(self, ms: float) -> int:
        if not ms > self.LO_MS:
            return 0
        return min(int(np.log(ms / self.LO_MS) * self._scale), self.BINS - 1)

    def add(self, stages_ms: dict) -> None:
        """One frame's ``{stage: ms}`` (as :func:`stage_timings_ms` gives it)."""
        self.frames += 1
        loop = 0.0
        for k, v in stages_ms.items():
            c = self.counts.get(k)
            if c is None:
                c = self.counts[k] = np.zeros(self.BINS, np.int64)
            c[self._bin(v)] += 1
            loop += v if k in LOOP_STAGES else 0.0
        c = self.counts.get("loop")
        if c is None:
            c = self.counts["loop"] = np.zeros(self.BINS, np.int64)
        c[self._bin(loop)] += 1

    def percentile(self, stage: str, q: float) -> float:
        """The ``q``-th percentile (0-100) of ``stage`` in ms (its bin's geometric centre; 0 for frames at
        or under 1 us); nan when the stage has no frames."""
        c = self.counts.get(stage)
        if c is None or not c.sum():
            return float("nan")
        k = int(np.searchsorted(np.cumsum(c), q / 100 * c.sum(), side="left"))
        k = min(k, self.BINS - 1)
        return 0.0 if k == 0 else float(self.LO_MS * np.exp((k + 0.5) / self._scale))

    def summary(self) -> dict:
        """``{stage: {"p50": ms, "p99": ms}}`` for every stage that took time, ``loop`` last; ``frames``."""
        out = {}
        for k, c in self.counts.items():
            if k != "loop" and c[1:].sum():
                out[k] = {"p50": round(self.percentile(k, 50), 4), "p99": round(self.percentile(k, 99), 4)}
        if self.frames:
            out["loop"] = {"p50": round(self.percentile("loop", 50), 4), "p99": round(self.percentile("loop", 99), 4)}
        return {"frames": self.frames, "stages_ms": out}


def stages_text(summary: dict) -> str:
    """One line of :meth:`StageStats.summary`: ``per frame (median ms): detect 0.61, refine 0.22, ...; the loop
    1.93 ms (518 frames/s), p99 4.10 ms``."""
    st = summary.get("stages_ms") or {}
    if not st:
        return "no frame timed"
    parts = [f"{k.replace('_', ' ')} {v['p50']:.3g}" for k, v in st.items() if k != "loop"]
    loop = st.get("loop")
    tail = ""
    if loop:
        rate = f" ({1000 / loop['p50']:.0f} frames/s)" if loop["p50"] > 0 else ""
        tail = f"; the loop {loop['p50']:.3g} ms{rate}, p99 {loop['p99']:.3g} ms (image decode apart)"
    return "per frame (median ms): " + ", ".join(parts) + tail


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
