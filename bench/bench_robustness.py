"""Detection under real-camera degradations: fidtrack against AprilTag 3 and OpenCV, each effect at four severities.

Same frames, one process, one thread each. Frames: the rendered envelope (``bench/bench_roi.py``'s:
default camera, structure and family, 640x480, noise sigma 2, blur 0.5 px), each degraded by one effect of
``bench/degrade.py`` at each of its severities (issue 27's units: motion blur px, defocus sigma px, shadow light
fraction, contrast share, over-exposure stops, JPEG quality, noise sigma in grey levels; the frame's own seed
for angles and noise). Detectors: fidtrack (its detector: decode, refine, reconcile), AprilTag 3
(pupil-apriltags, refine_edges on) at quad_decimate 1 and at its default 2, OpenCV's ``ArucoDetector`` with its
defaults and with its sub-pixel corner refinement (``CORNER_REFINE_SUBPIX``, the best of its refinements on
these frames by corner median).

Per effect and severity: recall (visible faces decoded), wrong ids (decoded ids no marker of the scene
carries), corner error median and p95 (px, against the rendered truth). Then: the harshest level of each
effect where each detector's recall is still >= 0.99; the visible-face recall at issue 27's harsh levels
averaged over the effects; fidtrack against the best peer at every level (recall >=, wrong ids 0, corner
median <=); ``--clutter N`` rendered clutter frames (no robot), each degraded by one harsh effect in turn,
and the ids fidtrack reads there (all false); the shared real photos (field-2023 tag16h5: the 15 real codes
of its README and the false ids; Duckietown: recall and corner agreement with AprilTag 3; the turntable:
the tag found in each of the 7 photos). Verdicts computed.

    python bench/bench_robustness.py [--frames 48] [--clutter 300] [--plots DIR] [--quick]

The default run costs about 3 minutes of one core (each effect and severity: ~40 ms of the five detectors per
frame; a clutter frame ~0.2 s, mostly rendering); issue 27's acceptance counts 2000 clutter frames
(``--clutter 2000``, about 7 minutes more).

``--quick`` (for the tests): 12 frames, 40 clutter frames. ``--no-real``: without the real photos. ``--json
FILE``: every figure printed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import degrade  # noqa: E402  (bench/degrade.py: the one seam to the renderer's camera profiles)

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"
#: field-2023's real codes per photo (its README)
FIELD_REAL = {"162_36_Angle.png": {5, 6, 7, 8}, "162_36_Straight.png": {7, 8}, "383_60_Angle1.png": {1, 2, 3},
              "383_60_Angle2.png": {1, 2, 3, 4}, "383_60_Straight.png": {1, 2}}
FIDTRACK = "fidtrack"
RECALL_OK = 0.99
HARSH_TARGET = 0.95


# ---- detectors ------------------------------------------------------------------------------------
def detectors(family: str = "tag36h11") -> dict:
    """name -> gray -> {id: (4, 2) corners}, fidtrack's conventions (TL TR BR BL, OpenCV pixel centres)."""
    import cv2

    from fidtrack.markers.structure import load_structure
    from fidtrack.vision.detect.backends import APRILTAG_TO_FIDTRACK, _safe_apriltag_detector
    from fidtrack.vision.detect.detector import Detector

    cv2.setNumThreads(1)
    det = Detector(registry=load_structure()) if family == "tag36h11" else Detector(family=family)

    def ours(g):
        return {f.marker_id: f.corners for f in det.detect(g).faces}

    def at(decimate):
        d = _safe_apriltag_detector()(families=family, nthreads=1, quad_decimate=decimate, refine_edges=1)
        order = list(APRILTAG_TO_FIDTRACK)
        return lambda g: {t.tag_id: np.asarray(t.corners, float)[order] - 0.5 for t in d.detect(g)}

    def cv(method):
        p = cv2.aruco.DetectorParameters()
        p.cornerRefinementMethod = method
        name = {"tag36h11": cv2.aruco.DICT_APRILTAG_36h11, "tag16h5": cv2.aruco.DICT_APRILTAG_16h5}[family]
        d = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(name), p)

        def run(g):
            c, ids, _ = d.detectMarkers(g)
            return {} if ids is None else {int(i): q.reshape(4, 2).astype(float) for i, q in zip(ids.ravel(), c)}
        return run

    return {FIDTRACK: ours, "AprilTag 3 quad_decimate 1": at(1.0), "AprilTag 3 default (decimate 2)": at(2.0),
            "OpenCV defaults": cv(cv2.aruco.CORNER_REFINE_NONE), "OpenCV subpix": cv(cv2.aruco.CORNER_REFINE_SUBPIX)}


