"""``fidtrack bag FOLDER --out run.bag``: a folder of frames as a ROS bag (ROS 1 ``.bag``, ROS 2 folder or
``.mcap``), with ``sensor_msgs/CameraInfo`` from ``--calib``, for ``fidtrack live --source run.bag``."""

from __future__ import annotations


def add_arguments(p):
    p.add_argument("folder", metavar="FOLDER", help="a folder of image files (PNG, JPEG, ...), taken in name order")
    p.add_argument("--out", required=True, metavar="BAG",
                   help="the bag to write: NAME.bag (ROS 1), NAME.mcap (a ROS 2 bag folder, mcap storage) or any "
                        "other NAME (a ROS 2 bag folder, sqlite3); never overwritten")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="frame k at --start + k / HZ seconds (default: the files' own times, from names that are "
                        "times in s, ms or ns such as 1700000000.033.png)")
    p.add_argument("--start", type=float, default=0.0, metavar="S",
                   help="the first frame's time with --rate, seconds (default 0)")
    p.add_argument("--calib", default=None, metavar="FILE",
                   help="camera calibration (OpenCV YAML or ROS camera_info) written as sensor_msgs/CameraInfo "
                        "beside every frame (default: no camera_info topic)")
    p.add_argument("--topic", default="/camera/image_raw",
                   help="the image topic (default /camera/image_raw)")
    p.add_argument("--info-topic", default="/camera/camera_info",
                   help="the camera_info topic (default /camera/camera_info)")
    p.add_argument("--compressed", action="store_true",
                   help="also each frame as a sensor_msgs/CompressedImage PNG (lossless) on TOPIC/compressed "
                        "(default: sensor_msgs/Image only)")


def frame_times(files, rate: float | None, start: float = 0.0) -> list[float]:
    """Each file's time in seconds: ``start + k / rate`` with a rate, else its name's number (s, ms or ns,
    :func:`fidtrack.vision.app.sources.timestamp_from_name`); UsageError when a name is not a time."""
    from fidtrack.vision.app.sources import timestamp_from_name
    from fidtrack.vision.errors import UsageError

    if rate is not None:
        return [start + k / rate for k in range(len(files))]
    times = [timestamp_from_name(p.stem) for p in files]
    bad = [p.name for p, t in zip(files, times) if t is None]
    if bad:
        raise UsageError(f"{bad[0]}: the file names are not times ({len(bad)} of {len(files)}); give --rate HZ")
    if any(b <= a for a, b in zip(times, times[1:])):
        raise UsageError("the times in the file names do not increase in name order; give --rate HZ")
    return times


def run(args) -> int:
    from pathlib import Path

    from fidtrack.vision.errors import UsageError
    from fidtrack.vision.io.bags import bag_kind, write_image_bag
    from fidtrack.vision.io.calibration import read_calibration
    from fidtrack.vision.io.images import IMAGE_EXTENSIONS, ImageError, load_image

    folder, out = Path(args.folder), Path(args.out)
    if not folder.is_dir():
        raise UsageError(f"{folder}: {'not a folder' if folder.exists() else 'no such folder'}")
    if args.rate is not None and not args.rate > 0:
        raise UsageError(f"--rate must be > 0 Hz, not {args.rate:g}")
    if out.exists():
        raise UsageError(f"{out}: exists already; give a new --out (a bag is never overwritten)")
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS)
    if not files:
        raise UsageError(f"{folder}: no image files ({', '.join(IMAGE_EXTENSIONS)})")
    times = frame_times(files, args.rate, args.start)
    calib = read_calibration(args.calib) if args.calib else None
    size = {}

    def frames():
        for p, t in zip(files, times):
            try:
                img = load_image(p)
            except ImageError as e:
                raise UsageError(f"{p}: {e}") from None
            h, w = img.shape[:2]
            size.setdefault("wh", (w, h))
            if calib is not None and (w, h) != (calib.width, calib.height):
                raise UsageError(f"{p.name} is {w}x{h} px, --calib {args.calib} is {calib.width}x{calib.height}")
            if (w, h) != size["wh"]:
                raise UsageError(f"{p.name} is {w}x{h} px, the first frame {size['wh'][0]}x{size['wh'][1]}")
            yield t, img

    n = write_image_bag(out, frames(), calib, topic=args.topic, info_topic=args.info_topic,
                        compressed_topic=f"{args.topic}/compressed" if args.compressed else None)
    kind = {"ros1": "ROS 1 bag", "ros2": "ROS 2 bag, sqlite3", "mcap": "ROS 2 bag, mcap"}[bag_kind(out)]
    w, h = size["wh"]
    span = times[-1] - times[0]
    info = f", camera_info on {args.info_topic}" if calib is not None else ", no camera_info (no --calib)"
    topics = args.topic + (f" and {args.topic}/compressed" if args.compressed else "")
    print(f"{out}: {n} frames {w}x{h} on {topics} over {span:.3f} s{info} ({kind})")
    return 0
