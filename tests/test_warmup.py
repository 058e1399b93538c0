"""A run that looks hung no more: the kernels' one-time compile is announced once, before it happens, and kept
out of every recorded time; the SLAM back end says when it runs after the bar's 100 %."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

MESSAGE = "compiling the compiled kernels (once, ~"


@pytest.fixture(scope="module")
def frames(tmp_path_factory, renderer, spec):
    """Nine rendered frames (0.25 s at 30 Hz) of the standard scenario, named by their times."""
    from fidtrack.render.effects import CAMERA_LIKE
    from fidtrack.render.world import render_leader
    from fidtrack.vision.camera.model import CameraModel
    from fidtrack.vision.track.scenarios import load_scenario
    from fidtrack.vision.track.simulate import scenario_poses

    renderer.set_camera(CameraModel.default())
    d = tmp_path_factory.mktemp("warm") / "frames"
    d.mkdir()
    rng = np.random.default_rng(3)
    for k, (t, leader, follower) in enumerate(scenario_poses(load_scenario("standard").with_(duration=0.25))):
        cv2.imwrite(str(d / f"{t:.6f}.png"), render_leader(renderer, spec, 0, leader, follower, CAMERA_LIKE, rng))
    return d


def _live(frames, out, cache):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    return subprocess.run([sys.executable, "-m", "fidtrack.vision.app.cli", "live", "--source", str(frames),
                           "--no-roi", "--out", str(out)], env=env, capture_output=True, text=True, timeout=600)


def test_the_compile_is_announced_once_and_in_no_frames_time(frames, tmp_path):
    """With an empty numba cache (``NUMBA_CACHE_DIR`` a new folder): the line once on stderr, before the first
    frame's work; the first frame's refine time of the order of the others' (it was 585 ms against ~1 ms when
    the compile fell into it). A second run loads the cache: no line."""
    r = _live(frames, tmp_path / "a.jsonl", tmp_path / "cache")
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stderr.count(MESSAGE) == 1, r.stderr
    recs = [json.loads(x) for x in (tmp_path / "a.jsonl").read_text().splitlines()]
    assert len(recs) == 9 and all(rec["ok"] for rec in recs)
    refine = [rec["timings_ms"]["refine"] for rec in recs]
    others = float(np.median(refine[1:]))
    print("refine ms per frame:", refine)
    assert refine[0] < 5 * max(others, 0.2), refine
    r = _live(frames, tmp_path / "b.jsonl", tmp_path / "cache")
    assert r.returncode == 0 and MESSAGE not in r.stderr, r.stderr


def test_warm_up_runs_once_per_process_and_is_quiet_when_cached(capsys):
    from fidtrack.vision.app import warmup

    warmup._READY = False
    warmup.warm_up()  # compiled (or loaded) here, whatever the cache held
    assert warmup.compiled_kernels_cached()
    capsys.readouterr()
    warmup._READY = False
    warmup.warm_up()
    assert MESSAGE not in capsys.readouterr().err  # the cache holds them: nothing to announce
    assert warmup.warm_up() == 0.0  # a second call in the process does nothing


def test_slam_says_when_its_back_end_runs_after_the_bar(tmp_path, capsys):
    from fidtrack.render.laser import Laser, simulate_office
    from fidtrack.vision.app.slam_run import run_log
    from tests.test_slam import _write_carmen

    run = simulate_office(30.0, seed=1, laser=Laser(n_beams=181))
    log = tmp_path / "syn.log"
    _write_carmen(log, run.ranges, 180, run.odom, run.times + 1000.0)
    s = run_log(log, tmp_path / "out", fusion="ekf", progress=True, plots=False, frontend="lines")
    err = capsys.readouterr().err.splitlines()
    start = [k for k, x in enumerate(err) if x.startswith("slam: back end: loop closures and the pose graph over "
                                                          f"{s['scans']} scans")]
    done = [x for x in err if x.startswith("slam: back end done in ")]
    assert len(start) == 1 and len(done) == 1, err
    assert float(done[0].split()[-2]) == pytest.approx(s["graph"]["seconds"], abs=0.05)
