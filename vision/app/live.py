"""The on-board loop (``fidtrack live``): frames -> :class:`fidtrack.vision.pipeline.Pipeline` -> one JSON line per frame.

Per frame the pipeline decodes and groups the faces per robot, solves each robot (its previous pose breaks
single-face ambiguities), and each robot's filter predicts over the time since its last frame, with the
follower's ``(v2, w2)`` from an odometry log (sample and hold) or zero, then updates with the planar
measurement (``update(None)``: predict only, when the robot was not seen). A failed solve is written with
its reason (``pose_error``), a gated measurement as ``filter.update == "gated"``.
Lines are written and flushed as they go, so an interrupted run keeps every
frame done. Faults: see :mod:`fidtrack.vision.app.sources`.
"""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

from fidtrack.vision.errors import UsageError
from fidtrack.vision.app.sources import SourceEnded
from fidtrack.vision.results import FrameSizeError


def load_odometry(path) -> tuple[np.ndarray, np.ndarray]:
    """``(t (N,), u (N, 2))`` from a CSV with columns ``t`` and ``v2, w2`` (or ``v2_used, w2_used``, as
    ``fidtrack track`` writes them), sorted by time."""
    p = Path(path)
    try:
        rows = list(csv.DictReader(p.open()))
    except OSError as e:
        raise UsageError(f"--odometry {path}: {e.strerror}") from None
    if not rows:
        raise UsageError(f"--odometry {path}: no rows")
    keys = ("v2_used", "w2_used") if "v2_used" in rows[0] else ("v2", "w2")
    if "t" not in rows[0] or keys[0] not in rows[0] or keys[1] not in rows[0]:
        raise UsageError(f"--odometry {path}: needs columns t, v2, w2")
    try:
        t = np.array([float(r["t"]) for r in rows])
        u = np.array([[float(r[keys[0]]), float(r[keys[1]])] for r in rows])
    except ValueError as e:
        raise UsageError(f"--odometry {path}: {e}") from None
    o = np.argsort(t, kind="stable")
    return t[o], u[o]


def _u_at(odo, t: float) -> tuple[float, float]:
    if odo is None:
        return 0.0, 0.0
    ts, us = odo
    i = int(np.searchsorted(ts, t + 1e-9, side="right")) - 1
    return (0.0, 0.0) if i < 0 else (float(us[i, 0]), float(us[i, 1]))


NO_ODOMETRY_WARNING = ("live: warning: no --odometry: the follower's own motion (v2, w2) is taken as zero, so the "
                       "estimated (v1, w1) are the leader's motion relative to the follower, not its own velocities "
                       "(give --odometry FILE.csv with columns t, v2, w2)")


