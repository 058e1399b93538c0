"""Runs that never die on one bad frame: per-robot filter resets with their reasons, unreadable frames as
lines, the warnings that say what costs accuracy, and wrong input refused with the fix named (exit 2)."""

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fidtrack.vision.app.cli import main
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.pipeline import Pipeline, RobotResult
from fidtrack.vision.track.filters import FilterError, Update, make_filter


class _Given(RobotResult):
    """A robot's result carrying a given measurement (z, R) instead of a solved pose."""

    def __init__(self, robot_id, z, R):
        super().__init__(robot_id, None)
        self._z, self._R = None if z is None else np.asarray(z, float), None if R is None else np.asarray(R, float)
        self.pose = object() if z is not None else None  # "solved": the pipeline takes z and R

    z = property(lambda self: self._z)
    R = property(lambda self: self._R)


def _hostile_steps(rng, n: int = 8):
    """The hostile steps of ``bench/bench_faults.py`` (one generator for the bench and the tests)."""
    path = Path(__file__).resolve().parents[1] / "bench" / "bench_faults.py"
    spec = importlib.util.spec_from_file_location("bench_faults", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.hostile_steps(rng, n)


def test_a_filter_that_fails_numerically_is_reset_and_the_other_robot_goes_on():
    """A failure constructed, not searched for: after a few clean frames robot 0's leader-velocity covariance
    is made indefinite (eigenvalues of -100, far beyond rounding on any processor); its next prediction
    carries it into the state covariance (J_w P_w J_w^T joins Q), which the filter's own check refuses with a
    FilterError. Robot 1, stepped through the same pipeline,
    must not notice (bit-identical to a standalone filter), and robot 0 restarts from its next measurement."""
    pipe = Pipeline(None, CameraModel.default(), filter_name="dukf", max_gap_s=10.0,
                    detector=object())
    clean = make_filter("dukf", [1.0, 0.0, 0.0])
    R0, R1 = np.diag([1e-4, 1e-4, 1e-3]), np.diag([1e-4, 1e-4, 1e-4])
    t, dt, u, events = 0.0, 1 / 32, (0.1, 0.05), []
    pipe.filter_step(_Given(0, [1.0, 0.0, 0.0], R0), t, (0.0, 0.0))
    pipe.filter_step(_Given(1, [1.0, 0.0, 0.0], R1), t, (0.0, 0.0))
    robot0 = []
    for k in range(8):
        if k == 4:
            pipe.filters[0].ukf_w.P = np.diag([-100.0, -100.0])  # the constructed fault
        t += dt
        r0 = _Given(0, [1.0 + 0.01 * k, 0.0, 0.0], R0)
        pipe.filter_step(r0, t, u)
        events += r0.events
        robot0.append(r0)
        if k == 5:  # the measurement after the fault started a new filter from itself
            assert r0.started and np.array_equal(pipe.filters[0].x, [1.05, 0.0, 0.0])
        pipe.filter_step(_Given(1, [1.0, 0.0, 0.0], R1), t, u)
        clean.predict(u, dt)
        clean.update([1.0, 0.0, 0.0], R1)
    assert pipe.counts["reset_filter_failed"] == 1
    fails = [e for e in events if "filter failed" in e]
    assert len(fails) == 1 and "positive definite" in fails[0] and "restarts from the next measurement" \
        in fails[0], events
    assert events.index(fails[0]) == 0, events  # the fault is the first event: nothing went wrong before it
    np.testing.assert_array_equal(pipe.filters[1].x, clean.x)  # robot 1 never noticed: bit-identical
    np.testing.assert_array_equal(pipe.filters[1].P, clean.P)
    np.testing.assert_array_equal(pipe.filters[1].w, clean.w)
    outcome = [r.update for r in robot0]
    assert outcome[:4] == [Update.ACCEPTED] * 4 and outcome[4] is None and outcome[5] is None, outcome
    assert outcome[6:] == [Update.ACCEPTED] * 2 and [r.started for r in robot0] == [False] * 5 + [True] + [False] * 2


def test_a_failed_filter_restarts_from_the_very_next_measurement():
    """The frame that fails starts nothing; the next frame with a measurement starts the filter from it."""
    pipe = Pipeline(None, CameraModel.default(), filter_name="dukf", max_gap_s=10.0, detector=object())
    R = np.diag([1e-4, 1e-4, 1e-3])
    pipe.filter_step(_Given(0, [1.0, 0.0, 0.0], R), 0.0, (0.0, 0.0))
    pipe.filters[0].ukf_w.P = np.diag([-100.0, -100.0])
    failing = _Given(0, [1.0, 0.0, 0.0], R)
    pipe.filter_step(failing, 0.03, (0.0, 0.0))
    assert failing.update is None and not failing.started and 0 not in pipe.filters
    assert pipe.counts["reset_filter_failed"] == 1
    unmeasured = _Given(0, None, None)  # no measurement: nothing to start from
    pipe.filter_step(unmeasured, 0.06, (0.0, 0.0))
    assert 0 not in pipe.filters and not unmeasured.started
    restart = _Given(0, [1.2, 0.1, 0.2], R)
    pipe.filter_step(restart, 0.09, (0.0, 0.0))
    assert restart.started and np.array_equal(pipe.filters[0].x, [1.2, 0.1, 0.2])


def test_a_time_gap_and_a_run_of_rejections_restart_the_filter():
    pipe = Pipeline(None, CameraModel.default(), filter_name="dukf", max_gap_s=1.0, reset_after_rejections=9,
                    detector=object())
    R = np.diag([1e-5, 1e-6, 1e-5])
    pipe.filter_step(_Given(0, [1.0, 0.0, 0.0], R), 0.0, (0.0, 0.0))
    late = _Given(0, [1.0, 0.0, 0.0], R)
    pipe.filter_step(late, 2.5, (0.0, 0.0))
    assert late.started and late.events == ["filter reset: 2.5 s since the robot's last frame (limit 1 s)"]
    outcomes, t = [], 2.5
    rng = np.random.default_rng(4)
    for k in range(12):  # the leader "teleports" every frame (independent frames): nothing a manoeuvre explains
        t += 1 / 30
        r = _Given(0, [rng.uniform(0.5, 2.0), rng.uniform(-0.5, 0.5), rng.uniform(-1.5, 1.5)], R)
        pipe.filter_step(r, t, (0.0, 0.0))
        outcomes.append("reset" if r.events else r.update.value)
    # measured: gated, gated, relocked, ... and the reset at the 9th rejection in a row
    assert outcomes[:8].count("accepted") == 0 and outcomes[8] == "reset", outcomes
    assert pipe.counts["reset_rejections"] >= 1 and pipe.counts["reset_time_gap"] == 1


@pytest.fixture(scope="module")
def jumpy(tmp_path_factory, renderer, spec):
    """40 independent envelope frames, shuffled, with 4 corrupt files among them."""
    from fidtrack.render.effects import CAMERA_LIKE
    from fidtrack.vision.app.render_run import render_to_dir

    base = tmp_path_factory.mktemp("jumpy")
    render_to_dir(base / "env", "envelope", 40, 5, CameraModel.default(), spec, CAMERA_LIKE, renderer=renderer)
    d = base / "mixed"
    d.mkdir()
    order = np.random.default_rng(3).permutation(40)
    for k, i in enumerate(order):
        shutil.copy(base / "env" / f"envelope_{i:06d}.png", d / f"f{k:03d}_ok.png")
    for k in range(4):
        (d / f"f{10 * k + 5:03d}_bad.png").write_bytes(b"\x89PNG\r\n\x1a\n" + os.urandom(300))
    return d


def test_live_over_jumpy_frames_with_corrupt_files_runs_through(jumpy, tmp_path, capsys):
    out = tmp_path / "live.jsonl"
    assert main(["live", "--source", str(jumpy), "--out", str(out)]) == 0
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert len(lines) == 44 and sum(not r["ok"] for r in lines) == 4
    assert all("PNG" in r["error"] for r in lines if not r["ok"])
    resets = [e for r in lines if r["ok"] for rb in r["robots"] for e in rb.get("events", [])
              if e.startswith("filter reset")]
    cap = capsys.readouterr()
    summary = cap.out.strip().splitlines()[-1]
    assert "Traceback" not in cap.err and "4 unreadable" in summary
    assert resets  # the leader jumps between frames: the filter restarts
    updates = {rb["filter"]["update"] for r in lines if r["ok"] for rb in r["robots"] if rb["filter"]}
    assert {"started", "gated"} <= updates and None not in updates
    n_reset = sum(int(w.split()[0]) for w in summary.split("filter resets: ")[1].split(";")[0].split(", "))
    assert n_reset == len(resets)


def test_live_warns_once_without_odometry_and_not_with_it(tmp_path, spec, capsys):
    from fidtrack.vision.app.live import NO_ODOMETRY_WARNING, run_live
    from fidtrack.vision.app.sources import Frame, SourceEnded

    class Blank:
        def __init__(self):
            self.i = 0

        def read(self):
            if self.i >= 3:
                raise SourceEnded
            self.i += 1
            return Frame(np.full((480, 640), 128, np.uint8), self.i / 30, self.i - 1, str(self.i))

        def close(self):
            pass

    cam = CameraModel.default()
    run_live(Blank(), cam, spec, log=sys.stderr)
    err = capsys.readouterr().err
    assert err.count(NO_ODOMETRY_WARNING) == 1 and "the default mount" in err
    run_live(Blank(), cam, spec, log=sys.stderr, odometry=(np.array([0.0]), np.array([[0.1, 0.0]])))
    assert "no --odometry" not in capsys.readouterr().err


def _one_line_exit_2(argv, capsys, needle):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and needle in err, err
    assert len([x for x in err.splitlines() if x.startswith("fidtrack")]) == 1


def test_an_empty_folder_is_refused(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    _one_line_exit_2(["detect", str(tmp_path / "empty")], capsys, "no image files")


def test_images_only_in_subfolders_name_recursive(tmp_path, capsys):
    (tmp_path / "parent" / "sub").mkdir(parents=True)
    (tmp_path / "parent" / "sub" / "a.png").write_bytes(b"x")
    _one_line_exit_2(["detect", str(tmp_path / "parent")], capsys, "add --recursive")
    _one_line_exit_2(["live", "--source", str(tmp_path / "parent")], capsys, "in subfolders")


def test_a_missing_path_is_an_argument_error(tmp_path, capsys):
    _one_line_exit_2(["detect", str(tmp_path / "missing.png")], capsys, "no such file or folder")


def test_a_misspelt_scenario_key_is_named(tmp_path, capsys):
    (tmp_path / "s.yaml").write_text("duration: 3\ndurration: 3\n")
    _one_line_exit_2(["track", "--scenario", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "t")], capsys,
                     "unknown key 'durration'")


def test_an_image_given_as_calibration_says_what_is_read(tmp_path, capsys):
    img = tmp_path / "calib.png"
    img.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))
    _one_line_exit_2(["detect", str(img), "--calib", str(img)], capsys, "is an image, not a calibration: give an "
                     "OpenCV FileStorage YAML")


