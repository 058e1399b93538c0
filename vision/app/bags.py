"""ROS bags through the ``rosbags`` package (pure Python; ROS 1 ``.bag`` files and ROS 2 bag folders, sqlite3
or mcap): what ``fidtrack live --source run.bag --topic /camera/image_raw`` and ``detect run.bag`` read.

* :func:`open_bag` / :func:`image_connections` / :func:`image_of`, behind
  :class:`fidtrack.vision.app.sources.BagSource`: ``sensor_msgs/Image`` (mono8, bgr8, rgb8, bgra8, rgba8, mono16 / 16UC1) or
  ``sensor_msgs/CompressedImage`` frames in bag order, timed by their header stamps (the bag's receive time
  where a stamp is zero);
* :func:`camera_from_bag`: the camera model of the first ``sensor_msgs/CameraInfo`` message (used when no
  ``--calib`` is given; a ``--calib`` that disagrees with it is reported);
* :func:`odometry_from_bag`: ``(t, u)`` with ``u = (v2, w2)`` from a ``nav_msgs/Odometry`` topic (its twist),
  in the form :func:`fidtrack.vision.app.live.load_odometry` returns.

Opening a bag, choosing a topic and reading stamps are :mod:`fidtrack.vision.bagio`'s (shared with the laser-log
reader :func:`fidtrack.vision.slam.logs.read_rosbag`; re-exported here). ``rosbags`` is an optional extra: ``pip install -e '.[ros]'``; without it a bag is refused with that line.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fidtrack.vision.bagio import BagError, connections, is_bag, open_bag, stamp
from fidtrack.vision.camera.imageio import ImageError, decode_image

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
ODOM_TYPE = "nav_msgs/msg/Odometry"


def image_of(msg, msgtype: str) -> np.ndarray:
    """The BGR (or grey, 8- or 16-bit) array of an Image or CompressedImage message."""
    import cv2

    if msgtype.endswith("CompressedImage"):
        return decode_image(bytes(msg.data), "compressed")
    enc = msg.encoding.lower()
    table = {"mono8": (np.uint8, 1), "8uc1": (np.uint8, 1), "bgr8": (np.uint8, 3), "rgb8": (np.uint8, 3),
             "8uc3": (np.uint8, 3), "bgra8": (np.uint8, 4), "rgba8": (np.uint8, 4), "mono16": (np.uint16, 1),
             "16uc1": (np.uint16, 1)}
    if enc not in table:
        raise ImageError(f"image encoding {msg.encoding!r} is not read (read: {', '.join(table)})")
    dtype, ch = table[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    itemsize = np.dtype(dtype).itemsize
    buf = np.frombuffer(bytes(msg.data), np.uint8)
    if step < w * ch * itemsize or buf.size < h * step:
        raise ImageError(f"image message of {buf.size} bytes is too short for {w}x{h} {msg.encoding}")
    rows = buf[: h * step].reshape(h, step)[:, : w * ch * itemsize]
    img = rows.copy().view(np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")).astype(dtype)
    img = img.reshape(h, w, ch) if ch > 1 else img.reshape(h, w)
    if enc == "rgb8":
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    elif enc == "rgba8":
        img = cv2.cvtColor(img, cv2.COLOR_RGBA2BGRA)
    return img


def camera_from_bag(path, topic: str | None = None, T_B_C=None):
    """The camera of the bag's first CameraInfo message (None when the bag has no CameraInfo topic)."""
    from fidtrack.vision.camera.model import CameraModel, default_mount

    r = open_bag(path)
    try:
        if topic is None and not any(c.msgtype == INFO_TYPE for c in r.connections):
            return None
        conns = connections(r, path, (INFO_TYPE,), topic, "camera_info")
        for conn, _, raw in r.messages(connections=conns):
            m = r.deserialize(raw, conn.msgtype)
            K = np.asarray(getattr(m, "k", getattr(m, "K", None)), float).reshape(3, 3)
            d = np.asarray(getattr(m, "d", getattr(m, "D", [])), float).reshape(-1)
            return CameraModel(K=K, width=int(m.width), height=int(m.height), dist=d,
                               T_B_C=default_mount() if T_B_C is None else T_B_C,
                               name=f"{conn.topic} in {Path(path).name}")
        return None
    finally:
        r.close()


def odometry_from_bag(path, topic: str) -> tuple[np.ndarray, np.ndarray]:
    """``(t (N,), u (N, 2))``: the follower's (v2, w2) from a nav_msgs/Odometry topic, sorted by time."""
    r = open_bag(path)
    try:
        conns = connections(r, path, (ODOM_TYPE,), topic, "odometry")
        ts, us = [], []
        for conn, t_ns, raw in r.messages(connections=conns):
            m = r.deserialize(raw, conn.msgtype)
            ts.append(stamp(m, t_ns))
            us.append((float(m.twist.twist.linear.x), float(m.twist.twist.angular.z)))
    finally:
        r.close()
    if not ts:
        raise BagError(f"{path}: the odometry topic {topic!r} holds no message")
    t, u = np.array(ts), np.array(us)
    o = np.argsort(t, kind="stable")
    return t[o], u[o]


__all__ = ["BagError", "camera_from_bag", "connections", "image_of", "is_bag", "odometry_from_bag", "open_bag",
           "stamp"]
