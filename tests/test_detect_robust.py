"""The detector under real-camera degradations (issue 27, point 2; issue 30, point 4): codes cut by the image
border, blurred, low-contrast and over-exposed codes, the false-id guard, refinement failures flagged and
counted, the per-face quality in the corner-noise model, pose failures in ``detect``'s summary.

References: the rendered truth (ids, corners), AprilTag 3 on the same frames, the shared field photos' README
(the 15 real codes), Monte Carlo-free measured errors of the faces themselves.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from fidtrack.assets import DEFAULT_CAMERA
from fidtrack.vision.app.cli import main
from fidtrack.vision.detect.detector import Detector

REPO = Path(__file__).resolve().parents[1]
FIELD = REPO.parent / "shared" / "data" / "real" / "field-2023"


def _bench(name):
    spec = importlib.util.spec_from_file_location(name, REPO / "bench" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    import sys

    sys.path.insert(0, str(REPO / "bench"))
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def env(renderer, spec):
    """29 rendered envelope frames (every fifth) (noise 2, blur 0.5 px): grey image, all ids, visible faces' true corners."""
    import cv2

    from fidtrack.render.effects import Effects, apply_effects
    from fidtrack.render.scenes import envelope_world
    from fidtrack.vision.camera.model import CameraModel

    cam = CameraModel.default()
    renderer.set_camera(cam)
    out = []
    for i in range(0, 144, 5):
        fr = renderer.render(envelope_world(i, 0, cam, spec))
        img = apply_effects(fr.image, Effects(noise_sigma=2.0, blur_sigma=0.5), np.random.default_rng([0, i, 1]))
        out.append({"gray": cv2.cvtColor(img, cv2.COLOR_RGB2GRAY),
                    "all_ids": {m["marker_id"] for m in fr.truth["markers"]},
                    "markers": {m["marker_id"]: np.asarray(m["corners"]) for m in fr.truth["markers"] if m["visible"]}})
    return out


@pytest.fixture(scope="module")
def det(spec):
    return Detector(registry=spec)


# ---- the degradations of the bench: each against its own analytic reference ------------------------------
def test_degradations_match_their_definitions():
    degrade = _bench("degrade")
    for L, a in ((9, 0.0), (6, 0.7), (12, 2.0)):
        k = degrade.motion_kernel(L, a)
        n = k.shape[0]
        yy, xx = np.mgrid[0:n, 0:n] - (n - 1) / 2
        t = xx * np.cos(a) + yy * np.sin(a)
        # a box of length L along the motion: variance L^2 / 12 (plus the bilinear spread, 1/6 px^2 at most)
        var = float((k * t**2).sum())
        assert abs(var - L**2 / 12) < 0.2 + 0.05 * L, (L, var)
        assert abs(k.sum() - 1) < 1e-12
    g = np.full((40, 40), 200, np.uint8)
    dark = degrade.degrade(g, "shadow", 0.3, np.random.default_rng(0))
    vals = set(np.unique(dark))
    assert vals == {200, round(200 * 0.3 ** (1 / 2.2))}  # linear-light fraction 0.3, gamma 2.2
    assert degrade.degrade(g, "overexposure", 2.0, np.random.default_rng(0)).max() == 255  # clipped whites
    import cv2

    img = np.random.default_rng(1).integers(0, 256, (48, 64)).astype(np.uint8)
    ref = cv2.imdecode(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 30])[1], cv2.IMREAD_GRAYSCALE)
    assert np.array_equal(degrade.degrade(img, "jpeg", 30, np.random.default_rng(0)), ref)
    n = degrade.degrade(np.full((200, 200), 128, np.uint8), "noise", 12, np.random.default_rng(2)).astype(float)
    assert abs(n.std() - 12) < 0.3  # 40000 samples: the std's own spread is 0.04


# ---- cut codes -------------------------------------------------------------------------------------------
def _big_faces(env, min_side=45.0):
    from fidtrack.vision.pose.corner_noise import face_geometry

    out = []
    for f in env:
        for mid, c in f["markers"].items():
            side, cos_v = face_geometry(c)
            if side >= min_side and cos_v > 0.75:
                out.append((f, mid, c))
    return out


DIRECTIONS = [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (1, -1), (-1, 1), (1, 1)]


