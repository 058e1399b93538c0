"""ROS bags as a frame source, and trajectories for evo: bags written with rosbags' own writers from rendered
frames must give the same planar measurements as the folder of the same frames."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

rosbags = pytest.importorskip("rosbags", reason="the ROS bag source needs the optional rosbags package "
                              "(pip install -e '.[ros]'; CI installs it)")

from fidtrack.vision.app.cli import main  # noqa: E402
from fidtrack.vision.camera.model import CameraModel  # noqa: E402

N = 61  # 2 s at 30 Hz


@pytest.fixture(scope="module")
def run(tmp_path_factory, renderer, spec):
    """61 rendered frames of the standard scenario, as a folder (named by their times) and as the messages."""
    from fidtrack.render.effects import CAMERA_LIKE
    from fidtrack.render.world import render_leader
    from fidtrack.vision.track.scenarios import load_scenario
    from fidtrack.vision.track.simulate import scenario_poses

    cam = CameraModel.default()
    renderer.set_camera(cam)
    d = tmp_path_factory.mktemp("bagrun")
    (d / "frames").mkdir()
    rng = np.random.default_rng(2)
    frames = []
    t0 = 1_700_000_000.0  # a real epoch, as a robot's clock gives
    for t, leader, follower in scenario_poses(load_scenario("standard").with_(duration=2.0)):
        img = render_leader(renderer, spec, 0, leader, follower, CAMERA_LIKE, rng)
        ts = t0 + t
        cv2.imwrite(str(d / "frames" / f"{ts:.9f}.png"), img)
        frames.append((ts, img))
    assert len(frames) == N
    return d, frames, cam


def write_bag(path: Path, frames, cam: CameraModel, ros1: bool, odometry=None):
    """The frames on ``/camera/image_raw`` (Image) and ``/camera/image_raw/compressed`` (PNG), ``cam`` as the
    camera_info, received 5 ms after their stamps (the stamp must win), through the package's writer (what
    ``fidtrack bag`` writes)."""
    from fidtrack.vision.io.bags import write_image_bag
    from fidtrack.vision.io.calibration import CameraCalibration

    calib = CameraCalibration(K=cam.K, dist=np.zeros(5), width=cam.width, height=cam.height, T_B_C=None,
                              name="camera")
    write_image_bag(path, frames, calib, compressed_topic="/camera/image_raw/compressed", odometry=odometry,
                    receive_delay_s=0.005, kind="ros1" if ros1 else "ros2")
    return path


def lines(p):
    return [json.loads(x) for x in Path(p).read_text().splitlines()]


def zs(recs):
    return np.array([r["robots"][0]["measurement"]["z"] for r in recs])


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_a_bag_gives_the_measurements_of_the_same_frames_in_a_folder(run, tmp_path, ros1, capsys):
    d, frames, cam = run
    bag = write_bag(tmp_path / ("run.bag" if ros1 else "run_ros2"), frames, cam, ros1)
    assert main(["live", "--source", str(d / "frames"), "--out", str(tmp_path / "folder.jsonl")]) == 0
    for topic in ("/camera/image_raw", "/camera/image_raw/compressed"):
        out = tmp_path / f"bag{topic.count('/')}.jsonl"
        assert main(["live", "--source", str(bag), "--topic", topic, "--out", str(out)]) == 0
        a, b = lines(tmp_path / "folder.jsonl"), lines(out)
        assert len(a) == len(b) == N
        np.testing.assert_allclose([r["t"] for r in b], [ts for ts, _ in frames], atol=1e-6)  # header stamps
        np.testing.assert_allclose(zs(b), zs(a), atol=1e-6)  # measured: identical (lossless frames)
    err = capsys.readouterr().err
    assert "no camera_info" not in err and "differ" not in err  # the bag's camera_info, equal to the default


def test_the_bags_camera_info_is_used_and_a_different_calib_reported(run, tmp_path, capsys):
    from fidtrack.vision.camera.files import save_camera

    d, frames, cam = run
    bag = write_bag(tmp_path / "run.bag", frames[:5], cam.with_(K=cam.K * [[1.02], [1.02], [1]]), True)
    save_camera(cam, tmp_path / "calib.yaml")
    assert main(["live", "--source", str(bag), "--topic", "/camera/image_raw", "--calib", str(tmp_path / "calib.yaml"),
                 "--out", str(tmp_path / "a.jsonl")]) == 0
    err = capsys.readouterr().err
    assert "--calib and the bag's camera_info differ: fx" in err
    assert main(["live", "--source", str(bag), "--topic", "/camera/image_raw", "--out", str(tmp_path / "b.jsonl")]) == 0
    za, zb = zs(lines(tmp_path / "a.jsonl")), zs(lines(tmp_path / "b.jsonl"))
    assert np.all(np.abs(za[:, 0] - zb[:, 0]) > 0.005)  # the bag's 2 % longer focal length: ~2 % farther


def test_odometry_from_a_bag_topic_equals_the_same_csv(run, tmp_path):
    d, frames, cam = run
    # about the follower's motion in the standard scenario (it follows the leader's 0.3 m/s, 0.5 sin(2 pi t / 10))
    odo = [(ts, 0.3, float(0.5 * np.sin(2 * np.pi * k / 300))) for k, (ts, _) in enumerate(frames[:20])]
    bag = write_bag(tmp_path / "odo.bag", frames[:20], cam, True, odometry=odo)
    csvp = tmp_path / "odo.csv"
    csvp.write_text("t,v2,w2\n" + "".join(f"{t:.9f},{float(v)!r},{float(w)!r}\n" for t, v, w in odo))
    assert main(["live", "--source", str(bag), "--topic", "/camera/image_raw", "--odometry-topic", "/odom",
                 "--out", str(tmp_path / "a.jsonl")]) == 0
    assert main(["live", "--source", str(bag), "--topic", "/camera/image_raw", "--odometry", str(csvp),
                 "--out", str(tmp_path / "b.jsonl")]) == 0
    fa = [r["robots"][0]["filter"]["w"] for r in lines(tmp_path / "a.jsonl")]
    fb = [r["robots"][0]["filter"]["w"] for r in lines(tmp_path / "b.jsonl")]
    np.testing.assert_allclose(fa, fb, atol=1e-9)


def test_a_bag_without_the_topic_names_the_topics_it_has(run, tmp_path, capsys):
    d, frames, cam = run
    bag = write_bag(tmp_path / "run.bag", frames[:2], cam, True)
    assert main(["live", "--source", str(bag), "--topic", "/nope"]) == 2
    assert "image topics: /camera/image_raw, /camera/image_raw/compressed" in capsys.readouterr().err
    assert main(["live", "--source", str(bag)]) == 2
    assert "several image topics" in capsys.readouterr().err


def test_track_writes_tum_tracks_that_evo_reads(tmp_path):
    """``fidtrack track --tum``: truth, measured and filter tracks; evo_ape's RMSE equals the RMSE of the same
    positions computed here from steps.csv."""
    import csv

    evo_ape = shutil.which("evo_ape") or shutil.which("evo_ape", path=str(Path(sys.executable).parent))
    if evo_ape is None:
        pytest.skip("evo is not installed (pip install evo; CI installs it)")
    assert main(["track", "--scenario", "standard", "--out", str(tmp_path / "t"), "--tum", str(tmp_path / "tum")]) == 0
    assert {p.name for p in (tmp_path / "tum").glob("*.tum")} == {"truth.tum", "measured.tum", "dukf.tum",
                                                                   "ukf.tum", "ekf.tum"}
    p = subprocess.run([evo_ape, "tum", str(tmp_path / "tum" / "truth.tum"), str(tmp_path / "tum" / "dukf.tum")],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    rmse = float(next(x for x in p.stdout.splitlines() if x.strip().startswith("rmse")).split()[1])
    rows = list(csv.DictReader((tmp_path / "t" / "steps.csv").open()))
    est = np.array([[float(r["dukf_e"]), float(r["dukf_alpha"])] for r in rows])
    tru = np.array([[float(r["true_e"]), float(r["true_alpha"])] for r in rows])
    d = np.hypot(est[:, 0] * np.cos(est[:, 1]) - tru[:, 0] * np.cos(tru[:, 1]),
                 est[:, 0] * np.sin(est[:, 1]) - tru[:, 0] * np.sin(tru[:, 1]))
    assert rmse == pytest.approx(float(np.sqrt(np.mean(np.square(d)))), abs=6e-7)  # evo prints 6 decimals


def test_detect_reads_a_bag_topic_frame_by_frame(run, tmp_path, capsys):
    d, frames, cam = run
    bag = write_bag(tmp_path / "run.bag", frames[:6], cam, True)
    out = tmp_path / "d.jsonl"
    assert main(["detect", str(bag), "--topic", "/camera/image_raw/compressed", "--out", str(out)]) == 0
    recs = lines(out)
    assert [r["image"] for r in recs] == [f"{bag}::/camera/image_raw/compressed#{i}" for i in range(6)]
    np.testing.assert_allclose([r["t"] for r in recs], [ts for ts, _ in frames[:6]], atol=1e-6)
    assert all(r["ok"] and r["markers"] for r in recs)
    assert main(["detect", str(bag), "--topic", "/camera/image_raw/compressed", "--out", str(out)]) == 0
    assert len(lines(out)) == 6 and "6 already" in capsys.readouterr().err  # a rerun resumes


# fidtrack bag: a folder of frames as a bag, read back by live


@pytest.mark.parametrize("name", ["run.bag", "run_ros2", "run.mcap"])
def test_fidtrack_bag_writes_what_live_reads_back(run, tmp_path, name, capsys):
    """``fidtrack bag`` on the folder, then ``live --source`` on the bag: the folder's measurements exactly
    (lossless frames), the times of the file names, the camera_info of ``--calib`` (no "differ" line)."""
    from fidtrack.vision.camera.files import save_camera
    from fidtrack.vision.io.bags import camera_info_from_bag

    d, frames, cam = run
    save_camera(cam, tmp_path / "calib.yaml")
    bag = tmp_path / name
    assert main(["bag", str(d / "frames"), "--out", str(bag), "--calib", str(tmp_path / "calib.yaml")]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    kind = {"run.bag": "ROS 1 bag", "run_ros2": "ROS 2 bag, sqlite3", "run.mcap": "ROS 2 bag, mcap"}[name]
    assert out == [f"{bag}: {N} frames {cam.width}x{cam.height} on /camera/image_raw over 2.000 s, camera_info on "
                   f"/camera/camera_info ({kind})"]
    info = camera_info_from_bag(bag)
    np.testing.assert_allclose(info.K, cam.K)
    assert (info.width, info.height) == (cam.width, cam.height)
    assert main(["live", "--source", str(d / "frames"), "--out", str(tmp_path / "folder.jsonl")]) == 0
    assert main(["live", "--source", str(bag), "--out", str(tmp_path / "bag.jsonl")]) == 0
    a, b = lines(tmp_path / "folder.jsonl"), lines(tmp_path / "bag.jsonl")
    assert len(a) == len(b) == N
    np.testing.assert_allclose([r["t"] for r in b], [ts for ts, _ in frames], atol=1e-6)
    np.testing.assert_allclose(zs(b), zs(a), atol=1e-6)
    err = capsys.readouterr().err
    assert "no camera_info" not in err and "differ" not in err


def test_fidtrack_bag_at_a_rate_and_compressed(run, tmp_path, capsys):
    """``--rate 10 --start 5``: frame k at 5 + k / 10 s; ``--compressed`` adds the PNG topic; no --calib: no
    camera_info topic, said so."""
    d, frames, cam = run
    few = tmp_path / "few"
    few.mkdir()
    for k, name in enumerate(["b.png", "a.png", "c.png"]):  # name order, not creation order
        cv2.imwrite(str(few / name), frames[k][1])
    bag = tmp_path / "rate.bag"
    assert main(["bag", str(few), "--out", str(bag), "--rate", "10", "--start", "5", "--compressed"]) == 0
    assert "on /camera/image_raw and /camera/image_raw/compressed over 0.200 s, no camera_info (no --calib)" \
        in capsys.readouterr().out
    for topic in ("/camera/image_raw", "/camera/image_raw/compressed"):
        out = tmp_path / f"{topic.count('/')}.jsonl"
        assert main(["detect", str(bag), "--topic", topic, "--out", str(out)]) == 0
        recs = lines(out)
        np.testing.assert_allclose([r["t"] for r in recs], [5.0, 5.1, 5.2], atol=1e-9)
        assert all(r["ok"] and r["markers"] for r in recs)


def test_fidtrack_bag_refuses_with_one_line(run, tmp_path, capsys):
    d, frames, cam = run
    bag = tmp_path / "old.bag"
    bag.write_bytes(b"precious")
    assert main(["bag", str(d / "frames"), "--out", str(bag)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"fidtrack bag: error: {bag}: exists already; give a new --out (a bag is never overwritten)"]
    assert bag.read_bytes() == b"precious"
    named = tmp_path / "named"
    named.mkdir()
    cv2.imwrite(str(named / "frame_a.png"), frames[0][1])
    assert main(["bag", str(named), "--out", str(tmp_path / "x.bag")]) == 2
    assert "frame_a.png: the file names are not times (1 of 1); give --rate HZ" in capsys.readouterr().err
    assert not (tmp_path / "x.bag").exists()
    from fidtrack.vision.camera.files import save_camera

    save_camera(cam.resized(320, 240), tmp_path / "small.yaml")
    assert main(["bag", str(named), "--out", str(tmp_path / "y.bag"), "--rate", "30",
                 "--calib", str(tmp_path / "small.yaml")]) == 2
    assert f"frame_a.png is {cam.width}x{cam.height} px, --calib" in capsys.readouterr().err
    assert not (tmp_path / "y.bag").exists()  # nothing half-written left
    assert main(["bag", str(named), "--out", str(tmp_path / "y_ros2"), "--rate", "30",
                 "--calib", str(tmp_path / "small.yaml")]) == 2
    assert not (tmp_path / "y_ros2").exists()  # nor a half-written ROS 2 bag folder


def test_fidtrack_bag_without_rosbags_says_how_to_install(tmp_path):
    """rosbags missing (blocked in a subprocess): one line naming the install command, exit 3."""
    (tmp_path / "f").mkdir()
    cv2.imwrite(str(tmp_path / "f" / "1.png"), np.zeros((8, 8), np.uint8))
    code = ("import sys; sys.modules['rosbags'] = None; sys.modules['rosbags.typesys'] = None; "
            "from fidtrack.vision.app.cli import main; "
            f"sys.exit(main(['bag', {str(tmp_path / 'f')!r}, '--out', {str(tmp_path / 'o.bag')!r}]))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 3, p.stderr
    assert p.stderr.strip().splitlines() == [
        f"fidtrack bag: error: {tmp_path / 'o.bag'}: writing ROS bags needs the rosbags package: "
        "pip install -e '.[ros]'"]
    assert not (tmp_path / "o.bag").exists()


def test_live_tum_writes_the_files_the_readme_names(run, tmp_path):
    """``live --tum DIR``: per robot the measured and the filtered track, named as the README's evo hint says
    (there is no truth track in ``live``); evo reads them."""
    from tests.conftest import REPO

    d, frames, cam = run
    assert main(["live", "--source", str(d / "frames"), "--tum", str(tmp_path / "tum"), "--max-frames", "20"]) == 0
    names = sorted(p.name for p in (tmp_path / "tum").glob("*.tum"))
    assert names == ["robot0_dukf.tum", "robot0_measured.tum"]
    readme = (REPO / "README.md").read_text()
    for n in names:
        assert f"`{n}`" in readme
    assert "truth.tum" not in readme.split("--tum DIR")[1].split("`fidtrack track")[0]
    rows = [x.split() for x in (tmp_path / "tum" / "robot0_dukf.tum").read_text().splitlines() if x[0] != "#"]
    assert len(rows) == 20 and all(len(r) == 8 for r in rows)  # TUM: t x y z qx qy qz qw