def scores(frames, got) -> dict:
    """recall, wrong ids, corner error median and p95 (px) of ``got`` (per frame {id: corners}) on ``frames``."""
    visible = found = wrong = 0
    errs = []
    for f, g in zip(frames, got):
        truth = f["markers"]
        visible += len(truth)
        wrong += len(set(g) - f.get("all_ids", set(truth)) - set(truth))
        for mid, c in truth.items():
            if mid in g:
                found += 1
                errs += list(np.linalg.norm(g[mid] - c, axis=1))
    e = np.asarray(errs)
    return {"recall": found / max(visible, 1), "wrong": int(wrong), "visible": int(visible),
            "corner_median": float(np.median(e)) if e.size else float("nan"),
            "corner_p95": float(np.percentile(e, 95)) if e.size else float("nan")}


def degraded(frames, effect: str, severity: float) -> list[dict]:
    """``frames`` with their grey images through :func:`degrade.degrade` (the frame's own seed)."""
    return [{**f, "gray": degrade.degrade(f["gray"], effect, severity, np.random.default_rng([27, i]),
                                          list(f["markers"].values()))} for i, f in enumerate(frames)]


def run_effects(frames, dets: dict, effects=degrade.EFFECTS) -> dict:
    """effect -> severity -> detector -> scores (and ms per frame)."""
    out = {}
    for eff in effects:
        out[eff] = {}
        for sev in degrade.SEVERITIES[eff]:
            fr = degraded(frames, eff, sev)
            row = {}
            for name, fn in dets.items():
                t0 = time.perf_counter()
                got = [fn(f["gray"]) for f in fr]
                row[name] = {**scores(fr, got), "ms": 1000 * (time.perf_counter() - t0) / len(fr)}
            out[eff][sev] = row
    return out


def harshest_ok(rows: dict, name: str) -> float | None:
    """The harshest severity (the last of the mild-to-harsh list) up to which ``name``'s recall stays >= 0.99."""
    last = None
    for sev, row in rows.items():
        if row[name]["recall"] < RECALL_OK:
            break
        last = sev
    return last


def clutter_ids(n: int, det_fn) -> tuple[int, int]:
    """(frames, ids read) on ``n`` rendered clutter frames (no robot: every id is false), frame k degraded by the
    harsh level of effect k mod 7."""
    import cv2

    from fidtrack.markers.structure import load_structure
    from fidtrack.render.effects import Effects, apply_effects
    from fidtrack.render.renderer import SceneRenderer
    from fidtrack.render.scenes import clutter_world
    from fidtrack.vision.camera.model import CameraModel

    cam, spec = CameraModel.default(), load_structure()
    false = 0
    with SceneRenderer(cam) as r:
        for i in range(n):
            img = apply_effects(r.render(clutter_world(i, 27, cam, spec)).image, Effects(noise_sigma=2.0, blur_sigma=0.5),
                                np.random.default_rng([27, i, 1]))
            eff = degrade.EFFECTS[i % len(degrade.EFFECTS)]
            g = degrade.degrade(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), eff, degrade.HARSH[eff],
                                np.random.default_rng([27, i]))
            false += len(det_fn(g))
    return n, false


def real_sets(dets16: dict, dets36: dict) -> dict:
    """The shared real photos (each skipped, with the reason printed, when absent)."""
    import cv2

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    out = {}
    field = REAL / "field-2023"
    if field.is_dir():
        out["field"] = {}
        for name, fn in dets16.items():
            found = wrong = 0
            for photo, ids in FIELD_REAL.items():
                got = fn(cv2.imread(str(field / photo), cv2.IMREAD_GRAYSCALE))
                found += len(ids & set(got))
                wrong += sum(i not in ids for i in got)
            out["field"][name] = {"found": found, "real": sum(len(v) for v in FIELD_REAL.values()), "wrong": wrong}
    else:
        print(f"(field-2023 photos absent: {field})")
    if (REAL / "duckietown").is_dir():
        import bench_roi

        fr = bench_roi.real_frames()
        out["duckietown"] = {n: scores(fr, [fn(f["gray"]) for f in fr]) for n, fn in dets36.items()}
    else:
        print(f"(Duckietown photos absent: {REAL / 'duckietown'})")
    turn = REAL / "dt-rotation"
    if turn.is_dir():
        photos = sorted(turn.glob("*.png"))
        out["turntable"] = {n: {"found": sum(76 in fn(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)) for p in photos),
                                "photos": len(photos)} for n, fn in dets36.items()}
    else:
        print(f"(turntable photos absent: {turn})")
    return out


