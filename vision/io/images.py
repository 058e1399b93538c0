"""Image files: read whole or refused with a clear :class:`ImageError`, never half an image; and
:func:`to_gray8`, the one conversion of any image array to grey uint8 (the detector's input).

``cv2.imread`` decodes a truncated JPEG into a partly grey image with only a
warning, and returns ``None`` for everything else that goes wrong; here every
failure has a reason. JPEG files must end with their EOI marker, PNG files
with their IEND chunk, BMP files must hold the bytes their header declares.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fidtrack.vision.errors import FidtrackError

#: file extensions every command treats as images (the folder scans of ``detect`` and ``live``)
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")
#: refuse images larger than this (pixels) rather than exhaust memory
MAX_PIXELS = 400_000_000


class ImageError(FidtrackError):
    """An image file is missing, unreadable, corrupt, truncated or not an image."""


def _check_complete(data: bytes, suffix: str) -> None:
    if data[:3] == b"\xff\xd8\xff":
        tail = data.rstrip(b"\x00")[-2:]
        if tail != b"\xff\xd9":
            raise ImageError("truncated JPEG (no end-of-image marker)")
    elif data[:8] == b"\x89PNG\r\n\x1a\n":
        if b"IEND" not in data[-16:]:
            raise ImageError("truncated PNG (no IEND chunk)")
    elif data[:2] == b"BM" and len(data) >= 6:
        declared = int.from_bytes(data[2:6], "little")
        if declared > len(data):
            raise ImageError(f"truncated BMP ({len(data)} of {declared} bytes)")


def decode_image(data: bytes, name: str = "<bytes>") -> np.ndarray:
    """Decode image bytes (grey, colour, 8- or 16-bit) or raise :class:`ImageError`.

    Parameters
    ----------
    data : bytes, the encoded file (PNG, JPEG, BMP, TIFF, PGM/PPM, WebP).
    name : str, the file's name, for its suffix.

    Returns
    -------
    (H, W) or (H, W, C) array, uint8 or uint16 (float32/float64 only when finite); colour in OpenCV's BGR(A).
    """
    import cv2

    if len(data) == 0:
        raise ImageError("empty file")
    _check_complete(data, Path(name).suffix.lower())
    buf = np.frombuffer(data, np.uint8)
    try:
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    except cv2.error as e:
        raise ImageError(f"cannot decode: {str(e).strip().splitlines()[-1]}") from None
    if img is None:
        raise ImageError("not a readable image (unknown format or corrupt data)")
    if img.size == 0 or img.shape[0] == 0 or img.shape[1] == 0:
        raise ImageError(f"image has zero size {img.shape}")
    if img.shape[0] * img.shape[1] > MAX_PIXELS:
        raise ImageError(f"image too large ({img.shape[1]}x{img.shape[0]} pixels; limit {MAX_PIXELS})")
    if img.dtype not in (np.uint8, np.uint16):
        if img.dtype == np.float32 or img.dtype == np.float64:
            if not np.all(np.isfinite(img)):
                raise ImageError("floating-point image with NaN or inf")
        else:
            raise ImageError(f"unsupported pixel type {img.dtype}")
    return img


def load_image(path: str | Path) -> np.ndarray:
    """Read an image file completely, or raise :class:`ImageError` saying why not.

    Returns
    -------
    (H, W) or (H, W, C) array, as :func:`decode_image`.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ImageError("file not found") from None
    except IsADirectoryError:
        raise ImageError("is a directory") from None
    except OSError as e:
        raise ImageError(f"cannot read: {e.strerror or e}") from None
    return decode_image(data, path.name)


def _as_float32(a: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore", invalid="ignore"):  # out-of-range values become inf: refused below
        return a.astype(np.float32)


def to_gray8(img: np.ndarray) -> np.ndarray:
    """Grey uint8 view of a grey/colour, 8/16-bit or float image: (H, W) or (H, W, C) -> (H, W) uint8.

    16-bit and float images are stretched between their 0.1 and 99.9
    percentiles (a 12-bit camera in a 16-bit container is then not nearly
    black); colour is converted with OpenCV's BGR weights (BGRA drops alpha).
    """
    import cv2

    a = np.asarray(img)
    if a.ndim == 3 and a.shape[2] in (3, 4) and a.dtype not in (np.uint8, np.uint16, np.float32):
        a = a.astype(np.uint8) * 255 if a.dtype == bool else _as_float32(a)  # what cvtColor accepts
    if a.ndim == 3:
        if a.shape[2] == 1:
            a = a[:, :, 0]
        elif a.shape[2] == 3:
            a = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY)
        elif a.shape[2] == 4:
            a = cv2.cvtColor(a, cv2.COLOR_BGRA2GRAY)
        else:
            raise ImageError(f"unsupported channel count {a.shape[2]}")
    elif a.ndim != 2:
        raise ImageError(f"an image must be 2-D (grey) or 3-D (colour), got shape {a.shape}")
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise ImageError(f"image has zero size {a.shape}")
    if a.dtype == np.uint8:
        return np.ascontiguousarray(a)
    if a.dtype == bool:
        return a.astype(np.uint8) * 255
    f = _as_float32(a)
    if not np.all(np.isfinite(f)):
        raise ImageError("image has NaN or inf pixels")
    lo, hi = np.percentile(f, [0.1, 99.9])
    if hi <= lo:
        return np.zeros(a.shape, np.uint8) if hi == 0 else np.full(a.shape, 128, np.uint8)
    return np.clip((f - lo) * (255.0 / (hi - lo)), 0, 255).astype(np.uint8)