def _crop_to(gray, c, d, depth):
    """A crop of ``gray`` whose border in direction ``d`` (dx, dy) lies ``depth`` px inside the face's outer
    edge (negative: outside it), 60 px of margin elsewhere; returns the crop and its origin."""
    H, W = gray.shape
    lo, hi = c.min(0), c.max(0)
    x0, y0, x1, y1 = max(0, int(lo[0] - 60)), max(0, int(lo[1] - 60)), min(W, int(hi[0] + 61)), min(H, int(hi[1] + 61))
    if d[0] < 0:
        x0 = int(round(lo[0] + 0.5 + depth))
    if d[0] > 0:
        x1 = int(round(hi[0] + 0.5 - depth))
    if d[1] < 0:
        y0 = int(round(lo[1] + 0.5 + depth))
    if d[1] > 0:
        y1 = int(round(hi[1] + 0.5 - depth))
    return np.ascontiguousarray(gray[y0:y1, x0:x1]), np.array([x0, y0], float)


def test_codes_touching_or_crossing_the_border_are_read_and_flagged_cut(env, det):
    """Every border and corner, six large faces: a face whose outer edge touches the border is read with its
    true id and flagged ``cut``; one whose black border cell is cut by a third of a cell is read less often;
    one cut into its data cells is not read. Never a wrong id; every face read at a border is flagged."""
    faces = _big_faces(env)[:6]
    assert len(faces) == 6
    n = {0: [0, 0], 1: [0, 0], 2: [0, 0]}  # depth -> [read, flagged cut]
    for f, mid, c in faces:
        cell = float(np.linalg.norm(c[1] - c[0])) / det.family.cells
        for d in DIRECTIONS:
            for k, depth in enumerate((0.0, cell / 3, 2.5 * cell)):
                g, off = _crop_to(f["gray"], c, d, depth)
                got = {x.marker_id: x for x in det.detect(g).faces}
                assert set(got) <= f["all_ids"], "a wrong id on a cut code"
                if mid in got:
                    n[k][0] += 1
                    n[k][1] += got[mid].cut
                    far = np.linalg.norm(got[mid].corners - (c - off), axis=1)
                    assert np.min(far) < 1.2  # a corner away from the cut near the truth (measured: 0.55 px at worst)
    # measured (48 crops each): touching 42 read, all flagged (before: 0 of 24: OpenCV refused candidates
    # within 3 px of the border); a third of the border cell cut: 8; into the data cells: 0
    assert n[0][0] >= 36 and n[0][1] == n[0][0]
    assert n[1][0] >= 4 and n[1][1] == n[1][0]
    assert n[2][0] == 0


def test_a_face_in_the_middle_is_not_cut(env, det):
    res = det.detect(env[0]["gray"])
    assert res.faces and not any(f.cut for f in res.faces if f.corners.min() > 5)
    assert res.counts["faces_cut"] == sum(f.cut for f in res.faces)


# ---- blur, contrast, over-exposure: against the truth and AprilTag 3 on the same frames -----------------
@pytest.mark.parametrize("effect,severity,as_peer", [("defocus", 1.8, True), ("contrast", 0.15, True),
                                                     ("overexposure", 2.0, True)])
def test_degraded_codes_are_read_as_well_as_apriltag3(env, det, effect, severity, as_peer):
    degrade = _bench("degrade")
    from fidtrack.vision.detect.backends import APRILTAG_TO_FIDTRACK, _safe_apriltag_detector

    at = _safe_apriltag_detector()(families="tag36h11", nthreads=1, quad_decimate=1.0)
    visible = ours = theirs = 0
    for i, f in enumerate(env):
        g = degrade.degrade(f["gray"], effect, severity, np.random.default_rng([27, i]), list(f["markers"].values()))
        got = {x.marker_id for x in det.detect(g).faces}
        assert got <= f["all_ids"], "a wrong id"
        ref = {t.tag_id for t in at.detect(g)}
        visible += len(f["markers"])
        ours += len(got & set(f["markers"]))
        theirs += len(ref & set(f["markers"]))
    assert list(APRILTAG_TO_FIDTRACK)  # the peer's corners are not compared here (bench_robustness does)
    # measured on these 29 frames (fidtrack vs AprilTag 3 quad_decimate 1): defocus 0.857 vs 0.757, contrast 1.0
    # vs 1.0, over-exposure 2 stops 0.914 vs 0.900 (0.886 without the large clipped candidates' rescue); a hard
    # shadow at 30 % light is not here: 0.971 vs 0.986 (issue 27 stays open there)
    assert ours >= 0.8 * visible, (ours, theirs, visible)
    if as_peer:
        assert ours >= theirs, (ours, theirs, visible)