def test_opencv_warnings_do_not_reach_the_terminal(tmp_path):
    bad = tmp_path / "x.avi"
    bad.write_bytes(b"not a video at all")
    env = {k: v for k, v in os.environ.items() if k != "OPENCV_LOG_LEVEL"}
    p = subprocess.run([sys.executable, "-m", "fidtrack.vision.app.cli", "live", "--source", str(bad)], capture_output=True,
                       text=True, env=env, timeout=120)
    assert p.returncode == 2 and "[ WARN" not in p.stderr and "[ERROR" not in p.stderr
    assert p.stderr.strip().splitlines() == [f"fidtrack live: error: cannot open {str(bad)!r} with OpenCV's "
                                             "VideoCapture"]


def test_a_refused_measurement_is_skipped_not_a_filter_failure():
    pipe = Pipeline(None, CameraModel.default(), filter_name="dukf", detector=object())
    R = np.diag([1e-5, 1e-6, 1e-5])
    pipe.filter_step(_Given(0, [1.0, 0.0, 0.0], R), 0.0, (0.0, 0.0))
    bad = _Given(0, [1.0, 0.0, 0.0], np.array([[1e-5, 1.0, 0], [1.0, 1e-5, 0], [0, 0, 1e-5]]))  # indefinite
    pipe.filter_step(bad, 1 / 30, (0.0, 0.0))
    assert bad.update is Update.NO_MEASUREMENT and bad.events == ["measurement refused: its covariance R is not "
                                                                  "positive definite"]
    assert 0 in pipe.filters and pipe.counts["refused_measurements"] == 1 and pipe.counts["reset_filter_failed"] == 0


