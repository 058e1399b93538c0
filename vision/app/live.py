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

from fidtrack.vision.detect.detector import COUNT_KEYS as DETECT_COUNT_KEYS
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


def run_summary(frames: int, frames_with_robot: int, unreadable: int, counts: dict, elapsed_s: float,
                retries: int = 0, stopped: bool = False, stages=None) -> dict:
    """The run's counters as :func:`run_live` returns them: frames, the rate, the pipeline's ``counts``
    (:func:`fidtrack.vision.results.zero_counts`) with the resets by reason, retried reads, ``stopped``;
    ``stages_ms``: per stage (and ``loop``, the per-frame loop without the image decode) the median and p99
    over the run's frames (``stages``, a :class:`fidtrack.vision.results.StageStats`; empty without)."""
    resets = {k[len("reset_"):]: v for k, v in counts.items() if k.startswith("reset_")}
    return {"frames": frames, "frames_with_robot": frames_with_robot, "unreadable_frames": unreadable,
            "fps": frames / elapsed_s if elapsed_s > 0 else 0.0,
            "failed_solves": counts["failed_solves"], "gated": counts["gated"],
            "relocked": counts["relocked"], "refused_measurements": counts["refused_measurements"],
            "joseph_fallbacks": counts["joseph_fallbacks"], "pose_fallbacks": counts["pose_fallbacks"],
            "faces": {k: counts[k] for k in DETECT_COUNT_KEYS}, "resets": resets,
            "retries": retries, "stopped": stopped, "roi": counts["roi"],
            "stages_ms": stages.summary()["stages_ms"] if stages is not None else {}}