def run_live(source, camera, spec, filter_name: str = "dukf", out=None, odometry=None, record=None,
             max_frames: int | None = None, record_fps: float = 30.0, log=sys.stderr, stop=None,
             max_gap_s: float = 1.0, tum=None, roi: bool = True) -> dict:
    """Run the loop until the source ends (or ``max_frames``, or ``stop()`` is true); return counts and the rate.

    ``out``: path of the JSON-lines file (None: no file). ``odometry``: ``(t, u)`` from :func:`load_odometry`.
    ``record``: path of an annotated video (MJPG in .avi, mp4v otherwise). ``stop``: checked before each
    frame (the CLI sets it on Ctrl-C, so a frame is never cut in half). ``max_gap_s``: a robot's filter
    restarts after a longer gap (:class:`fidtrack.vision.pipeline.Pipeline`). ``tum``: a folder for the leader's relative
    pose track in TUM format, per robot the measurements and the filter (``robot<id>_measured.tum``,
    ``robot<id>_<filter>.tum``), for evo. ``roi``: search tracked robots in regions of interest
    (:class:`fidtrack.vision.pipeline.RoiConfig`; False: every frame whole, at full resolution).

    Every line carries ``timings_ms``: ``image_decode`` (reading the frame from its source: the image
    file's decode for a folder), ``detect`` (grey conversion, region prediction, marker decoding,
    reconciliation), ``refine``, ``group``, ``pose``, ``filter``; in ROI mode also ``roi`` (how the frame was
    searched: ``mode``, ``scan``, ``fallback`` with its reason).

    A frame whose file cannot be read is a line with ``ok: false`` and the reason; a frame of another size
    than the calibration's is refused, unless it is the same camera at another resolution (a uniform
    rescale), which is used with a warning. Warnings (each once, on ``log``): no odometry, the default mount,
    a rescaled calibration.
    """
    import cv2

    from fidtrack.markers.registry import Registry
    from fidtrack.vision.app.annotate import annotate, frame_robots
    from fidtrack.vision.camera.model import mount_text
    from fidtrack.vision.pipeline import Pipeline
    from fidtrack.vision.results import unreadable_record, zero_counts

    say = (lambda msg: print(msg, file=log, flush=True)) if log is not None else (lambda msg: None)
    say("live: " + mount_text(camera))
    if odometry is None:
        say(NO_ODOMETRY_WARNING)
    registry = Registry(spec)
    pipe = Pipeline(registry, camera, "lowe", filter_name=filter_name, max_gap_s=max_gap_s, roi=roi,
                    rescale_camera=True)
    fh = open(out, "w", buffering=1) if out else None  # line-buffered: every frame reaches the disk
    tw = None
    if tum is not None:
        from fidtrack.vision.io.tum import TumWriter

        tw = TumWriter(tum)
    writer = None
    n = seen = unreadable = 0
    warned_rescale = False
    counts = zero_counts(roi=bool(roi))
    from fidtrack.vision.app.warmup import warm_up

    warm_up(spec.family, quiet=log is None, file=log)  # the kernels' compile (once) in no frame's timings
    t_start = time.perf_counter()
    try:
        while (max_frames is None or n < max_frames) and not (stop is not None and stop()):
            t_read = time.perf_counter()
            try:
                fr = source.read()
            except SourceEnded:
                break
            t_read = time.perf_counter() - t_read
            n += 1
            if fr.image is None:
                unreadable += 1
                if fh:
                    fh.write(json.dumps(unreadable_record(fr.index, fr.t, fr.name, fr.error, t_read)) + "\n")
                continue
            try:
                res = pipe.process(fr.image, fr.t, _u_at(odometry, fr.t))
            except FrameSizeError as e:
                raise FrameSizeError(f"frame {fr.index} ({fr.name}): {e}") from None
            if res.rescaled and not warned_rescale:
                warned_rescale = True
                h, w = fr.image.shape[:2]
                say(f"live: warning: frame {fr.index} is {w}x{h}, the calibration {camera.width}x{camera.height}: "
                    "the same camera at another resolution is assumed (K rescaled); calibrate at this size "
                    "if it is not")
            counts = res.counts
            if fh:
                fh.write(json.dumps(res.to_record(fr.index, fr.name, t_read)) + "\n")
            if tw is not None:
                for r in res.robots:
                    if r.pose is not None:
                        tw.write(f"robot{r.robot_id}_measured", fr.t, r.z)
                    if r.filter is not None:
                        tw.write(f"robot{r.robot_id}_{filter_name}", fr.t, r.filter.x)
            if record:
                img = annotate(fr.image, [d.to_dict() for d in res.detections.faces], res.camera,
                               robots=frame_robots(res), structure=registry)
                if writer is None:
                    fourcc = cv2.VideoWriter_fourcc(*("MJPG" if str(record).lower().endswith(".avi") else "mp4v"))
                    writer = cv2.VideoWriter(str(record), fourcc, record_fps, (img.shape[1], img.shape[0]))
                writer.write(img)
            seen += any(r.pose is not None for r in res.robots)
            if log is not None and n % 30 == 0:
                print(f"live: {n} frames, {n / (time.perf_counter() - t_start):.1f} fps", file=log, flush=True)
    finally:
        if fh:
            fh.close()
        if tw is not None:
            tw.close()
        if writer is not None:
            writer.release()
        source.close()
    dt = time.perf_counter() - t_start
    resets = {k[len("reset_"):]: v for k, v in counts.items() if k.startswith("reset_")}
    return {"frames": n, "frames_with_robot": seen, "unreadable_frames": unreadable, "fps": n / dt if dt > 0 else 0.0,
            "failed_solves": counts["failed_solves"], "gated": counts["gated"],
            "relocked": counts["relocked"], "refused_measurements": counts["refused_measurements"],
            "joseph_fallbacks": counts["joseph_fallbacks"], "resets": resets,
            "retries": getattr(source, "retries", 0), "stopped": bool(stop is not None and stop()), "roi": counts["roi"]}
