"""The two entry points of the camera-effects model.

* :func:`apply_image_effects`: a rendered linear image and its depth -> the camera's 8-bit output (defocus,
  vignetting, the sensor, Bayer, downsampling, gamma, JPEG);
* :func:`render_frame`: one frame with the time-domain effects (motion blur from sub-frames integrated in
  linear light, the rolling shutter), then :func:`apply_image_effects`, with its ground truth.

:class:`CameraSequence` runs :func:`render_frame` over a sequence (the auto-exposure's state, the lighting
change, the counters).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.geometry.transforms import apply_T, inv_T

from ..truth import frame_truth
from ..world import World
from . import optics, output, sensor
from .motion import image_motion_px, subframe_count
from .profile import CameraProfile
from .shutter import corner_times, row_times, row_weights


def sensor_camera(camera: CameraModel, profile: CameraProfile) -> CameraModel:
    """The camera the renderer renders for ``profile``: ``camera`` with ``output.downsample`` times its rows
    and columns."""
    k = int(profile.output.downsample)
    return camera if k == 1 else camera.scaled(k)


def effects_rng(seed: int, i: int, profile: CameraProfile) -> np.random.Generator:
    """The effects' noise of frame ``i``: drawn from (the run's seed, the profile's seed, i) alone."""
    return np.random.default_rng([int(seed), int(profile.seed), int(i), 2])


def apply_image_effects(linear: np.ndarray, depth: np.ndarray | None, camera: CameraModel, profile: CameraProfile,
                        rng: np.random.Generator, exposure_s: float | None = None) -> tuple[np.ndarray, dict]:
    """The image-level effects of ``profile`` on one rendered frame.

    Parameters
    ----------
    linear : (H*k, W*k, 3) float32
        Linear radiance, 0-1 (1: white paper in the scene's light), at the sensor's resolution (``k`` =
        ``profile.output.downsample``; :func:`sensor_camera`).
    depth : (H*k, W*k) float or None
        Depth along the optical axis, m (0: nothing, at infinity); None: no defocus.
    camera : CameraModel
        The output camera (``W`` x ``H``; its fx sets the focal length of eq. CE-6).
    profile : CameraProfile
    rng : numpy Generator
        The frame's noise (:func:`effects_rng`).
    exposure_s : float or None
        The exposure time, s (None: ``profile.exposure.time_s``, or metered on this frame with auto-exposure).

    Returns
    -------
    image : (H, W, 3) uint8 RGB
    info : dict
        ``exposure_s``, ``level`` (the mean output level, 0-1, what auto-exposure meters), ``saturated``
        (fraction of output pixels at 255), ``coc_px`` (the largest circle of confusion, output px).

    In order: defocus (eq. CE-6), vignetting, the sensor (eqs. CE-3 to CE-5; on the RGGB mosaic with
    ``bayer``), demosaicking, downsampling, the gamma and 8-bit quantisation, JPEG.
    """
    s, o, op = profile.sensor, profile.output, profile.optics
    k = int(o.downsample)
    img = np.ascontiguousarray(linear, dtype=np.float32)
    info = {"coc_px": 0.0}
    if op.f_number is not None and depth is not None:
        c = optics.coc_px(depth, camera.K[0, 0] * k, op)
        info["coc_px"] = round(float(c.max()) / k, 4)
        img = optics.defocus(img, c)
    if s.white_e_per_s is not None and s.vignetting > 0:
        img = img * sensor.vignetting(img.shape, s.vignetting)[..., None]
    if s.white_e_per_s is None:
        sig = np.clip(img, 0, 1)
        t_exp = profile.exposure.time_s if exposure_s is None else exposure_s
    else:
        t_exp = exposure_s
        if t_exp is None:
            a = profile.exposure.auto
            t_exp = profile.exposure.time_s if a is None else sensor.metered_exposure(img, s, a, o.gamma)
        if o.bayer:
            raw = sensor.expose(output.mosaic(img), s, t_exp, rng)
            dn = output.demosaic(raw)
        else:
            dn = sensor.expose(img, s, t_exp, rng)
        sig = sensor.signal(dn, s)
    sig = output.downsample(sig, k)
    out = output.to_uint8(sig, o.gamma)
    info["level"] = round(float(out.mean()) / 255.0, 5)
    info["saturated"] = round(float(np.mean(out == 255)), 5)
    if o.jpeg_quality is not None:
        out = output.jpeg(out, o.jpeg_quality)
    info["exposure_s"] = float(t_exp)
    return out, info