def test_blurred_codes_are_rescued_and_counted(env, det):
    """Defocus sigma 1.8 px: faces read only on the enhanced crop are flagged ``rescued``, counted, true ids."""
    degrade = _bench("degrade")
    rescued = 0
    for i, f in enumerate(env):
        g = degrade.degrade(f["gray"], "defocus", 1.8, np.random.default_rng([27, i]), list(f["markers"].values()))
        res = det.detect(g)
        assert res.counts["faces_rescued"] == sum(x.rescued for x in res.faces)
        rescued += sum(x.rescued and x.marker_id in f["markers"] for x in res.faces)
    assert rescued >= 2  # measured: 4 on these frames (0 without the rescue)


def test_clean_frames_are_not_enhanced(env):
    from fidtrack.vision.detect.backends import HybridBackend, crop_degradation, enhance_crop

    for f in env[:6]:
        for c in f["markers"].values():
            lo, hi = np.floor(c.min(0)).astype(int) - 6, np.ceil(c.max(0)).astype(int) + 6
            crop = f["gray"][max(lo[1], 0):hi[1], max(lo[0], 0):hi[0]]
            rng, sharp = crop_degradation(crop)
            # measured on clean faces: range ~221 grey levels, sharpness ~0.44 /px
            assert rng >= HybridBackend.LOW_RANGE and sharp >= HybridBackend.BLUR_SHARPNESS, (rng, sharp)
            assert enhance_crop(crop) is None


@pytest.mark.skipif(not FIELD.is_dir(), reason=f"the shared field photos are in {FIELD} (absent here)")
def test_field_photos_all_real_codes_and_no_false_id():
    import cv2

    real = _bench("bench_robustness").FIELD_REAL  # the README's table
    d = Detector(family="tag16h5")
    found = wrong = 0
    for name, ids in real.items():
        got = [x.marker_id for x in d.detect(cv2.imread(str(FIELD / name), cv2.IMREAD_GRAYSCALE)).faces]
        found += len(ids & set(got))
        wrong += sum(i not in ids for i in got)
    assert (found, wrong) == (15, 0)  # before the guard: 15 and 1 false id (3 with the rescue unguarded)


# ---- refinement failures and the per-face quality ----------------------------------------------------------
def test_refinement_failures_are_flagged_and_counted(spec):
    from fidtrack.vision.detect.backends import RawMarker
    from fidtrack.vision.detect.detector import Detections
    from fidtrack.vision.detect.refine import refine_quads_status

    g = np.full((120, 120), 200, np.uint8)
    g[30:90, 30:90] = 30
    square = np.array([[29.5, 29.5], [89.5, 29.5], [89.5, 89.5], [29.5, 89.5]])
    off = square + np.array([[1.2, -0.8], [-0.6, 1.0], [0.9, 0.7], [-1.1, -0.5]])
    flat = np.array([[5, 5], [25, 5], [25, 25], [5, 25]], float)  # nothing there
    c, st, sc = refine_quads_status(g, np.stack([off, flat]))
    assert st == ["refined", "failed"]
    assert np.abs(c[0] - square).max() < 0.05  # the truth of the drawn square
    assert np.array_equal(c[1], flat)  # the input kept, flagged
    assert sc[0] < 0.05 and np.isnan(sc[1])
    # 0.7 of the square about its centre, profiles of a whole cell's reach (cells=1): the fit reaches the square,
    # 9 * sqrt(2) = 12.7 px from each corner, more than a quarter of the 42 px side: ran away, the input kept
    small = 59.5 + (square - 59.5) * 0.7
    c2, st2, sc2 = refine_quads_status(g, small[None], cells=1)
    assert st2 == ["ran away"] and np.array_equal(c2[0], small) and np.isnan(sc2[0])
    d = Detector(registry=spec)
    raw = d.refine_corners(g, [RawMarker(0, q, 1.0, "confidence", None, "test") for q in (off, flat)])
    raw.append(RawMarker(1, small, 1.0, "confidence", None, "test", refine=st2[0]))
    faces = [d.face(m) for m in raw]
    counts = Detections(faces, 120, 120).counts
    assert counts["refine_failed"] == 1 and counts["refine_ran_away"] == 1
    assert [f.to_dict()["refine"] for f in faces] == ["refined", "failed", "ran away"]


