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
from fidtrack.vision.track.filters import FilterError, Update, make_filter


def _hostile_steps(rng, n: int = 8):
    """The hostile steps of ``bench/bench_faults.py`` (one generator for the bench and the tests)."""
    path = Path(__file__).resolve().parents[1] / "bench" / "bench_faults.py"
    spec = importlib.util.spec_from_file_location("bench_faults", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.hostile_steps(rng, n)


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
    _one_line_exit_2(["detect", str(img), "--calib", str(img)], capsys, "is an image, not a camera calibration: give an "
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


def test_joseph_form_updates_are_counted_and_keep_the_covariance_positive_definite(monkeypatch):
    """On hostile sequences filterpy's ``P - K S K^T`` loses positive definiteness now and then. Counted on the
    covariance as filterpy left it, before ``sane_covariance`` (which floors rounding or raises), by its own
    eigenvalues: every such update is redone in Joseph form and counted as one, and the covariance after every
    update is positive definite (measured over these 60 sequences: 33 updates lost it, 33 Joseph fallbacks;
    `-s` prints it)."""
    from fidtrack.vision.track.filters import base, joint_ukf

    in_update, lost = [False], [0]

    def recording(P, *args, **kw):
        w = np.linalg.eigvalsh((P + P.T) / 2)
        if in_update[0] and w.min() < -max(1e-6 * w.max(), 1e-12):  # indefinite beyond rounding
            lost[0] += 1
        return base.sane_covariance(P, *args, **kw)

    monkeypatch.setattr(joint_ukf, "sane_covariance", recording)
    rng = np.random.default_rng(0)
    total = not_pd = 0
    for _ in range(60):
        f = make_filter("ukf", [1.0, 0.0, 0.0])
        for u, dt, z, R in _hostile_steps(rng):
            try:
                f.predict(u, dt)
                in_update[0] = True
                f.update(z, R)
            except FilterError:
                break  # the documented failure (the pipeline resets); the covariance is not used after it
            finally:
                in_update[0] = False
            try:
                np.linalg.cholesky(f.P)  # positive definite after every update, Joseph or not
            except np.linalg.LinAlgError:
                not_pd += 1
        total += f.joseph_fallbacks
    assert not_pd == 0
    print(f"updates that lost positive definiteness {lost[0]}, Joseph fallbacks {total}")
    assert lost[0] > 0 and total == lost[0], (lost[0], total)


