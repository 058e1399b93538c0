"""ROS bags (vision/io/bags.py): image messages of every encoding, laser scans with the odometry at each. The bag
as a frame source of live and detect, end to end: test_bags.py."""

from __future__ import annotations

import math

import numpy as np
import pytest


def test_rosbag_laserscan_and_odometry(tmp_path):
    """A ROS 2 bag written with rosbags: ranges (inf -> no return), bearings from angle_min and
    angle_increment, stamps, and the odometry pose at each scan (interpolated; here at the same stamps)."""
    pytest.importorskip("rosbags", reason="ROS bags need the optional 'rosbags' package (pip install fidtrack[ros])")
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from fidtrack.vision.io.laser import read_log

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    LS, OD = T["sensor_msgs/msg/LaserScan"], T["nav_msgs/msg/Odometry"]
    H, Tm = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    g = {k: T[f"geometry_msgs/msg/{k}"] for k in ("PoseWithCovariance", "Pose", "Point", "Quaternion",
                                                  "TwistWithCovariance", "Twist", "Vector3")}
    bag = tmp_path / "bag"
    odom = [(0.0, 0.0, 0.0), (1.0, 0.5, 0.5), (2.0, 1.0, 3.0)]
    with Writer(bag, version=8) as w:
        cs = w.add_connection("/scan", LS.__msgtype__, typestore=ts)
        co = w.add_connection("/odom", OD.__msgtype__, typestore=ts)
        for k, o in enumerate(odom):
            st = Tm(sec=10 + k, nanosec=500_000_000)
            m = LS(header=H(stamp=st, frame_id="laser"), angle_min=-1.0, angle_max=0.5, angle_increment=0.5,
                   time_increment=0.0, scan_time=0.0, range_min=0.05, range_max=30.0,
                   ranges=np.array([1.0, 2.0, np.inf, 40.0], np.float32), intensities=np.zeros(0, np.float32))
            w.write(cs, (10 + k) * 10**9, ts.serialize_cdr(m, LS.__msgtype__))
            q = g["Quaternion"](x=0.0, y=0.0, z=math.sin(o[2] / 2), w=math.cos(o[2] / 2))
            v0 = g["Vector3"](x=0.0, y=0.0, z=0.0)
            od = OD(header=H(stamp=st, frame_id="odom"), child_frame_id="base",
                    pose=g["PoseWithCovariance"](pose=g["Pose"](position=g["Point"](x=o[0], y=o[1], z=0.0),
                                                                orientation=q), covariance=np.zeros(36)),
                    twist=g["TwistWithCovariance"](twist=g["Twist"](linear=v0, angular=v0), covariance=np.zeros(36)))
            w.write(co, (10 + k) * 10**9, ts.serialize_cdr(od, OD.__msgtype__))
    L = read_log(bag)
    assert len(L) == 3 and L.counts["Odometry"] == 3
    s = L.scans[2]
    np.testing.assert_allclose(s.angles, [-1.0, -0.5, 0.0, 0.5])
    assert s.ranges[0] == 1.0 and np.isnan(s.ranges[2]) and np.isnan(s.ranges[3]) and s.time == 12.5
    np.testing.assert_allclose(s.odom, odom[2], atol=1e-9)


@pytest.mark.parametrize("enc, dtype, ch", [("mono8", np.uint8, 1), ("mono16", np.uint16, 1),
                                            ("bgra8", np.uint8, 4)])
def test_image_messages_of_every_encoding_decode(enc, dtype, ch):
    from types import SimpleNamespace

    from fidtrack.vision.io.bags import image_of

    img = np.arange(6 * 5 * ch, dtype=dtype).reshape((6, 5, ch) if ch > 1 else (6, 5)) * 7
    step = 5 * ch * np.dtype(dtype).itemsize + 4  # padded rows
    rows = np.zeros((6, step), np.uint8)
    rows[:, : step - 4] = img.astype(np.dtype(dtype).newbyteorder(">")).view(np.uint8).reshape(6, -1)
    msg = SimpleNamespace(encoding=enc, height=6, width=5, step=step, is_bigendian=1, data=rows.reshape(-1))
    np.testing.assert_array_equal(image_of(msg, "sensor_msgs/msg/Image"), img)
