"""Design sweeps (``fidtrack sweep CONFIG.yaml --out DIR``): every combination of the config's axes
rendered, detected, solved and scored, on this process or a Dask cluster, resumable.

A config (YAML) names the axes; each is one value or a list, and the cells are every combination::

    name: my-study
    frames: 144                     # frames per cell (frame i of a cell drawn from (seed, i) alone)
    seed: 0
    scenes: [envelope, far]         # scene sets: envelope | side | far | clutter (render/scenes.py)
    family: [tag36h11, tag25h9]     # marker families (markers/families.py); default: the structure's
    code_size: [quiet-zone]         # metres, "quiet-zone" (face * cells / (cells + 2)) or "structure"
    structure: [default]            # structure spec files (relative to the config) or "default"
    camera: [default]               # calibration files (OpenCV or ROS YAML) or "default"
    resolution: [[640, 480]]        # [width, height] (K scales with the image) or null: the camera's own
    noise: [2.0]                    # Gaussian noise, grey levels
    blur: [0.5]                     # Gaussian blur sigma, px
    solvers: [lowe]                 # each cell is solved by each: one table row per cell and solver
    distance_bins: [0.3, 0.55, 1.0, 1.4, 2.0]   # m, camera to leader (bins.csv)
    heading_bins_deg: [-90, -60, -30, 0, 30, 60, 90]
    chunk: 8                        # frames per task

Unknown keys are refused with the known ones named. Every finished chunk is appended to ``DIR/frames.jsonl``
(one flushed line: the cell's id, its frames' scores); a rerun into the same folder computes only the frames
not there yet (a cell's id is a hash of its settings, so an edited config reuses the cells it kept). The
tables and plots are written by :mod:`fidtrack.vision.app.reports.sweep` from every stored frame of the config's cells.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fidtrack.vision.errors import UsageError

AXES = ("scenes", "family", "code_size", "structure", "camera", "resolution", "noise", "blur")
SETTINGS = ("name", "frames", "seed", "solvers", "distance_bins", "heading_bins_deg", "chunk", "supersample")
#: the scene sets (:data:`fidtrack.render.scenes.SCENE_SETS`) a sweep can render
SWEEP_SCENE_SETS = ("envelope", "side", "far", "clutter")
DEFAULTS = {"scenes": "envelope", "family": "structure", "code_size": "structure", "structure": "default",
            "camera": "default", "resolution": None, "noise": 2.0, "blur": 0.5}


@dataclass
class SweepConfig:
    """A parsed sweep config: ``axes`` maps each of :data:`AXES` to its list of values; ``base``: the folder
    relative paths in it are read from."""

    axes: dict
    name: str = "sweep"
    frames: int = 144
    seed: int = 0
    solvers: tuple = ("lowe",)
    distance_bins: tuple = (0.3, 0.55, 1.0, 1.4, 2.0)
    heading_bins_deg: tuple = (-90, -60, -30, 0, 30, 60, 90)
    chunk: int = 8
    supersample: int = 2
    base: Path = field(default_factory=Path)
    profile: object = None  # fidtrack sweep --effects: a CameraProfile every cell renders through (None: the axes' noise, blur)

    @property
    def varying(self) -> list[str]:
        """The axes with more than one value."""
        return [a for a in AXES if len(self.axes[a]) > 1]


def load_sweep(path: str | Path) -> SweepConfig:
    """Read and check a sweep config (see the module text); bad input raises :class:`UsageError`."""
    from fidtrack.vision.config import check_keys, read_mapping
    from fidtrack.vision.pose.robot import STRUCTURE_SOLVERS

    p = Path(path)
    d = read_mapping(p, "sweep config")
    check_keys(sorted(d), AXES + SETTINGS, f"sweep config {p}")
    axes = {}
    for a in AXES:
        v = d.get(a, DEFAULTS[a])
        v = v if isinstance(v, list) and not (a == "resolution" and len(v) == 2 and
                                              all(isinstance(x, int) for x in v)) else [v]
        if not v:
            raise UsageError(f"sweep config {p}: axis {a!r} has no value")
        axes[a] = v
    bad = [s for s in axes["scenes"] if s not in SWEEP_SCENE_SETS]
    if bad:
        raise UsageError(f"sweep config {p}: unknown scene set {bad[0]!r} (known: {', '.join(SWEEP_SCENE_SETS)})")
    solvers = d.get("solvers", ["lowe"])
    solvers = [solvers] if isinstance(solvers, str) else list(solvers)
    bad = [s for s in solvers if s not in STRUCTURE_SOLVERS]
    if bad or not solvers:
        raise UsageError(f"sweep config {p}: unknown solver {(bad or [None])[0]!r} "
                         f"(known: {', '.join(STRUCTURE_SOLVERS)})")
    cfg = SweepConfig(axes=axes, solvers=tuple(solvers), base=p.parent.resolve())
    for key, kind in (("name", str), ("frames", int), ("seed", int), ("chunk", int), ("supersample", int)):
        if key in d:
            if not isinstance(d[key], kind) or isinstance(d[key], bool):
                raise UsageError(f"sweep config {p}: {key} must be {kind.__name__}, got {d[key]!r}")
            setattr(cfg, key, d[key])
    if cfg.frames < 1 or cfg.chunk < 1 or cfg.supersample < 1:
        raise UsageError(f"sweep config {p}: frames, chunk and supersample must be >= 1")
    for key in ("distance_bins", "heading_bins_deg"):
        if key in d:
            e = d[key]
            if not isinstance(e, list) or len(e) < 2 or any(not isinstance(x, (int, float)) for x in e) \
                    or any(b <= a for a, b in itertools.pairwise(e)):
                raise UsageError(f"sweep config {p}: {key} must be an increasing list of >= 2 numbers")
            setattr(cfg, key, tuple(float(x) for x in e))
    return cfg


def quiet_zone_code(face_width: float, cells: int) -> float:
    """The code size (m) that leaves a one-cell quiet zone on a face ``face_width`` wide: face * cells / (cells + 2),
    rounded down to the micrometre."""
    return math.floor(face_width * cells / (cells + 2) * 1e6) / 1e6


def build_cell(cfg: SweepConfig, values: dict) -> dict:
    """One cell's settings (the render context of :func:`fidtrack.vision.app.render_run.render_frames` and the
    solvers) from its axis ``values``; its ``id`` is a hash of the values, the seed and the supersampling."""
    from fidtrack.markers.families import get_family
    from fidtrack.markers.structure import load_structure
    from fidtrack.render.effects import Effects
    from fidtrack.vision.camera.files import load_camera
    from fidtrack.vision.camera.model import CameraModel

    where = ", ".join(f"{a}={values[a]}" for a in AXES)
    try:
        spec = load_structure(None if values["structure"] == "default" else cfg.base / str(values["structure"]))
        change = {} if values["family"] == "structure" else {"family": str(values["family"])}
        cs = values["code_size"]
        if cs == "quiet-zone":
            cells = get_family(change.get("family", spec.family)).cells
            change["code_size"] = quiet_zone_code(spec.face_width, cells)
        elif cs != "structure":
            if not isinstance(cs, (int, float)) or isinstance(cs, bool):
                raise UsageError(f"code_size must be metres, 'quiet-zone' or 'structure', got {cs!r}")
            change["code_size"] = float(cs)
        spec = spec.with_(**change) if change else spec
        cam = CameraModel.default() if values["camera"] == "default" else load_camera(cfg.base / str(values["camera"]))
        if values["resolution"] is not None:
            w, h = values["resolution"]
            cam = cam.resized(int(w), int(h))
        effects = Effects(noise_sigma=float(values["noise"]), blur_sigma=float(values["blur"]))
    except UsageError as e:
        raise UsageError(f"sweep cell ({where}): {e}") from None
    except (TypeError, ValueError) as e:
        raise UsageError(f"sweep cell ({where}): {e}") from None
    key = json.dumps({"values": values, "seed": cfg.seed, "supersample": cfg.supersample,
                      **({"profile": cfg.profile.to_dict()} if cfg.profile is not None else {})}, sort_keys=True)
    return {"id": hashlib.sha1(key.encode()).hexdigest()[:12], "values": values, "scenes": values["scenes"],
            "seed": cfg.seed, "camera": cam, "spec": spec, "effects": effects, "supersample": cfg.supersample,
            "board": None, "solvers": cfg.solvers, "profile": cfg.profile}


def cells(cfg: SweepConfig) -> list[dict]:
    """Every combination of the axes, in the config's order (the last axis varies fastest)."""
    return [build_cell(cfg, dict(zip(AXES, combo))) for combo in itertools.product(*(cfg.axes[a] for a in AXES))]


