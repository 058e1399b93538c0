"""Detection at the speed limit: the full-frame and the ROI pipeline against AprilTag 3 and bare OpenCV.

Same frames, one process, one thread each (``cv2.setNumThreads(1)``); every frame is given to every
detector in turn (rotating order) and each is timed ``--repeats`` times, the fastest kept per frame, so a
scheduler's pause on a loaded machine falls on one repeat, not on one detector. Sets:

* **rendered envelope** (noise sigma 2, blur 0.5 px; ``bench/bench_detect.py``'s frames): full frame only
  (independent frames);
* **standard tracking run** (``fidtrack track --measurements render``'s scenario and camera look, 20 s at
  30 Hz) at 640x480 and 1280x960: the full-frame pipeline and the ROI pipeline in both its modes (``box
  decode``: every tracked robot's box decoded, ``RoiConfig(verify=False)``; ``verify``: tracked faces
  verified at their prediction, the default) with the DUKF and the follower's inputs, as ``fidtrack live``
  runs them, against the peers on the same frames; each ROI mode's faces also against the full frame's
  (ids missed and extra, corner differences); the acceptance targets of the ROI are computed on ``verify``;
* **the demo's sequence** (its 5 s ``standard`` run: the first 151 frames of the run above, through the
  demo's pipeline: no filter, the leader only);
* **real Duckietown photos** (../shared/data/real; AprilTag 3's reference corners): full frame only.

ms/frame for fidtrack is detection + refinement + grouping (grey input, as the peers get). Recall: visible
faces decoded; wrong ids: decoded ids no marker in the scene carries; corner error: median distance to the
rendered truth (AprilTag 3's corners for the photos). Then met / not met for each acceptance target of
issue 17, computed. Timings under load are what the machine gave; the ratios are the measurement.

    python bench/bench_roi.py [--cache DIR] [--repeats 3] [--frames-1280 150]
"""

from __future__ import annotations

import argparse
import json
import pickle
import time
from pathlib import Path

import numpy as np
from record import Results

RES: Results | None = None  # this run's results (bench/record.py), set by main()

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "duckietown"
SKIP_S = 2.0  # the filters' RMSE counts after this (as fidtrack track's)


# ---- frames ---------------------------------------------------------------------------------------
def tracking_frames(width: int, height: int, cache: Path | None, duration: float | None = None) -> list[dict]:
    """The ``standard`` run as the follower's camera sees it: per frame t, grey image, u = (v2, w2), the true
    relative state and the visible faces' true corners."""
    import cv2

    name = f"standard_{width}x{height}.pkl"
    if cache is not None and (cache / name).exists():
        return pickle.loads((cache / name).read_bytes())
    from fidtrack.markers.structure import load_structure
    from fidtrack.render.effects import CAMERA_LIKE
    from fidtrack.render.renderer import SceneRenderer
    from fidtrack.render.world import Robot, World
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.geometry.transforms import planar_T
    from fidtrack.vision.track.kinematics import relative_state
    from fidtrack.vision.track.scenarios import load_scenario
    from fidtrack.vision.track.simulate import formation_step

    cam, spec = CameraModel.default().resized(width, height), load_structure()
    sc = load_scenario("standard")
    if duration is not None:
        sc = sc.with_(duration=duration)
    dt = 1.0 / sc.camera_rate
    leader, follower = sc.start_poses()
    out = []
    with SceneRenderer(cam) as r:
        for k in range(round(sc.duration * sc.camera_rate) + 1):
            u = (0.0, 0.0)
            if k:
                v1, w1 = sc.leader_vw(k * dt)
                leader, follower, u = formation_step(sc, leader, follower, relative_state(leader, follower),
                                                     (v1, w1), v1, w1, dt)
            fr = r.render(World(robots=(Robot(0, planar_T(*leader), spec),), T_W_follower=planar_T(*follower)),
                          CAMERA_LIKE, np.random.default_rng([sc.seed, k]))
            out.append({"t": k * dt, "img": np.ascontiguousarray(fr.image[:, :, ::-1]), "u": u,
                        "x": relative_state(leader, follower),
                        "markers": {m["marker_id"]: np.asarray(m["corners"]) for m in fr.truth["markers"]
                                    if m["visible"]}})
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        (cache / name).write_bytes(pickle.dumps(out))
    for f in out:
        f["gray"] = cv2.cvtColor(f["img"], cv2.COLOR_BGR2GRAY)
    return out


