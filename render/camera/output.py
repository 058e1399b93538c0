"""The output stage: Bayer mosaic and demosaicking, downsampling, gamma, 8-bit quantisation, JPEG."""

from __future__ import annotations

import io

import numpy as np

from fidtrack.vision.errors import UsageError


def mosaic(rgb: np.ndarray) -> np.ndarray:
    """An RGGB colour-filter array: (H, W, 3) -> (H, W), R at (0, 0), G at (0, 1) and (1, 0), B at (1, 1)."""
    m = np.empty(rgb.shape[:2], rgb.dtype)
    m[0::2, 0::2] = rgb[0::2, 0::2, 0]
    m[0::2, 1::2] = rgb[0::2, 1::2, 1]
    m[1::2, 0::2] = rgb[1::2, 0::2, 1]
    m[1::2, 1::2] = rgb[1::2, 1::2, 2]
    return m


def demosaic(raw: np.ndarray) -> np.ndarray:
    """RGGB raw (H, W) uint16 -> RGB (H, W, 3) uint16, OpenCV's edge-aware demosaicking."""
    import cv2

    return cv2.cvtColor(raw, cv2.COLOR_BayerRGGB2RGB_EA)


def downsample(img: np.ndarray, k: int) -> np.ndarray:
    """Area-average ``k x k`` blocks (the sensor's rows and columns over the output's)."""
    if k == 1:
        return img
    import cv2

    H, W = img.shape[:2]
    return cv2.resize(img, (W // k, H // k), interpolation=cv2.INTER_AREA)


def to_uint8(signal: np.ndarray, gamma: float) -> np.ndarray:
    """Signal (0-1, float) -> ``round(255 * signal ** (1 / gamma))`` uint8."""
    s = np.clip(signal, 0, 1)
    if gamma != 1:
        s = s ** np.float32(1.0 / gamma)
    return np.rint(s * 255).astype(np.uint8)


def jpeg(img: np.ndarray, quality: int) -> np.ndarray:
    """``img`` (H, W, 3) uint8 RGB through a baseline JPEG at ``quality`` (Pillow's libjpeg, 4:2:0 chroma),
    decoded back."""
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow comes with pyrender
        from fidtrack.vision.errors import PackageError

        raise PackageError("JPEG output needs Pillow: pip install pillow") from None
    if not 1 <= int(quality) <= 100:
        raise UsageError(f"JPEG quality must be in 1..100, got {quality}")
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=int(quality), subsampling=2)
    return np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"))
