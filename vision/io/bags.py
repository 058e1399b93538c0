"""ROS bags, the one reader: ROS 1 ``.bag`` files and ROS 2 bag folders (sqlite3 or mcap), through the optional
``rosbags`` package (pure Python; ``pip install -e '.[ros]'``, without it a bag is refused with that line).

Opening and choosing topics:

* :func:`is_bag`: a ``.bag`` file or a ROS 2 bag folder;
* :func:`open_bag`: an open ``AnyReader`` with the ROS 2 Humble typestore for bags without message
  definitions (:class:`~fidtrack.vision.errors.PackageError`, exit 3, when ``rosbags`` is missing; :class:`BagError`
  when the file is not a bag);
* :func:`connections`: the connections of the one topic of a message type (the one asked for, else the
  bag's only one), :class:`BagError` naming the topics otherwise;
* :func:`stamp`: a message's header stamp in seconds (the bag's receive time where the stamp is zero).

The messages, as plain data:

* :func:`image_of`: ``sensor_msgs/Image`` (mono8, bgr8, rgb8, bgra8, rgba8, mono16 / 16UC1) or
  ``sensor_msgs/CompressedImage`` as an array (what ``fidtrack live --source run.bag --topic ...`` and
  ``detect run.bag`` read, through :class:`fidtrack.vision.app.sources.BagSource`);
* :func:`camera_info_from_bag`: the first ``sensor_msgs/CameraInfo`` message as a
  :class:`~fidtrack.vision.io.calibration.CameraCalibration` (the camera model:
  :func:`fidtrack.vision.camera.files.camera_from_bag`);
* :func:`odometry_from_bag`: ``(t, u)`` with ``u = (v2, w2)`` from a ``nav_msgs/Odometry`` topic (its twist);
* :func:`laser_log_from_bag`: ``sensor_msgs/LaserScan`` scans with the ``nav_msgs/Odometry`` pose at each, a
  :class:`~fidtrack.vision.io.scans.LaserLog` (``fidtrack slam run.bag``).

Writing (``fidtrack bag FOLDER --out run.bag``):

* :func:`write_image_bag`: frames as ``sensor_msgs/Image`` messages (or ``CompressedImage`` PNGs), each
  with a ``sensor_msgs/CameraInfo`` message when a calibration is given; a ROS 1 ``.bag`` or a ROS 2 bag
  folder (sqlite3, or mcap when the name ends in ``.mcap``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fidtrack.vision.errors import PackageError, UsageError
from fidtrack.vision.io.calibration import CameraCalibration
from fidtrack.vision.io.images import ImageError, decode_image
from fidtrack.vision.io.scans import LaserLog, LogError, Scan

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
ODOM_TYPE = "nav_msgs/msg/Odometry"
SCAN_TYPE = "sensor_msgs/msg/LaserScan"


class BagError(UsageError):
    """A bag that cannot be read, or lacks the topic asked for (exit 2)."""


def is_bag(path) -> bool:
    """A ROS 1 ``.bag`` file or a ROS 2 bag folder (with its ``metadata.yaml``)."""
    p = Path(path)
    return (p.is_file() and p.suffix == ".bag") or (p.is_dir() and (p / "metadata.yaml").is_file())


def open_bag(path):
    """An open ``rosbags`` AnyReader of the bag (PackageError when rosbags is missing, BagError when the bag is
    unreadable)."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise PackageError(f"{path}: reading ROS bags needs the rosbags package: pip install -e '.[ros]'") from None
    if not Path(path).exists():
        raise BagError(f"{path}: no such bag")
    try:
        r = AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        r.open()
    except Exception as e:  # noqa: BLE001 - rosbags raises its own errors for a file that is not a bag
        raise BagError(f"{path}: not a readable ROS bag ({type(e).__name__}: {e})") from None
    return r


