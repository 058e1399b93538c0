"""Detection over files and folders of images, written as it goes, resumable.

:func:`detect_paths` is what ``fidtrack detect`` runs: one JSON line per
image, flushed as each image finishes; images that already succeeded in the
output file are skipped, so a run killed at any point and run again loses
nothing and duplicates nothing. A file that cannot be read gives an
``ok: false`` line with the reason, and the run goes on; a rerun processes it
again and appends its new line: **the last line per image is the current
result** (read a file with ``{r["image"]: r for r in lines}``).
"""

from __future__ import annotations

import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fidtrack.vision.errors import FidtrackError, UsageError
from fidtrack.markers.registry import Registry
from fidtrack.vision.io.jsonl import JsonlWriter, load_done
from fidtrack.vision.app.sources import BagSource, SourceEnded
from fidtrack.vision.io.images import IMAGE_EXTENSIONS, load_image
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.pipeline import Pipeline


@dataclass
class Discovered:
    files: list[Path]
    skipped_non_images: int = 0
    bags: list[Path] = field(default_factory=list)


def discover(paths, recursive: bool = False) -> Discovered:
    """Image files under ``paths``: files given are taken as they are; folders are scanned for image
    extensions (:data:`fidtrack.vision.io.images.IMAGE_EXTENSIONS`), other files skipped and counted.

    Raises :class:`UsageError` (exit 2) for a path that does not exist, and when no image is found at all,
    saying ``--recursive`` where the images are in subfolders.
    """
    from fidtrack.vision.io.bags import is_bag

    files, bags, skipped, nested = [], [], 0, 0
    for p in map(Path, paths):
        if is_bag(p):
            bags.append(p)
        elif p.is_dir():
            it = p.rglob("*") if recursive else p.iterdir()
            for q in sorted(it):
                if q.is_dir():
                    if not recursive:
                        nested += sum(1 for r in q.rglob("*") if r.suffix.lower() in IMAGE_EXTENSIONS)
                    continue
                if q.suffix.lower() in IMAGE_EXTENSIONS:
                    files.append(q)
                else:
                    skipped += 1
        elif p.exists():
            files.append(p)
        else:
            raise UsageError(f"{p}: no such file or folder")
    if not files and not bags:
        where = ", ".join(str(p) for p in paths)
        if nested:
            raise UsageError(f"no image files in {where} itself, but {nested} in its subfolders: add --recursive")
        raise UsageError(f"no image files in {where} (image extensions: {', '.join(IMAGE_EXTENSIONS)})")
    seen, unique = set(), []
    for f in files:
        key = os.path.abspath(f)
        if key not in seen:
            seen.add(key)
            unique.append(f)
    return Discovered(unique, skipped, bags)


@dataclass
class DetectOptions:
    family: str | None = None
    backend: str = "auto"
    registry: Registry | None = None
    camera: CameraModel | None = None
    marker_size: float | None = None
    annotate_dir: Path | None = None
    solver: str = "lowe"
    corner_sigma_px: float = 0.25
    #: ``--annotate``'s file name per image (its absolute path): :func:`annotate_names`
    annotate_names: dict = field(default_factory=dict)


def annotate_names(files) -> dict:
    """The file name of each image's annotated copy: its own name as ``.png`` (``photo.jpg`` -> ``photo.png``).

    Names that collide are told apart by their extension (``a.png`` beside ``a.jpg``: ``a.png``, ``a.jpg.png``),
    else by their enclosing folders (two folders' ``test_image.png``: ``real__test_image.png``,
    ``synthetic__test_image.png``; innermost first, as many as it takes), and a name still taken by a number
    (``b-2.png``).

    Parameters
    ----------
    files : iterable of path-like, the images.

    Returns
    -------
    dict : absolute path (str) -> file name (str).
    """
    paths = list(dict.fromkeys(Path(os.path.abspath(f)) for f in files))
    groups: dict = {}
    for p in paths:
        groups.setdefault(p.stem + ".png", []).append(p)
    names = {}
    for first, g in groups.items():
        if len(g) == 1:
            names[g[0]] = first
            continue
        base = {p: p.stem if p.suffix.lower() == ".png" else p.name for p in g}  # a.png, a.jpg -> a, a.jpg
        for k in range(0, max(len(p.parents) for p in g) + 1):
            cand = {p: "__".join([q.name for q in list(p.parents)[:k]][::-1] + [base[p]]) + ".png" for p in g}
            if len(set(cand.values())) == len(g):
                break
        names.update(cand)
    seen: dict = {}
    for p in paths:  # a folder-prefixed name may still meet another image's own name: numbered
        n = names[p]
        if n in seen:
            seen[n] += 1
            n = f"{n[:-4]}-{seen[names[p]]}.png"
        seen.setdefault(n, 1)
        names[p] = n
    return {str(p): n for p, n in names.items()}


_worker_state: dict = {}


def _make_detector(opts: DetectOptions):
    from fidtrack.vision.detect.detector import Detector

    return Detector(family=opts.family, registry=opts.registry, backend=opts.backend)