def plot(results: dict, folder: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    for eff, rows in results.items():
        sev = list(rows)
        fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.5))
        for name in next(iter(rows.values())):
            a.plot(sev, [rows[s][name]["recall"] for s in sev], "o-", label=name)
            b.plot(sev, [rows[s][name]["corner_median"] for s in sev], "o-", label=name)
        a.set_xlabel(f"{eff} ({degrade.UNITS[eff]})")
        b.set_xlabel(f"{eff} ({degrade.UNITS[eff]})")
        a.set_ylabel("recall")
        b.set_ylabel("corner error median (px)")
        b.set_yscale("log")
        a.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(folder / f"robustness_{eff}.png", dpi=100)
        plt.close(fig)


#: short figure keys of the detectors (``detectors()`` order)
DET_KEYS = {FIDTRACK: "fid", "AprilTag 3 quad_decimate 1": "at1", "AprilTag 3 default (decimate 2)": "at2",
            "OpenCV defaults": "cv", "OpenCV subpix": "cvsub"}


def _sev_key(sev) -> str:
    """A severity as a figure key: 0.6 -> 0p6 (a page's reference takes a dot for an attribute)."""
    return format(sev, "g").replace(".", "p").replace("-", "m")


def record_figures(rec, res: dict, names: list, harshest: dict, harsh: dict, failures: list) -> None:
    """The printed figures of the rendered frames into ``rec`` (bench/record.py's Results): every detector's
    recall, wrong ids and corner median per effect and severity, the per-effect tables, the condensed table
    of docs/detection.md, the harshest levels and the harsh-level recall."""
    peers = names[1:]
    rows, summary = [], []
    for eff, by_sev in res.items():
        for sev, row in by_sev.items():
            for name in names:
                s, k = row[name], f"{eff}_{_sev_key(sev)}_{DET_KEYS[name]}"
                rec.figure(k + "_recall", s["recall"], f"{eff} {sev:g}, {name}: recall", fmt="{:.3f}")
                rec.figure(k + "_wrong", s["wrong"], f"{eff} {sev:g}, {name}: wrong ids", fmt="{:d}")
                rec.figure(k + "_corner", s["corner_median"], f"{eff} {sev:g}, {name}: corner error median",
                           unit="px", fmt="{:.3f}")
                rows.append([eff, f"{sev:g}", name, f"{s['recall']:.3f}", f"{s['wrong']:d}",
                             f"{s['corner_median']:.3f}", f"{s['corner_p95']:.3f}", f"{s['ms']:.1f}"])
            best = min(row[p]["corner_median"] for p in peers)
            rec.figure(f"{eff}_{_sev_key(sev)}_peer_corner", best, f"{eff} {sev:g}: the best peer's corner median",
                       unit="px", fmt="{:.3f}")
            summary.append([eff, f"{sev:g}", " / ".join(f"{row[n]['recall']:.3f}" for n in names),
                            f"{row[FIDTRACK]['wrong']:d}", f"{row[FIDTRACK]['corner_median']:.3f} / {best:.3f}"])
    rec.table("effects", ["effect", "severity", "detector", "recall", "wrong", "corner med", "p95", "ms"], rows)
    rec.table("summary", ["effect", "severity", "recall: fidtrack / AT3 d1 / AT3 d2 / OpenCV / OpenCV subpix",
                          "wrong ids (fidtrack)", "corner median px: fidtrack / best peer"], summary, exact=True)
    rec.table("harshest", ["effect", *names],
              [[eff, *("none" if v is None else format(v, "g") for v in h.values())] for eff, h in harshest.items()])
    for n in names:
        rec.figure(f"harsh_mean_{DET_KEYS[n]}", float(np.mean(list(harsh[n].values()))),
                   f"{n}: visible-face recall at issue 27's harsh levels, mean over the effects", fmt="{:.3f}",
                   **({"target": HARSH_TARGET, "op": ">="} if n == FIDTRACK else {}))
    rec.figure("peer_failures", len(failures), "effect and level where fidtrack is below the best peer (recall, "
               "wrong ids or corner median)", fmt="{:d}", target=0, op="<=")