def sweep_chunk(task) -> dict:
    """A worker's task: ``task = (cell, frame indices)``; renders them with the worker's renderer, detects and
    solves with the worker's pipeline for the cell's camera and structure; returns the cell id and per frame
    its scores (:func:`score_sweep_frame`)."""
    from fidtrack.markers.registry import Registry
    from fidtrack.vision.app.cluster import worker_cached
    from fidtrack.vision.app.render_run import render_frames
    from fidtrack.vision.pipeline import Pipeline

    cell, indices = task
    key = ("sweep-pipeline", json.dumps([cell["camera"].to_dict(), cell["spec"].to_dict()]))
    pipe = worker_cached(key, lambda: Pipeline(Registry(cell["spec"]), cell["camera"], warm_start=False))
    return {"cell": cell["id"], "frames": [score_sweep_frame(cell, pipe, i, img, rec)
                                           for i, _, img, rec in render_frames(cell, indices)]}


def score_sweep_frame(cell: dict, pipe, i: int, img_rgb: np.ndarray, rec: dict) -> dict:
    """One frame's scores: faces visible and decoded, ids no marker in view has (``wrong``), the corner errors'
    sum of squares per axis (px^2) and count, the detection time (ms); with a leader: its distance (m) and
    heading (deg), whether it was found, and per solver the e12 error (fraction of e12), alpha12 and theta12
    errors (deg), the NEES of the planar measurement and the solve time (ms), or the failure's reason."""
    import time

    import cv2

    from fidtrack.vision.app.evaluate import score_frame

    t0 = time.perf_counter()
    det, groups = pipe.detect(cv2.cvtColor(img_rgb, cv2.COLOR_RGB2BGR))
    detect_ms = 1000 * (time.perf_counter() - t0)
    vis = {m["marker_id"] for m in rec["markers"] if m["visible"]}
    got = {f.marker_id for f in det.faces}
    out = {"i": i, "visible": len(vis), "decoded": len(vis & got),
           "wrong": len(got - {m["marker_id"] for m in rec["markers"]}), "detect_ms": detect_ms,
           "corner_sq": 0.0, "corner_n": 0}
    if not rec["robots"]:
        return out
    rows, corners = score_frame(rec, None, cell["scenes"], cell["spec"], pipe, cell["solvers"],
                                detected=(det, groups), corners=True)
    d = np.array([c["dxy"] for c in corners], float).reshape(-1)
    T = np.asarray(rec["robots"][0]["T_cam_robot"])
    out.update(corner_sq=float(np.sum(d**2)), corner_n=int(d.size), distance=float(np.hypot(T[0, 3], T[2, 3])),
               heading_deg=math.degrees(rec["robots"][0]["planar"]["theta12"]),
               has_faces=bool(rec["robots"][0]["faces"]), found=any(r.get("detected") for r in rows), solvers={})
    for r in rows:
        if "e12_err" in r:
            out["solvers"][r["solver"]] = {"e12_rel": r["e12_err"] / r["e12_true"], "alpha_deg": r["alpha12_err_deg"],
                                           "theta_deg": r["theta12_err_deg"], "nees": r["nees"], "ms": r["ms"]}
        elif "failure" in r:
            out["solvers"][r["solver"]] = {"failed": r["failure"]}
    return out


