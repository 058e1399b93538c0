"""A run that looks hung no more: the kernels' one-time compile is announced once, before it happens, and kept
out of every recorded time; the SLAM back end says when it runs after the bar's 100 %."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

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


PHOTO = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "duckietown" / "test_image.png"


@pytest.mark.skipif(not PHOTO.exists(), reason="../shared/data/real/duckietown/test_image.png is absent")
def test_detect_with_an_empty_cache_does_not_wait_for_the_compile(tmp_path):
    """``fidtrack detect`` on one photo with an empty numba cache: the compile goes to a background process
    (said in one line with its pid), the photo is detected at once on the interpreted kernels (2.9 s wall at
    load 17, 1.5 s at load 4, against 55 s when the compile ran in the command: the command ends while the
    build still runs, whatever the machine's load), with the same markers and
    corners as the compiled kernels give in this process (0.0 px apart), and the record says ``kernels:
    interpreted``."""
    import signal
    import time

    from fidtrack.vision.app.detect_run import DetectOptions, process_image
    from fidtrack.vision.app import warmup

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "fidtrack.vision.app.cli", "detect", str(PHOTO)], env=env,
                       capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - t0
    lines = [x for x in r.stderr.splitlines() if x.startswith("building the compiled kernels in the background")]
    pid = int(lines[0].split("pid ")[1].split(",")[0]) if lines else None
    try:
        assert r.returncode == 0, r.stderr[-2000:]
        assert len(lines) == 1, r.stderr
        os.kill(pid, 0)  # the build still runs when the command is done: it did not wait for the compile
        print(f"detect with an empty cache: {wall:.1f} s wall")
        rec = json.loads(r.stdout.splitlines()[0])
        assert rec["ok"] and rec["kernels"] == "interpreted"
        warmup.warm_up()
        assert warmup.kernel_mode() == "compiled"
        ref = process_image(PHOTO, DetectOptions())
        assert [m["marker_id"] for m in rec["markers"]] == [m["marker_id"] for m in ref["markers"]]
        for a, b in zip(rec["markers"], ref["markers"]):
            np.testing.assert_allclose(a["corners"], b["corners"], atol=1e-9)
    finally:
        if pid is not None:
            try:
                os.killpg(pid, signal.SIGTERM)  # the build this test started (its own session)
            except ProcessLookupError:
                pass
    import tempfile

    for p in Path(tempfile.gettempdir()).glob("fidtrack-kernels-*.lock"):  # the killed build's lock
        if p.read_text().strip() == str(pid):
            p.unlink()


def test_refresh_swaps_the_compiled_kernels_in_when_the_build_is_done():
    """An interpreted process whose background build has exited: :func:`refresh` reloads the kernels compiled
    (numba dispatchers again, from the cache) and the mode says so; while the build runs it waits."""
    from fidtrack.vision.app import warmup

    warmup._READY = False
    warmup.warm_up()
    warmup._reload_kernels(True)
    warmup._INTERPRETED = True
    assert not hasattr(sys.modules["fidtrack.vision.detect.refine_kernel"].refine_kernel_status, "signatures")
    warmup._BUILDER = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        assert warmup.refresh() is False and warmup.kernel_mode() == "interpreted"
    finally:
        warmup._BUILDER.kill()
        warmup._BUILDER.wait()
    assert warmup.refresh() is True and warmup.kernel_mode() == "compiled"
    assert hasattr(sys.modules["fidtrack.vision.detect.refine_kernel"].refine_kernel_status, "signatures")


def test_a_warm_up_without_wls_leaves_the_wls_kernels_unloaded_until_asked():
    """``warm_up(wls=False)`` (``fidtrack detect`` without ``--solver wls|ci``): the refinement kernel is loaded,
    the WLS ones are not (no signature yet); a later ``warm_up()`` loads them."""
    code = ("from fidtrack.vision.app import warmup\n"
            "from fidtrack.vision.detect import refine_kernel\n"
            "from fidtrack.vision.estimation2d import wls_kernel\n"
            "warmup.warm_up(quiet=True, wls=False)\n"
            "assert refine_kernel.refine_kernel_status.signatures and not wls_kernel.solve.signatures\n"
            "assert warmup.warm_up(quiet=True) > 0 and wls_kernel.solve.signatures\n"
            "assert warmup.warm_up(quiet=True) == 0.0\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]


def test_a_failed_background_build_is_said_once_and_not_retried(capsys, monkeypatch):
    """A build that exited without filling the cache: one line naming its log, the run stays interpreted, and
    later images do not reload the kernels again (the refresh is then free)."""
    from fidtrack.vision.app import warmup

    warmup._READY = False
    warmup.warm_up()
    monkeypatch.setattr(warmup, "compiled_kernels_cached", lambda: False)  # the build left no cache
    warmup._reload_kernels(True)
    warmup._INTERPRETED, warmup._BUILD_FAILED = True, False
    warmup._BUILDER = subprocess.Popen([sys.executable, "-c", "raise SystemExit(1)"])
    warmup._BUILDER.wait()
    reloads = []
    real = warmup._reload_kernels
    monkeypatch.setattr(warmup, "_reload_kernels", lambda d: (reloads.append(d), real(d)))
    capsys.readouterr()
    assert warmup.refresh() is False and warmup.refresh() is False
    err = capsys.readouterr().err
    assert err.count("the background build of the compiled kernels failed (log ") == 1, err
    assert reloads == [False, True] and warmup.kernel_mode() == "interpreted"
    monkeypatch.undo()
    warmup._BUILD_FAILED = False
    warmup._BUILDER = None
    warmup._INTERPRETED = True
    assert warmup.refresh() is True and warmup.kernel_mode() == "compiled"  # the cache is whole here


def test_a_detection_warm_up_fills_the_cache_its_next_run_checks(tmp_path):
    """With an empty cache, ``warm_up(wls=False)`` (``fidtrack detect -j N`` in the foreground) compiles the
    detection kernels, and the next process finds them cached: no second compile announced. The scan
    matcher's kernels are not part of that check (``fidtrack slam`` warms them, ``warm_up(slam=True)``), and a
    detection warm-up does not import them."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    code = ("import sys\n"
            "from fidtrack.vision.app import warmup\n"
            "warmup.warm_up(quiet=True, wls=False)\n"
            "assert 'fidtrack.vision.slam.scanmatch' not in sys.modules\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    code = ("from fidtrack.vision.app import warmup\n"
            "assert warmup.compiled_kernels_cached(warmup.DETECT_KERNELS)\n"
            "assert not warmup.compiled_kernels_cached(warmup.SLAM_KERNELS)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