def run_live(source, camera, spec, filter_name: str = "dukf", out=None, odometry=None, record=None,
             max_frames: int | None = None, record_fps: float = 30.0, log=sys.stderr, stop=None,
             max_gap_s: float = 1.0, tum=None, roi: bool = True, serve=None, serve_info: dict | None = None,
             pace: float | None = None) -> dict:
    """Run the loop until the source ends (or ``max_frames``, or ``stop()`` is true); return counts and the rate.

    ``out``: path of the JSON-lines file (None: no file). ``odometry``: ``(t, u)`` from :func:`load_odometry`.
    ``record``: path of an annotated video (MJPG in .avi, mp4v otherwise). ``stop``: checked before each
    frame (the CLI sets it on Ctrl-C, so a frame is never cut in half). ``max_gap_s``: a robot's filter
    restarts after a longer gap (:class:`fidtrack.vision.pipeline.Pipeline`). ``tum``: a folder for the leader's relative
    pose track in TUM format, per robot the measurements and the filter (``robot<id>_measured.tum``,
    ``robot<id>_<filter>.tum``), for evo. ``roi``: search tracked robots in regions of interest
    (:class:`fidtrack.vision.pipeline.RoiConfig`; False: every frame whole, at full resolution).
    ``serve``: ``(host, port)`` of the live view (:class:`fidtrack.vision.app.view.server.LiveView`; its
    address is printed on ``log``, a non-loopback host with a warning), ``serve_info`` what its ``/info``
    adds (the source, the calibration file). ``pace``: play the source at ``pace`` times the rate of its
    timestamps (a folder or a video replayed for a viewer; None: as fast as the loop goes). Neither changes
    a result.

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
    from fidtrack.vision.app.annotate import annotate_result
    from fidtrack.vision.camera.model import mount_text
    from fidtrack.vision.pipeline import Pipeline
    from fidtrack.vision.results import StageStats, stage_timings_ms, unreadable_record, zero_counts

    say = (lambda msg: print(msg, file=log, flush=True)) if log is not None else (lambda msg: None)
    say("live: " + mount_text(camera))
    if odometry is None:
        say(NO_ODOMETRY_WARNING)
    registry = Registry(spec)
    pipe = Pipeline(registry, camera, "lowe", filter_name=filter_name, max_gap_s=max_gap_s, roi=roi,
                    rescale_camera=True)
    try:
        view = _open_view(serve, camera, registry, filter_name, roi, serve_info, say) if serve is not None else None
    except BaseException:
        source.close()
        raise
    fh = open(out, "w", buffering=1) if out else None  # line-buffered: every frame reaches the disk
    tw = None
    if tum is not None:
        from fidtrack.vision.io.tum import TumWriter

        tw = TumWriter(tum)
    writer = None
    n = seen = unreadable = 0
    warned_rescale = False
    counts = zero_counts(roi=bool(roi))
    stages = StageStats()  # per-stage medians and p99 of the run, in constant memory
    from fidtrack.vision.app.warmup import warm_up

    warm_up(spec.family, quiet=log is None, file=log)  # the kernels' compile (once) in no frame's timings
    t_start = time.perf_counter()
    t_first = None
    try:
        while (max_frames is None or n < max_frames) and not (stop is not None and stop()):
            t_read = time.perf_counter()
            try:
                fr = source.read()
            except SourceEnded:
                break
            t_read = time.perf_counter() - t_read
            n += 1
            if pace:
                t_first = t_first or (time.perf_counter() - t_read, fr.t)
                wait = t_first[0] + (fr.t - t_first[1]) / pace - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
            if fr.image is None:
                unreadable += 1
                rec = unreadable_record(fr.index, fr.t, fr.name, fr.error, t_read) if fh else None
                if fh:
                    fh.write(json.dumps(rec) + "\n")
                if view is not None:
                    view.publish(fr, None, t_read, rec, n, seen, unreadable, counts)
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
            stages.add(stage_timings_ms(res.timings, t_read))
            rec = res.to_record(fr.index, fr.name, t_read) if fh else None
            if fh:
                fh.write(json.dumps(rec) + "\n")
            if tw is not None:
                for r in res.robots:
                    if r.pose is not None:
                        tw.write(f"robot{r.robot_id}_measured", fr.t, r.z)
                    if r.filter is not None:
                        tw.write(f"robot{r.robot_id}_{filter_name}", fr.t, r.filter.x)
            if record:
                img = annotate_result(fr.image, res, registry)
                if writer is None:
                    fourcc = cv2.VideoWriter_fourcc(*("MJPG" if str(record).lower().endswith(".avi") else "mp4v"))
                    writer = cv2.VideoWriter(str(record), fourcc, record_fps, (img.shape[1], img.shape[0]))
                writer.write(img)
            seen += any(r.pose is not None for r in res.robots)
            if view is not None:
                view.publish(fr, res, t_read, rec, n, seen, unreadable, counts)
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
        summary = run_summary(n, seen, unreadable, counts, dt, getattr(source, "retries", 0),
                              bool(stop is not None and stop()), stages)
        if view is not None:
            view.finish(summary)  # the page gets the summary, then the server stops with the run
    return summary


def _open_view(serve, camera, registry, filter_name, roi, serve_info, say):
    """The live view's server, bound (or a :class:`fidtrack.vision.errors.UsageError`) and announced."""
    from fidtrack.vision.app.view.server import LiveView, is_loopback
    from fidtrack.vision.camera.model import mount_text

    host, port = serve
    info = {**(serve_info or {}), "filter": filter_name, "roi": bool(roi), "mount": mount_text(camera),
            "camera": {"width": camera.width, "height": camera.height, "K": camera.K.tolist(),
                       "dist": camera.dist.tolist(), "T_B_C": camera.T_B_C.tolist()}}
    view = LiveView(host, port, registry, info, run_summary)
    if not is_loopback(host):
        say(f"live: warning: the live view listens on {host}: anyone on that network can watch the run "
            "(read-only); give --serve 127.0.0.1:PORT to keep it on this machine")
    say(f"live: the live view is at {view.url} (read-only; it stops with the run)")
    return view