def envelope_frames(n: int = 144, cache: Path | None = None) -> list[dict]:
    """``bench/bench_detect.py``'s envelope frames (noise sigma 2, blur 0.5 px): grey image, the scene's ids and
    the visible faces' true corners; kept in / reused from ``cache`` when given."""
    import cv2

    name = f"envelope_{n}.pkl"
    if cache is not None and (cache / name).exists():
        return pickle.loads((cache / name).read_bytes())
    from fidtrack.markers.structure import load_structure
    from fidtrack.render.effects import Effects, apply_effects
    from fidtrack.render.renderer import SceneRenderer
    from fidtrack.render.scenes import envelope_world
    from fidtrack.vision.camera.model import CameraModel

    cam, spec = CameraModel.default(), load_structure()
    out = []
    with SceneRenderer(cam) as r:
        for i in range(n):
            fr = r.render(envelope_world(i, 0, cam, spec))
            img = apply_effects(fr.image, Effects(noise_sigma=2.0, blur_sigma=0.5), np.random.default_rng([0, i, 1]))
            out.append({"gray": cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), "all_ids": {m["marker_id"] for m in
                                                                                  fr.truth["markers"]},
                        "markers": {m["marker_id"]: np.asarray(m["corners"]) for m in fr.truth["markers"]
                                    if m["visible"]}})
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        (cache / name).write_bytes(pickle.dumps(out))
    return out


def real_frames() -> list[dict]:
    import cv2

    out = []
    for line in (REAL / "reference_apriltag3.jsonl").read_text().splitlines():
        ref = json.loads(line)
        g = cv2.imread(str(REAL / ref["image"]), cv2.IMREAD_GRAYSCALE)
        # the reference's corners are AprilTag 3's own: its order and pixel centres -> ours
        out.append({"gray": g, "markers": {t["id"]: np.asarray(t["corners"], float)[[1, 0, 3, 2]] - 0.5
                                           for t in ref["detections"]}})
    return out


# ---- detectors ------------------------------------------------------------------------------------
class Peer:
    """A stateless detector: gray -> {id: (4, 2) corners}, timed around the call."""

    def __init__(self, name, fn):
        self.name, self.fn = name, fn

    def reset(self):
        pass

    def step(self, f):
        t0 = time.perf_counter()
        got = self.fn(f["gray"])
        return got, time.perf_counter() - t0, None


class Ours:
    """fidtrack's pipeline (stateful: one per repeat); ms = detection + refinement + grouping."""

    DETECT = ("convert", "roi", "decode", "verify", "refine", "reconcile", "group")

    def __init__(self, name, make):
        self.name, self.make = name, make
        self.reset()

    def reset(self):
        self.pipe = self.make()

    def step(self, f):
        res = self.pipe.process(f["gray"], f.get("t", 0.0), f.get("u", (0.0, 0.0)))
        got = {d.marker_id: d.corners for d in res.detections.faces}
        return got, sum(res.timings.get(k, 0.0) for k in self.DETECT), res