def main(argv=None, record: bool = False) -> int:
    """The bench; ``record`` (when run as a script) writes bench/results/bench_robustness.json."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=None, help="rendered envelope frames (default 48; --quick 12)")
    ap.add_argument("--clutter", type=int, default=None,
                    help="rendered clutter frames for the false-id count (default 300; --quick 40; issue 27's "
                         "acceptance: 2000)")
    ap.add_argument("--no-real", action="store_true", help="leave the shared real photos out")
    ap.add_argument("--plots", type=Path, default=None, help="a folder for one plot per effect")
    ap.add_argument("--cache", type=Path, default=None, help="keep / reuse the rendered envelope here")
    ap.add_argument("--json", type=Path, default=None, help="write every figure here")
    ap.add_argument("--quick", action="store_true", help="12 frames, 40 clutter frames (for the tests)")
    args = ap.parse_args(argv)
    args.frames = args.frames or (12 if args.quick else 48)
    args.clutter = args.clutter if args.clutter is not None else (40 if args.quick else 300)
    import bench_roi
    from record import Results

    rec = Results(__file__)

    frames = bench_roi.envelope_frames(args.frames, args.cache)
    dets = detectors()
    res = run_effects(frames, dets)
    names = list(dets)
    peers = names[1:]
    failures = []
    print(f"rendered envelope, {len(frames)} frames 640x480, each effect of bench/degrade.py at 4 severities")
    for eff, rows in res.items():
        print(f"\n{eff} ({degrade.UNITS[eff]})")
        print(f"{'severity':>9s} {'detector':32s} {'recall':>7s} {'wrong':>5s} {'corner med':>10s} {'p95':>7s} "
              f"{'ms':>6s}")
        for sev, row in rows.items():
            for name in names:
                s = row[name]
                print(f"{sev:>9g} {name:32s} {s['recall']:7.3f} {s['wrong']:5d} {s['corner_median']:10.3f} "
                      f"{s['corner_p95']:7.3f} {s['ms']:6.1f}")
            best_recall = max(row[p]["recall"] for p in peers)
            best_corner = min(row[p]["corner_median"] for p in peers)
            me = row[FIDTRACK]
            if me["recall"] < best_recall:
                failures.append(f"{eff} {sev:g}: recall {me['recall']:.3f} < best peer's {best_recall:.3f}")
            if me["wrong"]:
                failures.append(f"{eff} {sev:g}: {me['wrong']} wrong ids")
            if me["corner_median"] > best_corner:
                failures.append(f"{eff} {sev:g}: corner median {me['corner_median']:.3f} > best peer's "
                                f"{best_corner:.3f} px")
    print(f"\nharshest level with recall >= {RECALL_OK}:")
    print(f"{'effect':14s} " + " ".join(f"{n[:20]:>20s}" for n in names))
    harshest = {}
    for eff, rows in res.items():
        harshest[eff] = {n: harshest_ok(rows, n) for n in names}
        print(f"{eff:14s} " + " ".join(f"{'none' if v is None else format(v, 'g'):>20s}" for v in
                                       harshest[eff].values()))
    harsh = {n: {eff: res[eff][degrade.HARSH[eff]][n]["recall"] for eff in res} for n in names}
    print("\nvisible-face recall at issue 27's harsh levels (" +
          ", ".join(f"{e} {degrade.HARSH[e]:g}" for e in degrade.EFFECTS) + "):")
    for n in names:
        print(f"  {n:32s} mean {np.mean(list(harsh[n].values())):.3f}  (" +
              ", ".join(f"{e} {v:.2f}" for e, v in harsh[n].items()) + ")")
    mean_harsh = float(np.mean(list(harsh[FIDTRACK].values())))
    rec.figure("frames", len(frames), "rendered envelope frames", fmt="{:d}")
    record_figures(rec, res, names, harshest, harsh, failures)
    out = {"frames": len(frames), "effects": {e: {str(s): r for s, r in rows.items()} for e, rows in res.items()},
           "harshest_ok": harshest, "harsh_recall": harsh, "fidtrack_vs_peers_failures": failures}
    n, false = clutter_ids(args.clutter, dets[FIDTRACK])
    print(f"\nclutter: {n} rendered frames, each at one harsh effect in turn: {false} ids read by fidtrack (all false)")
    out["clutter"] = {"frames": n, "false_ids": false}
    rec.figure("clutter_frames", n, "rendered clutter frames, each at one harsh effect", fmt="{:d}")
    rec.figure("clutter_false", false, "ids fidtrack reads on the clutter frames (all false)", fmt="{:d}", target=0,
               op="<=")
    real = {} if args.no_real else real_sets(detectors("tag16h5"), dets)
    out["real"] = real
    if "field" in real:
        print("\nfield-2023 (tag16h5, 5 photos): real codes found / 15, false ids")
        for name, s in real["field"].items():
            print(f"  {name:32s} {s['found']:3d} / {s['real']}  false ids {s['wrong']}")
            k = DET_KEYS[name]
            rec.figure(f"field_{k}_found", s["found"], f"field-2023, {name}: real codes found", fmt="{:d}",
                       **({"target": s["real"], "op": ">="} if name == FIDTRACK else {}))
            rec.figure(f"field_{k}_false", s["wrong"], f"field-2023, {name}: false ids", fmt="{:d}",
                       **({"target": 0, "op": "<="} if name == FIDTRACK else {}))
        rec.figure("field_real", real["field"][FIDTRACK]["real"], "field-2023: real codes (its README)", fmt="{:d}")
    if "duckietown" in real:
        print("Duckietown photos (AprilTag 3's corners as the reference): recall, corner agreement median (px)")
        for name, s in real["duckietown"].items():
            print(f"  {name:32s} {s['recall']:.3f} ({round(s['recall'] * s['visible'])} / {s['visible']})  "
                  f"{s['corner_median']:.3f}")
            k = DET_KEYS[name]
            rec.figure(f"duck_{k}_found", round(s["recall"] * s["visible"]), f"Duckietown, {name}: faces found",
                       fmt="{:d}", **({"target": s["visible"], "op": ">="} if name == FIDTRACK else {}))
            rec.figure(f"duck_{k}_corner", s["corner_median"], f"Duckietown, {name}: corner agreement with "
                       "AprilTag 3, median", unit="px", fmt="{:.3f}")
        rec.figure("duck_visible", real["duckietown"][FIDTRACK]["visible"], "Duckietown: visible faces", fmt="{:d}")
    if "turntable" in real:
        print("turntable (dt-rotation): the tag found in ... of 7 photos")
        for name, s in real["turntable"].items():
            print(f"  {name:32s} {s['found']} / {s['photos']}")
            rec.figure(f"turn_{DET_KEYS[name]}_found", s["found"], f"turntable, {name}: photos with the tag found",
                       fmt="{:d}", **({"target": 7, "op": ">="} if name == FIDTRACK else {}))
        rec.figure("turn_photos", real["turntable"][FIDTRACK]["photos"], "turntable photos", fmt="{:d}")
    verdicts = {
        "fidtrack >= best peer at every effect and level (recall, 0 wrong ids, corner median)": not failures,
        f"harsh-level recall averaged over the effects >= {HARSH_TARGET} ({mean_harsh:.3f})": mean_harsh >= HARSH_TARGET,
        f"0 false ids on {n} clutter frames ({false})": false == 0,
    }
    if "field" in real:
        f = real["field"][FIDTRACK]
        verdicts[f"field photos: all 15 real codes and 0 false ids ({f['found']} / 15, {f['wrong']})"] = \
            f["found"] == 15 and f["wrong"] == 0
    if "duckietown" in real:
        d = real["duckietown"][FIDTRACK]
        verdicts[f"Duckietown 56 / 56 ({round(d['recall'] * d['visible'])} / {d['visible']})"] = d["recall"] >= 1.0
    if "turntable" in real:
        t = real["turntable"][FIDTRACK]
        verdicts[f"turntable 7 / 7 ({t['found']} / {t['photos']})"] = t["found"] == t["photos"] == 7
    print("\nacceptance (issue 27):")
    acc = []
    for k, ok in verdicts.items():
        print(f"  {k}: {'met' if ok else 'not met'}")
        acc.append([k, "met" if ok else "not met"])
    rec.table("acceptance", ["target (issue 27)", "verdict"], acc)
    for f in failures:
        print(f"    below the best peer: {f}")
    out["verdicts"] = verdicts
    if args.plots is not None:
        plot(res, args.plots)
        print(f"plots: {args.plots}/robustness_<effect>.png")
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1, default=float))
    if record:
        rec.write()
    return 0


if __name__ == "__main__":
    sys.exit(main(record=True))