@dataclass
class CameraFrame:
    """One frame of :func:`render_frame`: ``image`` (H, W, 3) uint8 RGB, ``linear`` (sensor-resolution float32
    linear light before the image effects), ``depth`` (the middle sub-frame's, sensor resolution, m),
    ``truth`` (:mod:`fidtrack.render.truth`, at the frame's time, plus ``camera_effects``), ``subframes``,
    and per-stage timings (s)."""

    image: np.ndarray
    linear: np.ndarray
    depth: np.ndarray
    truth: dict
    subframes: int
    info: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)


def _linear_pass(renderer, world: World) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    color, depth = renderer.render_scene(renderer.build_scene(world))
    lin = renderer.finish(color.astype(np.float32) * np.float32(1 / 255))
    return lin, depth


def _depth_out(renderer, depth: np.ndarray) -> np.ndarray:
    import cv2

    d = depth.astype(np.float32)
    if renderer._map_x is not None:
        d = cv2.remap(d, renderer._map_x, renderer._map_y, cv2.INTER_NEAREST)
    cam = renderer.camera
    if d.shape[:2] != (cam.height, cam.width):
        d = cv2.resize(d, (cam.width, cam.height), interpolation=cv2.INTER_NEAREST)
    return d


def _marker_points(world: World, camera: CameraModel):
    """The code corners of every marker of ``world`` in the camera frame, in frame_truth's order: list of (4, 3)."""
    T_C_W = inv_T(world.T_W_follower @ camera.T_B_C)
    out = []
    for rb in world.robots:
        for f in range(rb.spec.faces_per_robot):
            out.append(apply_T(T_C_W @ rb.T_W_B, rb.spec.code_corners(f)))
    for lm in world.loose_markers:
        s = lm.code_size / 2
        out.append(apply_T(T_C_W @ lm.T_W_M, np.array([[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0]])))
    return out


def shutter_truth(world_at: Callable[[float], World], camera: CameraModel, line_delay_s: float) -> list:
    """Per marker (frame_truth's order): ``(corners (4, 2) px, times (4,) s)`` where each code corner is when
    its row is read out (eq. CE-2; :func:`fidtrack.render.camera.shutter.corner_times`)."""
    n = len(_marker_points(world_at(0.0), camera))
    if n == 0:
        return []

    def pts(t):
        return np.concatenate(_marker_points(world_at(t), camera))

    ok = np.all(pts(0.0)[:, 2] > 1e-6)
    if not ok:
        P0 = pts(0.0)
        res = []
        for m in range(n):
            Pm = P0[4 * m:4 * m + 4]
            if np.all(Pm[:, 2] > 1e-6):
                uv, tt = corner_times(lambda t, m=m: pts(t)[4 * m:4 * m + 4], camera, line_delay_s)
                res.append((uv, tt))
            else:
                res.append((None, None))
        return res
    uv, tt = corner_times(pts, camera, line_delay_s)
    return [(uv[4 * m:4 * m + 4], tt[4 * m:4 * m + 4]) for m in range(n)]