def peers(family: str = "tag36h11"):
    import cv2

    from fidtrack.vision.detect.backends import APRILTAG_TO_FIDTRACK, _safe_apriltag_detector

    def at(decimate):
        d = _safe_apriltag_detector()(families=family, nthreads=1, quad_decimate=decimate)
        order = list(APRILTAG_TO_FIDTRACK)
        return lambda g: {t.tag_id: np.asarray(t.corners, float)[order] - 0.5 for t in d.detect(g)}

    bare = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11),
                                   cv2.aruco.DetectorParameters())

    def cv(g):
        c, ids, _ = bare.detectMarkers(g)
        return {} if ids is None else {int(i): q.reshape(4, 2).astype(float) for i, q in zip(ids.ravel(), c)}

    return [Peer("AprilTag 3 default (quad_decimate 2)", at(2.0)), Peer("AprilTag 3 quad_decimate 1", at(1.0)),
            Peer("OpenCV ArucoDetector (bare)", cv)]


def run_set(frames, methods, repeats: int, on_result=None) -> dict:
    """Every method on every frame (rotating order), ``repeats`` times; per method: per-frame best seconds,
    the detections of the first repeat and (for ours) its FrameResults."""
    n = len(frames)
    for m in methods:  # warm up: compiled kernels loaded, lazy imports done, before any timing
        m.reset()
        for f in frames[:3]:
            m.step(f)
    best = {m.name: np.full(n, np.inf) for m in methods}
    got = {m.name: [None] * n for m in methods}
    results = {m.name: [None] * n for m in methods}
    for rep in range(repeats):
        for m in methods:
            m.reset()
        for i, f in enumerate(frames):
            k = (i + rep) % len(methods)
            for m in methods[k:] + methods[:k]:
                g, dt, res = m.step(f)
                best[m.name][i] = min(best[m.name][i], dt)
                if rep == 0:
                    got[m.name][i], results[m.name][i] = g, res
    return {"best": best, "got": got, "results": results}


def scores(frames, got) -> dict:
    visible = found = wrong = 0
    errs = []
    for f, g in zip(frames, got):
        truth = f["markers"]
        allowed = f.get("all_ids", set(truth))
        visible += len(truth)
        wrong += len(set(g) - allowed - set(truth))
        for mid, c in truth.items():
            if mid in g:
                found += 1
                errs += list(np.linalg.norm(g[mid] - c, axis=1))
    return {"recall": found / max(visible, 1), "wrong": wrong, "corner_px": float(np.median(errs)) if errs else np.nan}


def table(title, frames, out, names) -> dict:
    rows = {}
    print(f"\n{title}: {len(frames)} frames, {frames[0]['gray'].shape[1]}x{frames[0]['gray'].shape[0]}")
    print(f"{'detector':40s} {'ms/frame':>9s} {'recall':>7s} {'wrong ids':>9s} {'corner px':>9s}")
    for name in names:
        s = scores(frames, out["got"][name])
        s["ms"] = 1000 * float(np.mean(out["best"][name]))
        rows[name] = s
        print(f"{name:40s} {s['ms']:9.3f} {s['recall']:7.3f} {s['wrong']:9d} {s['corner_px']:9.3f}")
    if RES is not None:
        key = "".join(c if c.isalnum() else "_" for c in title.split(" (")[0].lower()).strip("_")
        key += f"_{frames[0]['gray'].shape[1]}" if key in RES.tables or key.startswith("standard") else ""
        RES.table(key, ["detector", "ms / frame", "recall", "wrong ids", "corner error median (px)"],
                  [[n, f"{r['ms']:.2f}", f"{r['recall']:.3f}", str(r["wrong"]), f"{r['corner_px']:.3f}"]
                   for n, r in rows.items()])
        RES.figure(f"{key}_frames", len(frames), f"{title}: frames", fmt="{:d}")
    return rows


def filter_rmse(frames, results) -> np.ndarray:
    """RMSE (e m, alpha rad, theta rad) of the DUKF's state after SKIP_S against the truth."""
    from fidtrack.vision.geometry.transforms import wrap_angle

    d = []
    for f, res in zip(frames, results):
        r = res.robot(0) if res is not None else None
        if f["t"] < SKIP_S or r is None:
            continue
        x = getattr(r, "x_filter", None)
        if x is None:
            continue
        e = np.asarray(x) - f["x"]
        d.append([e[0], float(wrap_angle(e[1])), float(wrap_angle(e[2]))])
    return np.sqrt(np.mean(np.square(d), axis=0)) if d else np.full(3, np.nan)


