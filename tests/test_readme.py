"""The README's promises: its length, its links, and the real-photo commands of "Your own robot in 10 minutes"
run exactly as written."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REPO, SHARED

README = (REPO / "README.md").read_text()
REAL = SHARED / "data" / "real" / "duckietown"


def _block(tag: str) -> list[str]:
    """The shell lines of the fenced block after ``<!-- readme-test: tag -->`` (continuations joined)."""
    m = re.search(rf"<!-- readme-test: {tag} -->\s*```sh\n(.*?)```", README, re.S)
    assert m, f"no readme-test block {tag}"
    return [c.strip() for c in m.group(1).replace("\\\n", " ").splitlines() if c.strip()]


def test_readme_is_short():
    words = len(re.sub(r"```.*?```", " ", README, flags=re.S).split())
    assert words <= 1500, words  # measured 1487 outside the code blocks


def test_readme_links_exist():
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README):
        if not target.startswith("http"):
            assert (REPO / target).exists(), target


@pytest.mark.skipif(not REAL.is_dir(), reason="the Duckietown photo lives in ../shared/data/real (not in this checkout)")
def test_real_photo_commands_as_written(tmp_path):
    """The commands run in a fresh folder beside ``../shared`` (a copy of the layout: repo next to shared),
    and the pose they print reprojects onto AprilTag 3's own corners of that photo (the folder's reference)."""
    work = tmp_path / "repo"
    work.mkdir()
    (tmp_path / "shared").symlink_to(SHARED)
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    out = ""
    for cmd in _block("real-photo"):
        r = subprocess.run(cmd, shell=True, cwd=work, env=env, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, (cmd, r.stderr[-2000:])
        out = r.stdout
    marker_id, tx, tz = out.split()
    # the values the README states, with their expected ranges
    m = re.search(r"It prints `(\d+) (\S+) (\S+)`: marker \d+ .*?\(expected (\S+) to (\S+) m\).*?"
                  r"\(expected (\S+) to (\S+) m\)", README, re.S)
    assert m, "the README states no expected values for the real-photo step"
    assert int(marker_id) == int(m.group(1))
    assert float(m.group(4)) <= float(tx) <= float(m.group(5)), (tx, m.groups())
    assert float(m.group(6)) <= float(tz) <= float(m.group(7)), (tz, m.groups())
    line = json.loads((work / "pose.jsonl").read_text().splitlines()[0])
    assert line["ok"] and int(marker_id) == line["markers"][0]["marker_id"] and float(tz) > 0
    ref = json.loads((REAL / "reference_apriltag3.jsonl").read_text().splitlines()[0])
    assert ref["image"] == "test_image.png"
    from fidtrack.vision.camera.files import load_camera

    cam = load_camera(REAL / "camera_sample.yaml")
    from fidtrack.vision.detect.backends import APRILTAG_TO_FIDTRACK

    worst = 0.0
    for m in line["markers"]:
        r_corners = next(d["corners"] for d in ref["detections"] if d["id"] == m["marker_id"])
        # AprilTag's corner order and pixel convention to fidtrack's (TL TR BR BL, OpenCV pixel centres)
        r_corners = np.asarray(r_corners, float)[list(APRILTAG_TO_FIDTRACK)] - 0.5
        s = m["marker_size"] / 2
        square = np.array([[-s, s, 0], [s, s, 0], [s, -s, 0], [-s, -s, 0]])  # TL TR BR BL in the marker frame
        T = np.asarray(m["T_cam_marker"])
        uv = cam.project(square @ T[:3, :3].T + T[:3, 3])
        d = np.linalg.norm(uv - r_corners, axis=1)  # corner k against reference corner k: the order counts
        worst = max(worst, float(d.max()))
        assert d.max() < 1.5, (m["marker_id"], d)  # measured: worst 0.80 px over the photo's 5 tags (`-s` prints it)
        # and any other corner order is far off (a quarter turn moves a corner by a side, tens of px)
        for k in (1, 2, 3):
            assert np.linalg.norm(uv - np.roll(r_corners, k, axis=0), axis=1).max() > 5.0
    print(f"worst corner against AprilTag 3's, in order: {worst:.2f} px")


#: what other tests write into the checkout while a README block runs beside them (``pytest -n``): Python's and
#: numba's caches, hypothesis' example database, pytest's cache; anything else a block writes is caught
RUNNER_CACHES = ("__pycache__/", ".hypothesis/", ".pytest_cache/")


def _repo_state() -> str:
    r = subprocess.run(["git", "status", "--porcelain", "--untracked-files=all", "--ignored"], cwd=REPO,
                       capture_output=True, text=True)
    if r.returncode != 0:
        return ""
    return "\n".join(line for line in r.stdout.splitlines()
                     if not any(c in line[3:] for c in RUNNER_CACHES))


def _run_block(tag: str, cwd: Path) -> str:
    """Run the README block ``tag`` line by line in ``cwd`` (each must succeed); the last line's output."""
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    out = ""
    for cmd in _block(tag):
        r = subprocess.run(cmd, shell=True, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, (cmd, r.stderr[-2000:])
        out = r.stdout + r.stderr
    return out


@pytest.fixture(scope="module")
def own_robot(tmp_path_factory):
    """Steps 2-4 of "Your own robot" run once, exactly as the README writes them, in an empty folder: the
    folder, the two blocks' outputs, and the repository's state before, after step 3 and after step 4 (both
    tests below start from them; step 5 reads the calibration and the mount they leave)."""
    d = tmp_path_factory.mktemp("own-robot")
    states = [_repo_state()]
    out_calib = _run_block("build-and-calibrate", d)
    states.append(_repo_state())
    out_mount = _run_block("mount", d)
    states.append(_repo_state())
    return d, out_calib, out_mount, states


@pytest.mark.gl
def test_build_and_calibrate_steps_as_written(own_robot):
    """Steps 2-4 of "Your own robot" with rendered board views, run exactly as the README writes them in an
    empty folder: every command succeeds, the files they name are there, nothing lands in the repository,
    the calibration prints an RMS and an fx inside the ranges the README states, and the mount from the
    rendered floor photo the forward offset, height and pitch it states (the truth: the default mount)."""
    tmp_path, out, out_mount, states = own_robot
    before = states[0]
    for f in ("sheet.pdf", "board.pdf", "board.yaml", "camera.yaml", "calib-report/residuals.png"):
        assert (tmp_path / f).stat().st_size > 0, f
    assert states[1] == before  # nothing written into the repository
    rms = float(re.search(r"RMS ([0-9.]+) px", out).group(1))
    fx = float(re.search(r"fx ([0-9.]+) \+- ", out).group(1))
    m = re.search(r"prints `RMS [0-9.]+ px` \(expected ([0-9.]+) to ([0-9.]+) px\) and `fx [0-9.]+ \+- [0-9.]+` "
                  r"\(expected ([0-9.]+) to\s+([0-9.]+) px", README)
    assert m, "the README states no expected RMS / fx for the calibration step"
    lo, hi, flo, fhi = map(float, m.groups())
    assert lo <= rms <= hi and flo <= fx <= fhi, (rms, fx, m.groups())

    # step 4: the mount, from one rendered photo of the board on the floor, into the camera.yaml of step 3
    out = out_mount
    assert states[2] == before
    got = re.search(r"([-0-9.]+) m forward, ([-0-9.]+) m left, ([-0-9.]+) m up; pitch ([-+0-9.]+) deg", out)
    assert got, out
    fwd, _, up, pitch = map(float, got.groups())
    m = re.search(r"It prints `[-0-9.]+ m forward, [-0-9.]+ m left, [-0-9.]+ m up; pitch [-+0-9.]+ deg` "
                  r"\(expected ([-0-9.]+) to ([-0-9.]+) m forward,\s+([-0-9.]+) to ([-0-9.]+) m up and pitch "
                  r"([-0-9.]+) to ([-0-9.]+) deg", README)
    assert m, "the README states no expected mount for step 4"
    flo, fhi, ulo, uhi, plo, phi = map(float, m.groups())
    assert flo <= fwd <= fhi and ulo <= up <= uhi and plo <= pitch <= phi, (fwd, up, pitch, m.groups())
    from fidtrack.vision.camera.files import load_camera
    from fidtrack.vision.camera.model import default_mount

    T = load_camera(tmp_path / "camera.yaml").T_B_C  # written into step 3's file; the truth: the default mount
    assert np.linalg.norm(T[:3, 3] - default_mount()[:3, 3]) < 0.005, T


@pytest.mark.gl
def test_run_on_board_steps_as_written(own_robot, tmp_path):
    """Step 5 of "Your own robot" on rendered frames of a leader, as the README writes it, after steps 3 and 4
    (a copy of the folder they ran in: the calibration and the mount they leave): track's rendered frames
    made a bag, `live` over the bag, and the last filtered e12 inside the README's range and within 1 cm of
    the renderer's truth at that time (track's `true_e`); nothing lands in the repository."""
    import shutil

    src, _, _, states = own_robot
    before = states[0]
    tmp_path = tmp_path / "own-robot"
    shutil.copytree(src, tmp_path)
    t, e12 = map(float, _run_block("run-on-board", tmp_path).split())
    assert _repo_state() == before
    m = re.search(r"It prints `\S+ \S+`: at t = \S+ s the filtered e12 \(expected ([0-9.]+) to ([0-9.]+) m", README)
    assert m, "the README states no expected e12 for step 5"
    assert float(m.group(1)) <= e12 <= float(m.group(2)), (e12, m.groups())
    import csv

    rows = list(csv.DictReader((tmp_path / "track" / "steps.csv").open()))
    truth = next(float(r["true_e"]) for r in rows if abs(float(r["t"]) - t) < 1e-6)
    assert abs(e12 - truth) < 0.01, (e12, truth)
    lines = (tmp_path / "run.jsonl").read_text().splitlines()
    assert len(lines) == len(rows) == 31  # every rendered frame through the bag: 3 s at 10 Hz, both ends
