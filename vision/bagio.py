"""The one ROS bag reader helper (through the optional ``rosbags`` package, pure Python; ROS 1 ``.bag``
files and ROS 2 bag folders, sqlite3 or mcap), shared by the camera-side bag source
(:mod:`fidtrack.vision.app.bags`) and the laser-log reader (:func:`fidtrack.vision.slam.logs.read_rosbag`).

It lives at the package's top level because both the application and the library read bags, and a
library module may not import :mod:`fidtrack.vision.app` (``tests/test_layering.py``). It imports only
``rosbags`` and :mod:`fidtrack.vision.errors`.

* :func:`is_bag`: a ``.bag`` file or a ROS 2 bag folder;
* :func:`open_bag`: an open ``AnyReader`` with the ROS 2 Humble typestore for bags without message
  definitions (:class:`~fidtrack.vision.errors.PackageError`, exit 3, when ``rosbags`` is missing; :class:`BagError`
  when the file is not a bag);
* :func:`connections`: the connections of the one topic of a message type (the one asked for, else the
  bag's only one), :class:`BagError` naming the topics otherwise;
* :func:`stamp`: a message's header stamp in seconds (the bag's receive time where the stamp is zero).
"""

from __future__ import annotations

from pathlib import Path

from fidtrack.vision.errors import PackageError, UsageError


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


__all__ = ["BagError", "connections", "is_bag", "open_bag", "stamp"]
