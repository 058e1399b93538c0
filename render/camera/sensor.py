"""The sensor: photo-electrons with shot and read noise, full well, gain, the ADC, vignetting, auto-exposure.

Per pixel (docs/methods.md, "The camera-effects model", eqs. CE-3 to CE-5)::

    mu_e = L * V(r) * white_e_per_s * t_exp                         (CE-3, e-)
    n_e  = min(Poisson(mu_e) + Normal(0, read_noise_e^2), full_well_e),  >= 0     (CE-4)
    DN   = clip(round(gain_dn_per_e * n_e + black_level_dn), 0, 2^bits - 1)       (CE-5)
    s    = (DN - black_level_dn) / (2^bits - 1 - black_level_dn)    (the signal, 0-1)

with ``L`` the rendered linear radiance (0-1, white paper under the scene's light near 1) and
``V(r) = 1 - vignetting * r^2`` (``r`` = 1 at the image corner).
"""

from __future__ import annotations

import math

import numpy as np

from .profile import AutoExposure, Sensor


def vignetting(shape: tuple, k: float) -> np.ndarray:
    """``V(r) = 1 - k r^2`` (H, W) float32, ``r`` the distance from the image centre over the corner's."""
    H, W = shape[:2]
    y = (np.arange(H, dtype=np.float32) - (H - 1) / 2) ** 2
    x = (np.arange(W, dtype=np.float32) - (W - 1) / 2) ** 2
    r2 = (y[:, None] + x[None, :]) / np.float32(((H - 1) / 2) ** 2 + ((W - 1) / 2) ** 2)
    return 1.0 - np.float32(k) * r2


def dn_max(s: Sensor) -> float:
    return float(2 ** int(s.adc_bits) - 1)


def expose(L: np.ndarray, s: Sensor, t_exp: float, rng: np.random.Generator) -> np.ndarray:
    """Linear radiance ``L`` (..., float, 0-1, vignetting applied) -> raw DN (same shape, uint16), eqs.
    CE-3 to CE-5."""
    mu = np.maximum(L, 0).astype(np.float64) * (s.white_e_per_s * t_exp)
    e = rng.poisson(mu).astype(np.float32)
    if s.read_noise_e > 0:
        e += rng.standard_normal(e.shape, dtype=np.float32) * np.float32(s.read_noise_e)
    np.clip(e, 0, s.full_well_e, out=e)
    dn = np.rint(e * np.float32(s.gain_dn_per_e) + np.float32(s.black_level_dn))
    return np.clip(dn, 0, dn_max(s)).astype(np.uint16)


def signal(dn: np.ndarray, s: Sensor) -> np.ndarray:
    """Raw DN -> the signal (float32, 0-1) after black-level subtraction."""
    return np.clip((dn.astype(np.float32) - s.black_level_dn) / np.float32(dn_max(s) - s.black_level_dn), 0, 1)


def mean_level(L_small: np.ndarray, s: Sensor, t_exp: float, gamma: float) -> float:
    """The noise-free mean output level (0-1, after the gamma) of ``L_small`` exposed for ``t_exp``."""
    sig = np.minimum(L_small * (s.white_e_per_s * t_exp), s.full_well_e) * s.gain_dn_per_e
    sig = np.clip(sig / (dn_max(s) - s.black_level_dn), 0, 1)
    return float(np.mean(sig ** (1.0 / gamma)))


def metered_exposure(L: np.ndarray, s: Sensor, a: AutoExposure, gamma: float) -> float:
    """The exposure time (s) whose mean output level is ``a.target`` (bisection in log t, within
    ``[a.min_s, a.max_s]``): what a settled auto-exposure gives on this frame."""
    small = L[::4, ::4].astype(np.float32)
    lo, hi = math.log(a.min_s), math.log(a.max_s)
    if mean_level(small, s, a.max_s, gamma) <= a.target:
        return a.max_s
    if mean_level(small, s, a.min_s, gamma) >= a.target:
        return a.min_s
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if mean_level(small, s, math.exp(mid), gamma) < a.target:
            lo = mid
        else:
            hi = mid
    return math.exp(0.5 * (lo + hi))


class ExposureControl:
    """Auto-exposure over a sequence: ``log t_k = log t_(k-1) + rate * log(target / m_(k-1-delay))``.

    ``next_exposure()`` gives the exposure of the coming frame from the output levels ``observe()``
    recorded ``delay_frames`` frames before; the first frames use the profile's ``time_s``. Every change
    of more than 2 % is counted (``changes``)."""

    def __init__(self, auto: AutoExposure, t0: float):
        self.a, self.t = auto, float(min(max(t0, auto.min_s), auto.max_s))
        self.levels: list[float] = []
        self.changes = 0

    def next_exposure(self) -> float:
        k = len(self.levels) - 1 - self.a.delay_frames
        if k >= 0 and self.levels[k] > 0:
            t = math.exp(math.log(self.t) + self.a.rate * math.log(self.a.target / self.levels[k]))
            t = min(max(t, self.a.min_s), self.a.max_s)
            self.changes += abs(math.log(t / self.t)) > 0.02  # a change of more than 2 %
            self.t = t
        return self.t

    def observe(self, level: float) -> None:
        self.levels.append(float(level))