def test_joseph_form_updates_are_counted_and_keep_the_covariance_positive_definite():
    """On the hostile sequences the UKFs' P - K S K^T loses positive definiteness now and then; those updates
    are redone in Joseph form and counted (measured: dozens over 300 sequences)."""
    rng = np.random.default_rng(0)
    total = not_pd = 0
    for _ in range(60):
        f = make_filter("ukf", [1.0, 0.0, 0.0])
        for u, dt, z, R in _hostile_steps(rng):
            try:
                f.predict(u, dt)
                f.update(z, R)
            except FilterError:
                break  # the documented failure (the pipeline resets); the covariance is not used after it
            try:
                np.linalg.cholesky(f.P)  # positive definite after every update, Joseph or not
            except np.linalg.LinAlgError:
                not_pd += 1
        total += f.joseph_fallbacks
    assert not_pd == 0
    assert total > 0


def test_a_robot_out_of_view_is_dropped_after_the_gap_limit():
    pipe = Pipeline(None, CameraModel.default(), filter_name="dukf", max_gap_s=1.0, detector=object())
    pipe.filter_step(_Given(0, [1.0, 0.0, 0.0], np.diag([1e-5, 1e-6, 1e-5])), 0.0, (0.0, 0.0))
    t, outcomes = 0.0, []
    for _ in range(40):  # predicted only, 30 Hz, for 1.33 s
        t += 1 / 30
        r = _Given(0, None, None)
        pipe.filter_step(r, t, (0.0, 0.0))
        outcomes.append(r.events[0] if r.events else r.update.value)
        if 0 not in pipe.filters:
            break
    assert outcomes[:-1] == ["no measurement"] * (len(outcomes) - 1) and "the robot is lost" in outcomes[-1]
    assert 30 <= len(outcomes) <= 31 and pipe.counts["reset_lost"] == 1
