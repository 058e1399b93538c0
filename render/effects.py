"""Image effects for synthetic frames: exposure, gamma, blur, Gaussian noise."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fidtrack.vision.errors import RenderError


@dataclass(frozen=True)
class Effects:
    """Options applied in this order: exposure (gain), gamma, Gaussian blur, additive noise.

    Attributes
    ----------
    noise_sigma : float
        Standard deviation of additive Gaussian noise, grey levels (0-255).
    blur_sigma : float
        Gaussian blur sigma, pixels (0: none).
    exposure : float
        Gain on linear intensity (1: none).
    gamma : float
        Output = input ** (1 / gamma) on [0, 1] (1: none).
    """

    noise_sigma: float = 0.0
    blur_sigma: float = 0.0
    exposure: float = 1.0
    gamma: float = 1.0

    def __post_init__(self):
        for k in ("noise_sigma", "blur_sigma"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v >= 0):
                raise RenderError(f"{k} must be >= 0, got {v}")
        for k in ("exposure", "gamma"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise RenderError(f"{k} must be > 0, got {v}")

    @property
    def identity(self) -> bool:
        return self.noise_sigma == 0 and self.blur_sigma == 0 and self.exposure == 1 and self.gamma == 1


#: the look of rendered test and tracking frames: a camera's sensor noise and a slight defocus
CAMERA_LIKE = Effects(noise_sigma=2.0, blur_sigma=0.5)


def apply_effects(img: np.ndarray, fx: Effects, rng: np.random.Generator | None = None) -> np.ndarray:
    """Apply ``fx`` to a uint8 image; returns a new uint8 image."""
    if fx.identity:
        return img
    import cv2

    out = img.astype(np.float32)
    if fx.exposure != 1 or fx.gamma != 1:
        out = 255.0 * np.clip(out * (fx.exposure / 255.0), 0, 1) ** (1.0 / fx.gamma)
    if fx.blur_sigma > 0:
        out = cv2.GaussianBlur(out, (0, 0), fx.blur_sigma)
    if fx.noise_sigma > 0:
        rng = rng if rng is not None else np.random.default_rng()
        noise = rng.standard_normal(out.shape, dtype=np.float32)
        out = cv2.scaleAdd(noise, float(fx.noise_sigma), out)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)