def connections(reader, path, types, topic, what, option: str = "--topic", required: bool = True):
    """The connections of the one topic of ``types`` (``topic`` when given). BagError naming the topics when
    the topic asked for is missing, when there are several (choose one with ``option``), or when there is
    none and ``required``; ``[]`` when there is none and not ``required``."""
    conns = [c for c in reader.connections if c.msgtype in types]
    if topic is not None:
        conns = [c for c in conns if c.topic == topic]
        if not conns:
            have = sorted({c.topic for c in reader.connections if c.msgtype in types})
            raise BagError(f"{path}: no {what} topic {topic!r}; {what} topics: {', '.join(have) or 'none'}")
    topics = sorted({c.topic for c in conns})
    if not topics and not required:
        return []
    if len(topics) != 1:
        raise BagError(f"{path}: {'no' if not topics else 'several'} {what} topics"
                       + (f" ({', '.join(topics)}): choose one with {option}" if topics else ""))
    return [c for c in conns if c.topic == topics[0]]


def stamp(msg, t_bag_ns: int) -> float:
    """Seconds of a message's header stamp (the bag's receive time where the stamp is zero)."""
    s = msg.header.stamp
    sec, nsec = int(getattr(s, "sec", 0)), int(getattr(s, "nanosec", 0))
    return sec + nsec * 1e-9 if (sec or nsec) else t_bag_ns * 1e-9


def image_of(msg, msgtype: str) -> np.ndarray:
    """The array of an Image or CompressedImage message: (H, W) grey or (H, W, C) BGR(A), uint8 or uint16.

    Raises
    ------
    ImageError : an encoding not read, a message too short for its size, or compressed data that is no image.
    """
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


def camera_info_from_bag(path, topic: str | None = None) -> CameraCalibration | None:
    """The bag's first CameraInfo message: K (3, 3) px, distortion (n,), image size px, no mount, named
    ``"<topic> in <bag>"``. None when no ``topic`` is asked for and the bag has no CameraInfo topic."""
    r = open_bag(path)
    try:
        if topic is None and not any(c.msgtype == INFO_TYPE for c in r.connections):
            return None
        conns = connections(r, path, (INFO_TYPE,), topic, "camera_info")
        for conn, _, raw in r.messages(connections=conns):
            m = r.deserialize(raw, conn.msgtype)
            K = np.asarray(getattr(m, "k", getattr(m, "K", None)), float).reshape(3, 3)
            d = np.asarray(getattr(m, "d", getattr(m, "D", [])), float).reshape(-1)
            return CameraCalibration(K=K, dist=d, width=int(m.width), height=int(m.height), T_B_C=None,
                                     name=f"{conn.topic} in {Path(path).name}")
        return None
    finally:
        r.close()


def odometry_from_bag(path, topic: str) -> tuple[np.ndarray, np.ndarray]:
    """``(t (N,) s, u (N, 2))``: the follower's (v2 m/s, w2 rad/s) from a nav_msgs/Odometry topic's twist,
    sorted by time (the form :func:`fidtrack.vision.app.live.load_odometry` returns)."""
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