def run_sweep(cfg: SweepConfig, out_dir: str | Path, workers: int = 1, scheduler: str | None = None,
              progress: bool = False) -> dict:
    """Run every cell's missing frames (in chunks of ``cfg.chunk``), append them to ``frames.jsonl`` as each
    chunk finishes, then write the tables and plots; returns what was done and where."""
    from fidtrack.vision.app.cluster import Engine, chunked
    from fidtrack.vision.io.jsonl import JsonlWriter, load_done
    from fidtrack.vision.app.reports.sweep import write_sweep

    out = Path(out_dir)
    all_cells = cells(cfg)  # a config refused here leaves no output folder behind
    out.mkdir(parents=True, exist_ok=True)
    store = out / "frames.jsonl"
    done: dict = {}
    for rec in load_done(store, key="cell")[0]:
        done.setdefault(rec["cell"], {}).update({f["i"]: f for f in rec["frames"]})
    tasks = []
    for c in all_cells:
        have = done.get(c["id"], {})
        tasks += [(c, ch) for ch in chunked([i for i in range(cfg.frames) if i not in have], cfg.chunk)]
    before = sum(all(i in done.get(c["id"], {}) for i in range(cfg.frames)) for c in all_cells)
    (out / "sweep.json").write_text(json.dumps({"name": cfg.name, "frames": cfg.frames, "seed": cfg.seed,
                                                "solvers": list(cfg.solvers), "axes": cfg.axes,
                                                "cells": [{"id": c["id"], **c["values"]} for c in all_cells]},
                                               indent=1))
    bar = None
    computed = 0
    if tasks:
        with Engine(workers, scheduler) as eng:
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=sum(len(t[1]) for t in tasks), unit="frame",
                           desc=f"sweep {cfg.name} ({eng.n_workers} workers)")
            try:
                with JsonlWriter(store) as w:
                    for _, res in eng.map(sweep_chunk, tasks):
                        w.write(_finite(res))
                        done.setdefault(res["cell"], {}).update({f["i"]: f for f in res["frames"]})
                        computed += len(res["frames"])
                        if bar:
                            bar.update(len(res["frames"]))
            finally:
                if bar:
                    bar.close()
    frames = {c["id"]: [done[c["id"]][i] for i in range(cfg.frames)] for c in all_cells}
    paths = write_sweep(out, cfg, all_cells, frames)
    return {"cells": len(all_cells), "complete_before": before, "chunks_computed": len(tasks),
            "frames_computed": computed, **paths}


def _finite(x):
    """``x`` with NaN and infinities as None (a JSON line has no NaN)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return x