def process_image(path: Path, opts: DetectOptions, detector=None) -> dict:
    """The JSON record of one image file (never raises for a bad image)."""
    t0 = time.perf_counter()
    try:
        img = load_image(path)
    except FidtrackError as e:
        return {"image": str(path), "path": os.path.abspath(path), "ok": False, "error": str(e),
                "ms": round((time.perf_counter() - t0) * 1000, 3)}
    return process_frame(img, str(path), opts, detector, t0, path=os.path.abspath(path))


def process_frame(img, name: str, opts: DetectOptions, detector=None, t0: float | None = None, **extra) -> dict:
    """The JSON record of one image array named ``name`` (a file, or a bag's ``BAG::TOPIC#i``)."""
    rec = {"image": name, **extra, "ok": False}
    t0 = time.perf_counter() if t0 is None else t0
    try:
        detector = detector or _make_detector(opts)
        h, w = img.shape[:2]
        rec.update(width=int(w), height=int(h))
        cam = opts.camera
        if cam is not None and (cam.width, cam.height) != (w, h):
            raise UsageError(f"image is {w}x{h} but the calibration is {cam.width}x{cam.height}")
        if opts.registry is None:
            det, results = detector.detect(img), []
            timings = det.timings
        else:
            fr = Pipeline(opts.registry, cam, opts.solver, opts.corner_sigma_px, warm_start=False,
                          detector=detector).process(img)
            det, results, timings = fr.detections, fr.robots, fr.timings
        markers = [f.to_dict() for f in det.faces]
        flagged = {(f.marker_id, tuple(np.round(f.corners[0], 3))) for r in results for f, _ in r.observation.flagged}
        for m, f in zip(markers, det.faces):
            if opts.registry is not None:
                m["flagged"] = (f.marker_id, tuple(np.round(f.corners[0], 3))) in flagged
        robots = []
        for r in results:
            rd = r.observation.to_dict()
            if cam is not None and r.observation.faces:  # a robot whose faces were all flagged is not solved
                if r.pose is None:
                    rd["pose_error"] = r.error
                else:
                    rd.update(r.pose.to_dict())
            robots.append(rd)
        if cam is not None and opts.marker_size:
            from fidtrack.vision.pose.marker import marker_pose

            for m, f in zip(markers, det.faces):
                try:
                    cands = marker_pose(f.corners, cam, opts.marker_size)
                except FidtrackError as e:
                    m["pose_error"] = str(e)
                    continue
                m["marker_size"] = opts.marker_size
                m["T_cam_marker"] = np.round(cands[0].T_cam_obj, 9).tolist()
                m["reprojection_rms_px"] = round(cands[0].rms_px, 4)
                if len(cands) > 1:
                    m["T_cam_marker_alt"] = np.round(cands[1].T_cam_obj, 9).tolist()
                    m["reprojection_rms_px_alt"] = round(cands[1].rms_px, 4)
        rec.update(ok=True, family=detector.family.name, backend=detector.backend_name, markers=markers,
                   robots=robots, dropped=[{"marker_id": i, "reason": why} for i, why in det.dropped], timings_ms={k: round(v * 1000, 3) for k, v in timings.items()})
        if opts.annotate_dir is not None:
            import cv2

            from fidtrack.vision.app.annotate import annotate

            own = opts.annotate_names.get(extra.get("path", ""))
            if own is None:  # a bag's frame (BAG::TOPIC#i): the bag's name, the topic and the index; an array
                # named like an image file: that name as .png
                safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in
                               name.replace("::", "_").replace("#", "_").replace(os.sep, "_")).strip("._")
                own = (Path(safe).stem if Path(safe).suffix.lower() in IMAGE_EXTENSIONS else safe) + ".png"
            target = Path(opts.annotate_dir) / own
            cv2.imwrite(str(target), annotate(img, markers, cam, robots=[r for r in robots if "planar" in r],
                                              structure=opts.registry))
    except FidtrackError as e:
        rec["error"] = str(e)
    except Exception as e:  # never a traceback for one image; the run goes on
        rec["error"] = f"internal error ({type(e).__name__}: {e})"
    rec["ms"] = round((time.perf_counter() - t0) * 1000, 3)
    return rec


def _init_worker(opts: DetectOptions):
    _worker_state["opts"] = opts
    _worker_state["det"] = _make_detector(opts)


def _work(path: Path) -> dict:
    return process_image(path, _worker_state["opts"], _worker_state["det"])