def laser_log_from_bag(path, scan_topic: str | None = None, odom_topic: str | None = None) -> LaserLog:
    """Read sensor_msgs/LaserScan and nav_msgs/Odometry from a ROS 1 or ROS 2 bag.

    Each topic is the one given, else the bag's only one (several: an error naming them; the odometry may be
    absent). Each scan takes the odometry pose interpolated at its time (the nearest one outside the
    odometry span); stamps are the header stamps (the bag's receive time where a stamp is zero). Ranges that
    are not finite, at or above ``range_max`` or below ``range_min`` are no return (``nan``).

    Raises
    ------
    LogError : the bag has no LaserScan topic or message.
    """
    p = Path(path)
    raw, odo = [], []
    reader = open_bag(p)
    try:
        cs = connections(reader, p, (SCAN_TYPE,), scan_topic, "sensor_msgs/LaserScan", "--scan-topic",
                         required=False)
        co = connections(reader, p, (ODOM_TYPE,), odom_topic, "nav_msgs/Odometry", "--odom-topic",
                         required=False)
        if not cs:
            raise LogError(f"{p}: no sensor_msgs/LaserScan topic")
        for conn, t_ns, data in reader.messages(connections=cs + co):
            msg = reader.deserialize(data, conn.msgtype)
            t = stamp(msg, t_ns)
            if conn.msgtype.endswith("LaserScan"):
                r = np.asarray(msg.ranges, float)
                stated = int(round((msg.angle_max - msg.angle_min) / msg.angle_increment)) + 1 \
                    if msg.angle_increment > 0 else len(r)
                if len(r) < stated:
                    raise LogError(f"{p}: a LaserScan on {conn.topic} at t = {t:.3f} s has {len(r)} ranges, fewer than "
                                   f"the {stated} its angles state ({msg.angle_min:.4f} to {msg.angle_max:.4f} rad "
                                   f"by {msg.angle_increment:.6f})")
                a = msg.angle_min + np.arange(len(r)) * msg.angle_increment
                r = np.where(~np.isfinite(r) | (r >= msg.range_max) | (r < max(msg.range_min, 1e-6)), np.nan, r)
                raw.append((t, r, a, float(msg.range_max)))
            else:
                q = msg.pose.pose.orientation
                yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
                odo.append((t, msg.pose.pose.position.x, msg.pose.pose.position.y, yaw))
    finally:
        reader.close()
    if not raw:
        raise LogError(f"{p}: no sensor_msgs/LaserScan messages")
    odo = np.array(sorted(odo), float).reshape(-1, 4)
    scans = []
    for t, r, a, mr in raw:
        if len(odo):
            th = np.unwrap(odo[:, 3])
            pose = np.array([np.interp(t, odo[:, 0], odo[:, 1]), np.interp(t, odo[:, 0], odo[:, 2]),
                             math.remainder(float(np.interp(t, odo[:, 0], th)), 2 * math.pi)])
        else:
            pose = np.zeros(3)
        scans.append(Scan(r, a, t, pose, mr, np.zeros(3), "LaserScan", 0))
    return LaserLog(str(p), scans, [], {"LaserScan": len(raw), "Odometry": len(odo), "skipped": 0}, odo)


def bag_kind(path) -> str:
    """What :func:`write_image_bag` writes at ``path``: ``"ros1"`` for a ``.bag`` name, ``"mcap"`` for a
    ``.mcap`` name (a ROS 2 bag folder in the mcap storage), ``"ros2"`` otherwise (a ROS 2 bag folder, sqlite3)."""
    suffix = Path(path).suffix.lower()
    return "ros1" if suffix == ".bag" else "mcap" if suffix == ".mcap" else "ros2"


def _header(store, ros1: bool, t: float, frame_id: str, seq: int):
    Time, Header = store.types["builtin_interfaces/msg/Time"], store.types["std_msgs/msg/Header"]
    sec = int(math.floor(t))
    nsec = min(int(round((t - sec) * 1e9)), 999_999_999)
    stamp_ = Time(sec=sec, nanosec=nsec)
    return Header(seq=seq, stamp=stamp_, frame_id=frame_id) if ros1 else Header(stamp=stamp_, frame_id=frame_id)


def _image_msg(store, img: np.ndarray, header):
    """A sensor_msgs/Image of a (H, W) mono8 / mono16 or (H, W, 3) bgr8 / (H, W, 4) bgra8 array."""
    Image = store.types["sensor_msgs/msg/Image"]
    a = np.ascontiguousarray(img)
    if a.dtype not in (np.uint8, np.uint16):
        raise ImageError(f"frames of {a.dtype} are not written (uint8 or uint16)")
    ch = 1 if a.ndim == 2 else a.shape[2]
    enc = {(1, 1): "mono8", (1, 2): "mono16", (3, 1): "bgr8", (4, 1): "bgra8"}.get((ch, a.dtype.itemsize))
    if enc is None:
        raise ImageError(f"frames of {ch} channels of {a.dtype} are not written (mono8, mono16, bgr8, bgra8)")
    a = a.astype(a.dtype.newbyteorder("<"), copy=False)
    h, w = a.shape[:2]
    return Image(header=header, height=h, width=w, encoding=enc, is_bigendian=0, step=w * ch * a.dtype.itemsize,
                 data=np.frombuffer(a.tobytes(), np.uint8))