class OursWithFilter(Ours):
    """Ours, keeping each frame's filter state of robot 0 (for the RMSE) and the whole loop's time."""

    LOOP = Ours.DETECT + ("pose", "filter")

    def step(self, f):
        got, dt, res = super().step(f)
        r = res.robot(0)
        if r is not None:
            r.x_filter = None if r.filter is None else r.filter.x
        res.loop_s = sum(res.timings.get(k, 0.0) for k in self.LOOP)
        return got, dt, res


def against_full(full, got) -> dict:
    """Faces of one ROI mode against the full-frame pipeline's, frame by frame: ids missed and extra, and the
    largest corner difference per face common to both (median, p99, max; px)."""
    missed = sum(len(set(a) - set(b)) for a, b in zip(full, got))
    extra = sum(len(set(b) - set(a)) for a, b in zip(full, got))
    d = [float(np.abs(a[m] - b[m]).max()) for a, b in zip(full, got) for m in a if m in b]
    return {"missed": missed, "extra": extra, "median": float(np.median(d)), "p99": float(np.percentile(d, 99)),
            "max": float(np.max(d))}


BOX, VER = "fidtrack ROI (box decode)", "fidtrack ROI (verify)"


def stage_breakdown(name: str, results) -> None:
    """Mean ms per detection stage (the pipeline's own timings, first repeat) by kind of frame: every tracked
    robot verified and no decoder run; verified, with faces too small to verify decoded in their own box;
    a robot's box decoded; the half-resolution scan; searched whole."""
    kinds: dict = {}
    for r in results:
        if r.roi["mode"] == "full":
            k = "searched whole"
        elif r.roi["scan"]:
            k = "scan"
        elif r.roi["box_decode"]:
            k = "a robot's box decoded"
        elif r.timings.get("decode", 0.0) > 0:
            k = "verified + small faces decoded"
        else:
            k = "verified, no decoder"
        kinds.setdefault(k, []).append(r.timings)
    print(f"{name}: mean ms per stage by kind of frame (first repeat)")
    for k, ts in kinds.items():
        parts = {s: 1000 * float(np.mean([t.get(s, 0.0) for t in ts])) for s in Ours.DETECT}
        print(f"  {k:32s} {len(ts):4d} frames: " + ", ".join(f"{s} {v:.3f}" for s, v in parts.items())
              + f"; sum {sum(parts.values()):.3f}")


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT MET"