def render_frame(renderer, world_at: Callable[[float], World], profile: CameraProfile, rng: np.random.Generator,
                 camera: CameraModel | None = None, t: float = 0.0, exposure_s: float | None = None) -> CameraFrame:
    """Render one frame with the time-domain effects of ``profile``, then the image effects.

    Parameters
    ----------
    renderer : SceneRenderer
        For :func:`sensor_camera` ``(camera, profile)``.
    world_at : callable
        ``world_at(dt)``: what the frame shows ``dt`` seconds after the frame's time (the middle row's read-out
        time; :func:`fidtrack.render.camera.motion.moving_world`).
    profile : CameraProfile
    rng : numpy Generator
    camera : CameraModel or None
        The output camera (default: the renderer's).
    t : float
        The frame's time in the sequence, s (the lighting change's phase).
    exposure_s : float or None
        As :func:`apply_image_effects`.

    The image is the sub-frames at ``t_k`` evenly from ``-RS/2 - T/2`` to ``RS/2 + T/2`` (``RS = (H - 1) *
    line_delay``; ``n`` odd, from the motion: :func:`fidtrack.render.camera.motion.subframe_count`),
    integrated in linear light, row by row over each row's exposure window (eqs. CE-1, CE-2). The truth is
    at the frame's time (the middle sub-frame: ``corners``); with a rolling shutter each marker also has
    ``corners_shutter`` and ``corner_times_s`` (the corner where its row is read).
    """
    t0 = time.perf_counter()
    cam = camera or renderer.camera
    scam = renderer.camera
    k = int(profile.output.downsample)
    L, sh = profile.lighting, profile.shutter
    renderer.ambient, renderer.light = L.ambient, L.light
    renderer.extra_lights, renderer.shadows, renderer.face_roughness = L.lights, L.shadows, L.face_roughness
    world0 = world_at(0.0)
    gain = 1.0 + L.change * math.sin(2 * math.pi * t / L.change_period_s) if L.change else 1.0
    lin0, depth0 = _linear_pass(renderer, world0)
    a = profile.exposure.auto
    if exposure_s is None and a is not None and profile.sensor.white_e_per_s is not None:
        exposure_s = sensor.metered_exposure(lin0 * np.float32(gain), profile.sensor, a, profile.output.gamma)
    T = profile.exposure.time_s if exposure_s is None else float(exposure_s)
    RS = (cam.height - 1) * sh.line_delay_s
    half = RS / 2 + T / 2
    motion = image_motion_px(world_at, cam, -half, half) if half > 0 else 0.0
    n = subframe_count(motion, profile.motion.subframe_px, profile.motion.max_subframes)
    t1 = time.perf_counter()
    if n == 1:
        lin = lin0
    else:
        h = 2 * half / (n - 1)
        ts = np.linspace(-half, half, n)  # the trapezoid rule: the ends' intervals reach h / 2 beyond the window
        rows_t = row_times((np.arange(scam.height) + 0.5) / k - 0.5, cam.height, sh.line_delay_s)
        W = row_weights(rows_t, ts, h, T).astype(np.float32)
        lin = np.zeros_like(lin0)
        mid = n // 2
        for j, tj in enumerate(ts):
            wj = W[:, j]
            if not wj.any():
                continue
            img = lin0 if j == mid else _linear_pass(renderer, world_at(float(tj)))[0]
            lin += img * wj[:, None, None]
    if gain != 1.0:
        lin = lin * np.float32(gain)
    t2 = time.perf_counter()
    depth = _depth_out(renderer, depth0)
    image, info = apply_image_effects(lin, depth, cam, profile, rng, exposure_s=T)
    t3 = time.perf_counter()
    truth = frame_truth(world0, cam, depth0, renderer._render_cam)
    fx = {"profile": profile.name, "exposure_s": round(T, 9), "line_delay_s": sh.line_delay_s,
          "subframes": n, "motion_px": round(motion, 4), "light_gain": round(gain, 6), **info,
          "time": "the middle row's read-out" if sh.line_delay_s > 0 else "the exposure's midpoint"}
    if sh.line_delay_s > 0:
        for rec, (uv, tt) in zip(truth["markers"], shutter_truth(world_at, cam, sh.line_delay_s)):
            rec["corners_shutter"] = None if uv is None or not np.all(np.isfinite(uv)) else np.round(uv, 4).tolist()
            rec["corner_times_s"] = None if tt is None else np.round(tt, 9).tolist()
    truth["camera_effects"] = fx
    t4 = time.perf_counter()
    return CameraFrame(image=image, linear=lin, depth=depth, truth=truth, subframes=n, info=fx,
                       timings={"plan": t1 - t0, "subframes": t2 - t1, "image": t3 - t2, "truth": t4 - t3})


class CameraSequence:
    """:func:`render_frame` over a sequence: auto-exposure reacting to the frames' brightness with its delay
    (:class:`fidtrack.render.camera.sensor.ExposureControl`), the lighting change, the counts.

    ``frame(world_at, t, i)`` renders frame ``i`` at time ``t``; ``counts``: frames, sub-frames in all,
    exposure changes, and the seconds spent."""

    def __init__(self, renderer, profile: CameraProfile, camera: CameraModel | None = None, seed: int = 0):
        self.r, self.p, self.cam, self.seed = renderer, profile, camera or renderer.camera, int(seed)
        a = profile.exposure.auto
        self.ae = None if a is None or profile.sensor.white_e_per_s is None else \
            sensor.ExposureControl(a, profile.exposure.time_s)
        self.counts = {"frames": 0, "subframes": 0, "exposure_changes": 0, "render_s": 0.0}

    def frame(self, world_at: Callable[[float], World], t: float, i: int) -> CameraFrame:
        T = None if self.ae is None else self.ae.next_exposure()
        if T is None and self.p.exposure.auto is None:
            T = self.p.exposure.time_s
        t0 = time.perf_counter()
        fr = render_frame(self.r, world_at, self.p, effects_rng(self.seed, i, self.p), self.cam, t=t, exposure_s=T)
        if self.ae is not None:
            self.ae.observe(fr.info["level"])
            self.counts["exposure_changes"] = self.ae.changes
        c = self.counts
        c["frames"] += 1
        c["subframes"] += fr.subframes
        c["render_s"] += time.perf_counter() - t0
        return fr