def _info_msg(store, ros1: bool, c: CameraCalibration, header):
    Info, RoI = store.types["sensor_msgs/msg/CameraInfo"], store.types["sensor_msgs/msg/RegionOfInterest"]
    K = np.asarray(c.K, float).reshape(3, 3)
    D = np.asarray(c.dist, float).reshape(-1)
    R, P = np.eye(3).reshape(-1), np.hstack([K, np.zeros((3, 1))]).reshape(-1)
    kw = dict(D=D, K=K.reshape(-1), R=R, P=P) if ros1 else dict(d=D, k=K.reshape(-1), r=R, p=P)
    model = "rational_polynomial" if D.size > 5 else "plumb_bob"
    return Info(header=header, height=int(c.height), width=int(c.width), distortion_model=model, binning_x=0,
                binning_y=0, roi=RoI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False), **kw)


def _odometry_msg(store, header, v: float, w: float):
    g = store.types
    V3, Cov = g["geometry_msgs/msg/Vector3"], np.zeros(36)
    pose = g["geometry_msgs/msg/PoseWithCovariance"](
        pose=g["geometry_msgs/msg/Pose"](position=g["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                         orientation=g["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
        covariance=Cov)
    twist = g["geometry_msgs/msg/TwistWithCovariance"](
        twist=g["geometry_msgs/msg/Twist"](linear=V3(x=float(v), y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=float(w))),
        covariance=Cov)
    return g[ODOM_TYPE](header=header, child_frame_id="base_link", pose=pose, twist=twist)


def write_image_bag(path, frames, calibration: CameraCalibration | None = None, *,
                    topic: str | None = "/camera/image_raw", compressed_topic: str | None = None,
                    info_topic: str = "/camera/camera_info", frame_id: str = "camera", odometry=None,
                    odom_topic: str = "/odom", receive_delay_s: float = 0.0, kind: str | None = None) -> int:
    """Write ``frames`` to a new bag at ``path``; return the number of frames written.

    Parameters
    ----------
    path : a ``.bag`` file (ROS 1), a ``.mcap`` name (a ROS 2 bag folder in the mcap storage) or any other
        name (a ROS 2 bag folder, sqlite3); it must not exist.
    frames : iterable of ``(t, image)``: ``t`` the frame's time in seconds (>= 0; the header stamp),
        ``image`` (H, W) uint8 / uint16 grey or (H, W, 3) BGR uint8 (or (H, W, 4) BGRA).
    calibration : written as a ``sensor_msgs/CameraInfo`` on ``info_topic`` beside every frame (K, the
        distortion, the image size; R the identity, P = [K | 0]); None: no camera_info topic.
    topic : the ``sensor_msgs/Image`` topic (None: none).
    compressed_topic : a ``sensor_msgs/CompressedImage`` topic with each frame as a PNG (lossless); None: none.
    odometry : iterable of ``(t s, v m/s, w rad/s)``, written as ``nav_msgs/Odometry`` twists on ``odom_topic``
        (the form :func:`odometry_from_bag` reads); None: none.
    receive_delay_s : each message's receive time in the bag after its header stamp (a recorder's latency).
    kind : ``"ros1"``, ``"ros2"`` or ``"mcap"``; default :func:`bag_kind` of ``path``.

    Raises
    ------
    PackageError : rosbags is missing (exit 3).
    BagError : ``path`` exists, a time is negative, or rosbags refuses to write it; nothing is left at ``path``.
    ImageError : a frame of a type no image message holds.
    """
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise PackageError(f"{path}: writing ROS bags needs the rosbags package: pip install -e '.[ros]'") from None
    p = Path(path)
    kind = kind or bag_kind(p)
    if kind not in ("ros1", "ros2", "mcap"):
        raise BagError(f"{path}: unknown bag kind {kind!r} (ros1, ros2, mcap)")
    if p.exists():
        raise BagError(f"{path}: exists already; give a new name (a bag is never overwritten)")
    if topic is None and compressed_topic is None:
        raise BagError(f"{path}: no image topic to write")
    ros1 = kind == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:
        from rosbags.rosbag1 import Writer
        writer = Writer(p)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        writer = Writer(p, version=8, storage_plugin=StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3)
    job = _BagJob(store, ros1, frame_id, int(round(receive_delay_s * 1e9)))
    try:
        return job.write(writer, p, frames, calibration, topic, compressed_topic, info_topic, odometry, odom_topic)
    except BaseException:  # nothing half-written is left behind (the path did not exist)
        _remove(p)
        raise


def _remove(p: Path) -> None:
    """A file, or a folder with what it holds (a half-written ROS 2 bag)."""
    if p.is_dir() and not p.is_symlink():
        for q in sorted(p.rglob("*"), key=lambda q: len(q.parts), reverse=True):
            q.rmdir() if q.is_dir() and not q.is_symlink() else q.unlink()
        p.rmdir()
    elif p.exists() or p.is_symlink():
        p.unlink()


class _BagJob:
    """One bag being written: the typestore, the serialiser, the header maker."""

    IMAGE, COMPRESSED = "sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"

    def __init__(self, store, ros1: bool, frame_id: str, delay_ns: int):
        self.store, self.ros1, self.frame_id, self.delay_ns = store, ros1, frame_id, delay_ns
        self.ser = store.serialize_ros1 if ros1 else store.serialize_cdr

    def header(self, t: float, seq: int, path):
        t = float(t)
        if not math.isfinite(t) or t < 0:
            raise BagError(f"{path}: message {seq} has the time {t!r} s; bag times are >= 0")
        h = _header(self.store, self.ros1, t, self.frame_id, seq)
        return h, h.stamp.sec * 1_000_000_000 + h.stamp.nanosec + self.delay_ns

    def write(self, writer, path, frames, calibration, topic, compressed_topic, info_topic, odometry, odom_topic):
        n = 0
        try:
            with writer:
                add = lambda name, t: writer.add_connection(name, t, typestore=self.store)  # noqa: E731
                c_img = add(topic, self.IMAGE) if topic is not None else None
                c_cmp = add(compressed_topic, self.COMPRESSED) if compressed_topic is not None else None
                c_inf = add(info_topic, INFO_TYPE) if calibration is not None else None
                c_odo = add(odom_topic, ODOM_TYPE) if odometry is not None else None
                for t, img in frames:
                    header, ns = self.header(t, n, path)
                    if c_img is not None:
                        writer.write(c_img, ns, self.ser(_image_msg(self.store, img, header), self.IMAGE))
                    if c_cmp is not None:
                        import cv2

                        ok, buf = cv2.imencode(".png", img)
                        if not ok:
                            raise ImageError(f"frame {n} cannot be encoded as PNG")
                        msg = self.store.types[self.COMPRESSED](header=header, format="png",
                                                                data=np.frombuffer(buf.tobytes(), np.uint8))
                        writer.write(c_cmp, ns, self.ser(msg, self.COMPRESSED))
                    if c_inf is not None:
                        writer.write(c_inf, ns, self.ser(_info_msg(self.store, self.ros1, calibration, header),
                                                         INFO_TYPE))
                    n += 1
                for k, (t, v, w) in enumerate(odometry or ()):
                    header, ns = self.header(t, k, path)
                    writer.write(c_odo, ns, self.ser(_odometry_msg(self.store, header, v, w), ODOM_TYPE))
        except (BagError, ImageError):
            raise
        except Exception as e:  # noqa: BLE001 - rosbags raises its own errors
            raise BagError(f"{path}: rosbags could not write the bag ({type(e).__name__}: {e})") from None
        return n


__all__ = ["IMAGE_TYPES", "INFO_TYPE", "ODOM_TYPE", "SCAN_TYPE", "BagError", "camera_info_from_bag", "connections",
           "image_of", "is_bag", "laser_log_from_bag", "odometry_from_bag", "open_bag", "stamp", "bag_kind",
           "write_image_bag"]