@dataclass
class RunSummary:
    """A run's counts: images processed, failed (unreadable, an error) and already done; pose failures (a robot
    with ``pose_error``, a marker with ``pose_error``), each with the image and reason in ``pose_failures_list``;
    the detector's flags over the run's faces (``faces``: refinements failed or run away, faces cut by the
    border, rescued faces, decodes dropped)."""

    processed: int = 0
    failed: int = 0
    already_done: int = 0
    skipped_non_images: int = 0
    failures: list = field(default_factory=list)
    robot_pose_failures: int = 0
    marker_pose_failures: int = 0
    pose_failures_list: list = field(default_factory=list)
    faces: dict = field(default_factory=lambda: {"refine_failed": 0, "refine_ran_away": 0, "faces_cut": 0,
                                                 "faces_rescued": 0, "decodes_dropped": 0})

    def count(self, rec: dict) -> None:
        """Add one record's pose failures and face flags."""
        for r in rec.get("robots", []):
            if "pose_error" in r:
                self.robot_pose_failures += 1
                self.pose_failures_list.append((rec["image"], f"robot {r.get('robot_id')}: {r['pose_error']}"))
        for m in rec.get("markers", []):
            if "pose_error" in m:
                self.marker_pose_failures += 1
                self.pose_failures_list.append((rec["image"], f"marker {m.get('marker_id')}: {m['pose_error']}"))
            self.faces["refine_failed"] += m.get("refine") == "failed"
            self.faces["refine_ran_away"] += m.get("refine") == "ran away"
            self.faces["faces_cut"] += bool(m.get("cut"))
            self.faces["faces_rescued"] += bool(m.get("rescued"))
        self.faces["decodes_dropped"] += len(rec.get("dropped", []))


def detect_paths(paths, out: str | Path | None, opts: DetectOptions, recursive: bool = False, jobs: int = 1,
                 progress: bool = False, stream=None, topic: str | None = None) -> RunSummary:
    """Detect in every image of ``paths``, appending records to ``out`` (or writing them to ``stream``); a ROS
    bag among ``paths`` gives one record per message of its image ``topic`` (named ``BAG::TOPIC#i``, with
    ``t`` from the message's stamp)."""
    found = discover(paths, recursive)
    if topic is not None and not found.bags:
        raise UsageError("--topic is for ROS bags; none of the paths is a bag (.bag file or ROS 2 bag folder)")
    summary = RunSummary(skipped_non_images=found.skipped_non_images)
    if opts.annotate_dir is not None:
        Path(opts.annotate_dir).mkdir(parents=True, exist_ok=True)
        from dataclasses import replace

        opts = replace(opts, annotate_names=annotate_names(found.files))
    done: set = set()
    if out is not None:  # the last line per image is its current result: only images that succeeded are done
        # keyed by the absolute path each record carries (``path``), so a rerun from another folder resumes
        last = {r.get("path") or os.path.abspath(r["image"]): r for r in load_done(out)[0]}
        done = {img for img, r in last.items() if r.get("ok")}
    todo = [f for f in found.files if os.path.abspath(f) not in done]
    summary.already_done = len(found.files) - len(todo)
    writer = JsonlWriter(out) if out is not None else None
    from fidtrack.vision.app import warmup

    if todo or found.bags:  # the kernels' compile (once) in no image's timings and before the bar
        fam = opts.family or (opts.registry.family if opts.registry is not None else None)
        # one process: a due compile goes to the background, this run starts at once on the interpreted
        # kernels (a few hundred ms per photo) and takes the compiled ones when the build is done
        warmup.warm_up(fam or "tag36h11", background=jobs <= 1 or len(todo) <= 1,
                       wls=opts.solver in ("wls", "ci") and opts.camera is not None)
    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="img", desc="detect")

    def emit(rec):
        if warmup.kernel_mode() != "compiled":  # this image's timings are of the interpreted kernels
            rec["kernels"] = warmup.kernel_mode()
        if writer is not None:
            writer.write(rec)
        else:
            import json

            stream.write(json.dumps(rec) + "\n")
            stream.flush()
        summary.processed += 1
        summary.count(rec)
        if not rec["ok"]:
            summary.failed += 1
            summary.failures.append((rec["image"], rec.get("error")))
        if bar:
            bar.update()

    try:
        for bag in found.bags:  # frame by frame in this process (a bag is one file)
            src, det = BagSource(bag, topic), _make_detector(opts)
            try:
                while True:
                    try:
                        fr = src.read()
                    except SourceEnded:
                        break
                    name = f"{bag}::{src.topic}#{fr.index}"
                    key = f"{os.path.abspath(bag)}::{src.topic}#{fr.index}"
                    if key in done:
                        summary.already_done += 1
                        continue
                    emit(process_frame(fr.image, name, opts, det, t=fr.t, path=key) if fr.image is not None else
                         {"image": name, "path": key, "t": fr.t, "ok": False, "error": fr.error})
            finally:
                src.close()
        if jobs <= 1 or len(todo) <= 1:
            det = _make_detector(opts) if todo else None
            for f in todo:
                warmup.refresh()
                emit(process_image(f, opts, det))
        else:
            with ProcessPoolExecutor(max_workers=jobs, initializer=_init_worker, initargs=(opts,)) as pool:
                pending, it = set(), iter(todo)
                for f in it:
                    pending.add(pool.submit(_work, f))
                    if len(pending) >= 4 * jobs:
                        ready, pending = wait(pending, return_when=FIRST_COMPLETED)
                        for fut in ready:
                            emit(fut.result())
                for fut in pending:
                    emit(fut.result())
    finally:
        if bar:
            bar.close()
        if writer is not None:
            writer.close()
    return summary