def test_unrefined_faces_get_the_unrefined_noise(env, spec):
    """A face whose refinement failed is weighed with the unrefined corners' noise: against the errors of
    faces decoded without refinement on these frames (measured 0.48 px per axis)."""
    from fidtrack.vision.pose.corner_noise import UNREFINED_SIGMA_PX, face_sigma

    raw = Detector(registry=spec, refine=False)
    e = [((x.corners - f["markers"][x.marker_id]) ** 2).mean() for f in env for x in raw.detect(f["gray"]).faces
         if x.marker_id in f["markers"]]
    meas = float(np.sqrt(np.mean(e)))
    assert 0.6 < meas / UNREFINED_SIGMA_PX < 1.6, meas
    c = next(iter(env[0]["markers"].values()))
    assert face_sigma(c, "failed") == face_sigma(c, "ran away") == UNREFINED_SIGMA_PX
    assert face_sigma(c) < 0.2 * UNREFINED_SIGMA_PX


def test_edge_quality_follows_the_measured_error(env, det):
    """Over-exposed by 2 stops (clipped whites): the predicted sigma with the edge-quality term is nearer the
    measured error than the geometric model's; clean faces keep about the model's sigma. (Under noise 12 the
    term over-predicts: measured / predicted mean squared error 7.6 with the model alone, 0.02 with the term.)"""
    degrade = _bench("degrade")
    from fidtrack.vision.pose.corner_noise import detection_sigma, face_sigma

    def ratios(effect, sev):
        m, q = [], []
        for i, f in enumerate(env):
            g = f["gray"] if effect is None else degrade.degrade(f["gray"], effect, sev, np.random.default_rng([27, i]),
                                                                 list(f["markers"].values()))
            for x in det.detect(g).faces:
                if x.marker_id in f["markers"] and x.refine == "refined":
                    msq = float(((x.corners - f["markers"][x.marker_id]) ** 2).mean())
                    m.append(msq / face_sigma(x.corners) ** 2)
                    q.append(msq / detection_sigma(x) ** 2)
        return np.mean(m), np.mean(q)

    clean_m, clean_q = ratios(None, 0)
    assert abs(clean_q / clean_m - 1) < 0.15  # measured 0.881 / 0.948: 0.93
    m, q = ratios("overexposure", 2.0)
    assert abs(np.log(q)) < 0.3 * abs(np.log(m)), (m, q)  # measured: 701 -> 2.17 (log 6.55 -> 0.78)


# ---- pose failures in detect's summary -------------------------------------------------------------------
def test_detect_counts_pose_failures_in_its_summary_and_exit(env, tmp_path, capsys, monkeypatch):
    import cv2

    from fidtrack.vision.errors import GeometryError
    from fidtrack.vision.pose import marker as marker_mod

    img = tmp_path / "frame.png"
    cv2.imwrite(str(img), env[0]["gray"])
    out = tmp_path / "d.jsonl"
    assert main(["detect", str(img), "--calib", str(DEFAULT_CAMERA), "--marker-size", "0.05", "--out",
                 str(out)]) == 0
    assert "0 robot and 0 marker pose failure(s)" in capsys.readouterr().err

    def boom(*a, **k):
        raise GeometryError("planted failure")

    monkeypatch.setattr(marker_mod, "marker_pose", boom)
    out2 = tmp_path / "e.jsonl"
    assert main(["detect", str(img), "--calib", str(DEFAULT_CAMERA), "--marker-size", "0.05", "--out",
                 str(out2)]) == 1
    err = capsys.readouterr().err
    n = len(json.loads(out2.read_text().splitlines()[0])["markers"])
    assert n > 0 and f"0 robot and {n} marker pose failure(s)" in err and "planted failure" in err


# ---- the bench itself ---------------------------------------------------------------------------------------
def test_bench_robustness_quick_runs(tmp_path, capsys):
    bench = _bench("bench_robustness")
    out = tmp_path / "r.json"
    assert bench.main(["--quick", "--frames", "3", "--clutter", "7", "--no-real", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "harshest level with recall >= 0.99" in text and "acceptance (issue 27)" in text
    r = json.loads(out.read_text())
    assert set(r["effects"]) == set(_bench("degrade").EFFECTS)
    assert all(len(v) >= 4 for v in r["effects"].values())  # four severities or more per effect
    assert r["clutter"]["frames"] == 7 and r["clutter"]["false_ids"] == 0
