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

from rosbags.typesys import Stores, get_typestore  # noqa: E402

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


def _stamp(ts, store, ros1):
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    sec = int(ts)
    stamp = Time(sec=sec, nanosec=int(round((ts - sec) * 1e9)))
    return Header(seq=0, stamp=stamp, frame_id="camera") if ros1 else Header(stamp=stamp, frame_id="camera")


def write_bag(path: Path, frames, cam: CameraModel, ros1: bool, odometry=None):
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    Image, Comp = store.types["sensor_msgs/msg/Image"], store.types["sensor_msgs/msg/CompressedImage"]
    Info = store.types["sensor_msgs/msg/CameraInfo"]
    ser = store.serialize_ros1 if ros1 else store.serialize_cdr
    if ros1:
        from rosbags.rosbag1 import Writer
        w = Writer(path)
    else:
        from rosbags.rosbag2 import Writer
        w = Writer(path, version=8)
    with w:
        c_raw = w.add_connection("/camera/image_raw", Image.__msgtype__, typestore=store)
        c_cmp = w.add_connection("/camera/image_raw/compressed", Comp.__msgtype__, typestore=store)
        c_inf = w.add_connection("/camera/camera_info", Info.__msgtype__, typestore=store)
        c_odo = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store) if odometry is not None else None
        RoI = store.types["sensor_msgs/msg/RegionOfInterest"]
        for k, (ts, img) in enumerate(frames):
            ns = int(round(ts * 1e9)) + 5_000_000  # received 5 ms after the exposure: the stamp must win
            h, wd = img.shape[:2]
            rgb = img[:, :, ::-1] if k % 2 else img  # odd frames as rgb8, even as bgr8
            w.write(c_raw, ns, ser(Image(header=_stamp(ts, store, ros1), height=h, width=wd,
                                         encoding="rgb8" if k % 2 else "bgr8", is_bigendian=0, step=wd * 3,
                                         data=np.ascontiguousarray(rgb).reshape(-1)), Image.__msgtype__))
            png = np.frombuffer(cv2.imencode(".png", img)[1].tobytes(), np.uint8)
            w.write(c_cmp, ns, ser(Comp(header=_stamp(ts, store, ros1), format="png", data=png), Comp.__msgtype__))
            if k == 0:
                K, D = cam.K.reshape(-1).astype(float), np.zeros(5)
                R, P = np.eye(3).reshape(-1), np.hstack([cam.K, np.zeros((3, 1))]).reshape(-1)
                kw = dict(D=D, K=K, R=R, P=P) if ros1 else dict(d=D, k=K, r=R, p=P)
                w.write(c_inf, ns, ser(Info(header=_stamp(ts, store, ros1), height=h, width=wd,
                                            distortion_model="plumb_bob", binning_x=0, binning_y=0,
                                            roi=RoI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
                                            **kw), Info.__msgtype__))
        if odometry is not None:
            Odo = store.types["nav_msgs/msg/Odometry"]
            g = store.types
            for ts, v, om in odometry:
                pose = g["geometry_msgs/msg/PoseWithCovariance"](
                    pose=g["geometry_msgs/msg/Pose"](position=g["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                                     orientation=g["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0,
                                                                                                   w=1.0)),
                    covariance=np.zeros(36))
                twist = g["geometry_msgs/msg/TwistWithCovariance"](
                    twist=g["geometry_msgs/msg/Twist"](linear=g["geometry_msgs/msg/Vector3"](x=v, y=0.0, z=0.0),
                                                       angular=g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=om)),
                    covariance=np.zeros(36))
                w.write(c_odo, int(ts * 1e9), ser(Odo(header=_stamp(ts, store, ros1), child_frame_id="base_link",
                                                      pose=pose, twist=twist), Odo.__msgtype__))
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
