"""Frame sources, faults and the live loop (no camera hardware: folders, video files, fakes, the renderer)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from fidtrack.vision.app.live import FrameSizeError, load_odometry, run_live
from fidtrack.vision.app.sources import (
    CaptureSource,
    FolderSource,
    Frame,
    Retrying,
    SourceEnded,
    SourceError,
    SourceOpenError,
    SourceReadError,
    open_source,
    timestamp_from_name,
)
from fidtrack.vision.camera.model import CameraModel


def _png(path, img):
    import cv2

    cv2.imwrite(str(path), img)


def test_timestamps_from_names():
    assert timestamp_from_name("12.5") == 12.5
    assert timestamp_from_name("1700000000123") == pytest.approx(1700000000.123)
    assert timestamp_from_name("1700000000123456789") == pytest.approx(1700000000.123456789)
    assert timestamp_from_name("frame_01") is None


def test_folder_source_orders_by_name_and_times_by_name_or_mtime(tmp_path):
    img = np.full((48, 64), 200, np.uint8)
    for name in ("2.0.png", "0.5.png", "1.0.png"):
        _png(tmp_path / name, img)
    src = FolderSource(tmp_path)
    ts = [src.read().t for _ in range(3)]
    assert ts == [0.5, 1.0, 2.0]
    with pytest.raises(SourceEnded):
        src.read()
    other = tmp_path / "named"
    other.mkdir()
    for k, name in enumerate(("b.png", "a.png")):
        _png(other / name, img)
        os.utime(other / name, (100.0 + k, 100.0 + k))
    src = FolderSource(other)
    f = src.read()
    assert f.name == "a.png" and f.t == 101.0


def test_video_file_ends_cleanly_and_bad_sources_are_refused(tmp_path):
    import cv2

    path = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    for k in range(5):
        w.write(np.full((48, 64, 3), 40 * k, np.uint8))
    w.release()
    src = CaptureSource(str(path))
    frames = []
    try:
        with pytest.raises(SourceEnded):
            while True:
                frames.append(src.read())
    finally:
        src.close()  # release the capture (and its decoder threads) here, not at some later collection
    assert len(frames) == 5 and frames[1].t == pytest.approx(1 / 30)
    for bad in (str(tmp_path / "missing.avi"), str(tmp_path / "missing.bag"), "missing.mp4"):
        with pytest.raises(SourceOpenError, match="no such file"):
            open_source(bad)
    with pytest.raises(SourceOpenError):
        open_source(str(tmp_path))  # a folder without images


class _Flaky:
    """Frames of a fixed image; reads listed in ``fail_at`` fail (``forever`` from ``die_at`` on)."""

    def __init__(self, img, n, fail_at=(), die_at=None):
        self.img, self.n, self.fail_at, self.die_at = img, n, set(fail_at), die_at
        self.i = self.calls = 0
        self.closed = False

    def read(self):
        self.calls += 1
        if self.die_at is not None and self.i >= self.die_at:
            raise SourceReadError("camera unplugged")
        if self.calls in self.fail_at:
            raise SourceReadError("timeout")
        if self.i >= self.n:
            raise SourceEnded
        self.i += 1
        return Frame(self.img, (self.i - 1) / 30, self.i - 1, f"{self.i - 1}")

    def close(self):
        self.closed = True


@pytest.fixture(scope="module")
def leader_frame(renderer, spec):
    from fidtrack.render.effects import Effects
    from fidtrack.render.world import Robot, World
    from fidtrack.vision.geometry.transforms import planar_T

    cam = CameraModel.default()
    world = World(robots=(Robot(0, planar_T(1.1, 0.05, 0.1), spec),))
    return renderer.render(world, Effects(), np.random.default_rng(0)).image[:, :, ::-1].copy(), cam


def test_a_source_failing_mid_stream_is_retried_and_the_run_goes_on(tmp_path, leader_frame, spec):
    img, cam = leader_frame
    sleeps = []
    src = Retrying(_Flaky(img, 6, fail_at={3, 4}), max_retries=3, sleep=sleeps.append)
    s = run_live(src, cam, spec, out=tmp_path / "r.jsonl", log=None)
    lines = [json.loads(x) for x in (tmp_path / "r.jsonl").read_text().splitlines()]
    assert s["frames"] == 6 and s["retries"] == 2 and len(lines) == 6
    assert sleeps == [0.05, 0.1]  # exponential back-off
    assert all(r["robots"] and r["robots"][0]["filter"]["x"] for r in lines)
    assert src.source.closed


def test_a_source_that_never_recovers_ends_clearly_with_results_kept(tmp_path, leader_frame, spec):
    img, cam = leader_frame
    src = Retrying(_Flaky(img, 100, die_at=4), max_retries=2, sleep=lambda s: None)
    with pytest.raises(SourceError, match="stopped delivering: camera unplugged"):
        run_live(src, cam, spec, out=tmp_path / "r.jsonl", log=None)
    lines = (tmp_path / "r.jsonl").read_text().splitlines()
    assert len(lines) == 4 and json.loads(lines[-1])["frame"] == 3


def test_a_frame_of_the_wrong_size_is_an_error_that_says_so(tmp_path, spec):
    cam = CameraModel.default()
    src = _Flaky(np.zeros((100, 120, 3), np.uint8), 3)
    with pytest.raises(FrameSizeError, match="120x100 but the calibration is for 640x480"):
        run_live(src, cam, spec, out=tmp_path / "r.jsonl", log=None)


def test_odometry_file(tmp_path):
    p = tmp_path / "o.csv"
    p.write_text("t,v2,w2\n0.1,0.3,0.0\n0.0,0.2,0.1\n")
    t, u = load_odometry(p)
    assert t.tolist() == [0.0, 0.1] and u[0].tolist() == [0.2, 0.1]
    p.write_text("time,v\n1,2\n")
    from fidtrack.vision.errors import UsageError

    with pytest.raises(UsageError, match="columns"):
        load_odometry(p)


def test_live_on_a_video_of_a_rendered_run_matches_track(tmp_path, renderer, spec):
    """A rendered leader-follower run (fidtrack track's code path, its frames kept) encoded to MJPG and run
    through the live loop with the follower's logged inputs: the same DUKF estimates within what
    compression changes (e12 RMSE difference <= 0.2 mm; measured 0.084 mm over the 61 frames of 2 s lined up
    by frame index, 0.079 mm over 121 frames of 4 s, where lining them up by list position gave 0.096 mm)."""
    import csv

    import cv2

    from fidtrack.vision.app.rendered_measurements import RenderedMeasurements
    from fidtrack.vision.app.track_run import run_track
    from fidtrack.vision.track.scenarios import load_scenario

    cam = CameraModel.default()
    sc = load_scenario("standard").with_(duration=2.0)
    frames = tmp_path / "frames"
    run_track(sc, tmp_path / "trk", ("dukf",), source=RenderedMeasurements(renderer, cam, spec, save_dir=frames),
              plots=False)
    video = tmp_path / "run.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), sc.camera_rate, (cam.width, cam.height))
    for p in sorted(frames.iterdir()):
        w.write(cv2.imread(str(p)))
    w.release()
    s = run_live(Retrying(CaptureSource(str(video))), cam, spec, "dukf", out=tmp_path / "live.jsonl",
                 odometry=load_odometry(tmp_path / "trk" / "steps.csv"), log=None)
    assert s["frames"] == len(list(frames.iterdir()))
    rows = list(csv.DictReader((tmp_path / "trk" / "steps.csv").open()))
    live = [json.loads(x) for x in (tmp_path / "live.jsonl").read_text().splitlines()]
    # lined up by frame: the track's step k rendered frame k (its saved file k), the live loop's line "frame" k
    e_trk = {k: float(r["dukf_e"]) for k, r in enumerate(rows) if r.get("dukf_e")}
    t_trk = {k: float(r["t"]) for k, r in enumerate(rows)}

    def by_frame(lines):
        return {r["frame"]: r["robots"][0]["filter"]["x"][0] for r in lines if r["ok"] and r["robots"]
                and r["robots"][0]["filter"]}

    e_live = by_frame(live)
    both = sorted(set(e_trk) & set(e_live))
    assert len(both) >= 0.95 * len(rows)
    diff = float(np.sqrt(np.mean([(e_trk[k] - e_live[k]) ** 2 for k in both])))
    print(f"e12 RMSE difference, live on the MJPG video vs track: {1000 * diff:.3f} mm over {len(both)} frames")
    assert diff <= 0.0002, diff
    # the same run from the lossless frame folder (timestamps from the file names) is nearly identical, and its
    # timestamps show the frames lined up: line "frame" k carries step k's time
    s2 = run_live(FolderSource(frames), cam, spec, "dukf", out=tmp_path / "live2.jsonl",
                  odometry=load_odometry(tmp_path / "trk" / "steps.csv"), log=None)
    live2 = [json.loads(x) for x in (tmp_path / "live2.jsonl").read_text().splitlines()]
    assert all(abs(r["t"] - t_trk[r["frame"]]) < 1e-6 for r in live2)
    e2 = by_frame(live2)
    both2 = sorted(set(e_trk) & set(e2))
    assert s2["frames"] == s["frames"] and len(both2) >= len(both)
    assert max(abs(e2[k] - e_trk[k]) for k in both2) < 1e-5


def test_ctrl_c_flushes_the_output_and_exits_0(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "r.jsonl"
    p = subprocess.Popen([sys.executable, "-m", "fidtrack.vision.app.cli", "live", "--source", "render:standard", "--out",
                          str(out)], stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    t0 = time.time()
    while time.time() - t0 < 120 and (not out.exists() or len(out.read_text().splitlines()) < 5):
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    lines = out.read_text().splitlines()
    assert len(lines) >= 5 and all(json.loads(x)["frame"] == k for k, x in enumerate(lines))
    assert "interrupted" in err
