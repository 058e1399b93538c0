"""Image-space degradations for the robustness bench (``bench/bench_robustness.py``), each in issue 27's units.

These are stand-ins applied to already rendered grey frames, until the renderer's physical camera-effects
model (issue 27, point 1: profiles with sub-frame motion blur, rolling shutter, a sensor, optics, JPEG)
lands. The one seam is :func:`degrade`: ``(gray, effect, severity, rng, faces) -> gray``; switching the bench
to the profiles means replacing that function's body (and :data:`SEVERITIES`' units) only.

Effects and their severity units (the harsh level of issue 27's acceptance in :data:`HARSH`):

* ``motion_blur``: a linear motion blur of ``N`` px (a box kernel ``N`` px long, 1 px wide, at an angle
  drawn per frame from ``rng``): the image integrated over an exposure during which it moved by ``N`` px.
* ``defocus``: a Gaussian blur of standard deviation ``sigma`` px.
* ``shadow``: a hard shadow edge through the middle of the visible faces (a straight line at an angle drawn per
  frame), the image on one side multiplied by the light fraction ``f`` (in linear light: 8-bit values are
  gamma 2.2 encoded, so the grey levels scale by ``f ** (1 / 2.2)``).
* ``contrast``: the contrast cut to ``c`` (a share, 1 = unchanged) about the image's mean grey level.
* ``overexposure``: the exposure raised by ``s`` stops (the grey levels multiplied by ``2 ** s``, whites clipped
  at 255: black cells become grey, white cells and the quiet zone saturate).
* ``jpeg``: JPEG encoding and decoding at quality ``q`` (OpenCV's ``imencode``).
* ``noise``: additive Gaussian noise of ``sigma`` grey levels, rounded and clipped to 0-255.
"""

from __future__ import annotations

import numpy as np

#: effect -> severities from mild to harsh, in the effect's own units (module text)
SEVERITIES = {
    "motion_blur": (3, 6, 9, 12),        # px
    "defocus": (0.6, 1.2, 1.8, 2.4),     # Gaussian sigma, px
    "shadow": (0.7, 0.5, 0.3, 0.15),     # light fraction in the shadow
    "contrast": (0.75, 0.5, 0.25, 0.15),  # share of the contrast kept
    "overexposure": (0.5, 1.0, 1.5, 2.0),  # stops
    "jpeg": (95, 70, 50, 30),            # quality
    "noise": (4, 8, 12, 16),             # sigma, grey levels
}
#: the unit of each effect's severity, for the tables
UNITS = {"motion_blur": "px", "defocus": "sigma px", "shadow": "light", "contrast": "share", "overexposure": "stops",
         "jpeg": "quality", "noise": "sigma grey"}
#: issue 27's harsh level of each effect (acceptance: the visible-face recall averaged over these >= 0.95)
HARSH = {"motion_blur": 9, "defocus": 1.8, "shadow": 0.3, "contrast": 0.25, "overexposure": 2.0, "jpeg": 30,
         "noise": 12}
EFFECTS = tuple(SEVERITIES)


def motion_kernel(length: float, angle: float) -> np.ndarray:
    """A normalised linear motion-blur kernel ``length`` px long at ``angle`` rad (image x right, y down),
    drawn with sub-pixel line sampling (square, odd size)."""
    n = int(np.ceil(length)) | 1
    n = max(n, 3)
    k = np.zeros((n, n), np.float64)
    c = (n - 1) / 2
    for t in np.linspace(-length / 2, length / 2, 8 * n):
        x, y = c + t * np.cos(angle), c + t * np.sin(angle)
        x0, y0 = int(np.floor(x)), int(np.floor(y))
        fx, fy = x - x0, y - y0
        for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
            if 0 <= x0 + dx < n and 0 <= y0 + dy < n:
                k[y0 + dy, x0 + dx] += w
    return k / k.sum()


def degrade(gray: np.ndarray, effect: str, severity: float, rng: np.random.Generator,
            faces: list | None = None) -> np.ndarray:
    """``gray`` (H, W) uint8 degraded by ``effect`` at ``severity`` (module text; units in :data:`UNITS`).

    ``rng``: the frame's generator (angles, noise); ``faces``: the visible faces' true (4, 2) corners, where the
    shadow edge is put (through their mean; the image centre without). Returns a new (H, W) uint8 image.
    """
    import cv2

    g = np.asarray(gray)
    if effect == "motion_blur":
        k = motion_kernel(float(severity), float(rng.uniform(0, np.pi)))
        return np.clip(np.rint(cv2.filter2D(g.astype(np.float32), -1, k, borderType=cv2.BORDER_REPLICATE)), 0,
                       255).astype(np.uint8)
    if effect == "defocus":
        return np.clip(np.rint(cv2.GaussianBlur(g.astype(np.float32), (0, 0), float(severity))), 0,
                       255).astype(np.uint8)
    if effect == "shadow":
        H, W = g.shape
        c = np.mean(np.concatenate([np.asarray(f, float) for f in faces]), 0) if faces else np.array([W / 2, H / 2])
        a = float(rng.uniform(0, np.pi))
        yy, xx = np.mgrid[0:H, 0:W]
        side = (xx - c[0]) * np.sin(a) - (yy - c[1]) * np.cos(a) > 0
        out = g.astype(np.float64)
        out[side] *= float(severity) ** (1 / 2.2)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)
    if effect == "contrast":
        m = float(g.mean())
        return np.clip(np.rint(m + float(severity) * (g.astype(np.float64) - m)), 0, 255).astype(np.uint8)
    if effect == "overexposure":
        return np.clip(np.rint(g.astype(np.float64) * 2.0 ** float(severity)), 0, 255).astype(np.uint8)
    if effect == "jpeg":
        ok, buf = cv2.imencode(".jpg", g, [cv2.IMWRITE_JPEG_QUALITY, int(severity)])
        return cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    if effect == "noise":
        return np.clip(np.rint(g + rng.normal(0.0, float(severity), g.shape)), 0, 255).astype(np.uint8)
    raise ValueError(f"unknown effect {effect!r}; one of {', '.join(EFFECTS)}")
