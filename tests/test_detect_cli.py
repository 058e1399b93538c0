"""``fidtrack detect`` on folders: JSON lines, bad files, resume after a kill, exit codes, poses."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fidtrack.assets import DEFAULT_CAMERA, DEFAULT_STRUCTURE
from fidtrack.vision.app.cli import main

VOLATILE = ("ms", "timings_ms")


@pytest.fixture(scope="module")
def frames(renderer, spec, tmp_path_factory):
    from fidtrack.render.effects import Effects
    from fidtrack.vision.app.render_run import render_to_dir
    from fidtrack.vision.camera.model import CameraModel

    d = tmp_path_factory.mktemp("frames")
    renderer.set_camera(CameraModel.default())
    render_to_dir(d, "envelope", 24, 2, CameraModel.default(), spec, Effects(noise_sigma=2.0, blur_sigma=0.5),
                  renderer=renderer)
    return d


def records(path):
    out = []
    for line in path.read_text().splitlines():
        rec = json.loads(line)
        for k in VOLATILE:
            rec.pop(k, None)
        out.append(rec)
    return out


def canon(recs):
    return sorted(json.dumps(r, sort_keys=True) for r in recs)


def test_detect_folder_writes_one_line_per_image(frames, tmp_path, capsys):
    out = tmp_path / "r.jsonl"
    assert main(["detect", str(frames), "--structure", str(DEFAULT_STRUCTURE), "--out", str(out)]) == 0
    recs = records(out)
    assert len(recs) == 24 and all(r["ok"] for r in recs)
    truth = {json.loads(l)["image"]: json.loads(l) for l in (frames / "truth.jsonl").read_text().splitlines()}
    for r in recs:
        t = truth[os.path.basename(r["image"])]
        vis = {m["marker_id"] for m in t["markers"] if m["visible"]}
        got = {m["marker_id"] for m in r["markers"]}
        assert vis <= got and got <= {m["marker_id"] for m in t["markers"]}
        assert r["robots"] and r["robots"][0]["robot_id"] == 0
    err = capsys.readouterr().err
    assert "24 image(s) processed, 0 failed" in err and "non-image file(s) skipped" in err


def test_killed_run_resumes_to_the_same_output(frames, tmp_path):
    full, part = tmp_path / "full.jsonl", tmp_path / "part.jsonl"
    assert main(["detect", str(frames), "--out", str(full)]) == 0
    proc = subprocess.Popen([sys.executable, "-m", "fidtrack.vision.app.cli", "detect", str(frames), "--out", str(part)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while time.time() - t0 < 60:
        if part.exists() and len(part.read_bytes().splitlines()) >= 5:
            break
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_before = len(part.read_text().splitlines())
    assert 1 <= n_before < 24, "the run was not interrupted mid-way"
    # a torn last line as well, as if killed while writing it
    with part.open("a") as fh:
        fh.write('{"image": "' + str(frames / "envelope_000023.png") + '", "ok": tr')
    assert main(["detect", str(frames), "--out", str(part)]) == 0
    a, b = records(full), records(part)
    assert len(b) == 24 and len({r["image"] for r in b}) == 24
    assert canon(a) == canon(b)


def test_rerun_from_another_folder_resumes(frames, tmp_path, monkeypatch, capsys):
    """Relative image paths: the records carry the absolute path, so a rerun from elsewhere skips them all."""
    out = tmp_path / "rel.jsonl"
    monkeypatch.chdir(frames.parent)
    assert main(["detect", frames.name, "--out", str(out)]) == 0
    first = out.read_text()
    assert all(not json.loads(x)["image"].startswith("/") for x in first.splitlines())
    monkeypatch.chdir(tmp_path)
    assert main(["detect", str(frames), "--out", str(out)]) == 0
    assert out.read_text() == first  # nothing reprocessed, nothing appended
    assert "24 already in" in capsys.readouterr().err


def test_a_foreign_line_in_the_middle_is_refused(frames, tmp_path, capsys):
    """A line that is not a record, before the last one, is not silently dropped: the run refuses the file."""
    out = tmp_path / "mixed.jsonl"
    assert main(["detect", str(frames / "envelope_000001.png"), "--out", str(out)]) == 0
    good = out.read_text()
    capsys.readouterr()
    out.write_text("some notes the user kept here\n" + good)
    assert main(["detect", str(frames), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "line 1 is not a result record" in err and len(err.strip().splitlines()) == 1
    assert out.read_text() == "some notes the user kept here\n" + good  # untouched


def test_bad_files_each_give_one_clear_line(frames, tmp_path, capsys):
    import cv2

    d = tmp_path / "mixed"
    d.mkdir()
    shutil.copy(frames / "envelope_000001.png", d / "good.png")
    jpg = cv2.imencode(".jpg", cv2.imread(str(frames / "envelope_000002.png")))[1].tobytes()
    (d / "truncated.jpg").write_bytes(jpg[: len(jpg) // 2])
    (d / "empty.png").write_bytes(b"")
    zero_ihdr = b"\x89PNG\r\n\x1a\n" + b"\x00\x00\x00\rIHDR" + bytes(8) + b"\x08\x00\x00\x00\x00" + bytes(4)
    (d / "zero.png").write_bytes(zero_ihdr + b"\x00\x00\x00\x00IEND\xaeB`\x82")
    (d / "noise.tif").write_bytes(np.random.default_rng(0).bytes(5000))
    (d / "notes.txt").write_text("not an image")
    out = tmp_path / "m.jsonl"
    code = main(["detect", str(d), str(d / "notes.txt"), "--out", str(out)])
    assert code == 1
    recs = {os.path.basename(r["image"]): r for r in records(out)}
    assert set(recs) == {"good.png", "truncated.jpg", "empty.png", "zero.png", "noise.tif", "notes.txt"}
    assert recs["good.png"]["ok"]
    for name, why in [("truncated.jpg", "truncated JPEG"), ("empty.png", "empty"), ("zero.png", "not a readable"),
                      ("noise.tif", "not a readable"), ("notes.txt", "not a readable")]:
        assert recs[name]["ok"] is False and why in recs[name]["error"], (name, recs[name])
    err = capsys.readouterr().err
    assert "Traceback" not in err and "5 failed" in err


def test_a_rerun_processes_failed_images_again(frames, tmp_path, capsys):
    """A failed image replaced by a good one is detected on the rerun; its new line is the last for it."""
    d = tmp_path / "later"
    d.mkdir()
    (d / "later.png").write_bytes(b"not yet an image")
    out = tmp_path / "later.jsonl"
    assert main(["detect", str(d / "later.png"), "--out", str(out)]) == 1
    shutil.copy(frames / "envelope_000001.png", d / "later.png")
    assert main(["detect", str(d / "later.png"), "--out", str(out)]) == 0
    lines = records(out)
    assert [r["ok"] for r in lines] == [False, True] and lines[-1]["markers"]
    assert "1 image(s) processed, 0 failed, 0 already" in capsys.readouterr().err
    assert main(["detect", str(d / "later.png"), "--out", str(out)]) == 0  # now done: skipped
    assert len(records(out)) == 2


@pytest.mark.parametrize("argv, msg", [
    (["--structure", "/nonexistent.yaml"], "cannot read structure spec"),
    (["--marker-size", "0.08"], "needs --calib"),
    (["--calib", str(DEFAULT_CAMERA), "--marker-size", "-1"], "positive"),
    (["--family", "tag99h9"], "unknown marker family"),
    (["--backend", "apriltag3", "--family", "DICT_4X4_50"], "cannot decode"),
    (["--jobs", "0"], "--jobs"),
])
def test_bad_arguments_exit_2(frames, tmp_path, capsys, argv, msg):
    assert main(["detect", str(frames), "--out", str(tmp_path / "x.jsonl")] + argv) == 2
    assert msg in capsys.readouterr().err
    assert not (tmp_path / "x.jsonl").exists()


def test_jobs_give_the_same_records(frames, tmp_path):
    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    assert main(["detect", str(frames), "--structure", str(DEFAULT_STRUCTURE), "--out", str(a)]) == 0
    assert main(["detect", str(frames), "--structure", str(DEFAULT_STRUCTURE), "--out", str(b), "--jobs", "2"]) == 0
    assert canon(records(a)) == canon(records(b))


def test_calib_and_marker_size_add_marker_poses(frames, tmp_path, spec):
    from fidtrack.vision.geometry.transforms import apply_T

    out = tmp_path / "p.jsonl"
    ann = tmp_path / "ann"
    assert main(["detect", str(frames), "--calib", str(DEFAULT_CAMERA), "--marker-size", str(spec.code_size),
                 "--structure", str(DEFAULT_STRUCTURE), "--out", str(out), "--annotate", str(ann)]) == 0
    truth = {json.loads(l)["image"]: json.loads(l) for l in (frames / "truth.jsonl").read_text().splitlines()}
    errs = []
    for r in records(out):
        t = truth[os.path.basename(r["image"])]
        T_cb = np.asarray(t["robots"][0]["T_cam_robot"])
        for m in r["markers"]:
            centre = apply_T(T_cb, spec.code_corners(m["face_index"]).mean(0, keepdims=True))[0]
            T = np.asarray(m["T_cam_marker"])
            errs.append(np.linalg.norm(T[:3, 3] - centre) / np.linalg.norm(centre))
            assert m["reprojection_rms_px"] < 1.0
    assert np.median(errs) < 0.01 and max(errs) < 0.05
    assert len(list(ann.glob("*.png"))) == 24


def test_calibration_size_mismatch_is_a_per_image_error(frames, tmp_path):
    from fidtrack.vision.camera.files import save_camera
    from fidtrack.vision.camera.model import CameraModel

    big = tmp_path / "big.yaml"
    save_camera(CameraModel(K=[[1000, 0, 639.5], [0, 1000, 479.5], [0, 0, 1]], width=1280, height=960), big)
    out = tmp_path / "s.jsonl"
    assert main(["detect", str(frames / "envelope_000000.png"), "--calib", str(big), "--out", str(out)]) == 1
    rec = records(out)[0]
    assert rec["ok"] is False and "640x480 but the calibration is 1280x960" in rec["error"]