def main() -> None:
    import cv2

    from fidtrack.markers.registry import Registry
    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.detect import refine as R
    from fidtrack.vision.detect.backends import HybridBackend
    from fidtrack.vision.detect.detector import Detector
    from fidtrack.vision.pipeline import Pipeline, RoiConfig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=None, help="keep / reuse the rendered runs here (pickles)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--frames-640", type=int, default=None, help="frames of the 640x480 run (default: all 601)")
    ap.add_argument("--frames-1280", type=int, default=150, help="frames of the 1280x960 run (from its start)")
    ap.add_argument("--envelope", type=int, default=144)
    a = ap.parse_args()
    global RES
    RES = Results(__file__)
    cv2.setNumThreads(1)
    spec = load_structure()
    reg = Registry(spec)
    targets = []

    def full(cam, **kw):
        return Ours("fidtrack full frame", lambda: Pipeline(reg, cam, **kw))

    # ---- rendered envelope: full frame ----
    env = envelope_frames(a.envelope, a.cache)
    cam = CameraModel.default()
    ms_env = [full(cam, warm_start=False)] + peers()
    out = run_set(env, ms_env, a.repeats)
    rows = table("rendered envelope", env, out, [m.name for m in ms_env])
    st = {k: 1000 * float(np.median([r.timings.get(k, 0.0) for r in out["results"]["fidtrack full frame"]]))
          for k in ("convert", "decode", "refine", "reconcile", "group")}
    print("fidtrack full frame by stage (ms, median frame of the first repeat): "
          + ", ".join(f"{k} {v:.3f}" for k, v in st.items()))
    f, at = rows["fidtrack full frame"], rows["AprilTag 3 default (quad_decimate 2)"]
    targets += [("full frame, envelope: detection + refine + grouping / AprilTag 3 default", f["ms"] / at["ms"],
                 "<= 0.35", f["ms"] / at["ms"] <= 0.35),
                ("full frame, envelope: corner error median (px)", f["corner_px"], "<= 0.08", f["corner_px"] <= 0.08),
                ("full frame, envelope: recall", f["recall"], "= 1.000", f["recall"] >= 1.0)]
    # the refinement alone: compiled against the numpy version, on the same quads
    quads = [np.stack(list(g.values())) for g in out["got"]["fidtrack full frame"] if g]
    grays = [fr["gray"] for fr, g in zip(env, out["got"]["fidtrack full frame"]) if g]
    tr = {}
    for fn in (R.refine_quads_numpy, R.refine_quads):
        t = []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            for g, q in zip(grays, quads):
                fn(g, q, 8)
            t.append((time.perf_counter() - t0) / len(grays))
        tr[fn.__name__] = 1000 * min(t)
    print(f"refinement per frame: compiled {tr['refine_quads']:.3f} ms, numpy {tr['refine_quads_numpy']:.3f} ms "
          f"({tr['refine_quads'] / tr['refine_quads_numpy']:.2f}x)")

    # ---- standard tracking run, 640x480 and 1280x960 ----
    loop = {}
    for W, H, nmax in ((640, 480, a.frames_640), (1280, 960, a.frames_1280)):
        frames = tracking_frames(W, H, a.cache)[:nmax]
        for fr in frames:
            fr.setdefault("gray", cv2.cvtColor(fr["img"], cv2.COLOR_BGR2GRAY))
            fr["all_ids"] = set(spec.marker_ids(0))  # the leader's faces seen at grazing angles are no wrong id
        cam = CameraModel.default().resized(W, H)
        ours = [OursWithFilter("fidtrack full frame", lambda cam=cam: Pipeline(reg, cam, filter_name="dukf")),
                OursWithFilter(BOX, lambda cam=cam: Pipeline(reg, cam, filter_name="dukf", roi=RoiConfig(verify=False))),
                OursWithFilter(VER, lambda cam=cam: Pipeline(reg, cam, filter_name="dukf", roi=True))]
        out = run_set(frames, ours + peers(), a.repeats)
        rows = table(f"standard tracking run {W}x{H}", frames, out, [m.name for m in ours + peers()])
        f, r = rows["fidtrack full frame"], rows[VER]
        cvb, at = rows["OpenCV ArucoDetector (bare)"], rows["AprilTag 3 default (quad_decimate 2)"]
        rm = {k: filter_rmse(frames, out["results"][k]) for k in ("fidtrack full frame", BOX, VER)}
        ratio = rm[VER] / rm["fidtrack full frame"]
        print(f"DUKF RMSE after {SKIP_S:g} s (e mm, alpha deg, theta deg) and its ratio to the full frame's:")
        for k, v in rm.items():
            print(f"  {k:40s} {1000 * v[0]:.3f}, {np.degrees(v[1]):.4f}, {np.degrees(v[2]):.3f}; "
                  f"{np.round(v / rm['fidtrack full frame'], 4).tolist()}")
        for k in (BOX, VER):
            res = out["results"][k]
            modes = [x.roi["mode"] for x in res]
            vs = against_full(out["got"]["fidtrack full frame"], out["got"][k])
            print(f"{k}: {modes.count('roi')} frames in ROIs, {modes.count('full')} whole, "
                  f"{sum(x.roi['scan'] for x in res)} scans, {sum(bool(x.roi['fallback']) for x in res)} whole-frame "
                  f"fall-backs; recall / full frame's {rows[k]['recall'] / f['recall']:.4f}; against the full "
                  f"frame's faces: {vs['missed']} missed, {vs['extra']} extra, corners median {vs['median']:.1e} px, "
                  f"p99 {vs['p99']:.3f} px, largest {vs['max']:.3f} px")
        c = res[-1].counts["roi"]  # the last repeat's
        print(f"{VER}: counts { {k: v for k, v in c.items() if not k.endswith('_reasons')} }; "
              f"box decodes by reason {c['box_decode_reasons']}")
        stage_breakdown(VER, out["results"][VER])
        if W == 640:
            targets += [("ROI (verify) 640x480: detection + refine + grouping / bare OpenCV", r["ms"] / cvb["ms"],
                         "<= 1.0", r["ms"] / cvb["ms"] <= 1.0),
                        ("ROI (verify) 640x480: recall / full frame's", r["recall"] / f["recall"], ">= 0.999",
                         r["recall"] / f["recall"] >= 0.999),
                        ("ROI (verify) 640x480: wrong ids", r["wrong"], "= 0", r["wrong"] == 0),
                        ("ROI (verify) 640x480: DUKF RMSE / full frame's (worst of e, alpha, theta)",
                         float(np.max(ratio)), "<= 1.05", float(np.max(ratio)) <= 1.05)]
            # the whole per-frame loop in ROI (verify) mode (best of the repeats per frame), the image decode apart
            from fidtrack.vision.results import StageStats, stage_timings_ms, stages_text

            best_loop = np.full(len(frames), np.inf)
            stages = StageStats()  # where a frame's time goes, per stage (medians of the first repeat)
            for rep in range(a.repeats):
                m = ours[2]
                m.reset()
                for i, fr in enumerate(frames):
                    res = m.step(fr)[2]
                    best_loop[i] = min(best_loop[i], res.loop_s)
                    if rep == 0:
                        stages.add({k: v for k, v in stage_timings_ms(res.timings).items() if k != "image_decode"})
            pngs = [cv2.imencode(".png", fr["img"])[1] for fr in frames[::10]]
            t0 = time.perf_counter()
            for p in pngs:
                cv2.imdecode(p, cv2.IMREAD_COLOR)
            dec = 1000 * (time.perf_counter() - t0) / len(pngs)
            fps = 1000 / (1000 * float(np.mean(best_loop)))
            loop = {"fps": fps, "ms": 1000 * float(np.mean(best_loop)), "decode_ms": dec}
            RES.figure("loop_ms", loop["ms"], "whole per-frame loop, ROI (verify), 640x480", unit="ms", fmt="{:.2f}",
                       kind="timing")
            RES.figure("decode_ms", dec, "PNG decode, 640x480", unit="ms", fmt="{:.1f}", kind="timing")
            print(f"whole per-frame loop in ROI (verify) mode (detect, refine, group, pose, filter): {loop['ms']:.3f} "
                  f"ms, {fps:.0f} frames/s; image decode (PNG, apart): {dec:.3f} ms/frame")
            print(f"  by stage, {stages_text(stages.summary())}")
            targets.append(("ROI (verify) 640x480: whole per-frame loop (frames/s, decode excluded)", fps, ">= 300",
                            fps >= 300))
            demo = frames[:151]
        else:
            label = f"ROI (verify) 1280x960 ({len(frames)} frames): detection + refine + grouping / AprilTag 3 default"
            targets.append((label, r["ms"] / at["ms"], "<= 0.15", r["ms"] / at["ms"] <= 0.15))

    # ---- the demo's sequence: the demo's pipeline (no filter, the leader only), both modes ----
    cam = CameraModel.default()
    ours = [Ours("fidtrack full frame", lambda: Pipeline(reg, cam, robots={0})),
            Ours(BOX, lambda: Pipeline(reg, cam, robots={0}, roi=RoiConfig(verify=False))),
            Ours(VER, lambda: Pipeline(reg, cam, robots={0}, roi=True))]
    out = run_set(demo, ours, a.repeats)
    rows = table("the demo's sequence (standard, 5 s)", demo, out, [m.name for m in ours])
    targets.append(("demo's sequence: ROI (verify) ms/frame / full frame's", rows[VER]["ms"] /
                    rows["fidtrack full frame"]["ms"], "< 1", rows[VER]["ms"] < rows["fidtrack full frame"]["ms"]))

    # ---- real photos: full frame ----
    if REAL.is_dir():
        real = real_frames()
        ms_real = [Ours("fidtrack full frame", lambda: Pipeline(Registry(spec), None, warm_start=False,
                                                                 detector=Detector(family="tag36h11")))] + peers()
        out = run_set(real, ms_real, a.repeats)
        table("real Duckietown photos (corner error against AprilTag 3's)", real, out, [m.name for m in ms_real])
    else:
        real = []
    sets = {"envelope": env, "standard 640x480 (the demo's 151)": demo, f"standard 1280x960 ({len(frames)})": frames,
            "real": real}
    # the hybrid's two rules: the markers found with and without each (the retry rule; two OpenCV threshold windows, not three).
    # "visible": the truth's visible faces (the reference tags for the photos)
    from fidtrack.markers.families import get_family

    fam = get_family("tag36h11")
    h_rule, h_all = HybridBackend(fam), HybridBackend(fam)
    h_all.RETRY_BELOW_PX_PER_CELL = np.inf
    h_win3 = HybridBackend(fam, opencv={"adaptiveThreshWinSizeMin": 3, "adaptiveThreshWinSizeMax": 23,
                                        "adaptiveThreshWinSizeStep": 10})  # OpenCV's windows 3, 13, 23
    for name, fr in sets.items():
        if not fr:
            continue
        vis = {(i, mid) for i, x in enumerate(fr) for mid in x["markers"]}
        a1, a2, a3 = ({(i, m.marker_id) for i, x in enumerate(fr) for m in h.detect(x["gray"])}
                      for h in (h_rule, h_all, h_win3))
        print(f"hybrid on the {name} frames: {len(a1)} markers; retrying every candidate {len(a2)}, "
              f"{len(a2 - a1)} lost by the retry rule; OpenCV's three threshold windows (3, 13, 23 px) {len(a3)}, "
              f"{len(a3 - a1)} lost by the two (3, 13), {len((a3 - a1) & vis)} of them visible")

    print("\nAcceptance (issue 17):")
    rows = []
    keys = ("envelope_vs_apriltag", "envelope_corner_px", "envelope_recall", "roi640_vs_opencv", "roi640_recall",
            "roi640_wrong_ids", "roi640_dukf_rmse", "roi640_fps", "roi1280_vs_apriltag", "demo_roi_vs_full")
    for key, (label, value, target, ok) in zip(keys, targets):
        print(f"  {label}: {value:.4g} (target {target}): {verdict(ok)}")
        op, num = target.split()
        kind = "ratio" if key in ("envelope_vs_apriltag", "roi640_vs_opencv", "roi1280_vs_apriltag",
                                  "demo_roi_vs_full") else ("timing" if key == "roi640_fps" else "exact")
        f = RES.figure(key, value, label, fmt="{:.3f}" if kind != "timing" else "{:.0f}",
                       target=float(num), op={"=": ">=" if "recall" in key else "=="}.get(op, op), kind=kind,
                       noise=0.5 if kind == "ratio" else None)
        assert (f["verdict"] == "met") == bool(ok), key
        rows.append([label, target, f["text"], f["verdict"]])
    RES.table("acceptance", ["target", "", "measured", "verdict"], rows)
    RES.write()


if __name__ == "__main__":
    main()
