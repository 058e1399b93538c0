"""Optics: depth-dependent defocus of a thin lens (the distortion is the camera model's, applied by the renderer).

The circle of confusion of a point at depth ``d`` with the lens focused at ``s`` (docs/methods.md, eq. CE-6)::

    c = f^2 |d - s| / (N d (s - f))          (m, on the sensor; f = fx * pixel_pitch, N the f-number)
    c_px = c / pixel_pitch

and the blur is a uniform disk of diameter ``c_px`` (geometric optics), applied per pixel from the depth map
by interpolating between images blurred at a ladder of disk diameters.
"""

from __future__ import annotations

import numpy as np

from .profile import Optics

#: disk diameters (px) of the blur ladder; a pixel's blur is interpolated between its two neighbours
_LADDER_STEP = 0.5


def coc_px(depth_m: np.ndarray, fx_px: float, o: Optics) -> np.ndarray:
    """Circle-of-confusion diameter (px, eq. CE-6) at ``depth_m`` (0 or inf: the background, at infinity)."""
    f = fx_px * o.pixel_pitch_m
    d = np.where((depth_m > 0) & np.isfinite(depth_m), depth_m, np.inf).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(np.isinf(d), f * f / (o.f_number * (o.focus_m - f)),
                     f * f * np.abs(d - o.focus_m) / (o.f_number * d * (o.focus_m - f)))
    return (c / o.pixel_pitch_m).astype(np.float32)


def disk_kernel(diameter_px: float, oversample: int = 9) -> np.ndarray:
    """A normalised uniform disk of ``diameter_px``, its pixels' covered fractions (by oversampling)."""
    r = max(diameter_px / 2.0, 1e-6)
    n = int(np.ceil(r - 0.5)) + 1
    g = (np.arange(-n * oversample, (n + 1) * oversample) + 0.5) / oversample - 0.5
    g = g[(g >= -n - 0.5) & (g <= n + 0.5)]
    xx, yy = np.meshgrid(g, g)
    inside = (xx**2 + yy**2 <= r * r).astype(np.float64)
    k = inside.reshape(2 * n + 1, oversample, 2 * n + 1, oversample).mean(axis=(1, 3))
    if k.sum() == 0:
        k[n, n] = 1.0
    return (k / k.sum()).astype(np.float32)


def defocus(img: np.ndarray, c_px: np.ndarray) -> np.ndarray:
    """``img`` (H, W[, C]) float32 blurred per pixel by a disk of diameter ``c_px`` (H, W)."""
    import cv2

    cmax = float(np.max(c_px)) if c_px.size else 0.0
    if cmax < 0.25:
        return img
    levels = np.arange(0.0, cmax + _LADDER_STEP, _LADDER_STEP)
    out = np.zeros_like(img)
    pos = np.clip(c_px / _LADDER_STEP, 0, len(levels) - 1)
    lo = np.floor(pos).astype(np.int32)
    w_hi = (pos - lo).astype(np.float32)
    for j, c in enumerate(levels):
        sel_lo, sel_hi = lo == j, (lo + 1) == j
        if not (sel_lo.any() or sel_hi.any()):
            continue
        b = img if c < 1e-6 else cv2.filter2D(img, -1, disk_kernel(c), borderType=cv2.BORDER_REFLECT)
        w = np.where(sel_lo, 1 - w_hi, 0) + np.where(sel_hi, w_hi, 0)
        out += b * (w[..., None] if img.ndim == 3 else w)
    return out
